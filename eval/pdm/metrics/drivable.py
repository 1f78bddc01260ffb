"""Drivable area compliance (NavSim ``_calculate_drivable_area_compliance``): 0 if any frame is non-drivable.

Explanation (ours, NavSim records none): at the first failing frame, the first ego corner (BBCoordsIndex order)
outside every drivable-area polygon and the drivable-area polygon nearest to it, as ``"<corner>:<token>"``, with
``none`` for the token when no polygon lies within the search radius.
"""

from __future__ import annotations

import numpy as np
import shapely

from eval.pdm.geometry import BBCoordsIndex, BoolArray, points_in_bounds
from eval.pdm.inputs import FloatArray, IntArray, StrArray
from eval.pdm.metrics.collision import MetricTrace
from eval.pdm.metrics.common import first_true, trace_from_first
from eval.pdm.prepared import DrivableMap

#: Corner names of an explanation, in BBCoordsIndex order.
CORNER_NAMES: tuple[str, ...] = ("front_left", "rear_left", "rear_right", "front_right")
#: Token of an explanation when no drivable-area polygon is near the corner.
NO_POLYGON = "none"


def drivable_area_compliance(non_drivable: BoolArray, horizon_frames: IntArray) -> MetricTrace:
    """DAC ``[P, H]`` from the non-drivable flag ``[P, T]`` (a corner outside every drivable-area polygon)."""
    return trace_from_first(first_true(non_drivable), horizon_frames)


def corners_in_area(drivable_map: DrivableMap, corners: FloatArray) -> BoolArray:
    """``[K, 4]``: corner ``corners [K, 4, 2]`` strictly inside some drivable-area polygon (the DAC test)."""
    points = corners.reshape(-1, 2)
    inside = np.zeros(points.shape[0], dtype=bool)
    in_box = points_in_bounds(points, drivable_map.bounds[drivable_map.area_idx])  # [4K, A]
    for k, j in enumerate(drivable_map.area_idx.tolist()):
        cand = np.flatnonzero(in_box[:, k] & ~inside)
        if cand.size:
            inside[cand] = shapely.contains_xy(drivable_map.polygons[j], points[cand, 0], points[cand, 1])
    return inside.reshape(corners.shape[:-1])


def off_area_cause(
    drivable_map: DrivableMap, coords: FloatArray, time_idx: IntArray, search_radius_m: float
) -> StrArray:
    """DAC causes ``[P, H] str`` at ``time_idx [P, H]`` (-1: '') of ``coords [P, T, 5, 2]``: ``"<corner>:<token>"``
    naming the first corner outside the drivable area and the nearest drivable-area polygon (``none`` beyond
    ``search_radius_m``)."""
    cause = np.full(time_idx.shape, "", dtype=object)
    rows = np.flatnonzero((time_idx >= 0).any(axis=1))
    if rows.size == 0:
        return cause.astype(str)
    frame = time_idx[rows].max(axis=1)  # the first failing frame, equal at every failing horizon
    corners = coords[rows, frame, : BBCoordsIndex.CENTER]  # [K, 4, 2]
    outside = ~corners_in_area(drivable_map, corners)
    corner = np.argmax(outside, axis=1)  # every failing pose has an outside corner
    points = corners[np.arange(rows.size), corner]
    token = np.full(rows.size, NO_POLYGON, dtype=object)
    areas = drivable_map.polygons[drivable_map.area_idx]
    if areas.size:
        tree = shapely.STRtree(areas)
        point, polygon = tree.query_nearest(shapely.points(points), max_distance=search_radius_m, all_matches=True)
        nearest = np.full(rows.size, areas.size, dtype=np.int64)
        np.minimum.at(nearest, point, polygon)  # equidistant polygons: the first in map order
        near = nearest < areas.size
        token[near] = drivable_map.tokens[drivable_map.area_idx[nearest[near]]]
    label = np.array([f"{CORNER_NAMES[c]}:{t}" for c, t in zip(corner.tolist(), token.tolist())], dtype=object)
    failing = time_idx[rows] >= 0
    cause[rows] = np.where(failing, label[:, None], "")
    return cause.astype(str)
