"""Shared sparse intersection tables: ego boxes x obstacles per frame, points x map polygons.

Broad phase: per frame, axis-aligned bounds in numpy. Narrow phase: box-box pairs by the separating-axis test
with a safety margin (pairs within the margin of touching, and every red-light polygon, go to GEOS's exact
``intersects``), so the result equals NavSim's STRtree ``query(..., predicate="intersects")``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.geometry import BoolArray, closed_rings
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.prepared import DrivableMap, Obstacles

#: Separating-axis results closer than this to touching are re-checked by GEOS [m] (float error here ~1e-10 m).
SAT_MARGIN_M = 1e-6


@dataclass(frozen=True)
class OverlapPairs:
    """Sparse intersecting pairs: ``query: [K]`` row into the queried boxes, ``obstacle: [K]`` obstacle index."""

    query: IntArray
    obstacle: IntArray


def quad_bounds(corners: FloatArray) -> FloatArray:
    """Bounds (xmin, ymin, xmax, ymax) of ``[..., 4, 2]`` quadrilaterals -> ``[..., 4]``."""
    c = corners
    lo = np.minimum(np.minimum(c[..., 0, :], c[..., 1, :]), np.minimum(c[..., 2, :], c[..., 3, :]))
    hi = np.maximum(np.maximum(c[..., 0, :], c[..., 1, :]), np.maximum(c[..., 2, :], c[..., 3, :]))
    return np.concatenate([lo, hi], axis=-1)


def _min4(v: FloatArray) -> FloatArray:
    return np.minimum(np.minimum(v[..., 0], v[..., 1]), np.minimum(v[..., 2], v[..., 3]))


def _max4(v: FloatArray) -> FloatArray:
    return np.maximum(np.maximum(v[..., 0], v[..., 1]), np.maximum(v[..., 2], v[..., 3]))


def separating_axis_gap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Largest interval gap [m] over the edge normals of rectangles ``a, b [K, 4, 2]``: > 0 separated, < 0 overlapping."""
    origin = a[:, :1]
    a, b = a - origin, b - origin
    axes = np.stack(
        [a[:, 1] - a[:, 0], a[:, 2] - a[:, 1], b[:, 1] - b[:, 0], b[:, 2] - b[:, 1]], axis=1
    )  # [K, 4, 2]
    axes = axes / np.sqrt(axes[..., 0] ** 2 + axes[..., 1] ** 2)[..., None]
    ax, ay = axes[..., 0][..., None], axes[..., 1][..., None]  # [K, 4 axes, 1]
    pa = ax * a[:, None, :, 0] + ay * a[:, None, :, 1]  # [K, 4 axes, 4 corners]
    pb = ax * b[:, None, :, 0] + ay * b[:, None, :, 1]
    gap = np.maximum(_min4(pb) - _max4(pa), _min4(pa) - _max4(pb))
    return _max4(gap)


def box_obstacle_overlaps(
    obstacles: Obstacles, corners: FloatArray, frames: IntArray, include_red_lights: bool = True
) -> OverlapPairs:
    """Which obstacles present at ``frames [Q]`` intersect boxes ``corners [Q, 4+, 2]`` (FL, RL, RR, FR)."""
    empty = np.zeros(0, dtype=np.int64)
    if corners.shape[0] == 0 or obstacles.count == 0:
        return OverlapPairs(empty, empty)
    boxes = corners[:, :4]
    q_bounds = quad_bounds(boxes)
    order = np.argsort(frames, kind="stable")
    uniq, starts = np.unique(frames[order], return_index=True)
    ends = np.append(starts[1:], order.size)
    q_parts, o_parts = [], []
    for f, s, e in zip(uniq, starts, ends):  # one broad phase per 0.1 s frame
        present_mask = (
            obstacles.present[:, f]
            if include_red_lights
            else obstacles.present[:, f] & ~obstacles.is_red_light
        )
        present = np.flatnonzero(present_mask)
        if present.size == 0:
            continue
        qs = order[s:e]
        ob, qb = obstacles.bounds[present, f], q_bounds[qs]
        cand = (
            (qb[None, :, 0] <= ob[:, None, 2])
            & (ob[:, None, 0] <= qb[None, :, 2])
            & (qb[None, :, 1] <= ob[:, None, 3])
            & (ob[:, None, 1] <= qb[None, :, 3])
        )
        oi, qi = np.nonzero(cand)
        q_parts.append(qs[qi])
        o_parts.append(present[oi])
    if not q_parts:
        return OverlapPairs(empty, empty)
    q_idx, o_idx = np.concatenate(q_parts), np.concatenate(o_parts)
    hit = np.zeros(q_idx.size, dtype=bool)
    is_box = ~obstacles.is_red_light[o_idx]
    exact = ~is_box
    if is_box.any():
        gap = separating_axis_gap(
            boxes[q_idx[is_box]], obstacles.corners[o_idx[is_box], frames[q_idx[is_box]]]
        )
        box_rows = np.flatnonzero(is_box)
        hit[box_rows[gap < -SAT_MARGIN_M]] = True
        exact[box_rows[np.abs(gap) <= SAT_MARGIN_M]] = True
    rows = np.flatnonzero(exact)
    if rows.size:
        uq, inverse = np.unique(q_idx[rows], return_inverse=True)
        ego_polys = shapely.polygons(closed_rings(boxes[uq]))
        hit[rows] = shapely.intersects(
            obstacles.polygons[o_idx[rows], frames[q_idx[rows]]], ego_polys[inverse]
        )
    q_idx, o_idx = q_idx[hit], o_idx[hit]
    srt = np.lexsort((o_idx, q_idx))
    return OverlapPairs(q_idx[srt].astype(np.int64), o_idx[srt].astype(np.int64))


def points_in_map(drivable_map: DrivableMap, points: FloatArray) -> BoolArray:
    """Strict containment of ``points [N, 2]`` in every map polygon -> ``[N, M]`` (``shapely.contains_xy``)."""
    n, m = points.shape[0], drivable_map.polygons.shape[0]
    out = np.zeros((n, m), dtype=bool)
    if n == 0 or m == 0:
        return out
    b = drivable_map.bounds
    x, y = points[:, 0], points[:, 1]
    for j in range(m):  # M map polygons (tens); vectorised over all points
        cand = np.flatnonzero((x >= b[j, 0]) & (x <= b[j, 2]) & (y >= b[j, 1]) & (y <= b[j, 3]))
        if cand.size:
            out[cand, j] = shapely.contains_xy(drivable_map.polygons[j], x[cand], y[cand])
    return out
