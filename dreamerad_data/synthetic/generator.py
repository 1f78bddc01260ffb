"""Synthetic scenes: road network, ego and traffic composed into a validated ``Scene``; groups of frames.

Determinism: scene ``index`` of ``seed`` draws everything from
``np.random.default_rng(np.random.SeedSequence([seed, index]))`` in a fixed order, so the same (seed, index, config)
gives bit-identical arrays on every run and machine, and scenes can be made in any order or in parallel. The other
frames of a world (its previous frame, its stage-2 follow-ups) replay the same draws at another time; their tokens
and perturbations come from ``SeedSequence([seed, index, ...])`` streams of their own.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from dreamerad_data.synthetic.agents import sample_agents
from dreamerad_data.synthetic.config import PlacementConfig, SynthConfig
from dreamerad_data.synthetic.ego import (
    CurveSpeed,
    EgoStart,
    ego_history,
    human_future_poses,
    sample_ego_start,
    simulate_follower,
)
from dreamerad_data.synthetic.geometry import Placement, ReferenceLine, lane_length, s_at_lane_length
from dreamerad_data.synthetic.junctions import (
    Junction,
    TurnGeometry,
    build_junction_map,
    ego_turn_geometry,
    junction_route,
    sample_junction,
)
from dreamerad_data.synthetic.manoeuvres import plan_manoeuvre, without_tracks
from dreamerad_data.synthetic.paths import line_pieces_before, reframe_tracks, turn_path_line
from dreamerad_data.synthetic.signals import cap_for_stop_line, for_connector, sample_signals, stop_line_blocker
from dreamerad_data.synthetic.roads import (
    RoadLayout,
    RoadMap,
    add_carpark,
    build_road_map,
    route_for_lane,
    sample_carpark,
    sample_road_layout,
)
from dreamerad_data.synthetic.tracks import concat_tracks, past_agent_tracks, slice_frames, to_agent_tracks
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
GENERATOR_NAME: str = "dreamerad_data.synthetic v4"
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
    mirrored = bool(rng.random() < config.left_hand_traffic_probability)
    return Placement(rotation, x, y, mirrored)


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
    if layout.median_m > 0.0:
        tags.append("median")
    if layout.kind.startswith("junction") and np.any(layout.line.curvature_1pm):
        tags.append("curved_approach")
    if not math.isfinite(layout.speed_limit_mps):
        tags.append("speed_limit_missing")
    return tags


def _map_tags(road_map: RoadMap) -> list[str]:
    return ["carpark"] if np.any(road_map.map.layers == "CARPARK_AREA") else []


def _placement_tags(placement: Placement) -> list[str]:
    return ["left_hand_traffic"] if placement.mirrored else []


@dataclass(frozen=True)
class FrameRequest:
    """Which frame of world ``(seed, index)`` to build: ``time_shift_s`` from the world's planning time, the ego
    start to use (None: the world's own), the token stream ``token_key`` (() = the world's) and identity links."""

    time_shift_s: float = 0.0
    ego_start: EgoStart | None = None
    token_key: tuple[int, ...] = ()
    previous_token: str | None = None
    stage: int | None = None
    parent_token: str | None = None


@dataclass(frozen=True)
class FrameEnd:
    """The human's lane position [m] and speed [m/s] at the frame's last scoring frame, and the ego start used."""

    ell_m: float
    speed_mps: float
    ego: EgoStart
    #: The line the ego's lane position is measured along (the road's, or its turn path's).
    line: ReferenceLine
    #: Largest lateral offset that keeps the ego box clear of its lanes' edges (the narrower of the ego lane and,
    #: when turning, the exit lane) [m].
    lateral_room_m: float
    #: The turn's speed profile (None when going straight).
    curve: CurveSpeed | None = None


def generate_scene(seed: int, index: int, split: str, config: SynthConfig = DEFAULT_CONFIG) -> Scene:
    """Scene ``index`` of the synthetic set ``seed`` (see the module docstring for the random stream)."""
    return build_frame(seed, index, split, config, FrameRequest())[0]


def shift_ego_start(ego: EgoStart, layout: RoadLayout, dt_s: float) -> EgoStart:
    """The ego ``dt_s`` later (< 0: earlier) along its constant-acceleration past/lane, same offset and heading."""
    ell = ego.lane_position_m(layout) + ego.speed_mps * dt_s + 0.5 * ego.acceleration_mps2 * dt_s * dt_s
    s = float(s_at_lane_length(layout.line, np.float64(ell), ego.lane_offset_m))
    speed = max(ego.speed_mps + ego.acceleration_mps2 * dt_s, 0.0)
    accel = ego.acceleration_mps2 if speed > 0.0 else 0.0
    return dataclasses.replace(ego, s_m=s, speed_mps=speed, acceleration_mps2=accel)


def build_frame(
    seed: int, index: int, split: str, config: SynthConfig, request: FrameRequest
) -> tuple[Scene, FrameEnd]:
    """One frame of world ``(seed, index)``: every random draw of the world is the same for every request, so the
    previous frame and the stage-2 frames see the same roads and traffic, shifted in time."""
    rng = scene_rng(seed, index)
    vehicle = VehicleParameters()
    token = _token(rng)
    if request.token_key:
        token = _token(np.random.default_rng(np.random.SeedSequence([seed, index, *request.token_key])))
    placement = _placement(rng, config.placement)
    world_time_us, log_name = _time_and_log(rng, config.placement)
    shift_us = int(round(request.time_shift_s * 1e6))
    time_us = world_time_us + shift_us
    weights = np.asarray(config.road.kind_weights, dtype=np.float64)
    kind = config.road.kinds[int(rng.choice(len(weights), p=weights / weights.sum()))]
    # Frames on the 0.1 s grid of world time; the agents are sampled over the world's own 4 s and this frame's.
    shift_frames = int(round(request.time_shift_s / FRAME_INTERVAL_S))
    last = NUM_SCORING_FRAMES - 1
    grid_frames = np.arange(min(0, shift_frames), max(last, shift_frames + last) + 1)
    grid_times_s = grid_frames * FRAME_INTERVAL_S
    world_frames = (grid_frames >= 0) & (grid_frames <= last)
    frame_columns = np.flatnonzero((grid_frames >= shift_frames) & (grid_frames <= shift_frames + last))
    frame_times_s = grid_times_s[frame_columns]
    frame_time_us = time_us + FRAME_INTERVAL_US * np.arange(NUM_SCORING_FRAMES, dtype=np.int64)

    # 1. Road network (and, at a junction, its signals).
    junction, signals, world_signals, axis_signals, grid_open, left_open = None, None, None, None, None, True
    grid_cross_open = None
    turn = None
    if kind.startswith("junction"):
        layout, junction = sample_junction(rng, config.road, config.junction, kind)
        junction_map = build_junction_map(layout, junction, placement, rng, config.road)
        road_map = junction_map.road_map
        plan = sample_signals(rng, junction_map, config.junction)
        # World decisions (ego speed cap, who crosses, who waits) use the world's own 4 s; the frame shows its own.
        # The ego obeys the light of the connector it drives; traffic on the ego axis the axis' straight light.
        turn = ego_turn_geometry(layout, junction)
        ego_lane_key = f"ego_{junction.ego_turn}:{turn[0]}" if turn is not None else None
        axis_signals = plan.at(np.arange(NUM_SCORING_FRAMES) * FRAME_INTERVAL_S, config.junction)
        world_signals = axis_signals
        signals = plan.at(frame_times_s, config.junction)
        if plan.pattern != "none":
            grid_signals = plan.at(grid_times_s, config.junction)
            grid_open, grid_cross_open = grid_signals.ego_green, grid_signals.cross_green
            left_open = not plan.left_red
        if ego_lane_key is not None:
            connector_id = str(road_map.lanes.lane_ids[junction_map.lane_index[ego_lane_key]])
            world_signals = for_connector(world_signals, connector_id)
            signals = for_connector(signals, connector_id)
        road_map = dataclasses.replace(
            road_map,
            lanes=dataclasses.replace(
                road_map.lanes, has_traffic_light=np.isin(road_map.lanes.lane_ids, plan.lit_lane_ids)
            ),
        )
    else:
        layout = sample_road_layout(rng, config.road, kind)
        road_map = build_road_map(layout, placement, rng, config.road)
        carpark = sample_carpark(rng, layout, config.road)
        if carpark is not None:
            road_map = add_carpark(road_map, carpark, placement, rng, config.road)

    # 2. Ego start and traffic (road frame).
    ego_config = config.ego
    if junction is not None:
        far, near = config.junction.approach_distance_m
        if turn is not None:
            far, near = config.junction.turn_approach_distance_m
        stop = junction.x0_m - vehicle.front_length_m
        ego_config = dataclasses.replace(ego_config, rear_axle_s_m=(stop - near, stop - far))
        if world_signals is not None and world_signals.late_stop:
            c = config.junction
            ego_config = dataclasses.replace(
                ego_config,
                rear_axle_s_m=(stop - c.late_stop_distance_m[1], stop - c.late_stop_distance_m[0]),
                speed_mps=c.late_stop_speed_mps,
                stationary_probability=0.0,
            )
    ego = sample_ego_start(rng, layout, ego_config, vehicle, None if turn is None else turn[0])
    if junction is not None and signals is not None:
        ego = cap_for_stop_line(ego, junction.x0_m - vehicle.front_length_m, world_signals, config.junction)
    # The ego's own path: the road, or the road up to its turn, the connector's quarter circle and the exit arm.
    ego_layout, curve = layout, None
    if turn is not None and junction is not None:
        ego_layout, curve, ego = _turn_path(rng, layout, junction, turn[1], ego, config, vehicle)
    world_ego = ego
    if request.ego_start is not None:
        ego = request.ego_start
    elif request.time_shift_s != 0.0:
        ego = shift_ego_start(world_ego, ego_layout, request.time_shift_s)
    tracks = sample_agents(
        rng,
        layout,
        world_ego,
        config.agents,
        vehicle,
        grid_times_s,
        junction,
        None if axis_signals is None else axis_signals.ego_green,
        None if axis_signals is None else axis_signals.cross_green,
        config.junction,
        world_frames,
        config.traffic,
        grid_open,
        left_open,
        grid_cross_open,
    )
    world_tracks = slice_frames(tracks, np.flatnonzero(world_frames))
    tracks = slice_frames(tracks, frame_columns)
    agent_tokens = [_token(rng) for _ in range(tracks.num_agents)]

    # 3. Ego history, human future (IDM lane follower) and the reference built from it.
    initial, past = ego_history(ego_layout, placement, ego, config.ego, vehicle, time_us)
    obstacles = tracks if ego_layout is layout else reframe_tracks(tracks, layout.line, ego_layout.line)
    violation = None
    no_go = None if junction is None else (junction.x0_m, junction.x1_m)
    manoeuvre = plan_manoeuvre(rng, layout, world_ego, world_tracks, config.manoeuvre, vehicle, no_go)
    if turn is not None:
        manoeuvre = None  # a turning human keeps its lane
    if manoeuvre is not None:
        obstacles = without_tracks(obstacles, manoeuvre.ignored_tracks)
    if junction is not None and signals is not None:
        # The stop line lies on the approach, where the road and the ego path frames agree.
        blocker, violation = stop_line_blocker(
            rng, layout, ego, junction, signals, vehicle, config.junction, frame_times_s
        )
        obstacles = concat_tracks(obstacles, blocker)
    ell, speed = simulate_follower(ego_layout, ego, obstacles, config.ego, vehicle, FRAME_INTERVAL_S, curve)
    step = round(TRAJECTORY_INTERVAL_S / FRAME_INTERVAL_S)
    pose_frames = step * np.arange(1, NUM_TRAJECTORY_POSES + 1)
    human_future = human_future_poses(ego_layout, placement, ego, initial, ell, pose_frames, config.ego, manoeuvre)
    reference = poses_to_ego_states(initial, human_future, TRAJECTORY_INTERVAL_S)

    # 4. Global tracks and past detections.
    agents = to_agent_tracks(tracks, layout.line, placement, agent_tokens, frame_time_us)
    past_agents = past_agent_tracks(agents, np.asarray(PAST_AGENT_OFFSETS_S), time_us)
    if signals is None:
        lights = TrafficLights(
            str_array([]), frame_time_us.copy(), np.zeros((0, NUM_SCORING_FRAMES), dtype=np.int8)
        )
    else:
        lights = TrafficLights(signals.lane_connector_ids, frame_time_us.copy(), signals.status)

    inputs = SceneInputs(
        token=token,
        initial=initial,
        past=past,
        human_future=human_future,
        reference=reference,
        reference_kind="human",
        map=road_map.map,
        lanes=road_map.lanes,
        route=(
            junction_route(junction_map, layout, junction, ego.lane_index)
            if junction is not None
            else route_for_lane(road_map, ego.lane_index)
        ),
        agents=agents,
        past_agents=past_agents,
        traffic_lights=lights,
        vehicle=vehicle,
    )
    roles = list(dict.fromkeys(tracks.roles.tolist()))
    tags = tuple(
        _layout_tags(layout)
        + _placement_tags(placement)
        + _map_tags(road_map)
        + roles
        + ([f"signal_{signals.pattern}"] if signals is not None else [])
        + ([f"human_violation_{violation}"] if violation else [])
        + ([f"human_{manoeuvre.kind}"] if manoeuvre is not None else [])
        + ([f"ego_turn_{junction.ego_turn}"] if junction is not None and turn is not None else [])
        + (["left_arrow_red"] if junction is not None and not left_open else [])
        + (["ego_stationary"] if ego.speed_mps == 0.0 else [])
        + (["nonzero_initial_steering"] if initial.states[0, StateIndex.STEERING_ANGLE] != 0.0 else [])
    )
    radius_text = f", radius {layout.curve_radius_m:.0f} m" if kind in ("curve", "s_curve") else ""
    description = (
        f"{kind} road{radius_text}, {layout.num_forward_lanes} lane(s) forward / {layout.num_oncoming_lanes} oncoming, "
        f"lane width {layout.lane_width_m:.2f} m; ego in lane {ego.lane_index} at {ego.speed_mps:.1f} m/s"
        f"{'' if junction is None or turn is None else ', turning ' + junction.ego_turn}; "
        f"agents: {', '.join(roles) if roles else 'none'}"
    )
    identity = SceneIdentity(
        token=token,
        log_name=log_name,
        timestamp_us=time_us,
        split=split,
        kind=kind,
        previous_token=request.previous_token,
        stage=request.stage,
        parent_token=request.parent_token,
    )
    scene = Scene(
        identity=identity,
        inputs=inputs,
        provenance=Provenance(
            source="synthetic", generator=GENERATOR_NAME, seed=seed, tags=tags, description=description
        ),
    )
    lane_width = layout.lane_width_m
    if turn is not None and junction is not None:
        lane_width = min(lane_width, junction.cross_lane_width_m)
    room = max(0.0, (lane_width - vehicle.width_m) / 2.0 - config.ego.lane_edge_clearance_m)
    return scene, FrameEnd(float(ell[-1]), float(speed[-1]), ego, ego_layout.line, room, curve)


def _turn_path(
    rng: np.random.Generator,
    layout: RoadLayout,
    junction: Junction,
    turn: TurnGeometry,
    ego: EgoStart,
    config: SynthConfig,
    vehicle: VehicleParameters,
) -> tuple[RoadLayout, CurveSpeed, EgoStart]:
    """The turning ego's path layout (the connector's quarter circle with wound-in and wound-out steering), its
    speed cap on the turn (``sqrt(a_lat / curvature)`` of the turn's tightest piece) and the ego start slowed so
    that it can reach that speed in time. One draw."""
    c = config.junction
    lateral = float(rng.uniform(*c.turn_lateral_accel_mps2))
    start_s = junction.x0_m + turn.straight_m
    exit_m = turn.exit_m + junction.arm_length_m + c.turn_path_overrun_m
    d = ego.lane_offset_m
    line = turn_path_line(layout.line, start_s, d, turn.radius_m, turn.side, exit_m, c.turn_transition_share)
    path = dataclasses.replace(layout, line=line)
    # Every piece of the turn is driven at most at sqrt(a_lat / curvature) of its lane parallel.
    first = line_pieces_before(line, start_s + 1e-9) - 1
    bounds = np.append(line.start_s_m[first:], line.length_m)[:-1]
    ells = [float(lane_length(line, np.float64(b), d)) for b in bounds]
    k = np.abs(line.curvature_1pm[first:-1] / (1.0 - line.curvature_1pm[first:-1] * d))
    curve = CurveSpeed(
        tuple(ells[:-1]), tuple(ells[1:]), tuple(math.sqrt(lateral / float(x)) for x in k), c.turn_brake_onset_mps2
    )
    cap = curve.max_start_speed_mps(ego.lane_position_m(path) + ego.speed_mps * 0.5, c.turn_decel_mps2)
    if ego.speed_mps > cap:
        accel = min(ego.acceleration_mps2, cap / 1.5)
        ego = dataclasses.replace(ego, speed_mps=cap, acceleration_mps2=accel)
    return path, curve, ego


def _stage_two_start(
    seed: int, index: int, k: int, end: FrameEnd, layout_line: ReferenceLine, config: SynthConfig
) -> EgoStart:
    """A perturbed ego start near the stage-1 human's end point (NavSim navhard_two_stage style)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 2, k]))
    c = config.two_stage
    ell = end.ell_m + float(rng.normal(0.0, c.along_sigma_m))
    speed = max(0.0, end.speed_mps * float(rng.uniform(*c.speed_factor)))
    if end.curve is not None and ell < end.curve.last_ell_m:
        # not faster than the turn allows (at the deceleration the human plans for it)
        speed = min(speed, end.curve.max_start_speed_mps(ell, config.junction.turn_decel_mps2))
    limit = min(c.lateral_max_m, end.lateral_room_m)
    lateral = float(np.clip(rng.normal(0.0, c.lateral_sigma_m), -limit, limit))
    heading = float(np.clip(rng.normal(0.0, c.heading_sigma_rad), -c.heading_max_rad, c.heading_max_rad))
    s = float(s_at_lane_length(layout_line, np.float64(ell), end.ego.lane_offset_m))
    # A perturbed start mid-curve (or mid-turn) steers with the curve, as a logged ego state there would.
    return dataclasses.replace(
        end.ego,
        s_m=s,
        speed_mps=speed,
        acceleration_mps2=0.0,
        lateral_offset_m=lateral,
        heading_error_rad=heading,
        curvature_steering=True,
    )


def group_size(split: str, two_stage: int) -> int:
    """Rows per scene group: [previous,] current [, stage-2 x k] (a previous frame for the test split)."""
    return (2 if split == "test" else 1) + two_stage


def generate_group(
    seed: int, index: int, split: str, config: SynthConfig = DEFAULT_CONFIG, two_stage: int = 0
) -> list[Scene]:
    """The fixed rows of scene ``index``: for the test split its previous frame (0.5 s earlier, same world and log)
    first; then the frame itself (``stage=1`` when ``two_stage`` > 0); then ``two_stage`` stage-2 frames starting
    4 s later from perturbed states near the human's end point (``parent_token`` = the stage-1 token)."""
    rows: list[Scene] = []
    previous = None
    if split == "test":
        previous, _ = build_frame(seed, index, split, config, FrameRequest(-0.5, token_key=(1,)))
        rows.append(previous)
    stage = 1 if two_stage else None
    current, end = build_frame(
        seed, index, split, config, FrameRequest(previous_token=previous.token if previous else None, stage=stage)
    )
    rows.append(current)
    if two_stage:
        for k in range(two_stage):
            start = _stage_two_start(seed, index, k, end, end.line, config)
            request = FrameRequest(
                config.two_stage.time_offset_s, start, (2, k), stage=2, parent_token=current.token
            )
            rows.append(build_frame(seed, index, split, config, request)[0])
    return rows


def generate_scenes(
    seed: int, start: int, count: int, split: str, config: SynthConfig = DEFAULT_CONFIG
) -> Iterator[Scene]:
    """Scenes ``start`` ... ``start + count - 1`` of the synthetic set ``seed``."""
    for index in range(start, start + count):
        yield generate_scene(seed, index, split, config)
