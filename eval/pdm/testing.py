"""Random scorer inputs for property tests and fuzzing: small road scenes, degenerate maps, wild trajectories.

Everything is drawn from a numpy ``Generator``, so a seed reproduces a case. The scenes are valid inputs, not
plausible driving: a straight two-lane road (or a degenerate map), a few agents, the ego near the lane.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.frames import global_to_ego, poses_to_ego_states
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    FRAME_INTERVAL_US,
    NUM_SCORING_FRAMES,
    STATE_SIZE,
    TRACKED_OBJECT_TYPES,
    AgentIndex,
    AgentTracks,
    EgoStates,
    FloatArray,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    StateIndex,
    TrafficLights,
    TrafficLightStatus,
    str_array,
)

#: Trajectory families the fuzzer draws from.
TRAJECTORY_KINDS: tuple[str, ...] = ("standing", "forward", "reversing", "jump", "spinning", "noise", "reference")
#: Map families: a normal straight road, one tiny polygon, a map that does not reach the ego.
MAP_KINDS: tuple[str, ...] = ("road", "tiny", "far")
#: Allowed values per sub-score (NaN never allowed).
ALLOWED_VALUES: dict[str, tuple[float, ...] | None] = {
    "no_at_fault_collisions": (0.0, 0.5, 1.0),
    "drivable_area_compliance": (0.0, 1.0),
    "driving_direction_compliance": (0.0, 0.5, 1.0),
    "traffic_light_compliance": (0.0, 1.0),
    "ego_progress": None,  # anywhere in [0, 1]
    "time_to_collision_within_bound": (0.0, 1.0),
    "lane_keeping": (0.0, 1.0),
    "history_comfort": (0.0, 1.0),
}


def _rect(x0: float, x1: float, y0: float, y1: float) -> FloatArray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def random_scene_inputs(rng: np.random.Generator, map_kind: str = "road") -> SceneInputs:
    """A small random scene in a UTM-like frame: ``map_kind`` in MAP_KINDS, 0-5 agents, optional red light."""
    origin = np.array([664000.0, 3997000.0]) + rng.uniform(-3000, 3000, 2)
    yaw = float(rng.uniform(-np.pi, np.pi))
    c, s = np.cos(yaw), np.sin(yaw)

    def to_global(xy: FloatArray) -> FloatArray:
        return origin + np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)

    t0 = int(1_620_000_000_000_000 + rng.integers(0, 10**12))
    lane_w = float(rng.uniform(3.0, 3.8))
    if map_kind == "road":
        rings = [_rect(-60, 140, -lane_w, lane_w), _rect(-60, 140, -lane_w, 0), _rect(-60, 140, 0, lane_w),
                 _rect(30, 50, -lane_w, lane_w), _rect(30, 50, -lane_w, 0)]
        layers = ["ROADBLOCK", "LANE", "LANE", "INTERSECTION", "LANE_CONNECTOR"]
    elif map_kind == "tiny":
        rings, layers = [_rect(-0.5, 0.5, -0.5, 0.5)], ["ROADBLOCK"]
    elif map_kind == "far":
        rings, layers = [_rect(500, 520, 500, 520), _rect(500, 520, 500, 510)], ["ROADBLOCK", "LANE"]
    else:
        raise ValueError(f"unknown map kind {map_kind!r}")
    tokens = [f"m{i}" for i in range(len(rings))]
    route_lanes = [t for t, layer in zip(tokens, layers) if layer in ("LANE", "LANE_CONNECTOR")]
    center_x = np.arange(-60.0, 160.0, 1.0)
    centerline_local = np.stack([center_x, np.full_like(center_x, -lane_w / 2)], axis=1)
    centerline = np.concatenate([to_global(centerline_local), np.full((center_x.shape[0], 1), yaw)], axis=1)

    speed = float(rng.choice([0.0, rng.uniform(0, 20)]))
    ego_local = np.array([0.0, -lane_w / 2 + rng.normal(0, 0.3)])
    heading = float(np.arctan2(np.sin(yaw + rng.normal(0, 0.05)), np.cos(yaw + rng.normal(0, 0.05))))
    initial = np.zeros(STATE_SIZE)
    initial[[StateIndex.X, StateIndex.Y]] = to_global(ego_local)
    initial[StateIndex.HEADING] = heading
    initial[StateIndex.VELOCITY_X] = speed
    initial[StateIndex.ACCELERATION_X] = float(rng.uniform(-1.5, 1.0))
    past_times = t0 + np.array([-1_500_000, -1_000_000, -500_000, 0], dtype=np.int64)
    past = np.repeat(initial[None], 4, axis=0)
    back = np.array([-1.5, -1.0, -0.5, 0.0]) * speed
    past[:, StateIndex.X] += np.cos(heading) * back
    past[:, StateIndex.Y] += np.sin(heading) * back
    initial_states = EgoStates(np.array([t0], dtype=np.int64), initial[None])
    human = np.stack([np.arange(1, 9) * 0.5 * speed, np.zeros(8), np.zeros(8)], axis=1)

    num_agents = int(rng.integers(0, 6))
    times = t0 + FRAME_INTERVAL_US * np.arange(NUM_SCORING_FRAMES, dtype=np.int64)
    states = np.zeros((num_agents, NUM_SCORING_FRAMES, AGENT_STATE_SIZE))
    valid = rng.random((num_agents, NUM_SCORING_FRAMES)) > 0.1
    types = rng.choice(np.asarray(TRACKED_OBJECT_TYPES[:-1]), size=num_agents)
    for a in range(num_agents):
        start = np.array([rng.uniform(-20, 80), rng.uniform(-2 * lane_w, 2 * lane_w)])
        v = rng.uniform(-15, 15) if types[a] in ("VEHICLE", "BICYCLE", "PEDESTRIAN") else 0.0
        xs = start[0] + v * 0.1 * np.arange(NUM_SCORING_FRAMES)
        pts = to_global(np.stack([xs, np.full_like(xs, start[1])], axis=1))
        states[a, :, AgentIndex.X : AgentIndex.Y + 1] = pts
        states[a, :, AgentIndex.HEADING] = yaw if v >= 0 else float(np.arctan2(-s, -c))
        states[a, :, AgentIndex.VELOCITY_X] = c * v
        states[a, :, AgentIndex.VELOCITY_Y] = s * v
        states[a, :, AgentIndex.LENGTH] = rng.uniform(0.5, 12)
        states[a, :, AgentIndex.WIDTH] = rng.uniform(0.5, 3)
        states[a, :, AgentIndex.HEIGHT] = 1.5
    states[~valid] = 0.0
    connector = [t for t, layer in zip(tokens, layers) if layer == "LANE_CONNECTOR"]
    status = rng.choice([int(TrafficLightStatus.RED), int(TrafficLightStatus.GREEN)], size=(len(connector), NUM_SCORING_FRAMES))
    reference_poses = np.stack([np.arange(1, 9) * 0.5 * max(speed, 1.0), np.zeros(8), np.zeros(8)], axis=1)
    lanes = LaneGraph.empty()
    return SceneInputs(
        token=f"fuzz{int(rng.integers(0, 2**40)):010x}",
        initial=initial_states,
        past=EgoStates(past_times, past),
        human_future=human,
        reference=poses_to_ego_states(initial_states, reference_poses, 0.5),
        reference_kind="external",
        map=MapPolygons(str_array(tokens), str_array(layers), Polygons.from_exteriors([to_global(r) for r in rings])),
        lanes=lanes,
        route=Route(str_array(["rb0"]), str_array(route_lanes), centerline),
        agents=AgentTracks(str_array(f"ag{a}" for a in range(num_agents)), str_array(types.tolist()), times, states, valid),
        past_agents=AgentTracks.empty(past_times[:3]),
        traffic_lights=TrafficLights(str_array(connector), times, status.astype(np.int8)),
    )


def random_trajectories(rng: np.random.Generator, inputs: SceneInputs, kind: str, count: int = 4) -> FloatArray:
    """``count`` ego-frame trajectories [count, 8, 3] of family ``kind`` (TRAJECTORY_KINDS)."""
    t = np.arange(1, 9) * 0.5
    out = np.zeros((count, 8, 3))
    for k in range(count):
        if kind == "standing":
            continue
        if kind == "forward":
            out[k, :, 0] = rng.uniform(0, 20) * t + rng.uniform(-1, 1) * t**2
            out[k, :, 1] = rng.normal(0, 1) * t**2 / 4
        elif kind == "reversing":
            out[k, :, 0] = -rng.uniform(0, 5) * t
        elif kind == "jump":
            out[k] = rng.uniform(-1000, 1000, size=(8, 3))
        elif kind == "spinning":
            out[k, :, 2] = rng.uniform(-20, 20) * t
            out[k, :, 0] = rng.uniform(0, 3) * t
        elif kind == "noise":
            out[k] = rng.normal(0, 5, size=(8, 3))
        elif kind == "reference":
            origin = inputs.initial_state[: StateIndex.HEADING + 1]
            out[k] = global_to_ego(origin, inputs.reference.states[1:9, : StateIndex.HEADING + 1])
        else:
            raise ValueError(f"unknown trajectory kind {kind!r}")
    return out


def check_allowed(sub_scores: FloatArray, names: tuple[str, ...]) -> list[str]:
    """Problems of ``sub_scores: [..., 8]`` against ALLOWED_VALUES (empty when all values are allowed)."""
    problems = []
    for j, name in enumerate(names):
        values = sub_scores[..., j]
        allowed = ALLOWED_VALUES[name]
        if not np.isfinite(values).all():
            problems.append(f"{name}: non-finite value")
        elif allowed is None:
            if ((values < 0) | (values > 1)).any():
                problems.append(f"{name}: value outside [0, 1]")
        elif not np.isin(values, allowed).all():
            problems.append(f"{name}: value outside {allowed}")
    return problems
