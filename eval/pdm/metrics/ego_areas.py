"""Ego areas per frame (NavSim ``PDMScorer._calculate_ego_area``): multiple lanes, non-drivable, oncoming."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.geometry import (
    BBCoordsIndex,
    BoolArray,
    UInt64Array,
    grid_lookup,
    polygon_mask,
    resolve_unknown,
)
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.prepared import DrivableMap


@dataclass(frozen=True)
class EgoAreas:
    """Flags ``[P, T] bool``: ``multiple_lanes`` (corners in > 1 lane, none holding all 4), ``non_drivable`` (a
    corner outside every ROADBLOCK / INTERSECTION / DRIVABLE_AREA / CARPARK_AREA), ``oncoming`` (centre in no
    on-route lane or connector), ``center_in_intersection`` and ``rear_axle_in_intersection`` (strictly inside an
    INTERSECTION polygon)."""

    multiple_lanes: BoolArray
    non_drivable: BoolArray
    oncoming: BoolArray
    center_in_intersection: BoolArray
    rear_axle_in_intersection: BoolArray

    @property
    def lateral_at_fault(self) -> BoolArray:
        """``[P, T]``: multiple lanes or non-drivable (turns lateral collisions at fault, widens TTC)."""
        return self.multiple_lanes | self.non_drivable


def area_flags(
    corners_in: BoolArray,
    center_in: BoolArray,
    lane_idx: IntArray,
    area_idx: IntArray,
    on_route_idx: IntArray,
) -> tuple[BoolArray, BoolArray, BoolArray]:
    """Kernel: ``corners_in [..., 4, M]``, ``center_in [..., M]`` -> (multiple_lanes, non_drivable, oncoming) ``[...]``."""
    lane_counts = corners_in[..., lane_idx].sum(axis=-2)  # [..., L] corners per lane polygon
    multiple = ((lane_counts > 0).sum(axis=-1) > 1) & np.all(lane_counts != 4, axis=-1)
    corner_hits = corners_in[..., area_idx].sum(axis=-1)  # [..., 4] drivable polygons per corner
    non_drivable = (corner_hits > 0).sum(axis=-1) < 4
    oncoming = center_in[..., on_route_idx].sum(axis=-1) == 0
    return multiple, non_drivable, oncoming


class _SortedPoints:
    """Points sorted by x once, so each polygon's bounding box selects its candidates by binary search."""

    def __init__(self, points: FloatArray) -> None:
        self.x, self.y = points[:, 0], points[:, 1]
        self.order = np.argsort(self.x)
        self.sorted_x = self.x[self.order]

    def in_box(self, box: FloatArray) -> IntArray:
        """Indices of points inside the closed box (xmin, ymin, xmax, ymax)."""
        lo = np.searchsorted(self.sorted_x, box[0], side="left")
        hi = np.searchsorted(self.sorted_x, box[2], side="right")
        idx = self.order[lo:hi]
        return idx[(self.y[idx] >= box[1]) & (self.y[idx] <= box[3])]


#: Up to this many (box, point) pairs the candidates of every box a loop visits come from one broadcast
#: comparison; above it each box searches the x-sorted points (fewer operations per call on large inputs).
_DENSE_BOX_PAIRS = 65536


class _BoxCandidates:
    """Candidates of the closed boxes ``bounds [M, 4]`` among points ``x, y [N]``: ``of(k)`` = indices of the
    points inside box ``k`` (ascending, or in x order on large inputs; the callers only use them as a set)."""

    def __init__(self, x: FloatArray, y: FloatArray, bounds: FloatArray) -> None:
        self.x, self.y = x, y
        self.bounds = bounds
        self.dense = None
        self.sorted = None
        if x.shape[0] * bounds.shape[0] <= _DENSE_BOX_PAIRS:
            self.dense = ((x[None] >= bounds[:, 0, None]) & (x[None] <= bounds[:, 2, None])
                          & (y[None] >= bounds[:, 1, None]) & (y[None] <= bounds[:, 3, None]))
        else:
            self.sorted = _SortedPoints(np.stack([x, y], axis=1))

    def occupied(self) -> IntArray:
        """Indices of the boxes holding at least one point (ascending; every box on large inputs)."""
        if self.dense is not None:
            return np.flatnonzero(self.dense.any(axis=1))
        return np.arange(self.bounds.shape[0])

    def of(self, k: int, keep: BoolArray) -> IntArray:
        """Points inside box ``k`` with ``keep`` set (``keep: [N] bool``)."""
        if self.dense is not None:
            return np.flatnonzero(self.dense[k] & keep)
        cand = self.sorted.in_box(self.bounds[k])
        return cand[keep[cand]]


