"""Lane keeping (NavSim ``_calculate_lane_keeping``).

Fails once the centre has been more than 0.5 m from the centerline for ``ceil(2 s / 0.1 s)`` = 20 counted frames
in a row. Frames with the centre inside an INTERSECTION neither count nor reset the run.

Explanation (ours, NavSim records none): at the failing frame, the on-route lane or connector (first in map order)
holding the centerline point nearest to the ego centre, or ``centerline`` when that point lies in none of them.
"""

from __future__ import annotations

import numpy as np
import shapely

from eval.pdm.geometry import BoolArray, points_in_bounds
from eval.pdm.inputs import FloatArray, IntArray, StrArray
from eval.pdm.metrics.collision import MetricTrace
from eval.pdm.metrics.common import trace_from_first
from eval.pdm.metrics.progress import locate_on_polyline
from eval.pdm.prepared import BandParts, DrivableMap, LaneKeepingBand

#: Cause of a lane-keeping failure whose nearest centerline point lies in no on-route lane polygon.
CENTERLINE_CAUSE = "centerline"


def lateral_deviation(centerline: object, centers: FloatArray) -> FloatArray:
    """Distance [m] of centres ``[P, T, 2]`` to the centerline -> ``[P, T]``."""
    pts = shapely.points(centers.reshape(-1, 2))
    return shapely.distance(pts, centerline).reshape(centers.shape[:2])


def exceeds_limit(band: LaneKeepingBand, centers: FloatArray, limit_m: float) -> BoolArray:
    """``[P, T]``: centre farther than ``limit_m`` from the band's centerline; exact GEOS distance only between the
    band's buffers."""
    return _beyond(_band_parts(band, centers, limit_m), centers, limit_m)


def _band_parts(band: LaneKeepingBand, centers: FloatArray, limit_m: float) -> BandParts:
    """``band`` around ``centers [..., 2]``, built for ``limit_m`` (else a ValueError)."""
    if limit_m != band.limit_m:
        raise ValueError(f"lane-keeping limit {limit_m} m differs from the band's {band.limit_m} m")
    return band.around(centers.reshape(-1, 2))


def _beyond(parts: BandParts, centers: FloatArray, limit_m: float) -> BoolArray:
    """``exceeds_limit`` with the band ``parts`` valid for ``centers [P, T, 2]``."""
    x, y = centers[..., 0].reshape(-1), centers[..., 1].reshape(-1)
    rest = np.flatnonzero(~shapely.contains_xy(parts.inner, x, y))  # inside the inner buffer: within the limit
    out = np.zeros(x.shape[0], dtype=bool)
    out[rest] = ~shapely.contains_xy(parts.outer, x[rest], y[rest])
    unsure = rest[~out[rest]]
    if unsure.size:
        dist = shapely.distance(shapely.points(x[unsure], y[unsure]), parts.near)
        out[unsure] = dist > limit_m
    return out.reshape(centers.shape[:2])


def exceeds_where_needed(
    band: LaneKeepingBand,
    centers: FloatArray,
    limit_m: float,
    in_intersection: BoolArray,
    required_frames: int,
) -> BoolArray:
    """``exceeds_limit`` of ``centers [P, T, 2]`` for the proposals that can fail LK, all False for the others.

    A failing run spans >= ``required_frames`` consecutive frames, so it holds a frame ``k R - 1`` (R = required
    frames) that is an intersection frame or exceeds the limit; a proposal with neither at every such frame cannot
    fail, and only its sentinel frames are tested.
    """
    num_p, num_t = centers.shape[:2]
    parts = _band_parts(band, centers, limit_m)  # one band over every centre tested below
    if required_frames < 1:  # every frame fails at once: no sentinel argument
        return _beyond(parts, centers, limit_m)
    out = np.zeros((num_p, num_t), dtype=bool)
    sentinels = np.arange(required_frames - 1, num_t, required_frames)
    if num_p == 0 or sentinels.size == 0:
        return out
    at_sentinel = _beyond(parts, centers[:, sentinels], limit_m)
    open_rows = np.flatnonzero((at_sentinel | in_intersection[:, sentinels]).any(axis=1))
    if open_rows.size:
        out[open_rows] = _beyond(parts, centers[open_rows], limit_m)
    return out


