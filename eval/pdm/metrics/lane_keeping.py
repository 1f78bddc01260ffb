"""Lane keeping (NavSim ``_calculate_lane_keeping``).

Fails once the centre has been more than 0.5 m from the centerline for ``ceil(2 s / 0.1 s)`` = 20 counted frames
in a row. Frames with the centre inside an INTERSECTION neither count nor reset the run.
"""

from __future__ import annotations

import numpy as np
import shapely

from eval.pdm.geometry import BoolArray
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.metrics.collision import MetricTrace
from eval.pdm.metrics.common import trace_from_first


def lateral_deviation(centerline: object, centers: FloatArray) -> FloatArray:
    """Distance [m] of centres ``[P, T, 2]`` to the centerline -> ``[P, T]``."""
    pts = shapely.points(centers.reshape(-1, 2))
    return shapely.distance(pts, centerline).reshape(centers.shape[:2])


def exceeds_limit(
    centerline: object, band: tuple[object, object], centers: FloatArray, limit_m: float
) -> BoolArray:
    """``[P, T]``: centre farther than ``limit_m`` from the centerline; exact distance only inside the band."""
    inner, outer = band
    x, y = centers[..., 0].reshape(-1), centers[..., 1].reshape(-1)
    rest = np.flatnonzero(~shapely.contains_xy(inner, x, y))  # inside the inner buffer: within the limit
    out = np.zeros(x.shape[0], dtype=bool)
    out[rest] = ~shapely.contains_xy(outer, x[rest], y[rest])
    unsure = rest[~out[rest]]
    if unsure.size:
        dist = shapely.distance(shapely.points(x[unsure], y[unsure]), centerline)
        out[unsure] = dist > limit_m
    return out.reshape(centers.shape[:2])


def first_lane_keeping_failure(
    exceeds: BoolArray, in_intersection: BoolArray, required_frames: int
) -> IntArray:
    """Frame at which the run of exceeding, non-intersection frames reaches ``required_frames`` -> ``[P]`` (-1)."""
    num_p, num_t = exceeds.shape
    run = np.zeros(num_p, dtype=np.int64)
    first = np.full(num_p, -1, dtype=np.int64)
    for t in range(num_t):
        counted = ~in_intersection[:, t]
        run = np.where(counted, np.where(exceeds[:, t], run + 1, 0), run)
        hit = counted & (run >= required_frames) & (first < 0)
        first[hit] = t
    return first


def lane_keeping(
    exceeds: BoolArray, in_intersection: BoolArray, horizon_frames: IntArray, required_frames: int
) -> MetricTrace:
    """LK ``[P, H]`` from the over-the-limit flags ``[P, T]`` (e.g. ``lateral_deviation(...) > 0.5``)."""
    first = first_lane_keeping_failure(exceeds, in_intersection, required_frames)
    return trace_from_first(first, horizon_frames)
