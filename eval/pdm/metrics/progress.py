"""Ego progress (NavSim ``_calculate_progress`` + the normalisation in ``_aggregate_pdm_scores``).

Raw progress = projection of the last centre minus projection of the first centre onto the route centerline,
clipped at 0. EP = raw / max(raw x multiplicative product) over the proposals scored together, clipped to
[0, 1]; all 1 when that maximum is not above 5 m.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree

from eval.pdm.inputs import BoolArray, FloatArray, IntArray

#: Points whose two nearest segments are this close in squared distance [m^2] are re-projected by GEOS.
_NEAR_TIE_M2 = 1e-6
#: Nearest centerline vertices fetched per point; points with more vertices in their candidate ball query it all.
_NEAREST_VERTICES = 8
#: Up to this many (point, segment) pairs every segment is a candidate (cheaper than building the KD-tree; the
#: two break even near 15,000 pairs on a 250-vertex centreline).
_ALL_PAIRS_MAX = 8192


def _candidate_segments(vertices: FloatArray, seg_len: FloatArray, points: FloatArray) -> tuple[IntArray, IntArray]:
    """(point, segment) pairs that can hold each point's nearest segment, sorted by point then segment: the
    segments next to the vertices within r0 + max segment length / 2 (r0 the nearest-vertex distance)."""
    num_seg = seg_len.shape[0]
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
    return key // num_seg, key % num_seg


def _nearest_of_pairs(pt: IntArray, seg: IntArray, dist2: FloatArray, num_points: int) -> tuple[IntArray, BoolArray]:
    """Per point (every point has a pair): the pair of its first strictly nearest segment -> [N], and whether its
    second candidate is within ``_NEAR_TIE_M2`` (a near tie) -> [N] bool."""
    order = np.lexsort((seg, dist2, pt))
    pt_s = pt[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = pt_s[1:] != pt_s[:-1]
    best = order[first]  # in point order
    second = np.flatnonzero(first) + 1
    has_second = second < order.size
    has_second[has_second] &= pt_s[second[has_second]] == pt_s[second[has_second] - 1]
    tie = np.zeros(num_points, dtype=bool)
    idx = np.flatnonzero(has_second)
    tie[pt_s[second[idx] - 1]] = dist2[order[second[idx]]] - dist2[order[second[idx] - 1]] < _NEAR_TIE_M2
    return best, tie


def _nearest_of_table(dist2: FloatArray) -> tuple[IntArray, BoolArray]:
    """``_nearest_of_pairs`` when every point has every segment: ``dist2 [N, S]`` -> nearest segment [N], near
    tie [N] (argmin takes the first minimum, as the lexicographic sort does)."""
    num_points, num_seg = dist2.shape
    best_seg = np.argmin(dist2, axis=1)
    if num_seg < 2:
        return best_seg, np.zeros(num_points, dtype=bool)
    second = np.partition(dist2, 1, axis=1)[:, 1]
    return best_seg, second - dist2[np.arange(num_points), best_seg] < _NEAR_TIE_M2


def _segment_terms(rel_x: FloatArray, rel_y: FloatArray, dx: FloatArray, dy: FloatArray,
                   len2: FloatArray) -> tuple[FloatArray, FloatArray]:
    """GEOS's point-segment terms of point - segment start ``rel_x, rel_y`` and segment vectors ``dx, dy`` (squared
    lengths ``len2``; any broadcastable shapes): the clamped projection parameter and the squared distance (inf for
    zero-length segments, which never win in GEOS either)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (rel_x * dx + rel_y * dy) / len2
    degenerate = len2 == 0
    clamped = np.clip(np.where(degenerate, 0.0, r), 0.0, 1.0)
    dist2 = (rel_x - clamped * dx) ** 2 + (rel_y - clamped * dy) ** 2
    return clamped, np.where(degenerate, np.inf, dist2)


def locate_on_polyline(line: object, vertices: FloatArray, points: FloatArray) -> FloatArray:
    """Arc length [m] of the point of polyline ``vertices [C, 2]`` (``line``: its LineString) closest to each of
    ``points [N, 2]``, by GEOS's rule (``LengthIndexOfPoint``: first strictly nearest segment, clamped projection).

    Small inputs (up to ``_ALL_PAIRS_MAX`` point-segment pairs) test every segment. Otherwise the candidates come
    from a KD-tree: the nearest segment lies within the nearest-vertex distance r0, so one of its end points lies
    within r0 + max segment length / 2. Near ties go to GEOS ``line_locate_point``.
    """
    a, b = vertices[:-1], vertices[1:]
    d = b - a
    seg_len2 = d[:, 0] ** 2 + d[:, 1] ** 2
    seg_len = np.sqrt(seg_len2)
    num_seg = seg_len.shape[0]
    if num_seg == 0 or points.shape[0] == 0:
        return shapely.line_locate_point(line, shapely.points(points)) if points.shape[0] else np.zeros(0)
    start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    if points.shape[0] * num_seg <= _ALL_PAIRS_MAX:  # every segment, as [N, S] tables
        clamped, dist2 = _segment_terms(points[:, None, 0] - a[None, :, 0], points[:, None, 1] - a[None, :, 1],
                                        d[None, :, 0], d[None, :, 1], seg_len2[None])
        best_seg, tie = _nearest_of_table(dist2)
        best_clamped = clamped[np.arange(points.shape[0]), best_seg]
    else:
        pt, seg = _candidate_segments(vertices, seg_len, points)
        clamped, dist2 = _segment_terms(points[pt, 0] - a[seg, 0], points[pt, 1] - a[seg, 1], d[seg, 0], d[seg, 1],
                                        seg_len2[seg])
        best, tie = _nearest_of_pairs(pt, seg, dist2, points.shape[0])
        best_seg, best_clamped = seg[best], clamped[best]
    along = start[best_seg] + best_clamped * seg_len[best_seg]
    close = np.flatnonzero(tie)
    if close.size:
        along[close] = shapely.line_locate_point(line, shapely.points(points[close]))
    return along


def raw_progress(
    centerline: object, centerline_xy: FloatArray, centers: FloatArray, horizon_frames: IntArray
) -> FloatArray:
    """Raw progress ``[P, H]`` [m] of centres ``[P, T, 2]`` along the centerline (``[C, 2]`` vertices) up to ``N_h``."""
    num_p = centers.shape[0]
    start = centers[:, 0]
    if num_p > 1 and (start == start[:1]).all():  # proposals from one initial state: its point is located once
        pts = np.concatenate([start[:1], centers[:, horizon_frames].reshape(-1, 2)])
        ends = locate_on_polyline(centerline, centerline_xy, pts)
        along = np.concatenate([np.repeat(ends[:1], num_p)[:, None], ends[1:].reshape(num_p, -1)], axis=1)
    else:
        frames = np.concatenate([[0], horizon_frames])
        along = locate_on_polyline(centerline, centerline_xy, centers[:, frames].reshape(-1, 2)).reshape(num_p, -1)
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
