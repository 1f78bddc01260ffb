"""Traffic of a synthetic scene in the road frame: who is where, and how each object moves over the frames.

Roles: at most one object ahead in the ego lane (``lead_const``, ``lead_braking``, ``stopped_vehicle``, the latter
sometimes with a ``lead_queueing`` vehicle closing up on it, ``static_in_lane``), an ``oncoming`` vehicle, an
``adjacent_lane`` vehicle (sometimes behind a slower ``adjacent_queue`` one), a ``cut_in`` from a neighbour lane, a
``cyclist`` along the curb, ``parked`` cars at the curb reaching into the curb lane, a car ``pulling_out`` of the
curb, ``crossing_pedestrian`` / ``sidewalk_pedestrian``, a ``static_on_shoulder`` object, and at junctions
``cross_traffic``, ``cross_waiting`` and ``turning`` vehicles on the cross road, ``oncoming_left_turn`` vehicles
crossing the ego's path and ``red_light_runner``s. Leads, adjacent, oncoming and pulling-out vehicles are driven by
the IDM (``traffic.py``: they follow the vehicle ahead in their lane and stop at red lights); the others follow
prescribed profiles. Tracks are sampled at any ``times`` on the 0.1 s grid (t = 0 is the world's planning frame).
Obstacles ahead of the ego are put beyond the ego's stopping distance; an object whose swept box (over all frames)
would overlap an earlier one or the ego's t = 0 box is dropped (crossing pedestrians are exempt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig, JunctionConfig, TrafficConfig
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.geometry import curvature_at, lane_length, s_at_lane_length
from dreamerad_data.synthetic.junctions import Junction, oncoming_left_track, turning_track
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from dreamerad_data.synthetic.traffic import LaneGroup, StopLine, rollout, smoothstep
from eval.pdm.inputs import BoolArray, FloatArray, VehicleParameters


@dataclass(frozen=True)
class _Track:
    """One object: ``s, d, ds_dt, dd_dt: [T]``, heading relative to the road (scalar or [T]), size (L, W, H),
    type, role."""

    s: FloatArray
    d: FloatArray
    ds_dt: FloatArray
    dd_dt: FloatArray
    rel_heading: float | FloatArray
    size: FloatArray
    type: str
    role: str

    def swept_box(self, frames: np.ndarray | slice = slice(None)) -> tuple[float, float, float, float]:
        """(s_min, s_max, d_min, d_max) covered over ``frames`` (default all) [m]."""
        rel = np.broadcast_to(np.asarray(self.rel_heading, dtype=np.float64), self.s.shape)[frames]
        c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
        long_half = c * self.size[0] / 2.0 + s * self.size[1] / 2.0
        lat_half = s * self.size[0] / 2.0 + c * self.size[1] / 2.0
        return (
            float(np.min(self.s[frames] - long_half)),
            float(np.max(self.s[frames] + long_half)),
            float(np.min(self.d[frames] - lat_half)),
            float(np.max(self.d[frames] + lat_half)),
        )


def _overlaps(
    a: tuple[float, float, float, float], b: tuple[float, float, float, float], clearance_m: float
) -> bool:
    """Whether two (s_min, s_max, d_min, d_max) boxes come closer than ``clearance_m`` on both axes."""
    return (
        a[0] < b[1] + clearance_m
        and b[0] < a[1] + clearance_m
        and a[2] < b[3] + clearance_m
        and b[2] < a[3] + clearance_m
    )


def _frame_boxes(track: _Track, frames: np.ndarray | slice) -> FloatArray:
    """Per-frame (s_min, s_max, d_min, d_max) of ``track`` over ``frames`` -> [T', 4] [m]."""
    rel = np.broadcast_to(np.asarray(track.rel_heading, dtype=np.float64), track.s.shape)[frames]
    c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
    long_half = c * track.size[0] / 2.0 + s * track.size[1] / 2.0
    lat_half = s * track.size[0] / 2.0 + c * track.size[1] / 2.0
    centre_s, centre_d = track.s[frames], track.d[frames]
    return np.stack([centre_s - long_half, centre_s + long_half, centre_d - lat_half, centre_d + lat_half], axis=1)


def _overlap_in_some_frame(a: _Track, b: _Track, frames: np.ndarray | slice, clearance_m: float) -> bool:
    """Whether the boxes of ``a`` and ``b`` come closer than ``clearance_m`` on both axes in any of ``frames``."""
    p, q = _frame_boxes(a, frames), _frame_boxes(b, frames)
    return bool(
        np.any(
            (p[:, 0] < q[:, 1] + clearance_m)
            & (q[:, 0] < p[:, 1] + clearance_m)
            & (p[:, 2] < q[:, 3] + clearance_m)
            & (q[:, 2] < p[:, 3] + clearance_m)
        )
    )


def _first_frame(times: FloatArray) -> np.ndarray:
    """Mask of the t = 0 frame of ``times``."""
    return np.abs(times) == np.min(np.abs(times))


def _size(rng: np.random.Generator, ranges: tuple[tuple[float, float], ...]) -> FloatArray:
    return np.array([rng.uniform(*r) for r in ranges])


def _lane_follow(
    layout: RoadLayout, s0: float, d: float, speed: FloatArray, direction: float, times: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Move along the parallel at ``d`` with lane speeds ``speed [T]`` at ``times [T]`` (direction +1 = forward),
    at ``s0`` when t = 0 -> (s, ds_dt) [T]."""
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(times))])
    if times[0] != 0.0:
        dist = dist - np.interp(0.0, times, dist)
    ell = lane_length(layout.line, np.float64(s0), d) + direction * dist
    s = s_at_lane_length(layout.line, ell, d)
    return s, direction * speed / (1.0 - curvature_at(layout.line, s) * d)


def _idm_lane(
    layout: RoadLayout, d: float, direction: float, group: LaneGroup, times: FloatArray, config: TrafficConfig
) -> list[tuple[FloatArray, FloatArray]]:
    """Roll ``group`` (lane coordinates ``q = direction * lane length`` at offset ``d``) out with the IDM ->
    (s, ds_dt) [T] per vehicle."""
    q, v = rollout(group, times, config)
    s = s_at_lane_length(layout.line, direction * q, d)
    ds_dt = direction * v / (1.0 - curvature_at(layout.line, s) * d)
    return [(s[k], ds_dt[k]) for k in range(q.shape[0])]


def _lane_q(layout: RoadLayout, s: float, d: float, direction: float) -> float:
    """Lane coordinate of road ``s`` on the lane at ``d`` driven in ``direction``."""
    return direction * float(lane_length(layout.line, np.float64(s), d))


def _stop_line(
    layout: RoadLayout, junction: Junction | None, open_frames: BoolArray | None, d: float, direction: float
) -> StopLine | None:
    """The junction's stop line on the lane at ``d`` (forward lanes stop at the box's near edge, oncoming lanes at
    its far edge), open on ``open_frames``; None off junctions or without lights."""
    if junction is None or open_frames is None:
        return None
    edge = junction.x0_m if direction > 0 else junction.x1_m
    return StopLine(_lane_q(layout, edge, d, direction), open_frames)


def _s_ahead(layout: RoadLayout, ego: EgoStart, front_m: float, gap_m: float, half_length_m: float) -> float:
    """Road s of a box centre ``gap_m`` ahead of the ego's front bumper along the ego lane."""
    ell = ego.lane_position_m(layout) + front_m + gap_m + half_length_m
    return float(s_at_lane_length(layout.line, np.float64(ell), ego.lane_offset_m))


def _stopping_gap(speed_mps: float, config: AgentConfig) -> float:
    """Distance the ego needs to stop comfortably, plus spare [m]."""
    return speed_mps * speed_mps / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m


def _static(s: float, d: float, rel_heading: float, size: FloatArray, kind: str, role: str, t: int) -> _Track:
    """A motionless object at (s, d) over ``t`` frames."""
    zero = np.zeros(t)
    return _Track(np.full(t, s), np.full(t, d), zero, zero, rel_heading, size, kind, role)


def _static_size(rng: np.random.Generator, kind: str, config: AgentConfig) -> FloatArray:
    ranges = {
        "TRAFFIC_CONE": config.cone_size_m,
        "BARRIER": config.barrier_size_m,
        "CZONE_SIGN": config.sign_size_m,
        "GENERIC_OBJECT": config.generic_size_m,
    }[kind]
    return _size(rng, ranges)


def _ego_lane_objects(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    config: AgentConfig,
    vehicle: VehicleParameters,
    times: FloatArray,
    traffic: TrafficConfig,
    stop_line: StopLine | None,
) -> list[_Track]:
    """The one role ahead in the ego lane (or none); a constant lead and a queueing lead are IDM-driven."""
    weights = np.asarray(config.ego_lane_role_weights, dtype=np.float64)
    role = config.ego_lane_roles[int(rng.choice(len(weights), p=weights / weights.sum()))]
    t, v = times.shape[0], ego.speed_mps
    front, d = vehicle.front_length_m, ego.lane_offset_m
    if role in ("lead_const", "lead_braking"):
        size = _size(rng, config.vehicle_size_m)
        u0 = float(rng.uniform(*config.lead_speed_mps))
        if role == "lead_const":
            speed = np.full(t, u0)
            need = (
                max(0.0, v * v - u0 * u0) / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m
            )
        else:
            decel = float(rng.uniform(*config.lead_brake_decel_mps2))
            start = float(rng.uniform(*config.lead_brake_start_s))
            speed = np.where(times < start, u0, np.maximum(u0 - decel * (times - start), 0.0))
            need = _stopping_gap(v, config) - (u0 * start + u0 * u0 / (2.0 * decel))
        gap = max(float(rng.uniform(*config.lead_gap_m)), need, config.placement_spare_gap_m)
        s0 = _s_ahead(layout, ego, front, gap, size[0] / 2.0)
        if role == "lead_const":
            group = LaneGroup(stop_line=stop_line)
            group.add(_lane_q(layout, s0, d, 1.0), u0, u0, float(size[0]))
            s, ds_dt = _idm_lane(layout, d, 1.0, group, times, traffic)[0]
        else:
            s, ds_dt = _lane_follow(layout, s0, d, speed, 1.0, times)
        return [_Track(s, np.full(t, d), ds_dt, np.zeros(t), 0.0, size, "VEHICLE", role)]
    if role == "stopped_vehicle":
        size = _size(rng, config.vehicle_size_m)
        gap = max(float(rng.uniform(*config.stopped_gap_m)), _stopping_gap(v, config))
        queue_u, lead_size = rng.random(2), _size(rng, config.vehicle_size_m)
        s_stop = _s_ahead(layout, ego, front, gap, size[0] / 2.0)
        out = [_static(s_stop, d, 0.0, size, "VEHICLE", role, t)]
        # Sometimes a lead between the ego and the stopped vehicle closes up on it (and stops behind it).
        room = gap - lead_size[0] - traffic.idm_min_gap_m - _stopping_gap(v, config)
        if queue_u[0] < config.lead_queue_probability and room > 0.0:
            lead_gap = _stopping_gap(v, config) + 0.5 * room
            # It can stop behind the stopped vehicle at the placement deceleration.
            u0 = min(
                _lerp(config.lead_speed_mps, float(queue_u[1])),
                math.sqrt(2.0 * config.placement_decel_mps2 * 0.5 * room),
            )
            s0 = _s_ahead(layout, ego, front, lead_gap, lead_size[0] / 2.0)
            group = LaneGroup(stop_line=stop_line)
            group.add(_lane_q(layout, s0, d, 1.0), u0, u0, float(lead_size[0]))
            group.obstacle_back_m.append(_lane_q(layout, s_stop, d, 1.0) - size[0] / 2.0)
            s, ds_dt = _idm_lane(layout, d, 1.0, group, times, traffic)[0]
            out.append(_Track(s, np.full(t, d), ds_dt, np.zeros(t), 0.0, lead_size, "VEHICLE", "lead_queueing"))
        return out
    if role == "static_in_lane":
        kind = config.static_types[int(rng.integers(len(config.static_types)))]
        count = (
            int(rng.integers(config.static_cone_count[0], config.static_cone_count[1] + 1))
            if kind == "TRAFFIC_CONE"
            else 1
        )
        gap = max(float(rng.uniform(*config.stopped_gap_m)), _stopping_gap(v, config))
        lateral = float(rng.uniform(-1.0, 1.0)) * config.static_in_lane_lateral_fraction * layout.lane_width_m
        out = []
        for c in range(count):
            size = _static_size(rng, kind, config)
            rel = float(rng.uniform(-math.pi, math.pi)) if kind == "TRAFFIC_CONE" else 0.0
            s = _s_ahead(layout, ego, front, gap + c * config.static_cone_spacing_m, size[0] / 2.0)
            out.append(_static(s, d + lateral, rel, size, kind, role, t))
        return out
    return []


def _cross_traffic(
    rng: np.random.Generator,
    layout: RoadLayout,
    junction: Junction,
    cross_green: BoolArray,
    config: AgentConfig,
    junction_config: JunctionConfig,
    times: FloatArray,
) -> list[_Track]:
    """Vehicles on the cross road: crossing the box while their light is green at t = 0, else waiting at their
    stop line (``s`` = the cross lane's x, ``d`` along the cross road)."""
    out = []
    t = times.shape[0]
    count = int(rng.integers(junction_config.cross_vehicle_count[0], junction_config.cross_vehicle_count[1] + 1))
    for _ in range(count):
        size = _size(rng, config.vehicle_size_m)
        up = (not junction.has_top_arm) or rng.random() < 0.5
        lanes = junction.num_up_lanes if up else junction.num_down_lanes
        k = int(rng.integers(lanes))
        x = junction.up_lane_x_m(k) if up else junction.down_lane_x_m(k)
        sign = 1.0 if up else -1.0
        heading = sign * math.pi / 2.0
        stop_d = junction.y0_m - 1.0 - size[0] / 2.0 if up else junction.y1_m + 1.0 + size[0] / 2.0
        turn = rng.random() < junction_config.turning_probability
        if turn and up and bool(cross_green.all()) and layout is not None:
            u = float(rng.uniform(*junction_config.turning_speed_mps))
            u0 = -float(rng.uniform(*junction_config.turning_start_m))
            x_t, y_t, vx, vy, h = turning_track(junction, layout, u0, u, times)
            out.append(_Track(x_t, y_t, vx, vy, h, size, "VEHICLE", "turning"))
            continue
        if bool(cross_green[0]) and bool(cross_green[-1]):
            u = float(rng.uniform(*junction_config.cross_speed_mps))
            d0 = stop_d - sign * float(rng.uniform(-5.0, 25.0))
            out.append(_Track(np.full(t, x), d0 + sign * u * times, np.zeros(t), np.full(t, sign * u), heading, size, "VEHICLE", "cross_traffic"))
        else:
            d0 = stop_d - sign * float(rng.uniform(0.0, 12.0))
            out.append(_static(x, d0, heading, size, "VEHICLE", "cross_waiting", t))
    return out


def sample_agents(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    config: AgentConfig,
    vehicle: VehicleParameters,
    frame_times_s: FloatArray,
    junction: Junction | None = None,
    ego_green: BoolArray | None = None,
    cross_green: BoolArray | None = None,
    junction_config: JunctionConfig | None = None,
    world_frames: np.ndarray | None = None,
    traffic: TrafficConfig = TrafficConfig(),
    ego_axis_open: BoolArray | None = None,
    left_turn_open: bool = True,
) -> RoadFrameTracks:
    """Draw every role (see the module docstring) and return their road-frame tracks over ``frame_times_s [T]``.

    ``ego_axis_open: [T] bool`` (over ``frame_times_s``; None without lights) is when the ego road's stop lines are
    open for the IDM traffic; ``left_turn_open`` whether the left-turn connectors of the ego axis show green.

    At a junction, ``ego_green`` / ``cross_green: [T] bool`` are the frames each axis may enter the box; objects
    that would stand in the box or park near it are dropped, and moving leads must stop short of a non-green box.
    Every keep/drop decision looks only at ``world_frames`` (a boolean mask over ``frame_times_s``: the world's own
    4 s), so every frame of a world (previous, stage 2) keeps the same objects; ``ego_green`` / ``cross_green`` are
    over those world frames.
    """
    times = frame_times_s
    t, v = times.shape[0], ego.speed_mps
    front = vehicle.front_length_m
    ego_half = vehicle.width_m / 2.0 + abs(ego.lateral_offset_m)
    ego_box = (
        ego.s_m - vehicle.rear_length_m,
        ego.s_m + front,
        ego.lane_offset_m - ego_half,
        ego.lane_offset_m + ego_half,
    )
    placed: list[_Track] = []
    boxes = [ego_box]

    decide = slice(None) if world_frames is None else world_frames

    checked: list[_Track] = []

    def add(track: _Track, check: bool = True, per_frame: bool = False) -> None:
        box = track.swept_box(decide)
        if junction is not None and not _junction_allows(track, box, junction, ego_green, junction_config, decide):
            return
        if per_frame:
            # Objects crossing the box: frame by frame against every earlier object (their swept boxes are large).
            clear = config.swept_clearance_m
            if _overlaps(track.swept_box(_first_frame(times)), ego_box, clear) or any(
                _overlap_in_some_frame(track, other, decide, clear) for other in checked
            ):
                return
        elif check and any(_overlaps(box, other, config.swept_clearance_m) for other in boxes):
            return
        placed.append(track)
        if check:
            boxes.append(box)
            checked.append(track)

    ego_line = _stop_line(layout, junction, ego_axis_open, ego.lane_offset_m, 1.0)
    for track in _ego_lane_objects(rng, layout, ego, config, vehicle, times, traffic, ego_line):
        add(track)

    if layout.num_oncoming_lanes and rng.random() < config.oncoming_probability:
        lane = int(rng.integers(layout.num_oncoming_lanes))
        size = _size(rng, config.vehicle_size_m)
        s0 = ego.s_m + float(rng.uniform(*config.oncoming_ahead_m))
        d = layout.oncoming_lane_offset_m(lane)
        u = float(rng.uniform(*config.oncoming_speed_mps))
        group = LaneGroup(stop_line=_stop_line(layout, junction, ego_axis_open, d, -1.0))
        group.add(_lane_q(layout, s0, d, -1.0), u, u, float(size[0]))
        s, ds_dt = _idm_lane(layout, d, -1.0, group, times, traffic)[0]
        add(_Track(s, np.full(t, d), ds_dt, np.zeros(t), math.pi, size, "VEHICLE", "oncoming"))

    parked = rng.random() < config.parked_probability
    if layout.num_forward_lanes > 1 and rng.random() < config.adjacent_lane_probability:
        others = [i for i in range(layout.num_forward_lanes) if i != ego.lane_index]
        lane = others[int(rng.integers(len(others)))]
        size = _size(rng, config.vehicle_size_m)
        s0 = ego.s_m + float(rng.uniform(*config.adjacent_offset_m))
        u = max(v, config.adjacent_min_speed_mps) * float(rng.uniform(*config.adjacent_speed_factor))
        d = layout.forward_lane_offset_m(lane)
        queue_u = rng.random(3)
        head_size = _size(rng, config.vehicle_size_m)
        line = _stop_line(layout, junction, ego_axis_open, d, 1.0)
        group = LaneGroup(stop_line=line)
        group.add(_lane_q(layout, s0, d, 1.0), u, u, float(size[0]))
        if queue_u[0] < config.adjacent_queue_probability:
            # A slower vehicle ahead in the same lane (placed first): the adjacent vehicle closes up and follows
            # it, from a gap that leaves room to brake comfortably.
            head_u = max(
                u * _lerp(config.adjacent_queue_speed_factor, float(queue_u[2])), config.adjacent_min_speed_mps / 2.0
            )
            need = (u * u - head_u * head_u) / (2.0 * config.placement_decel_mps2) + traffic.idm_min_gap_m
            gap = max(_lerp(config.adjacent_queue_gap_m, float(queue_u[1])), need) + (size[0] + head_size[0]) / 2.0
            group.add(_lane_q(layout, s0, d, 1.0) + gap, head_u, head_u, float(head_size[0]))
            s_h, ds_h = _idm_lane(layout, d, 1.0, group, times, traffic)[1]
            before = len(placed)
            add(_Track(s_h, np.full(t, d), ds_h, np.zeros(t), 0.0, head_size, "VEHICLE", "adjacent_queue"))
            if len(placed) == before:  # the head did not fit: the adjacent vehicle drives alone
                group = LaneGroup(stop_line=line)
                group.add(_lane_q(layout, s0, d, 1.0), u, u, float(size[0]))
        s_a, ds_a = _idm_lane(layout, d, 1.0, group, times, traffic)[0]
        add(_Track(s_a, np.full(t, d), ds_a, np.zeros(t), 0.0, size, "VEHICLE", "adjacent_lane"))

    if layout.num_forward_lanes > 1 and rng.random() < config.cut_in_probability:
        others = [i for i in (ego.lane_index - 1, ego.lane_index + 1) if 0 <= i < layout.num_forward_lanes]
        lane = others[int(rng.integers(len(others)))]
        size = _size(rng, config.vehicle_size_m)
        u = max(v, config.adjacent_min_speed_mps) * float(rng.uniform(*config.cut_in_speed_factor))
        gap = max(float(rng.uniform(*config.cut_in_gap_m)), config.placement_spare_gap_m + max(0.0, v - u) * 3.0)
        s0 = _s_ahead(layout, ego, front, gap, size[0] / 2.0)
        d_from, d_to = layout.forward_lane_offset_m(lane), ego.lane_offset_m
        start = float(rng.uniform(*config.cut_in_start_s))
        x = np.clip((times - start) / config.cut_in_duration_s, 0.0, 1.0)
        d = d_from + (d_to - d_from) * (3 * x**2 - 2 * x**3)
        dd = (d_to - d_from) * (6 * x - 6 * x**2) / config.cut_in_duration_s
        s, ds_dt = _lane_follow(layout, s0, d_from, np.full(t, u), 1.0, times)
        add(_Track(s, d, ds_dt, dd, 0.0, size, "VEHICLE", "cut_in"))

    if rng.random() < config.cyclist_probability:
        size = _size(rng, config.cyclist_size_m)
        u = float(rng.uniform(*config.cyclist_speed_mps))
        d = layout.right_edge_m + config.cyclist_curb_offset_m + size[1] / 2.0
        gap = float(rng.uniform(*config.cyclist_ahead_m))
        if ego.lane_index == layout.num_forward_lanes - 1:
            gap = max(gap, max(0.0, v * v - u * u) / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m)
        s, ds_dt = _lane_follow(layout, _s_ahead(layout, ego, front, gap, size[0] / 2.0), d, np.full(t, u), 1.0, times)
        add(_Track(s, np.full(t, d), ds_dt, np.zeros(t), 0.0, size, "BICYCLE", "cyclist"))

    if parked:
        count = int(rng.integers(config.parked_count[0], config.parked_count[1] + 1))
        gap = float(rng.uniform(*config.parked_ahead_m))
        if ego.lane_index == layout.num_forward_lanes - 1:
            gap = max(gap, _stopping_gap(v, config))
        for _ in range(count):
            size = _size(rng, config.vehicle_size_m)
            d = layout.right_edge_m + float(rng.uniform(*config.parked_intrusion_m)) - size[1] / 2.0
            s = _s_ahead(layout, ego, front, gap, size[0] / 2.0)
            add(_static(s, d, 0.0, size, "VEHICLE", "parked", t))
            gap += size[0] + float(rng.uniform(*config.parked_clearance_m))

    pull_u = rng.random(5)
    if pull_u[0] < config.pull_out_probability:
        size = _size(rng, config.vehicle_size_m)
        curb = layout.num_forward_lanes - 1
        d_lane = layout.forward_lane_offset_m(curb)
        d_park = layout.right_edge_m + config.parked_intrusion_m[0] - size[1] / 2.0
        gap = _lerp(config.pull_out_ahead_m, float(pull_u[1]))
        if ego.lane_index == curb:
            gap = max(gap, _stopping_gap(v, config) + size[0])
        s0 = _s_ahead(layout, ego, front, gap, size[0] / 2.0)
        start = _lerp(config.pull_out_start_s, float(pull_u[2]))
        merge = _lerp(config.pull_out_merge_m, float(pull_u[4]))
        group = LaneGroup(stop_line=_stop_line(layout, junction, ego_axis_open, d_lane, 1.0))
        q0 = _lane_q(layout, s0, d_lane, 1.0)
        group.add(q0, 0.0, _lerp(config.pull_out_target_speed_mps, float(pull_u[3])), float(size[0]), start)
        q, speed = rollout(group, times, traffic)
        shape, slope = smoothstep((q[0] - q0) / merge)
        d = d_park + (d_lane - d_park) * shape
        lateral_slope = (d_lane - d_park) * slope / merge
        s = s_at_lane_length(layout.line, q[0], d_lane)
        ds_dt = speed[0] / (1.0 - curvature_at(layout.line, s) * d_lane)
        add(
            _Track(
                s, d, ds_dt, lateral_slope * speed[0], np.arctan(lateral_slope), size, "VEHICLE", "pulling_out"
            )
        )

    if rng.random() < config.crossing_pedestrian_probability:
        size = _size(rng, config.pedestrian_size_m)
        gap = max(float(rng.uniform(*config.crossing_ahead_m)), _stopping_gap(v, config))
        s0 = _s_ahead(layout, ego, front, gap, 0.0)
        u = float(rng.uniform(*config.pedestrian_speed_mps))
        from_right = rng.random() < 0.5
        offset = float(rng.uniform(*config.sidewalk_offset_m))
        d0 = layout.right_edge_m - offset if from_right else layout.left_edge_m + offset
        sign = 1.0 if from_right else -1.0
        d = d0 + sign * u * times
        add(
            _Track(
                np.full(t, s0),
                d,
                np.zeros(t),
                np.full(t, sign * u),
                sign * math.pi / 2.0,
                size,
                "PEDESTRIAN",
                "crossing_pedestrian",
            ),
            check=False,
        )

    if rng.random() < config.sidewalk_pedestrian_probability:
        size = _size(rng, config.pedestrian_size_m)
        right = rng.random() < 0.5
        offset = float(rng.uniform(*config.sidewalk_offset_m))
        d = layout.right_edge_m - offset if right else layout.left_edge_m + offset
        direction = 1.0 if rng.random() < 0.5 else -1.0
        s0 = ego.s_m + float(rng.uniform(*config.sidewalk_ahead_m))
        s, ds_dt = _lane_follow(
            layout, s0, d, np.full(t, float(rng.uniform(*config.pedestrian_speed_mps))), direction, times
        )
        add(
            _Track(
                s,
                np.full(t, d),
                ds_dt,
                np.zeros(t),
                0.0 if direction > 0 else math.pi,
                size,
                "PEDESTRIAN",
                "sidewalk_pedestrian",
            )
        )

    if rng.random() < config.shoulder_object_probability:
        kind = config.static_types[int(rng.integers(len(config.static_types)))]
        size = _static_size(rng, kind, config)
        d = layout.right_edge_m - float(rng.uniform(*config.shoulder_offset_m)) - size[1] / 2.0
        s = ego.s_m + float(rng.uniform(*config.shoulder_ahead_m))
        add(_static(s, d, 0.0, size, kind, "static_on_shoulder", t))

    if junction is not None and cross_green is not None and junction_config is not None:
        for track in _cross_traffic(rng, layout, junction, cross_green, config, junction_config, times):
            add(track)
        conflict = _crossing_conflicts(
            rng, layout, ego, vehicle, junction, ego_green, cross_green, config, junction_config, times, left_turn_open,
            ego_axis_open is not None,
        )
        for track in conflict:
            add(track, per_frame=True)

    return _stack(placed, t)


def _crossing_conflicts(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    vehicle: VehicleParameters,
    junction: Junction,
    ego_green: BoolArray | None,
    cross_green: BoolArray,
    config: AgentConfig,
    junction_config: JunctionConfig,
    times: FloatArray,
    left_turn_open: bool,
    signalised: bool,
) -> list[_Track]:
    """Vehicles that cross the ego's path in the box while the ego has green: an oncoming left-turner (on a
    permissive green at t = 0, already at or past its stop line, while the ego goes straight or turns right into
    another lane) and a cross-road red-light runner; only where the ego can still stop before the box
    (``crossing_yield_*``). Fixed number of draws."""
    c = junction_config
    u = rng.random(8)
    size_left, size_run = _size(rng, config.vehicle_size_m), _size(rng, config.vehicle_size_m)
    out: list[_Track] = []
    room = junction.x0_m - (ego.s_m + vehicle.front_length_m)
    can_yield = room >= ego.speed_mps**2 / (2.0 * c.crossing_yield_decel_mps2) + c.crossing_yield_spare_m
    green_now = ego_green is not None and bool(ego_green[0])
    apart = junction.ego_turn == "straight" or (junction.ego_turn == "right" and junction.num_down_lanes > 1)
    if (
        u[0] < c.oncoming_left_turn_probability
        and can_yield
        and green_now
        and left_turn_open
        and layout.num_oncoming_lanes
        and apart
    ):
        speed = _lerp(c.oncoming_left_turn_speed_mps, float(u[1]))
        u0 = _lerp(c.oncoming_left_turn_start_m, float(u[2]))
        x, y, vx, vy, h = oncoming_left_track(junction, layout, u0, speed, times)
        out.append(_Track(x, y, vx, vy, h, size_left, "VEHICLE", "oncoming_left_turn"))
    cross_red = not bool(cross_green.any())
    if u[3] < c.red_light_runner_probability and can_yield and signalised and green_now and cross_red:
        up = (not junction.has_top_arm) or u[4] < 0.5
        lanes = junction.num_up_lanes if up else junction.num_down_lanes
        k = min(int(u[5] * lanes), lanes - 1)
        x = junction.up_lane_x_m(k) if up else junction.down_lane_x_m(k)
        sign = 1.0 if up else -1.0
        speed = _lerp(c.red_light_runner_speed_mps, float(u[6]))
        edge = junction.y0_m if up else junction.y1_m
        d0 = edge - sign * (_lerp(c.red_light_runner_start_m, float(u[7])) + size_run[0] / 2.0)
        t = times.shape[0]
        out.append(
            _Track(
                np.full(t, x),
                d0 + sign * speed * times,
                np.zeros(t),
                np.full(t, sign * speed),
                sign * math.pi / 2.0,
                size_run,
                "VEHICLE",
                "red_light_runner",
            )
        )
    return out


def _lerp(bounds: tuple[float, float], u: float) -> float:
    """``low + u (high - low)``."""
    return bounds[0] + u * (bounds[1] - bounds[0])


def _junction_allows(
    track: _Track,
    box: tuple[float, float, float, float],
    junction: Junction,
    ego_green: BoolArray | None,
    config: JunctionConfig | None,
    frames: np.ndarray | slice = slice(None),
) -> bool:
    """Whether an object fits a junction scene (see ``sample_agents``), judged over ``frames``."""
    if track.role in (
        "cross_traffic", "cross_waiting", "crossing_pedestrian", "turning", "oncoming_left_turn", "red_light_runner"
    ):
        return True
    if junction.ego_turn == "left" and track.role == "oncoming" and box[0] < junction.x1_m + 1.0:
        return False  # the left-turning ego would cut across it: no oncoming traffic in or before the box
    keep = config.keep_clear_m if config is not None else 10.0
    if track.role in ("parked", "static_on_shoulder", "sidewalk_pedestrian", "pulling_out"):
        return box[1] < junction.x0_m - keep or box[0] > junction.x1_m + keep
    if box[1] > junction.x0_m - 1.0 and box[0] < junction.x1_m + 1.0 and not np.any(track.ds_dt):
        return False  # nothing stands inside the box
    if np.any(track.ds_dt) and ego_green is not None and not bool(ego_green.all()):
        s = track.s[frames]
        return bool(s.max() + track.size[0] / 2.0 < junction.x0_m - 1.0 or s.min() > junction.x1_m)
    return True


def _stack(tracks: list[_Track], t: int) -> RoadFrameTracks:
    """List of tracks -> RoadFrameTracks (all frames valid)."""
    if not tracks:
        e2 = np.zeros((0, t))
        return RoadFrameTracks(
            e2,
            e2,
            e2,
            e2,
            e2,
            np.zeros((0, 3)),
            np.zeros(0, dtype="<U1"),
            np.zeros(0, dtype="<U1"),
            np.zeros((0, t), dtype=bool),
        )
    return RoadFrameTracks(
        s_m=np.stack([tr.s for tr in tracks]),
        d_m=np.stack([tr.d for tr in tracks]),
        ds_dt_mps=np.stack([tr.ds_dt for tr in tracks]),
        dd_dt_mps=np.stack([tr.dd_dt for tr in tracks]),
        rel_heading_rad=np.stack([np.broadcast_to(np.asarray(tr.rel_heading, dtype=np.float64), (t,)) for tr in tracks]),
        size_m=np.stack([tr.size for tr in tracks]),
        types=np.array([tr.type for tr in tracks]),
        roles=np.array([tr.role for tr in tracks]),
        valid=np.ones((len(tracks), t), dtype=bool),
    )
