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


def _box_frame(
    r: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Rectangles ``[K, 4, 2]`` (FL, RL, RR, FR) -> unit length axis (x, y), unit width axis (x, y), half length and
    half width ``[K]`` each."""
    ux, uy = r[:, 0, 0] - r[:, 1, 0], r[:, 0, 1] - r[:, 1, 1]
    vx, vy = r[:, 0, 0] - r[:, 3, 0], r[:, 0, 1] - r[:, 3, 1]
    lu, lv = np.sqrt(ux * ux + uy * uy), np.sqrt(vx * vx + vy * vy)
    return ux / lu, uy / lu, vx / lv, vy / lv, 0.5 * lu, 0.5 * lv


def separating_axis_gap(a: FloatArray, b: FloatArray) -> FloatArray:
    """Largest interval gap [m] over the edge normals of rectangles ``a, b [K, 4, 2]``: > 0 separated, < 0 overlapping
    (projections of the half extents onto each box axis; float error ~1e-9 m at map coordinates)."""
    aux, auy, avx, avy, ah, aw = _box_frame(a)
    bux, buy, bvx, bvy, bh, bw = _box_frame(b)
    dx = 0.5 * ((b[:, 0, 0] + b[:, 2, 0]) - (a[:, 0, 0] + a[:, 2, 0]))
    dy = 0.5 * ((b[:, 0, 1] + b[:, 2, 1]) - (a[:, 0, 1] + a[:, 2, 1]))
    uu = np.abs(aux * bux + auy * buy)
    uv = np.abs(aux * bvx + auy * bvy)
    vu = np.abs(avx * bux + avy * buy)
    vv = np.abs(avx * bvx + avy * bvy)
    g1 = np.abs(dx * aux + dy * auy) - (ah + bh * uu + bw * uv)
    g2 = np.abs(dx * avx + dy * avy) - (aw + bh * vu + bw * vv)
    g3 = np.abs(dx * bux + dy * buy) - (bh + ah * uu + aw * vu)
    g4 = np.abs(dx * bvx + dy * bvy) - (bw + ah * uv + aw * vv)
    return np.maximum(np.maximum(g1, g2), np.maximum(g3, g4))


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
    hit = _narrow_phase(obstacles, boxes[q_idx], q_idx, frames[q_idx], o_idx)
    q_idx, o_idx = q_idx[hit], o_idx[hit]
    srt = np.lexsort((o_idx, q_idx))
    return OverlapPairs(q_idx[srt].astype(np.int64), o_idx[srt].astype(np.int64))


def _narrow_phase(
    obstacles: Obstacles, boxes: FloatArray, box_id: IntArray, frame: IntArray, o_idx: IntArray
) -> BoolArray:
    """``[K]``: box ``boxes [K, 4, 2]`` (``box_id [K]``: equal ids are equal boxes) intersects obstacle ``o_idx``
    at ``frame`` (separating axes for agent boxes; GEOS ``intersects`` for red-light polygons and for pairs within
    SAT_MARGIN_M of touching)."""
    hit = np.zeros(box_id.size, dtype=bool)
    is_box = ~obstacles.is_red_light[o_idx]
    exact = ~is_box
    if is_box.any():
        gap = separating_axis_gap(boxes[is_box], obstacles.corners[o_idx[is_box], frame[is_box]])
        box_rows = np.flatnonzero(is_box)
        hit[box_rows[gap < -SAT_MARGIN_M]] = True
        exact[box_rows[np.abs(gap) <= SAT_MARGIN_M]] = True
    rows = np.flatnonzero(exact)
    if rows.size:
        _, first, inverse = np.unique(box_id[rows], return_index=True, return_inverse=True)
        ego_polys = shapely.polygons(closed_rings(boxes[rows[first]]))
        hit[rows] = shapely.intersects(obstacles.polygons[o_idx[rows], frame[rows]], ego_polys[inverse])
    return hit


def broad_phase(
    obstacles: Obstacles,
    box_bounds: FloatArray,
    frames: IntArray,
    active: BoolArray | None,
    obs: IntArray,
    shifts: FloatArray | None = None,
) -> tuple[IntArray, IntArray, IntArray]:
    """Candidate (row, column, obstacle) ``[K]`` whose bounds overlap: ``box_bounds [P, F, 4]`` vs the bounds of
    obstacles ``obs`` at ``frames [F]`` (present ones only, where ``active [P, F]``). Per (obstacle, column) the
    union of the column's boxes is tested first. With ``shifts [P, F, 2]`` the boxes of column ``c`` are those of
    ``box_bounds[:, c // R]`` (``R = F / box_bounds.shape[1]``) moved by ``shifts[:, c]``."""
    empty = np.zeros(0, dtype=np.int64)
    ob = obstacles.bounds[obs[:, None], frames[None, :]]  # [O, F, 4]; NaN where absent never overlaps
    # union per column over all rows (inactive ones too: a superset); fmin / fmax skip NaN rows
    lo = np.fmin.reduce(box_bounds[..., :2], axis=0)
    hi = np.fmax.reduce(box_bounds[..., 2:], axis=0)  # [F', 2]
    if shifts is not None:
        # min(b + s) >= min(b) + min(s) in floats too (rounding is monotonic): a superset of the moved union
        rep = frames.shape[0] // box_bounds.shape[1]
        col = np.concatenate(
            [np.repeat(lo, rep, axis=0) + np.fmin.reduce(shifts, axis=0),
             np.repeat(hi, rep, axis=0) + np.fmax.reduce(shifts, axis=0)],
            axis=-1,
        )
    else:
        rep = 1
        col = np.concatenate([lo, hi], axis=-1)  # [F, 4]
    coarse = (
        (col[None, :, 0] <= ob[..., 2])
        & (ob[..., 0] <= col[None, :, 2])
        & (col[None, :, 1] <= ob[..., 3])
        & (ob[..., 1] <= col[None, :, 3])
    )
    coarse &= obstacles.present[obs[:, None], frames[None, :]]
    oi, fi = np.nonzero(coarse)
    if oi.size == 0:
        return empty, empty, empty
    qb = box_bounds[:, fi // rep]  # [P, K, 4]
    if shifts is not None:
        # bounds(corners + s) == bounds(corners) + s exactly: rounding of c + s is monotonic in c
        sh = shifts[:, fi]
        qb = qb + np.concatenate([sh, sh], axis=-1)
    o_b = ob[oi, fi]  # [K, 4]
    cand = (
        (qb[..., 0] <= o_b[:, 2])
        & (o_b[:, 0] <= qb[..., 2])
        & (qb[..., 1] <= o_b[:, 3])
        & (o_b[:, 1] <= qb[..., 3])
    )
    if active is not None:
        cand &= active[:, fi]
    p, k = np.nonzero(cand)
    return p, fi[k], obs[oi[k]]


def dense_box_overlaps(
    obstacles: Obstacles,
    corners: FloatArray,
    frames: IntArray,
    active: BoolArray | None = None,
    include_red_lights: bool = True,
    shifts: FloatArray | None = None,
    box_bounds: FloatArray | None = None,
) -> tuple[IntArray, IntArray, IntArray]:
    """Intersecting (row, column, obstacle) triples ``[K]`` of boxes ``corners [P, F, 4+, 2]`` (FL, RL, RR, FR)
    with the obstacles of frame ``frames [F]``, only where ``active [P, F]``; sorted by (row, column, obstacle).
    Same pairs as ``box_obstacle_overlaps`` on the flattened boxes. With ``shifts [P, F, 2]`` the boxes are
    ``corners[:, c // R] + shifts[:, c]`` for ``R = F / corners.shape[1]`` (projected boxes, built per candidate
    only); ``box_bounds [P, F', 4]``: the bounds of ``corners`` when known."""
    empty = np.zeros(0, dtype=np.int64)
    num_p, num_f = corners.shape[0], frames.shape[0]
    obs = np.arange(obstacles.count) if include_red_lights else np.flatnonzero(~obstacles.is_red_light)
    if num_p == 0 or num_f == 0 or obs.size == 0:
        return empty, empty, empty
    base = corners[:, :, :4]
    rep = num_f // base.shape[1]
    if box_bounds is None:
        box_bounds = quad_bounds(base)
    p, f, o = broad_phase(obstacles, box_bounds, frames, active, obs, shifts)
    boxes = base[p, f // rep]
    if shifts is not None:
        boxes = boxes + shifts[p, f][:, None, :]
    hit = _narrow_phase(obstacles, boxes, p * num_f + f, frames[f], o)
    o, p, f = o[hit], p[hit], f[hit]
    order = np.lexsort((o, f, p))
    return p[order], f[order], o[order]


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
