"""Small helpers shared by the per-frame metrics: first failing frame and its horizon trace."""

from __future__ import annotations

import numpy as np

from eval.pdm.geometry import BoolArray
from eval.pdm.inputs import IntArray
from eval.pdm.metrics.collision import MetricTrace


def first_true(mask: BoolArray) -> IntArray:
    """First index along the last axis where ``mask [P, T]`` holds -> ``[P]`` (-1 if never)."""
    any_true = mask.any(axis=-1)
    return np.where(any_true, np.argmax(mask, axis=-1), -1).astype(np.int64)


def trace_from_first(first_frame: IntArray, horizon_frames: IntArray, fail_score: float = 0.0) -> MetricTrace:
    """``[P]`` first failing frame (-1 none) -> trace ``[P, H]`` failing where that frame is <= ``N_h``."""
    fails = (first_frame[:, None] >= 0) & (first_frame[:, None] <= horizon_frames[None, :])
    score = np.where(fails, fail_score, 1.0)
    time_idx = np.where(fails, first_frame[:, None], -1)
    return MetricTrace(
        score.astype(np.float64), time_idx.astype(np.int64), np.full(score.shape, -1, dtype=np.int64)
    )