def _inside_any(
    drivable_map: DrivableMap,
    xy: FloatArray,
    polygon_idx: IntArray,
    known: BoolArray | None = None,
) -> BoolArray:
    """``[N]``: point of ``xy [N, 2]`` strictly inside at least one of the polygons (``known`` points are taken as
    inside; tested in map order, found points skipped)."""
    n = xy.shape[0]
    found = np.zeros(n, dtype=bool) if known is None else known.copy()
    if n == 0 or polygon_idx.size == 0:
        return found
    x, y = xy[:, 0], xy[:, 1]
    boxes = _BoxCandidates(x, y, drivable_map.bounds[polygon_idx])
    for k in boxes.occupied().tolist():
        j = int(polygon_idx[k])
        cand = boxes.of(k, ~found)
        if cand.size:
            found[cand] = shapely.contains_xy(drivable_map.polygons[j], x[cand], y[cand])
    return found


def _first_container(drivable_map: DrivableMap, xy: FloatArray, polygon_idx: IntArray) -> IntArray:
    """``[N]``: index of the first polygon (in ``polygon_idx`` order) strictly containing each point of ``xy [N,
    2]``, -1 if none."""
    n = xy.shape[0]
    found = np.full(n, -1, dtype=np.int64)
    if n == 0 or polygon_idx.size == 0:
        return found
    x, y = xy[:, 0], xy[:, 1]
    boxes = _BoxCandidates(x, y, drivable_map.bounds[polygon_idx])
    for k in boxes.occupied().tolist():
        j = int(polygon_idx[k])
        cand = boxes.of(k, found < 0)
        if cand.size:
            found[cand[shapely.contains_xy(drivable_map.polygons[j], x[cand], y[cand])]] = j
    return found


def _any_bit(words: UInt64Array, mask: UInt64Array) -> BoolArray:
    """``[N, W]`` bit words -> ``[N]``: some bit of ``mask [W]`` set."""
    if words.shape[-1] == 1:
        return (words[:, 0] & mask[0]) != 0
    return ((words & mask) != 0).any(axis=-1)


def _per_pose(words: UInt64Array, op: np.ufunc) -> UInt64Array:
    """Corner words ``[4 Q, W]`` combined over each pose's four corners with ``op`` -> ``[Q, W]``."""
    w = words.reshape(-1, 4, words.shape[-1])
    return op(op(w[:, 0], w[:, 1]), op(w[:, 2], w[:, 3]))


def compute_ego_areas(drivable_map: DrivableMap, coords: FloatArray, rear_axle_xy: FloatArray) -> EgoAreas:
    """Ego areas of ``coords [P, T, 5, 2]`` (BBCoordsIndex) and ``rear_axle_xy [P, T, 2]`` (same flags as
    ``area_flags`` on the dense containment table; the map's containment grid decides all but the points near a
    polygon boundary, which GEOS tests, skipping those whose flags are already settled)."""
    corners = coords[:, :, : BBCoordsIndex.CENTER].reshape(-1, 2)
    grid = drivable_map.containment_grid(corners)
    if grid is None:
        return _compute_ego_areas_sparse(drivable_map, coords, rear_axle_xy)
    p, t = coords.shape[:2]
    poses = p * t
    m = drivable_map.polygons.shape[0]
    polys, bounds = drivable_map.polygons, drivable_map.bounds
    lane = polygon_mask(drivable_map.lane_idx, m)
    area = polygon_mask(drivable_map.area_idx, m)
    drivable_mask = area | polygon_mask(np.flatnonzero(drivable_map.lane_in_area), m)
    route = polygon_mask(drivable_map.on_route_lane_idx, m)
    inter = polygon_mask(drivable_map.intersection_idx, m)
    points = np.concatenate(
        [corners, coords[:, :, BBCoordsIndex.CENTER].reshape(-1, 2), rear_axle_xy.reshape(-1, 2)]
    )
    n4 = 4 * poses
    c_in, c_unk = grid_lookup(grid, corners, lane | area)
    o_in, o_unk = grid_lookup(grid, points[n4:], route | inter)
    # Pass 1: lanes of the corners of poses not certainly inside one lane with all four corners; on-route lanes
    # of centres not certainly on route; intersections of centres / rear axles not certainly inside one.
    full = _any_bit(_per_pose(c_in, np.bitwise_and), lane)
    pass1 = np.concatenate([c_unk & lane, o_unk])
    pass1[:n4].reshape(poses, 4, -1)[full] = 0
    zero = np.zeros_like(route)
    pass1[n4:] &= ~np.where(_any_bit(o_in, route)[:, None], route, zero)
    pass1[n4:] &= ~np.where(_any_bit(o_in, inter)[:, None], inter, zero)
    exact = resolve_unknown(polys, bounds, points, np.concatenate([c_in, o_in]), pass1)
    # Pass 2: drivable-area polygons of the corners not yet known drivable.
    corner_words = exact[:n4]
    pending = ~_any_bit(corner_words, drivable_mask)
    unk2 = np.where(pending[:, None], c_unk & area, np.uint64(0))
    if unk2.any():
        corner_words = resolve_unknown(polys, bounds, corners, corner_words, unk2)
    touched = np.bitwise_count(_per_pose(corner_words, np.bitwise_or) & lane).sum(axis=-1)
    all_four = _any_bit(_per_pose(corner_words, np.bitwise_and), lane)
    drivable = _any_bit(corner_words, drivable_mask).reshape(poses, 4)
    center_words, rear_words = exact[n4 : n4 + poses], exact[n4 + poses :]
    shape = (p, t)
    return EgoAreas(
        multiple_lanes=((touched > 1) & ~all_four).reshape(shape),
        non_drivable=(~drivable.all(axis=-1)).reshape(shape),
        oncoming=(~_any_bit(center_words, route)).reshape(shape),
        center_in_intersection=_any_bit(center_words, inter).reshape(shape),
        rear_axle_in_intersection=_any_bit(rear_words, inter).reshape(shape),
    )


