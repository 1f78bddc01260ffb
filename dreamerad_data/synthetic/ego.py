"""The ego: initial state on its lane, the 1.5 s past, and the human future from an IDM-like lane follower.

The ego drives forward lane ``lane_index`` of the road; its position is ``ell``, the arc length along that lane's
centre (see ``geometry.lane_length``). Its rear axle sits ``lateral_offset_m`` left of the lane centre with heading
error ``heading_error_rad``; both settle in the future with the distance driven (``settle_offset``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dreamerad_data.synthetic.config import EgoConfig
from dreamerad_data.synthetic.geometry import (
    Placement,
    curvature_at,
    heading_at,
    lane_length,
    road_point_pairs,
    s_at_lane_length,
)
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from eval.pdm.frames import global_to_ego
from eval.pdm.idm import IDMConfig, idm_acceleration_scalar
from eval.pdm.inputs import STATE_SIZE, EgoStates, FloatArray, StateIndex, VehicleParameters


class LateralProfile(Protocol):
    """A lateral offset over the lane position (``manoeuvres.LateralManoeuvre``)."""

    def offset(self, ell: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(offset [N] [m], slope [N]) at lane positions ``ell [N]``."""
        ...


@dataclass(frozen=True)
class EgoStart:
    """The ego at t = 0: rear axle at road ``s_m`` on forward lane ``lane_index`` (centre offset ``lane_offset_m``)."""

    s_m: float
    lane_index: int
    lane_offset_m: float
    lateral_offset_m: float
    heading_error_rad: float
    speed_mps: float
    acceleration_mps2: float
    desired_speed_mps: float
    #: Steering angle and yaw rate match the lane curvature (else 0, as NavSim's log-built ego states).
    curvature_steering: bool = False

    def lane_position_m(self, layout: RoadLayout) -> float:
        """Rear-axle arc length along the ego lane ``ell`` [m]."""
        return float(lane_length(layout.line, np.float64(self.s_m), self.lane_offset_m))


def max_lane_curvature_1pm(layout: RoadLayout, d: float) -> float:
    """Largest |curvature| of the parallel at offset ``d`` anywhere on the road [1/m]."""
    k = layout.line.curvature_1pm
    return float(np.max(np.abs(k / (1.0 - k * d))))


def sample_ego_start(
    rng: np.random.Generator,
    layout: RoadLayout,
    config: EgoConfig,
    vehicle: VehicleParameters,
    lane_index: int | None = None,
) -> EgoStart:
    """Lane (drawn unless ``lane_index`` is given), pose noise, speed (capped so that v^2 * curvature <= max
    lateral acceleration) and acceleration. Fixed number of draws."""
    drawn = int(rng.integers(layout.num_forward_lanes))
    lane_index = drawn if lane_index is None else lane_index
    lane_offset = layout.forward_lane_offset_m(lane_index)
    s = float(rng.uniform(*config.rear_axle_s_m))
    room = (layout.lane_width_m - vehicle.width_m) / 2.0 - config.lane_edge_clearance_m
    max_lateral = max(0.0, min(config.lateral_offset_max_m, room))
    lateral = float(np.clip(rng.normal(0.0, config.lateral_offset_sigma_m), -max_lateral, max_lateral))
    curvature = max_lane_curvature_1pm(layout, lane_offset)
    # The front corners stay in the lane: what the offset leaves, less the bulge of the box on the curve.
    corner_room = room + config.lane_edge_clearance_m - abs(lateral) - 0.5 * vehicle.front_length_m**2 * curvature
    max_heading = min(config.heading_error_max_rad, max(0.0, corner_room - 0.1) / vehicle.front_length_m)
    heading = float(np.clip(rng.normal(0.0, config.heading_error_sigma_rad), -max_heading, max_heading))
    limit = float(rng.uniform(*config.lateral_acceleration_limit_mps2))
    cap = math.sqrt(limit / curvature) if curvature > 0 else math.inf
    stationary = rng.random() < config.stationary_probability
    speed = 0.0 if stationary else min(float(rng.uniform(*config.speed_mps)), cap)
    # Past speeds v + a t (t < 0) stay >= 0; a standing ego does not accelerate.
    high = min(config.acceleration_mps2[1], speed / -config.past_times_s[0])
    low = max(config.acceleration_mps2[0], -speed)
    accel = float(rng.uniform(low, high)) if high > low else 0.0
    desired = max(config.min_desired_speed_mps, speed + float(rng.uniform(*config.desired_speed_delta_mps)))
    if math.isfinite(layout.speed_limit_mps):
        desired = min(desired, config.speed_limit_factor * layout.speed_limit_mps)
    desired = min(desired, cap)
    steering = bool(rng.random() < config.curvature_steering_probability)
    return EgoStart(s, lane_index, lane_offset, lateral, heading, speed, accel, desired, steering)