def first_lane_keeping_failure(
    exceeds: BoolArray, in_intersection: BoolArray, required_frames: int
) -> IntArray:
    """Frame at which the run of exceeding, non-intersection frames reaches ``required_frames`` -> ``[P]`` (-1).

    The run at frame t counts the exceeding counted frames since the last counted in-limit frame (integer cumsums).
    """
    num_p, num_t = exceeds.shape
    if num_t == 0:
        return np.full(num_p, -1, dtype=np.int64)
    counted = ~in_intersection
    hits = np.cumsum(counted & exceeds, axis=1)
    at_reset = np.maximum.accumulate(np.where(counted & ~exceeds, hits, 0), axis=1)
    failing = counted & (hits - at_reset >= required_frames)
    return np.where(failing.any(axis=1), np.argmax(failing, axis=1), -1).astype(np.int64)


def lane_keeping(
    exceeds: BoolArray, in_intersection: BoolArray, horizon_frames: IntArray, required_frames: int
) -> MetricTrace:
    """LK ``[P, H]`` from the over-the-limit flags ``[P, T]`` (e.g. ``lateral_deviation(...) > 0.5``)."""
    first = first_lane_keeping_failure(exceeds, in_intersection, required_frames)
    return trace_from_first(first, horizon_frames)


def point_at_arc_length(vertices: FloatArray, along_m: FloatArray) -> FloatArray:
    """Points ``[N, 2]`` at arc lengths ``along_m [N]`` [m] of the polyline ``vertices [C, 2]`` (clamped)."""
    a, d = vertices[:-1], np.diff(vertices, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    start = np.concatenate([[0.0], np.cumsum(seg_len)])
    seg = np.clip(np.searchsorted(start, along_m, side="right") - 1, 0, seg_len.shape[0] - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(seg_len[seg] > 0, np.clip((along_m - start[seg]) / seg_len[seg], 0.0, 1.0), 0.0)
    return a[seg] + frac[:, None] * d[seg]


def deviated_lane_cause(
    drivable_map: DrivableMap,
    centerline: object,
    centers: FloatArray,
    time_idx: IntArray,
    centerline_xy: FloatArray | None = None,
) -> StrArray:
    """LK causes ``[P, H] str`` at ``time_idx [P, H]`` (-1: '') of ``centers [P, T, 2]``: the on-route lane /
    connector token holding the centerline point nearest to the centre (``centerline`` when none does);
    ``centerline_xy [C, 2]``: the centerline's vertices (default: those of ``centerline``)."""
    cause = np.full(time_idx.shape, "", dtype=object)
    rows = np.flatnonzero((time_idx >= 0).any(axis=1))
    if rows.size == 0:
        return cause.astype(str)
    frame = time_idx[rows].max(axis=1)  # the failing frame, equal at every failing horizon
    vertices = shapely.get_coordinates(centerline) if centerline_xy is None else centerline_xy
    foot = point_at_arc_length(vertices, locate_on_polyline(centerline, vertices, centers[rows, frame]))
    label = np.full(rows.size, CENTERLINE_CAUSE, dtype=object)
    open_ = np.ones(rows.size, dtype=bool)
    lanes = drivable_map.on_route_lane_idx
    in_box = points_in_bounds(foot, drivable_map.bounds[lanes])  # [K, L]
    for k, j in enumerate(lanes.tolist()):  # closed polygons: a foot on a shared edge takes the first lane
        cand = np.flatnonzero(in_box[:, k] & open_)
        if cand.size == 0:
            continue
        hit = cand[shapely.intersects_xy(drivable_map.polygons[j], foot[cand, 0], foot[cand, 1])]
        label[hit] = drivable_map.tokens[j]
        open_[hit] = False
    cause[rows] = np.where(time_idx[rows] >= 0, label[:, None], "")
    return cause.astype(str)
