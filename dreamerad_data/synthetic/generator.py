"""Synthetic scenes: road network, ego and traffic composed into a validated ``Scene``.

Determinism: scene ``index`` of ``seed`` draws everything from
``np.random.default_rng(np.random.SeedSequence([seed, index]))`` in a fixed order, so the same (seed, index, config)
gives bit-identical arrays on every run and machine, and scenes can be made in any order or in parallel.
"""

from __future__ import annotations

import datetime
import math
from collections.abc import Iterator

import numpy as np

from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from dreamerad_data.synthetic.agents import sample_agents
from dreamerad_data.synthetic.config import PlacementConfig, SynthConfig
from dreamerad_data.synthetic.ego import ego_history, human_future_poses, sample_ego_start, simulate_follower
from dreamerad_data.synthetic.geometry import Placement
from dreamerad_data.synthetic.roads import RoadLayout, build_road_map, route_for_lane, sample_road_layout
from dreamerad_data.synthetic.tracks import past_agent_tracks, to_agent_tracks
from eval.pdm.frames import poses_to_ego_states
from eval.pdm.inputs import (
    FRAME_INTERVAL_S,
    FRAME_INTERVAL_US,
    NUM_SCORING_FRAMES,
    NUM_TRAJECTORY_POSES,
    TRAJECTORY_INTERVAL_S,
    SceneInputs,
    StateIndex,
    TrafficLights,
    VehicleParameters,
    str_array,
)

#: Generator name and version recorded in every scene's provenance.
GENERATOR_NAME: str = "dreamerad_data.synthetic v1"
#: Past detections are at these offsets from the planning frame [s].
PAST_AGENT_OFFSETS_S: tuple[float, ...] = (-1.5, -1.0, -0.5)
#: The default configuration (frozen, so safe to share).
DEFAULT_CONFIG: SynthConfig = SynthConfig()


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """The per-scene random generator: ``default_rng(SeedSequence([seed, index]))``."""
    return np.random.default_rng(np.random.SeedSequence([seed, index]))


def _token(rng: np.random.Generator) -> str:
    """16 hex characters."""
    return rng.bytes(8).hex()


def _placement(rng: np.random.Generator, config: PlacementConfig) -> Placement:
    """Random rotation and UTM-like offset."""
    rotation = float(rng.uniform(-math.pi, math.pi))
    x = config.origin_x_m + float(rng.uniform(-config.origin_spread_m, config.origin_spread_m))
    y = config.origin_y_m + float(rng.uniform(-config.origin_spread_m, config.origin_spread_m))
    return Placement(rotation, x, y)


def _time_and_log(rng: np.random.Generator, config: PlacementConfig) -> tuple[int, str]:
    """Planning-frame timestamp [us] and a nuPlan-pattern log name ``YYYY.MM.DD.HH.MM.SS_veh-NN_SSSSS_EEEEE``."""
    time_us = int(rng.integers(*config.timestamp_us))
    start_s = time_us // 1_000_000 - int(rng.integers(*config.log_elapsed_s))
    stamp = datetime.datetime.fromtimestamp(start_s, tz=datetime.timezone.utc).strftime("%Y.%m.%d.%H.%M.%S")
    vehicle = int(rng.integers(config.vehicle_number[0], config.vehicle_number[1] + 1))
    first = int(rng.integers(*config.log_first_index))
    last = first + int(rng.integers(*config.log_index_span))
    return time_us, f"{stamp}_veh-{vehicle:02d}_{first:05d}_{last:05d}"


def _layout_tags(layout: RoadLayout) -> list[str]:
    tags = [layout.kind]
    if layout.num_forward_lanes > 1:
        tags.append("multi_lane")
    if layout.num_oncoming_lanes:
        tags.append("oncoming_lanes")
    if not math.isfinite(layout.speed_limit_mps):
        tags.append("speed_limit_missing")
    return tags