def ego_local_poses(
    layout: RoadLayout, ego: EgoStart, ell: FloatArray, lateral_m: FloatArray, heading_error_rad: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Rear-axle poses at lane positions ``ell [N]`` with offsets/heading errors ``[N]`` -> (xy [N, 2], heading
    [N]) local, and the lane curvature [N] there."""
    s = s_at_lane_length(layout.line, ell, ego.lane_offset_m)
    xy = road_point_pairs(layout.line, s, ego.lane_offset_m + lateral_m)
    heading = heading_at(layout.line, s) + heading_error_rad
    return np.concatenate([xy, heading[:, None]], axis=1), layout.lane_curvature_1pm(s, ego.lane_offset_m)


def _global_poses(placement: Placement, local: FloatArray) -> FloatArray:
    """Local (x, y, heading) [N, 3] -> global [N, 3]."""
    return np.concatenate([placement.points(local[:, :2]), placement.headings(local[:, 2])[:, None]], axis=1)


def ego_history(
    layout: RoadLayout,
    placement: Placement,
    ego: EgoStart,
    config: EgoConfig,
    vehicle: VehicleParameters,
    time_us: int,
) -> tuple[EgoStates, EgoStates]:
    """(initial [1, 11], past [P, 11]) global rear-axle states; the past follows the lane at constant acceleration
    and its last row is the initial state. Velocity/acceleration in the ego frame, lateral accel = v^2 * curvature;
    steering and yaw rate 0 unless ``ego.curvature_steering`` (then atan(wheel base * curvature) and v * curvature)."""
    t = np.asarray(config.past_times_s, dtype=np.float64)
    ell0 = ego.lane_position_m(layout)
    ell = ell0 + ego.speed_mps * t + 0.5 * ego.acceleration_mps2 * t * t
    n = t.shape[0]
    local, curvature = ego_local_poses(
        layout, ego, ell, np.full(n, ego.lateral_offset_m), np.full(n, ego.heading_error_rad)
    )
    speed = np.maximum(ego.speed_mps + ego.acceleration_mps2 * t, 0.0)
    curvature = curvature * placement.handedness
    states = np.zeros((n, STATE_SIZE))
    states[:, : StateIndex.HEADING + 1] = _global_poses(placement, local)
    states[:, StateIndex.VELOCITY_X] = speed
    states[:, StateIndex.ACCELERATION_X] = ego.acceleration_mps2
    states[:, StateIndex.ACCELERATION_Y] = speed * speed * curvature
    if ego.curvature_steering:
        states[:, StateIndex.STEERING_ANGLE] = np.arctan(vehicle.wheel_base_m * curvature)
        states[:, StateIndex.ANGULAR_VELOCITY] = speed * curvature
    times = time_us + np.round(t * 1e6).astype(np.int64)
    states[-1, StateIndex.VELOCITY_X] = ego.speed_mps
    initial = EgoStates(times[-1:].copy(), states[-1:].copy())
    return initial, EgoStates(times, states)


@dataclass(frozen=True)
class CurveSpeed:
    """Stretches of lane ``[start_ell_m[i], end_ell_m[i]]`` (the pieces of a turn) driven at most at
    ``speed_mps[i]``; before each the driver brakes at the constant deceleration that reaches its speed at its start,
    once that deceleration exceeds ``onset_mps2``."""

    start_ell_m: tuple[float, ...]
    end_ell_m: tuple[float, ...]
    speed_mps: tuple[float, ...]
    onset_mps2: float

    @property
    def last_ell_m(self) -> float:
        """End of the last stretch [m]."""
        return max(self.end_ell_m)

    def target_mps(self, ell_m: float, desired_mps: float) -> float:
        """``desired_mps`` capped by the stretches holding ``ell_m`` [m/s]."""
        out = desired_mps
        for start, end, speed in zip(self.start_ell_m, self.end_ell_m, self.speed_mps):
            if start <= ell_m <= end:
                out = min(out, speed)
        return out

    def max_start_speed_mps(self, ell_m: float, decel_mps2: float) -> float:
        """Highest speed at ``ell_m`` from which ``decel_mps2`` reaches every stretch's speed at its start [m/s]."""
        return min(
            math.sqrt(speed**2 + 2.0 * decel_mps2 * max(start - ell_m, 0.0))
            for start, end, speed in zip(self.start_ell_m, self.end_ell_m, self.speed_mps)
            if end >= ell_m
        ) if ell_m <= self.last_ell_m else math.inf

    def limit_accel(self, ell_m: float, speed_mps: float, accel_mps2: float, step_s: float) -> float:
        """``accel_mps2`` lowered to the stretches' braking needs at rear-axle position ``ell_m`` [m/s^2]; on a
        stretch (or within one step of it) the speed comes down to its cap within ``step_s``."""
        out = accel_mps2
        for start, end, speed in zip(self.start_ell_m, self.end_ell_m, self.speed_mps):
            if ell_m > end or speed_mps <= speed:
                continue
            room = start - ell_m
            if room <= speed_mps * step_s:
                out = min(out, (speed - speed_mps) / step_s)
                continue
            need = -(speed_mps**2 - speed**2) / (2.0 * room)
            if need < -self.onset_mps2:
                out = min(out, need)
        return out


def simulate_follower(
    layout: RoadLayout,
    ego: EgoStart,
    tracks: RoadFrameTracks,
    config: EgoConfig,
    vehicle: VehicleParameters,
    frame_interval_s: float,
    curve: CurveSpeed | None = None,
) -> tuple[FloatArray, FloatArray]:
    """IDM along the ego lane with the nearest object ahead in the ego's swath as leader -> (ell [T], speed [T]).

    An object blocks at frame k if its box reaches into the swath (ego width + margins) at any frame k ...
    k + ``block_lookahead_frames``. The follower never closes within ``hard_min_gap_m`` of a blocking object.
    A ``curve`` (a turn) caps the speed on its stretches and makes the follower brake for them in time.
    """
    t = tracks.valid.shape[1]
    line, d_lane = layout.line, ego.lane_offset_m
    front = vehicle.front_length_m
    half_swath = (
        vehicle.width_m / 2.0
        + config.swath_margin_m
        + abs(ego.lateral_offset_m)
        + abs(ego.heading_error_rad) * front
    )
    if tracks.num_agents:
        lat = tracks.lateral_half_extent_m()
        centre = d_lane + ego.lateral_offset_m
        in_swath = (
            (tracks.d_m + lat > centre - half_swath) & (tracks.d_m - lat < centre + half_swath) & tracks.valid
        )
        look = config.block_lookahead_frames
        padded = np.concatenate([in_swath, np.zeros((in_swath.shape[0], look), dtype=bool)], axis=1)
        blocking = np.lib.stride_tricks.sliding_window_view(padded, look + 1, axis=1)[:, :t].any(axis=-1)
        k = curvature_at(line, tracks.s_m)
        scale = (1.0 - k * d_lane) / (1.0 - k * tracks.d_m)
        back = lane_length(line, tracks.s_m, d_lane) - tracks.longitudinal_half_extent_m() * scale
        back = np.where(blocking, back, np.inf)
        along = tracks.ds_dt_mps * (1.0 - k * d_lane)
    else:
        back = np.full((0, t), np.inf)
        along = np.zeros((0, t))
    # Per frame, the blocking objects as (back, speed along the lane) lists; the loop runs on Python floats.
    backs, alongs = back.T.tolist(), along.T.tolist()
    ell = [ego.lane_position_m(layout)] + [0.0] * (t - 1)
    speed = [ego.speed_mps] + [0.0] * (t - 1)
    v0 = max(ego.desired_speed_mps, 1e-3)
    dt = frame_interval_s
    params = IDMConfig(
        min_gap_m=config.idm_min_gap_m,
        headway_s=config.idm_headway_s,
        accel_max_mps2=config.idm_max_accel_mps2,
        decel_max_mps2=config.idm_comfort_decel_mps2,
        acceleration_exponent=config.idm_exponent,
    )
    for i in range(t - 1):
        x, v = ell[i], speed[i]
        leader = _nearest_ahead(backs[i], x)
        # eval.pdm.idm (NavSim's BatchIDMPolicy formula); nothing ahead: a leader at infinity.
        lead_x, lead_v = (backs[i][leader], alongs[i][leader]) if leader >= 0 else (math.inf, v)
        target = v0 if curve is None else curve.target_mps(x, v0)
        accel = idm_acceleration_scalar(
            x + front, v, lead_x, lead_v, target, params, brake_limit_mps2=config.idm_max_decel_mps2
        )
        if curve is not None:
            accel = curve.limit_accel(x, v, accel, dt)
        v_next = v + accel * dt
        if v_next < 0.0:
            x_next, v_next = x + (v * v / (-2.0 * accel) if accel < 0 else 0.0), 0.0
        else:
            x_next = x + 0.5 * (v + v_next) * dt
        blocker = _nearest_ahead(backs[i + 1], x)
        if blocker >= 0:
            limit = backs[i + 1][blocker] - front - config.hard_min_gap_m
            if x_next > limit:
                x_next = max(x, limit)
                v_next = min(v_next, max(alongs[i + 1][blocker], 0.0))
        ell[i + 1], speed[i + 1] = x_next, v_next
    return np.array(ell), np.array(speed)


def _nearest_ahead(backs: list[float], position: float) -> int:
    """Index of the smallest finite back > ``position`` (-1 if none)."""
    best, best_back = -1, math.inf
    for j, value in enumerate(backs):
        if position < value < best_back:
            best, best_back = j, value
    return best


def settle_offset(
    offset_m: float, heading_error_rad: float, distance_m: FloatArray, length_m: float
) -> tuple[FloatArray, FloatArray]:
    """Critically damped return to the lane centre over the distance driven ``distance_m [N]``: (offset [N] [m],
    heading error [N] [rad]) with ``offset(0) = offset_m`` and slope ``heading_error_rad`` at 0, so the heading
    always matches the motion."""
    rate = heading_error_rad + offset_m / length_m
    decay = np.exp(-distance_m / length_m)
    offset = (offset_m + rate * distance_m) * decay
    slope = (heading_error_rad - rate * distance_m / length_m) * decay
    return offset, np.arctan(slope)


def human_future_poses(
    layout: RoadLayout,
    placement: Placement,
    ego: EgoStart,
    initial: EgoStates,
    ell: FloatArray,
    pose_frames: np.ndarray,
    config: EgoConfig,
    manoeuvre: LateralProfile | None = None,
) -> FloatArray:
    """Ego-frame poses [N, 3] of the follower (lane positions ``ell: [T]``) at frames ``pose_frames``; the initial
    offset and heading error settle with the distance driven (:func:`settle_offset`), so a standing ego stays put;
    a ``manoeuvre``'s lateral offset over ``ell`` comes on top."""
    ell_p = ell[pose_frames]
    offset, heading_error = settle_offset(
        ego.lateral_offset_m, ego.heading_error_rad, ell_p - ell[0], config.offset_settle_m
    )
    if manoeuvre is not None:
        extra, slope = manoeuvre.offset(ell_p)
        offset = offset + extra
        heading_error = np.arctan(np.tan(heading_error) + slope)
    local, _ = ego_local_poses(layout, ego, ell_p, offset, heading_error)
    return global_to_ego(initial.states[0, : StateIndex.HEADING + 1], _global_poses(placement, local))
