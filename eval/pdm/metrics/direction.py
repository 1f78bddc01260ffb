"""Driving direction compliance (NavSim ``_calculate_driving_direction_compliance``).

Centre displacement per frame counts while the centre is in no on-route lane (and not inside an INTERSECTION);
the worst sum over a window of ``int(1 s / 0.1 s) + 1`` frames gives 1 (< 2 m), 0.5 (< 6 m) or 0.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.geometry import BoolArray
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.metrics.collision import MetricTrace


def oncoming_progress(centers: FloatArray, oncoming: BoolArray, in_intersection: BoolArray) -> FloatArray:
    """Per-frame centre displacement ``[P, T]`` [m] counted against the driving direction (frame 0 is 0)."""
    out = np.zeros(centers.shape[:2], dtype=np.float64)
    out[:, 1:] = np.linalg.norm(centers[:, 1:] - centers[:, :-1], axis=-1)
    out[~oncoming | in_intersection] = 0.0
    return out


def window_sums(progress: FloatArray, window_frames: int) -> FloatArray:
    """Sum over frames ``max(0, t - w) ... t`` for every t -> ``[P, T]`` (same slicing as NavSim; rows that are all
    zero, most of them, sum to zero without the loop)."""
    num_p, num_t = progress.shape
    out = np.zeros((num_p, num_t), dtype=np.float64)
    rows = np.flatnonzero(progress.any(axis=1))
    if rows.size == 0 or num_t == 0:
        return out
    part = progress[rows] if rows.size < num_p else progress
    cols = [part[:, max(0, t - window_frames) : t + 1].sum(axis=-1) for t in range(num_t)]
    out[rows] = np.stack(cols, axis=-1)
    return out


def driving_direction_compliance(
    sums: FloatArray, horizon_frames: IntArray, compliance_threshold_m: float, violation_threshold_m: float
) -> MetricTrace:
    """DDC ``[P, H]`` from window sums ``[P, T]``; time = first frame whose window reaches the level that is scored."""
    num_p = sums.shape[0]
    h = horizon_frames.shape[0]
    score = np.ones((num_p, h))
    time_idx = np.full((num_p, h), -1, dtype=np.int64)
    running = np.maximum.accumulate(sums, axis=-1) if sums.shape[1] else sums
    for j, n in enumerate(horizon_frames):
        worst = running[:, n]
        level = np.where(
            worst < compliance_threshold_m, 1.0, np.where(worst < violation_threshold_m, 0.5, 0.0)
        )
        score[:, j] = level
        limit = np.where(level == 0.0, violation_threshold_m, compliance_threshold_m)
        reached = sums[:, : n + 1] >= limit[:, None]
        first = np.argmax(reached, axis=-1)
        time_idx[:, j] = np.where(level < 1.0, first, -1)
    return MetricTrace(score, time_idx, np.full((num_p, h), -1, dtype=np.int64))