def generate_scene(seed: int, index: int, split: str, config: SynthConfig = DEFAULT_CONFIG) -> Scene:
    """Scene ``index`` of the synthetic set ``seed`` (see the module docstring for the random stream)."""
    rng = scene_rng(seed, index)
    vehicle = VehicleParameters()
    token = _token(rng)
    placement = _placement(rng, config.placement)
    time_us, log_name = _time_and_log(rng, config.placement)
    kind = config.road.kinds[int(rng.integers(len(config.road.kinds)))]

    # 1. Road network.
    layout = sample_road_layout(rng, config.road, kind)
    road_map = build_road_map(layout, placement, rng, config.road)

    # 2. Ego start and traffic (road frame).
    ego = sample_ego_start(rng, layout, config.ego, vehicle)
    frame_times_s = np.arange(NUM_SCORING_FRAMES) * FRAME_INTERVAL_S
    tracks = sample_agents(rng, layout, ego, config.agents, vehicle, frame_times_s)
    agent_tokens = [_token(rng) for _ in range(tracks.num_agents)]

    # 3. Ego history, human future (IDM lane follower) and the reference built from it.
    initial, past = ego_history(layout, placement, ego, config.ego, vehicle, time_us)
    ell, _ = simulate_follower(layout, ego, tracks, config.ego, vehicle, FRAME_INTERVAL_S)
    step = round(TRAJECTORY_INTERVAL_S / FRAME_INTERVAL_S)
    pose_frames = step * np.arange(1, NUM_TRAJECTORY_POSES + 1)
    human_future = human_future_poses(layout, placement, ego, initial, ell, pose_frames, config.ego)
    reference = poses_to_ego_states(initial, human_future, TRAJECTORY_INTERVAL_S)

    # 4. Global tracks and past detections.
    frame_time_us = time_us + FRAME_INTERVAL_US * np.arange(NUM_SCORING_FRAMES, dtype=np.int64)
    agents = to_agent_tracks(tracks, layout.line, placement, agent_tokens, frame_time_us)
    past_agents = past_agent_tracks(agents, np.asarray(PAST_AGENT_OFFSETS_S), time_us)
    lights = TrafficLights(
        str_array([]), frame_time_us.copy(), np.zeros((0, NUM_SCORING_FRAMES), dtype=np.int8)
    )

    inputs = SceneInputs(
        token=token,
        initial=initial,
        past=past,
        human_future=human_future,
        reference=reference,
        reference_kind="human",
        map=road_map.map,
        lanes=road_map.lanes,
        route=route_for_lane(road_map, ego.lane_index),
        agents=agents,
        past_agents=past_agents,
        traffic_lights=lights,
        vehicle=vehicle,
    )
    roles = list(dict.fromkeys(tracks.roles.tolist()))
    tags = tuple(
        _layout_tags(layout)
        + roles
        + (["ego_stationary"] if ego.speed_mps == 0.0 else [])
        + (["nonzero_initial_steering"] if initial.states[0, StateIndex.STEERING_ANGLE] != 0.0 else [])
    )
    curve = f", radius {layout.curve_radius_m:.0f} m" if kind == "curve" else ""
    description = (
        f"{kind} road{curve}, {layout.num_forward_lanes} lane(s) forward / {layout.num_oncoming_lanes} oncoming, "
        f"lane width {layout.lane_width_m:.2f} m; ego in lane {ego.lane_index} at {ego.speed_mps:.1f} m/s; "
        f"agents: {', '.join(roles) if roles else 'none'}"
    )
    return Scene(
        identity=SceneIdentity(token=token, log_name=log_name, timestamp_us=time_us, split=split, kind=kind),
        inputs=inputs,
        provenance=Provenance(
            source="synthetic", generator=GENERATOR_NAME, seed=seed, tags=tags, description=description
        ),
    )


def generate_scenes(
    seed: int, start: int, count: int, split: str, config: SynthConfig = DEFAULT_CONFIG
) -> Iterator[Scene]:
    """Scenes ``start`` ... ``start + count - 1`` of the synthetic set ``seed``."""
    for index in range(start, start + count):
        yield generate_scene(seed, index, split, config)