def _compute_ego_areas_sparse(
    drivable_map: DrivableMap, coords: FloatArray, rear_axle_xy: FloatArray
) -> EgoAreas:
    """``compute_ego_areas`` without a grid: polygon by polygon, found points skipped."""
    p, t = coords.shape[:2]
    poses = p * t
    corners_xy = coords[:, :, : BBCoordsIndex.CENTER].reshape(-1, 2)
    cx, cy = corners_xy[:, 0], corners_xy[:, 1]
    centers = coords[:, :, BBCoordsIndex.CENTER].reshape(-1, 2)
    rears = rear_axle_xy.reshape(-1, 2)
    # Centre lane first (on-route lanes tried first, so "centre in an on-route lane" falls out); most poses lie
    # in it entirely, which resolves their multiple-lanes flag.
    route = np.zeros(drivable_map.polygons.shape[0] + 1, dtype=bool)  # the last entry stands for "no lane" (-1)
    route[drivable_map.on_route_lane_idx] = True
    on_route = route[drivable_map.lane_idx]
    lane_order = np.concatenate([drivable_map.lane_idx[on_route], drivable_map.lane_idx[~on_route]])
    lane_of_center = _first_container(drivable_map, centers, lane_order)
    center_on_route = route[lane_of_center]
    in_center = np.zeros(poses * 4, dtype=bool)  # corner strictly inside its pose's centre lane
    for j in np.unique(lane_of_center[lane_of_center >= 0]):
        pose = np.flatnonzero(lane_of_center == j)
        pts = (pose[:, None] * 4 + np.arange(4)).reshape(-1)
        in_center[pts] = shapely.contains_xy(drivable_map.polygons[j], cx[pts], cy[pts])
    corner_hits = in_center.reshape(poses, 4)
    resolved = corner_hits.all(axis=1)
    # Multiple lanes: count lanes holding >= 1 corner; a lane holding all 4 clears the flag. Only the
    # unresolved poses' corners take part (their own sorted set). Their centre lane is already known (it holds
    # some corners, never all four) and is not tested again.
    lanes_touched = corner_hits.any(axis=1).astype(np.int64)
    any_full = resolved.copy()
    open_pts = (np.flatnonzero(~resolved)[:, None] * 4 + np.arange(4)).reshape(-1)
    rest_x, rest_y = corners_xy[open_pts, 0], corners_xy[open_pts, 1]
    rest_pose = open_pts // 4
    rest_center = lane_of_center[rest_pose]
    boxes = _BoxCandidates(rest_x, rest_y, drivable_map.bounds[drivable_map.lane_idx])
    for k in boxes.occupied().tolist():
        j = int(drivable_map.lane_idx[k])
        cand = boxes.of(k, ~any_full[rest_pose] & (rest_center != j))
        if cand.size == 0:
            continue
        hit = open_pts[cand[shapely.contains_xy(drivable_map.polygons[j], rest_x[cand], rest_y[cand])]]
        per_pose = np.bincount(hit // 4, minlength=poses)
        lanes_touched += per_pose > 0
        any_full |= per_pose == 4
    # Drivable area: every corner against the area polygons (found corners skipped).
    corner_ok = _inside_any(drivable_map, corners_xy, drivable_map.area_idx).reshape(poses, 4)
    center_inter = _inside_any(drivable_map, centers, drivable_map.intersection_idx)
    rear_inter = _inside_any(drivable_map, rears, drivable_map.intersection_idx)
    shape = (p, t)
    return EgoAreas(
        multiple_lanes=((lanes_touched > 1) & ~any_full).reshape(shape),
        non_drivable=(corner_ok.sum(axis=-1) < 4).reshape(shape),
        oncoming=(~center_on_route).reshape(shape),
        center_in_intersection=center_inter.reshape(shape),
        rear_axle_in_intersection=rear_inter.reshape(shape),
    )
