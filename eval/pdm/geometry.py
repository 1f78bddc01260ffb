"""Geometry primitives of the scorer, written to reproduce NavSim / nuPlan floating-point order.

Corner order everywhere is NavSim's ``BBCoordsIndex``: front-left, rear-left, rear-right, front-right, centre.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely
from scipy import ndimage

from eval.pdm.inputs import FloatArray, IntArray, StateIndex, VehicleParameters

BoolArray = npt.NDArray[np.bool_]
ObjectArray = npt.NDArray[np.object_]


class BBCoordsIndex(enum.IntEnum):
    """Rows of a box coordinate array (NavSim ``BBCoordsIndex``)."""

    FRONT_LEFT = 0
    REAR_LEFT = 1
    REAR_RIGHT = 2
    FRONT_RIGHT = 3
    CENTER = 4


def translate_lon_lat(
    centers: FloatArray, headings: FloatArray, lon: float | FloatArray, lat: float | FloatArray
) -> FloatArray:
    """Shift ``centers [..., 2]`` by ``lon`` along and ``lat`` left of ``headings [...]`` [m] (nuPlan's formula)."""
    half_pi = np.pi / 2.0
    dx = (lat * np.cos(headings + half_pi)) + (lon * np.cos(headings))
    dy = (lat * np.sin(headings + half_pi)) + (lon * np.sin(headings))
    return centers + np.stack([dx, dy], axis=-1)


def ego_centers(states: FloatArray, vehicle: VehicleParameters) -> FloatArray:
    """Box centres of rear-axle states ``[..., 11]`` -> ``[..., 2]`` [m]."""
    headings = states[..., StateIndex.HEADING]
    r2c = vehicle.rear_axle_to_center_m
    shift = np.stack([r2c * np.cos(headings), r2c * np.sin(headings)], axis=-1)
    return states[..., StateIndex.X : StateIndex.Y + 1] + shift


def _trig(headings: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """cos / sin of ``headings`` and of ``headings + pi / 2`` (``translate_lon_lat``'s four terms)."""
    return (np.cos(headings), np.sin(headings), np.cos(headings + np.pi / 2.0), np.sin(headings + np.pi / 2.0))


def _write_corners(out: FloatArray, cx: FloatArray, cy: FloatArray,
                   trig: tuple[FloatArray, FloatArray, FloatArray, FloatArray], half_length: FloatArray,
                   half_width: FloatArray) -> None:
    """Box corners FL, RL, RR, FR of centres ``(cx, cy)`` into ``out[..., 0:4, :]``: ``translate_lon_lat``'s
    arithmetic per corner with the trigonometric terms ``trig`` (``_trig``) computed once."""
    cos_h, sin_h, cos_l, sin_l = trig
    hl, hw = half_length, half_width
    for row, lon, lat in ((BBCoordsIndex.FRONT_LEFT, hl, hw), (BBCoordsIndex.REAR_LEFT, -hl, hw),
                          (BBCoordsIndex.REAR_RIGHT, -hl, -hw), (BBCoordsIndex.FRONT_RIGHT, hl, -hw)):
        out[..., row, 0] = cx + ((lat * cos_l) + (lon * cos_h))
        out[..., row, 1] = cy + ((lat * sin_l) + (lon * sin_h))


def ego_coords(states: FloatArray, vehicle: VehicleParameters) -> FloatArray:
    """Ego corners and centre of rear-axle states ``[..., 11]`` -> ``[..., 5, 2]`` (BBCoordsIndex order) [m]."""
    trig = _trig(states[..., StateIndex.HEADING])
    r2c = vehicle.rear_axle_to_center_m
    out = np.empty(states.shape[:-1] + (5, 2), dtype=np.float64)
    cx = states[..., StateIndex.X] + r2c * trig[0]
    cy = states[..., StateIndex.Y] + r2c * trig[1]
    out[..., BBCoordsIndex.CENTER, 0] = cx
    out[..., BBCoordsIndex.CENTER, 1] = cy
    _write_corners(out, cx, cy, trig, vehicle.length_m / 2.0, vehicle.width_m / 2.0)
    return out


def box_corners(
    centers: FloatArray, headings: FloatArray, lengths: FloatArray, widths: FloatArray
) -> FloatArray:
    """Oriented-box corners (FL, RL, RR, FR) of centres ``[..., 2]`` -> ``[..., 4, 2]`` (nuPlan ``OrientedBox``)."""
    hl, hw = lengths / 2.0, widths / 2.0
    shape = np.broadcast_shapes(np.shape(centers)[:-1], np.shape(headings), np.shape(hl), np.shape(hw))
    out = np.empty(shape + (4, 2), dtype=np.float64)
    _write_corners(out, centers[..., 0], centers[..., 1], _trig(headings), hl, hw)
    return out


def closed_rings(corners: FloatArray) -> FloatArray:
    """``[..., 4 or 5, 2]`` box coordinates -> ``[..., 5, 2]`` closed ring FL, RL, RR, FR, FL (NavSim's exterior)."""
    ring = np.empty(corners.shape[:-2] + (5, 2), dtype=np.float64)
    ring[..., :4, :] = corners[..., :4, :]
    ring[..., 4, :] = corners[..., 0, :]
    return ring


def polygons_from_corners(corners: FloatArray) -> ObjectArray:
    """Shapely polygons of ``[N, 4 or 5, 2]`` box coordinates (ring FL, RL, RR, FR, FL) -> ``[N]``."""
    if corners.shape[0] == 0:
        return np.zeros(0, dtype=object)
    return shapely.polygons(closed_rings(corners))


def box_centroids(corners: FloatArray) -> FloatArray:
    """Centroids [m] of the box polygons of ``corners [N, 4 or 5, 2]`` (ring FL, RL, RR, FR, FL) -> ``[N, 2]``.

    GEOS's polygon centroid in its own arithmetic, bit for bit: the triangle fan from the ring's first vertex,
    sum(area2 * (p0 + p1 + p2)) / 3 / sum(area2) (its two zero-area triangles add nothing, and its orientation
    sign cancels). Degenerate boxes (zero area) go to GEOS itself.
    """
    p0, p1, p2, p3 = corners[:, 0], corners[:, 1], corners[:, 2], corners[:, 3]

    def area2(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])

    first, second = area2(p0, p1, p2), area2(p0, p2, p3)
    total = first + second
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (first[:, None] * ((p0 + p1) + p2) + second[:, None] * ((p0 + p2) + p3)) / 3 / total[:, None]
    flat = np.flatnonzero(total == 0.0)
    if flat.size:
        out[flat] = shapely.get_coordinates(shapely.centroid(polygons_from_corners(corners[flat])))
    return out


def sliding_window_reduce(values: FloatArray, length: int, op: np.ufunc) -> FloatArray:
    """``op`` (an associative, idempotent ufunc such as ``np.fmin``) over windows of ``length`` along axis 1:
    ``[A, T, ...]`` -> ``[A, T - length + 1, ...]``, out[:, t] = op over values[:, t : t + length]. Windows of
    doubling size, so about log2(length) calls; min / max are exact, so equal to a direct reduction."""
    n = values.shape[1] - length + 1
    if length < 1 or n < 1:
        raise ValueError(f"window length {length} for {values.shape[1]} frames")
    out: FloatArray | None = None
    span, offset, rest, windows = 1, 0, length, values
    while rest:
        if rest & 1:
            part = windows[:, offset : offset + n]
            out = part.copy() if out is None else op(out, part)
            offset += span
        rest >>= 1
        if rest:
            windows = op(windows[:, :-span], windows[:, span:])
            span *= 2
    return out


def bounds_of_points(points: FloatArray) -> FloatArray:
    """Axis-aligned bounds of ``[..., K, 2]`` points -> ``[..., 4]`` (xmin, ymin, xmax, ymax)."""
    lo, hi = points[..., 0, :], points[..., 0, :]
    for k in range(1, points.shape[-2]):  # pairwise over the K points: few calls on long leading axes
        lo, hi = np.minimum(lo, points[..., k, :]), np.maximum(hi, points[..., k, :])
    return np.concatenate([lo, hi], axis=-1)


def points_in_bounds(points: FloatArray, bounds: FloatArray) -> BoolArray:
    """``[K, M]``: point ``points [K, 2]`` inside the closed box ``bounds [M, 4]`` (xmin, ymin, xmax, ymax)."""
    x, y = points[:, 0, None], points[:, 1, None]
    return (x >= bounds[:, 0]) & (x <= bounds[:, 2]) & (y >= bounds[:, 1]) & (y <= bounds[:, 3])


def relative_angle(ego_xy: FloatArray, ego_heading: FloatArray, agent_xy: FloatArray) -> FloatArray:
    """Angle [rad] between ego heading and the ego->agent direction (nuPlan ``get_agent_relative_angle``)."""
    vx = agent_xy[..., 0] - ego_xy[..., 0]
    vy = agent_xy[..., 1] - ego_xy[..., 1]
    norm = np.sqrt(vx * vx + vy * vy)
    with np.errstate(invalid="ignore", divide="ignore"):
        dot = np.cos(ego_heading) * (vx / norm) + np.sin(ego_heading) * (vy / norm)
        return np.arccos(dot)


UInt64Array = npt.NDArray[np.uint64]


@dataclass(frozen=True)
class PolygonGrid:
    """Conservative raster of ``M`` polygons over ``ny x nx`` square cells of ``cell_m`` from ``origin [2]``.

    Bit ``j % 64`` of word ``j // 64`` of ``inside: [ny * nx, W] uint64`` (``W = ceil(M / 64)``) says the closed
    cell lies strictly inside polygon ``j``; of ``edge`` that the cell comes within ``margin_m`` of its boundary
    (only points there need an exact test). A cell with neither bit lies strictly outside polygon ``j``.
    """

    origin: FloatArray
    cell_m: float
    nx: int
    ny: int
    num_polygons: int
    inside: UInt64Array
    edge: UInt64Array


def polygon_mask(indices: IntArray, num_polygons: int) -> UInt64Array:
    """Bit mask ``[W]`` (PolygonGrid word layout) of the polygons ``indices``."""
    mask = np.zeros(max((num_polygons + 63) // 64, 1), dtype=np.uint64)
    idx = np.asarray(indices, dtype=np.int64)
    np.bitwise_or.at(mask, idx // 64, np.left_shift(np.uint64(1), (idx % 64).astype(np.uint64)))
    return mask


def _cell_index(values: FloatArray, origin: float, cell_m: float) -> IntArray:
    """Floor cell index of ``values [...]`` (NaN / huge values -> a large negative index)."""
    with np.errstate(invalid="ignore"):
        idx = np.floor((values - origin) / cell_m)
    return np.where(np.isfinite(idx) & (np.abs(idx) < 2.0**40), idx, -(2.0**40)).astype(np.int64)


def _edge_cells(
    polygons: ObjectArray, origin: FloatArray, cell_m: float, margin_m: float
) -> tuple[IntArray, IntArray, IntArray]:
    """Cells ``(polygon, ix, iy) [K]`` (sorted by polygon, duplicates allowed) within ``margin_m`` of a boundary
    segment of ``polygons [M]``: segments split into pieces no longer than ``cell_m``, each piece's bounds (grown
    by the margin) span at most 3 x 3 cells."""
    empty = np.zeros(0, dtype=np.int64)
    rings, owner = shapely.get_rings(polygons, return_index=True)
    if rings.size == 0:
        return empty, empty, empty
    xy, ring_idx = shapely.get_coordinates(rings, return_index=True)
    same = ring_idx[1:] == ring_idx[:-1]
    a, b = xy[:-1][same], xy[1:][same]
    seg_owner = owner[ring_idx[:-1][same]]
    length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    pieces = np.maximum(np.ceil(length / cell_m), 1.0).astype(np.int64)
    seg = np.repeat(np.arange(a.shape[0]), pieces)
    start = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    k = np.arange(seg.size) - start[seg]
    f0 = (k / pieces[seg])[:, None]
    f1 = ((k + 1) / pieces[seg])[:, None]
    d = b[seg] - a[seg]
    p0 = a[seg] + d * f0
    p1 = np.where(f1 >= 1.0, b[seg], a[seg] + d * f1)
    lo = np.minimum(p0, p1) - margin_m
    hi = np.maximum(p0, p1) + margin_m
    ilo, ihi = _cell_index(lo[:, 0], origin[0], cell_m), _cell_index(hi[:, 0], origin[0], cell_m)
    jlo, jhi = _cell_index(lo[:, 1], origin[1], cell_m), _cell_index(hi[:, 1], origin[1], cell_m)
    off = np.arange(3)
    ix = np.broadcast_to((ilo[:, None] + off)[:, :, None], (seg.size, 3, 3))
    iy = np.broadcast_to((jlo[:, None] + off)[:, None, :], (seg.size, 3, 3))
    ok = (ix <= ihi[:, None, None]) & (iy <= jhi[:, None, None])
    poly = np.broadcast_to(seg_owner[seg][:, None, None], (seg.size, 3, 3))
    return poly[ok], ix[ok], iy[ok]


def build_polygon_grid(
    polygons: ObjectArray, bounds: FloatArray, lo: FloatArray, hi: FloatArray, cell_m: float, margin_m: float
) -> PolygonGrid:
    """Raster ``polygons [M]`` (``bounds [M, 4]``) over the rectangle ``lo [2] .. hi [2]`` (see PolygonGrid).

    Edge cells come from the boundary segments; the other cells of a polygon's bounds form 4-connected components
    that cannot cross its boundary, so one ``contains_xy`` of a cell centre classifies a whole component."""
    m = int(polygons.shape[0])
    origin = np.floor(np.asarray(lo, dtype=np.float64) / cell_m) * cell_m
    nx, ny = (int(v) for v in np.maximum(np.ceil((np.asarray(hi) - origin) / cell_m), 1))
    width = max((m + 63) // 64, 1)
    inside = np.zeros((width, ny, nx), dtype=np.uint64)
    edge = np.zeros((width, ny, nx), dtype=np.uint64)
    valid = ~shapely.is_missing(polygons) & np.isfinite(bounds).all(axis=1) if m else np.zeros(0, dtype=bool)
    e_poly, e_ix, e_iy = _edge_cells(polygons[valid], origin, cell_m, margin_m)
    e_poly = np.flatnonzero(valid)[e_poly] if e_poly.size else e_poly
    starts = np.searchsorted(e_poly, np.arange(m + 1))
    four = ndimage.generate_binary_structure(2, 1)
    for j in np.flatnonzero(valid).tolist():
        ix0, ix1 = (_cell_index(bounds[j, [0, 2]], origin[0], cell_m) + np.array([-1, 1])).tolist()
        iy0, iy1 = (_cell_index(bounds[j, [1, 3]], origin[1], cell_m) + np.array([-1, 1])).tolist()
        if ix1 < 0 or iy1 < 0 or ix0 >= nx or iy0 >= ny:
            continue
        ix0, iy0, ix1, iy1 = max(ix0, 0), max(iy0, 0), min(ix1, nx - 1), min(iy1, ny - 1)
        ex, ey = e_ix[starts[j] : starts[j + 1]], e_iy[starts[j] : starts[j + 1]]
        ok = (ex >= ix0) & (ex <= ix1) & (ey >= iy0) & (ey <= iy1)
        sub = np.zeros((iy1 - iy0 + 1, ix1 - ix0 + 1), dtype=bool)  # this polygon's edge cells
        sub[ey[ok] - iy0, ex[ok] - ix0] = True
        labels, count = ndimage.label(~sub, structure=four)
        flat = labels.ravel()
        run = np.flatnonzero(flat[1:] != flat[:-1]) + 1  # run starts; every label starts one
        run = np.concatenate([[0], run])
        run = run[flat[run] > 0]
        ids, first = np.unique(flat[run], return_index=True)
        ry, rx = np.divmod(run[first], sub.shape[1])
        lut = np.zeros(count + 1, dtype=bool)
        lut[ids] = shapely.contains_xy(
            polygons[j], origin[0] + (rx + ix0 + 0.5) * cell_m, origin[1] + (ry + iy0 + 0.5) * cell_m
        )
        bit = np.left_shift(np.uint64(1), np.uint64(j % 64))
        window = (j // 64, slice(iy0, iy1 + 1), slice(ix0, ix1 + 1))
        if lut.any():
            np.bitwise_or(inside[window], bit, out=inside[window], where=lut[labels])
        np.bitwise_or(edge[window], bit, out=edge[window], where=sub)
    flat_shape = (width, nx * ny)
    return PolygonGrid(
        origin,
        cell_m,
        nx,
        ny,
        m,
        np.ascontiguousarray(inside.reshape(flat_shape).T),
        np.ascontiguousarray(edge.reshape(flat_shape).T),
    )


def grid_lookup(grid: PolygonGrid, points: FloatArray, mask: UInt64Array) -> tuple[UInt64Array, UInt64Array]:
    """Grid bits of ``points [N, 2]`` within ``mask [W]`` -> (certainly strictly inside, unknown) ``[N, W]``; points
    outside the grid are unknown for every polygon of the mask."""
    with np.errstate(invalid="ignore"):
        u = (
            points[:, 0] - grid.origin[0]
        ) / grid.cell_m  # same cell as _cell_index: floor == trunc for u >= 0
        v = (points[:, 1] - grid.origin[1]) / grid.cell_m
        in_grid = (u >= 0) & (u < grid.nx) & (v >= 0) & (v < grid.ny)
    cell = np.where(in_grid, v, 0).astype(np.int64) * grid.nx + np.where(in_grid, u, 0).astype(np.int64)
    inside = np.take(grid.inside, cell, axis=0)
    unknown = np.take(grid.edge, cell, axis=0)
    inside &= mask
    unknown &= mask
    if not in_grid.all():
        inside[~in_grid] = 0
        unknown[~in_grid] = mask
    return inside, unknown


def _set_bits(values: UInt64Array) -> tuple[IntArray, IntArray]:
    """Every set bit of ``values [K] uint64`` -> (position in values, bit index) ``[B]``."""
    idx = np.arange(values.size)
    pos_parts, bit_parts = [], []
    one = np.uint64(1)
    while values.size:
        low = values & (~values + one)  # lowest set bit
        pos_parts.append(idx)
        bit_parts.append(np.bitwise_count(low - one).astype(np.int64))
        values = values ^ low
        keep = values != 0
        values, idx = values[keep], idx[keep]
    if not pos_parts:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(pos_parts), np.concatenate(bit_parts)


def resolve_unknown(
    polygons: ObjectArray, bounds: FloatArray, points: FloatArray, inside: UInt64Array, unknown: UInt64Array
) -> UInt64Array:
    """``inside [N, W]`` plus the ``unknown [N, W]`` (point, polygon) bits that ``shapely.contains_xy`` finds
    strictly inside (points outside a polygon's bounds are not tested) -> ``[N, W]``."""
    out = inside.copy()
    rows, words = np.nonzero(unknown)
    if rows.size == 0:
        return out
    k, bit = _set_bits(unknown[rows, words])
    row, word = rows[k], words[k]
    poly = word * 64 + bit
    b = bounds[poly]
    x, y = points[row, 0], points[row, 1]
    keep = np.flatnonzero((x >= b[:, 0]) & (x <= b[:, 2]) & (y >= b[:, 1]) & (y <= b[:, 3]))
    keep = keep[np.argsort(poly[keep], kind="stable")]
    row, word, bit, poly = row[keep], word[keep], bit[keep], poly[keep]
    x, y = x[keep], y[keep]
    hit = np.zeros(row.size, dtype=bool)
    starts = np.flatnonzero(np.r_[True, poly[1:] != poly[:-1]]) if poly.size else np.zeros(0, dtype=np.int64)
    for s, e in zip(starts.tolist(), np.r_[starts[1:], poly.size].tolist()):
        hit[s:e] = shapely.contains_xy(polygons[poly[s]], x[s:e], y[s:e])
    np.bitwise_or.at(out, (row[hit], word[hit]), np.left_shift(np.uint64(1), bit[hit].astype(np.uint64)))
    return out


def grid_contains_words(
    grid: PolygonGrid, polygons: ObjectArray, bounds: FloatArray, points: FloatArray, mask: UInt64Array
) -> UInt64Array:
    """Strict containment of ``points [N, 2]`` in the polygons of ``mask [W]`` -> bits ``[N, W]`` (PolygonGrid
    layout), equal to ``shapely.contains_xy``: grid lookup, GEOS only for points in edge cells or off the grid."""
    inside, unknown = grid_lookup(grid, points, mask)
    return resolve_unknown(polygons, bounds, points, inside, unknown)


def unpack_words(words: UInt64Array, num_polygons: int) -> BoolArray:
    """Bits ``[N, W] uint64`` (PolygonGrid layout) -> ``[N, num_polygons]`` bool."""
    as_bytes = np.ascontiguousarray(words.astype("<u8")).view(np.uint8).reshape(words.shape[0], -1)
    return np.unpackbits(as_bytes, axis=1, count=num_polygons, bitorder="little").view(bool)
