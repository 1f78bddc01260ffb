"""Motion along the road's lanes while the traffic is drawn: lane coordinates, IDM rollouts of a lane group, the
junction's stop lines, and distances ahead of the ego (shapes ``[T]`` frames, ``[G]`` grid frames)."""

from __future__ import annotations

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig, TrafficConfig
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.geometry import curvature_at, lane_length, s_at_lane_length
from dreamerad_data.synthetic.junctions import Junction
from dreamerad_data.synthetic.objects import ObjectTrack
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.traffic import LaneGroup, StopLine, rollout
from eval.pdm.inputs import BoolArray, FloatArray


def lerp(bounds: tuple[float, float], u: float) -> float:
    """``low + u (high - low)``."""
    return bounds[0] + u * (bounds[1] - bounds[0])


def lane_follow(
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


def lane_q(layout: RoadLayout, s: float, d: float, direction: float) -> float:
    """Lane coordinate of road ``s`` on the lane at ``d`` driven in ``direction``."""
    return direction * float(lane_length(layout.line, np.float64(s), d))


def lane_rollout(
    layout: RoadLayout, d: float, direction: float, group: LaneGroup, times: FloatArray, config: TrafficConfig
) -> list[tuple[FloatArray, FloatArray]]:
    """Roll ``group`` (lane coordinates ``q = direction * lane length`` at offset ``d``) out with the IDM ->
    (s, ds_dt) [T] per vehicle."""
    q, v = rollout(group, times, config)
    s = s_at_lane_length(layout.line, direction * q, d)
    ds_dt = direction * v / (1.0 - curvature_at(layout.line, s) * d)
    return [(s[k], ds_dt[k]) for k in range(q.shape[0])]


def lane_back_track(layout: RoadLayout, track: ObjectTrack, d: float) -> tuple[FloatArray, FloatArray]:
    """A forward object as an IDM leader on the lane at ``d``: its back's lane coordinate and its speed along that
    lane -> ([T], [T])."""
    k = curvature_at(layout.line, track.s)
    scale = (1.0 - k * d) / (1.0 - k * track.d)
    rel = np.broadcast_to(np.asarray(track.rel_heading, dtype=np.float64), track.s.shape)
    half = np.abs(np.cos(rel)) * track.size[0] / 2.0 + np.abs(np.sin(rel)) * track.size[1] / 2.0
    back = lane_length(layout.line, track.s, d) - half * scale
    return back, track.ds_dt * (1.0 - k * d)


def junction_stop_line(
    layout: RoadLayout, junction: Junction | None, open_frames: BoolArray | None, d: float, direction: float
) -> StopLine | None:
    """The junction's stop line on the lane at ``d`` (forward lanes stop at the box's near edge, oncoming lanes at
    its far edge), open on ``open_frames``; None off junctions or without lights."""
    if junction is None or open_frames is None:
        return None
    edge = junction.x0_m if direction > 0 else junction.x1_m
    return StopLine(lane_q(layout, edge, d, direction), open_frames)


def s_ahead(layout: RoadLayout, ego: EgoStart, front_m: float, gap_m: float, half_length_m: float) -> float:
    """Road s of a box centre ``gap_m`` ahead of the ego's front bumper along the ego lane."""
    ell = ego.lane_position_m(layout) + front_m + gap_m + half_length_m
    return float(s_at_lane_length(layout.line, np.float64(ell), ego.lane_offset_m))


def stopping_gap(speed_mps: float, config: AgentConfig) -> float:
    """Distance the ego needs to stop comfortably, plus spare [m]."""
    return speed_mps * speed_mps / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m
