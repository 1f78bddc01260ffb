"""Time to collision within bound (NavSim ``PDMScorer._calculate_ttc``).

At every frame ``t <= N - 9`` the ego box is projected along its heading at its speed by 0, 0.3, 0.6 and 0.9 s and
intersected with the obstacles of frame ``t + k``. Events are skipped for red lights, for an ego slower than
5e-3 m/s, and for tracks already passed. The first remaining event of a (proposal, track) pair decides: it fails
TTC when the track centroid is < 30 deg off the ego heading, or when the ego is in multiple lanes, off the
drivable area or with its rear axle inside an INTERSECTION and the track is not > 150 deg off; otherwise the
track is ignored from then on. Horizon ``h`` only sees frames ``t <= 10 h - 9`` (none at 0.5 s).
"""

from __future__ import annotations

import numpy as np

from eval.pdm.geometry import BoolArray, relative_angle
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.metrics.collision import EventTable, MetricTrace, failures_over_horizons, first_event_per_pair
from eval.pdm.metrics.overlaps import box_obstacle_overlaps, quad_bounds
from eval.pdm.prepared import Obstacles


def _swept_candidates(
    obstacles: Obstacles, boxes: FloatArray, shift: FloatArray, t_idx: IntArray
) -> BoolArray:
    """``[Q]``: the box swept by ``shift [Q, 2]`` may meet an agent box of frames ``t .. t + k`` (broad phase)."""
    agents = ~obstacles.is_red_light
    if not agents.any() or t_idx.size == 0:
        return np.zeros(t_idx.size, dtype=bool)
    b0 = quad_bounds(boxes)
    b1 = b0 + np.concatenate([shift, shift], axis=-1)
    swept = np.concatenate([np.minimum(b0[:, :2], b1[:, :2]), np.maximum(b0[:, 2:], b1[:, 2:])], axis=-1)
    win = obstacles.ttc_window_bounds[agents][:, t_idx]  # [Oa, Q, 4]; NaN never overlaps
    hit = (
        (swept[None, :, 0] <= win[..., 2])
        & (win[..., 0] <= swept[None, :, 2])
        & (swept[None, :, 1] <= win[..., 3])
        & (win[..., 1] <= swept[None, :, 3])
    )
    return hit.any(axis=0)


def ttc_events(
    obstacles: Obstacles,
    coords: FloatArray,
    headings: FloatArray,
    speeds: FloatArray,
    future_frames: tuple[int, ...],
    interval_s: float,
    stopped_speed_mps: float,
) -> tuple[EventTable, IntArray]:
    """Projected-box x obstacle events ``(proposal, frame t, obstacle)`` and their projection step ``[K]``."""
    num_p, num_t = speeds.shape
    max_k = max(future_frames)
    n_eval = num_t - max_k  # frames t = 0 .. num_t - 1 - max_k
    if n_eval <= 0 or num_p == 0:
        empty = np.zeros(0, dtype=np.int64)
        return EventTable(empty, empty, empty), empty
    p_idx, t_idx = np.nonzero(speeds[:, :n_eval] >= stopped_speed_mps)  # slower egos are skipped by NavSim
    n_steps = len(future_frames)
    heading, speed = headings[p_idx, t_idx], speeds[p_idx, t_idx]
    dxy = np.stack([np.cos(heading) * speed, np.sin(heading) * speed], axis=-1)  # [Q, 2]
    deltas = np.array([float(k) * interval_s for k in future_frames])
    keep = _swept_candidates(obstacles, coords[p_idx, t_idx, :4], dxy * deltas.max(), t_idx)
    p_idx, t_idx, dxy = p_idx[keep], t_idx[keep], dxy[keep]
    q_boxes = (coords[p_idx, t_idx, :4][:, None] + dxy[:, None, None] * deltas[None, :, None, None]).reshape(
        -1, 4, 2
    )
    q_p = np.repeat(p_idx, n_steps)
    q_t = np.repeat(t_idx, n_steps)
    q_s = np.tile(np.arange(n_steps), p_idx.size)
    frames = q_t + np.asarray(future_frames, dtype=np.int64)[q_s]
    pairs = box_obstacle_overlaps(
        obstacles, q_boxes, frames, include_red_lights=False
    )  # NavSim skips red lights
    ev = EventTable(q_p[pairs.query], q_t[pairs.query], pairs.obstacle)
    return ev, q_s[pairs.query]


def time_to_collision(
    obstacles: Obstacles,
    events: EventTable,
    steps: IntArray,
    future_frames: tuple[int, ...],
    states_xy: FloatArray,
    states_heading: FloatArray,
    widened: BoolArray,
    horizon_frames: IntArray,
    ahead_angle_deg: float,
    behind_angle_deg: float,
) -> MetricTrace:
    """TTC ``[P, H]``; ``widened [P, T]`` = multiple lanes | non-drivable | rear axle in an intersection."""
    num_p = states_xy.shape[0]
    keep = ~obstacles.is_red_light[events.obstacle]
    ev, st = events.subset(keep), steps[keep]
    first = first_event_per_pair(ev, ev.frame * len(future_frames) + st)
    ev, st = ev.subset(first), st[first]
    p, t, o = ev.proposal, ev.frame, ev.obstacle
    current = t + np.asarray(future_frames, dtype=np.int64)[st]
    angle = relative_angle(states_xy[p, t], states_heading[p, t], obstacles.centroids[o, current])
    ahead = angle < np.deg2rad(ahead_angle_deg)
    behind = angle > np.deg2rad(behind_angle_deg)
    fail = ahead | (widened[p, t] & ~behind)
    max_k = max(future_frames)
    eval_limit = horizon_frames - max_k  # last evaluated frame per horizon
    return failures_over_horizons(num_p, p[fail], t[fail], o[fail], np.zeros(int(fail.sum())), eval_limit)
