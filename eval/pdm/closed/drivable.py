"""PDM-Closed's drivable map and starting lane.

Sources: ``pdm_planner/observation/pdm_occupancy_map.py`` (``PDMDrivableMap.from_simulation``) and
``abstract_pdm_planner.py`` (``_get_starting_lane``, ``_get_intersecting_lanes``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.lane_map import LaneMap, box_intersects
from eval.pdm.frames import normalize_angle
from eval.pdm.geometry import ego_coords, polygons_from_corners
from eval.pdm.inputs import (
    FloatArray,
    InputError,
    IntArray,
    MapPolygons,
    StrArray,
    VehicleParameters,
    str_array,
)

ObjectArray = np.ndarray


@dataclass(frozen=True)
class DrivableMapObjects:
    """``PDMDrivableMap`` in its order: ``tokens``, ``layers`` (ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION,
    CARPARK_AREA) and ``polygons: [M]``; ``lane_rows: [M]`` lane index for LANE / LANE_CONNECTOR rows, else -1;
    ``map_rows: [M]`` the rows of ``inputs.map`` they come from."""

    tokens: StrArray
    layers: StrArray
    polygons: ObjectArray
    lane_rows: IntArray
    map_rows: IntArray


def drivable_map(lane_map: LaneMap, ego_center: FloatArray, config: ClosedConfig) -> DrivableMapObjects:
    """Roadblocks in the box, their lanes, the lanes of roadblock connectors in the box, then intersections and
    car parks in the box (the box is +- map radius around the ego centre)."""
    r = config.map_radius_m
    blocks = box_intersects(lane_map.block_polygons, ego_center, r)
    kinds = lane_map.block_kinds[blocks]
    roadblocks = blocks[kinds == "ROADBLOCK"]
    lane_groups = [roadblocks, blocks[kinds == "ROADBLOCK_CONNECTOR"]]  # LANE rows, then LANE_CONNECTOR rows
    lanes = [np.concatenate([np.zeros(0, dtype=np.int64)] + [lane_map.block_lanes[b] for b in g.tolist()])
             for g in lane_groups]
    all_lanes = np.concatenate(lanes)
    missing = np.flatnonzero(shapely.is_missing(lane_map.lane_polygons[all_lanes]))
    if missing.size:
        lane_map.lane_polygon(int(all_lanes[missing[0]]), "drivable map")  # raises, naming the lane
    areas = box_intersects(lane_map.area_polygons, ego_center, r)
    area_layers = lane_map.area_layers[areas]
    area_groups = [areas[area_layers == "INTERSECTION"], areas[area_layers == "CARPARK_AREA"]]
    none = np.full(roadblocks.size, -1, dtype=np.int64)
    return DrivableMapObjects(
        str_array(np.concatenate([lane_map.block_ids[roadblocks], lane_map.lane_ids[all_lanes]]
                                 + [lane_map.area_tokens[g] for g in area_groups]).tolist()),
        str_array(["ROADBLOCK"] * roadblocks.size + ["LANE"] * lanes[0].size + ["LANE_CONNECTOR"] * lanes[1].size
                  + ["INTERSECTION"] * area_groups[0].size + ["CARPARK_AREA"] * area_groups[1].size),
        np.concatenate([lane_map.block_polygons[roadblocks], lane_map.lane_polygons[all_lanes]]
                       + [lane_map.area_polygons[g] for g in area_groups]).astype(object),
        np.concatenate([none, all_lanes] + [np.full(g.size, -1, dtype=np.int64) for g in area_groups]),
        np.concatenate([lane_map.block_map_rows[roadblocks], lane_map.lane_map_rows[all_lanes]]
                       + [lane_map.area_map_rows[g] for g in area_groups]).astype(np.int64),
    )


def drivable_subset(map_polygons: MapPolygons, dmap: DrivableMapObjects) -> MapPolygons:
    """The drivable map as ``MapPolygons`` in ``PDMDrivableMap`` order (rows of the scene's map, layers as NavSim
    types them)."""
    sub = map_polygons.subset(dmap.map_rows)
    return MapPolygons(dmap.tokens, dmap.layers, sub.polygons)


@dataclass(frozen=True)
class StartingLane:
    """The starting lane index, the on-route candidates under the rear axle with their heading errors [rad]
    (empty when the fallback chose the lane)."""

    lane: int
    candidates: IntArray
    heading_errors_rad: FloatArray


def starting_lane(
    lane_map: LaneMap,
    dmap: DrivableMapObjects,
    route_lanes: IntArray,
    initial_state: FloatArray,
    vehicle: VehicleParameters,
    config: ClosedConfig,
) -> StartingLane:
    """``_get_starting_lane``: the on-route lane under the rear axle with the smallest heading error to its nearest
    baseline vertex; else the first route lane containing the ego centre, else the one nearest the footprint."""
    if route_lanes.size == 0:
        raise InputError("route.roadblock_ids", "the corrected route has no lanes", lane_map.token)
    rear = initial_state[:3]
    on_route = set(route_lanes.tolist())
    cands: list[int] = []
    errors: list[float] = []
    if dmap.polygons.size:
        tree = shapely.STRtree(dmap.polygons, node_capacity=config.strtree_node_capacity)
        hits = tree.query(shapely.points(rear[:2]), predicate="intersects")
        for h in np.asarray(hits, dtype=np.int64):
            lane = int(dmap.lane_rows[h])
            if lane < 0 or lane not in on_route:
                continue
            base = lane_map.baseline(lane)
            dist = ((rear[None, :2] - base[:, :2]) ** 2).sum(axis=-1) ** 0.5
            cands.append(lane)
            errors.append(abs(float(normalize_angle(base[int(np.argmin(dist)), 2] - rear[2]))))
    if cands:
        return StartingLane(cands[int(np.argmin(np.abs(errors)))], np.array(cands), np.array(errors))
    coords = ego_coords(initial_state[None], vehicle)[0]
    center = shapely.points(coords[4])
    footprint = polygons_from_corners(coords[None])[0]
    chosen, closest = -1, np.inf
    for lane in route_lanes.tolist():
        poly = lane_map.lane_polygon(lane, "starting-lane fallback")
        if shapely.contains(poly, center):
            chosen = lane
            break
        d = float(shapely.distance(poly, footprint))
        if d < closest:
            chosen, closest = lane, d
    if chosen < 0:
        raise InputError("initial", "the ego is near no on-route lane", lane_map.token)
    return StartingLane(chosen, np.zeros(0, dtype=np.int64), np.zeros(0))
