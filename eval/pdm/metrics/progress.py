"""Ego progress (NavSim ``_calculate_progress`` + the normalisation in ``_aggregate_pdm_scores``).

Raw progress = projection of the last centre minus projection of the first centre onto the route centerline,
clipped at 0. EP = raw / max(raw x multiplicative product) over the proposals scored together, clipped to
[0, 1]; all 1 when that maximum is not above 5 m.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

from eval.pdm.inputs import FloatArray, IntArray

#: Points whose two nearest segments are this close in squared distance [m^2] are re-projected by GEOS.
_NEAR_TIE_M2 = 1e-6
#: Nearest centerline vertices fetched per point; points with more vertices in their candidate ball query it all.
_NEAREST_VERTICES = 8


def locate_on_polyline(line: object, vertices: FloatArray, points: FloatArray) -> FloatArray:
    """Arc length [m] of the point of polyline ``vertices [C, 2]`` (``line``: its LineString) closest to each of
    ``points [N, 2]``, by GEOS's rule (``LengthIndexOfPoint``: first strictly nearest segment, clamped projection).

    Candidate segments come from a KD-tree: the nearest segment lies within the nearest-vertex distance r0, so one
    of its end points lies within r0 + max segment length / 2. Near ties go to GEOS ``line_locate_point``.
    """
    a, b = vertices[:-1], vertices[1:]
    d = b - a
    seg_len2 = d[:, 0] ** 2 + d[:, 1] ** 2
    seg_len = np.sqrt(seg_len2)
    num_seg = seg_len.shape[0]
    if num_seg == 0 or points.shape[0] == 0:
        return shapely.line_locate_point(line, shapely.points(points)) if points.shape[0] else np.zeros(0)
    start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    tree = cKDTree(vertices)
    k = min(_NEAREST_VERTICES, vertices.shape[0])
    dist, near = tree.query(points, k=k)
    dist, near = dist.reshape(points.shape[0], k), near.reshape(points.shape[0], k)
    radius = dist[:, 0] + seg_len.max() / 2.0 + 1e-6
    within = dist <= radius[:, None] + 1e-9  # a superset of the ball is harmless: farther segments never win
    pt, vert = np.nonzero(within)
    vert = near[pt, vert]
    crowded = np.flatnonzero(within[:, -1]) if k < vertices.shape[0] else np.zeros(0, dtype=np.int64)
    if crowded.size:  # more vertices in the ball than queried: take the whole ball
        lists = tree.query_ball_point(points[crowded], radius[crowded], return_sorted=False)
        counts = np.array([len(v) for v in lists], dtype=np.int64)
        pt = np.concatenate([pt, np.repeat(crowded, counts)])
        vert = np.concatenate([vert, np.concatenate([np.asarray(v, dtype=np.int64) for v in lists])])
    pt, seg = np.concatenate([pt, pt]), np.concatenate([vert - 1, vert])
    ok = (seg >= 0) & (seg < num_seg)
    key = np.unique(pt[ok] * num_seg + seg[ok])
    pt, seg = key // num_seg, key % num_seg
    rel_x = points[pt, 0] - a[seg, 0]
    rel_y = points[pt, 1] - a[seg, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (rel_x * d[seg, 0] + rel_y * d[seg, 1]) / seg_len2[seg]
    degenerate = seg_len2[seg] == 0
    clamped = np.clip(np.where(degenerate, 0.0, r), 0.0, 1.0)
    dist2 = (rel_x - clamped * d[seg, 0]) ** 2 + (rel_y - clamped * d[seg, 1]) ** 2
    dist2 = np.where(degenerate, np.inf, dist2)  # zero-length segments never win in GEOS either
    order = np.lexsort((seg, dist2, pt))
    pt_s = pt[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = pt_s[1:] != pt_s[:-1]
    best = order[first]
    along = np.empty(points.shape[0])
    along[pt[best]] = start[seg[best]] + clamped[best] * seg_len[seg[best]]
    # Near ties (second candidate of a point almost as close) -> GEOS decides.
    second = np.flatnonzero(first) + 1
    has_second = second < order.size
    has_second[has_second] &= pt_s[second[has_second]] == pt_s[second[has_second] - 1]
    tie = np.zeros(points.shape[0], dtype=bool)
    idx = np.flatnonzero(has_second)
    tie[pt_s[second[idx] - 1]] = dist2[order[second[idx]]] - dist2[order[second[idx] - 1]] < _NEAR_TIE_M2
    close = np.flatnonzero(tie)
    if close.size:
        along[close] = shapely.line_locate_point(line, shapely.points(points[close]))
    return along


def raw_progress(
    centerline: object, centerline_xy: FloatArray, centers: FloatArray, horizon_frames: IntArray
) -> FloatArray:
    """Raw progress ``[P, H]`` [m] of centres ``[P, T, 2]`` along the centerline (``[C, 2]`` vertices) up to ``N_h``."""
    frames = np.concatenate([[0], horizon_frames])
    pts = centers[:, frames].reshape(-1, 2)
    along = locate_on_polyline(centerline, centerline_xy, pts).reshape(centers.shape[0], frames.size)
    return np.clip(along[:, 1:] - along[:, :1], 0.0, None)


def normalise_progress(raw: FloatArray, multiplicative: FloatArray, threshold_m: float) -> FloatArray:
    """EP ``[P, ...]`` for one batch (axis 0 = the proposals scored together), as NavSim's ``_aggregate_pdm_scores``."""
    norm = np.max(raw * multiplicative, axis=0)
    safe = np.where(norm > threshold_m, norm, 1.0)
    return np.where(norm > threshold_m, np.clip(raw / safe, 0.0, 1.0), 1.0)


def normalise_progress_pairwise(
    raw: FloatArray, multiplicative: FloatArray, threshold_m: float
) -> FloatArray:
    """EP ``[1 + P, ...]``: row 0 (reference) scored alone, row ``i`` as NavSim's batch ``[reference, i]``."""
    masked = raw * multiplicative
    norm = np.maximum(masked[:1], masked)
    safe = np.where(norm > threshold_m, norm, 1.0)
    return np.where(norm > threshold_m, np.clip(raw / safe, 0.0, 1.0), 1.0)


def normalise_progress_alone(raw: FloatArray, multiplicative: FloatArray, threshold_m: float) -> FloatArray:
    """EP ``[P, ...]`` with every row its own batch (NavSim scoring one trajectory alone, e.g. the human filter's)."""
    norm = raw * multiplicative
    safe = np.where(norm > threshold_m, norm, 1.0)
    return np.where(norm > threshold_m, np.clip(raw / safe, 0.0, 1.0), 1.0)
