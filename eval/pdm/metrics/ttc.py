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
from eval.pdm.metrics.overlaps import dense_box_overlaps
from eval.pdm.prepared import Obstacles


def ttc_events(
    obstacles: Obstacles,
    coords: FloatArray,
    headings: FloatArray,
    speeds: FloatArray,
    future_frames: tuple[int, ...],
    interval_s: float,
    stopped_speed_mps: float,
    box_bounds: FloatArray | None = None,
    box_events: EventTable | None = None,
) -> tuple[EventTable, IntArray]:
    """Projected-box x obstacle events ``(proposal, frame t, obstacle)`` and their projection step ``[K]``, unsorted
    (``box_bounds [P, T, 4]``: bounds of the ego boxes ``coords[..., :4, :]`` when already known; ``box_events``:
    the unprojected ego-box x obstacle table of the same boxes, which then supplies the events of a 0-frame step)."""
    num_p, num_t = speeds.shape
    max_k = max(future_frames)
    n_eval = num_t - max_k  # frames t = 0 .. num_t - 1 - max_k
    empty = np.zeros(0, dtype=np.int64)
    if n_eval <= 0 or num_p == 0:
        return EventTable(empty, empty, empty), empty
    active = speeds[:, :n_eval] >= stopped_speed_mps  # slower egos are skipped by NavSim
    steps = np.asarray(future_frames, dtype=np.int64)
    # A 0-frame step tests the unprojected boxes against their own frame: those are the box table's events.
    reuse = box_events is not None and bool((steps == 0).any())
    projected = np.flatnonzero(steps != 0) if reuse else np.arange(steps.size)
    n_proj = projected.size
    p = col = o = empty
    if n_proj:
        heading, speed = headings[:, :n_eval], speeds[:, :n_eval]
        dxy = np.stack([np.cos(heading) * speed, np.sin(heading) * speed], axis=-1)  # [P, n_eval, 2]
        deltas = np.array([float(future_frames[s]) * interval_s for s in projected])
        shifts = dxy[:, :, None] * deltas[None, None, :, None]  # [P, n_eval, S', 2]
        frames = (np.arange(n_eval)[:, None] + steps[projected][None, :]).reshape(-1)  # column t * S' + s
        p, col, o = dense_box_overlaps(
            obstacles,
            coords[:, :n_eval],
            frames,
            np.repeat(active, n_proj, axis=1),
            include_red_lights=False,  # NavSim skips red lights
            shifts=shifts.reshape(num_p, n_eval * n_proj, 2),
            box_bounds=None if box_bounds is None else box_bounds[:, :n_eval],
        )
    t, step = (col // n_proj, projected[col % n_proj]) if n_proj else (empty, empty)
    if reuse:
        ev = box_events
        keep = (ev.frame < n_eval) & ~obstacles.is_red_light[ev.obstacle]
        keep[keep] = active[ev.proposal[keep], ev.frame[keep]]
        zero = int(np.flatnonzero(steps == 0)[0])
        p = np.concatenate([p, ev.proposal[keep]])
        t = np.concatenate([t, ev.frame[keep]])
        o = np.concatenate([o, ev.obstacle[keep]])
        step = np.concatenate([step, np.full(int(keep.sum()), zero, dtype=np.int64)])
    return EventTable(p, t, o), step.astype(np.int64)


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
