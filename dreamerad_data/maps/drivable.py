"""NavSim's drivable-area map (``PDMDrivableMap.from_simulation``) from a nuPlan map, as ``MapPolygons``.

NavSim queries ``get_proximal_map_objects`` with a square patch of ``map_radius`` around the ego *centre* for
ROADBLOCK, ROADBLOCK_CONNECTOR, INTERSECTION and CARPARK_AREA, then lists, in this order:

1. the ROADBLOCK polygons;
2. for each roadblock its interior lanes (typed LANE), then for each roadblock connector its interior lane
   connectors (typed LANE_CONNECTOR, their scaled-width polygons); roadblock-connector polygons stay out;
3. the INTERSECTION, then the CARPARK_AREA polygons.

Every list keeps nuPlan's table order. Interior lanes enter whether or not they reach into the patch.
"""

from __future__ import annotations

import numpy as np
import shapely

from dreamerad_data.maps.nuplan_map import NuPlanMap, ObjectArray, square_patch
from eval.pdm.inputs import FloatArray, MapPolygons, Polygons, StrArray, str_array

#: NavSim's metric caching uses PDM-Closed's ``map_radius`` = 100 m (``metric_cache_processor.py``).
NAVSIM_MAP_RADIUS_M = 100.0
#: ``from_simulation``'s query layers: the roadblock layers, then the other drivable layers.
ROADBLOCK_LAYERS: tuple[str, ...] = ("ROADBLOCK", "ROADBLOCK_CONNECTOR")
AREA_LAYERS: tuple[str, ...] = ("INTERSECTION", "CARPARK_AREA")


def ego_center_xy(rear_axle_pose: FloatArray, rear_axle_to_center_m: float) -> FloatArray:
    """Ego box centre [2] [m] from the rear-axle pose [x, y, heading] (``translate_longitudinally``)."""
    x, y, heading = (float(v) for v in np.asarray(rear_axle_pose, dtype=np.float64)[:3])
    return np.array(
        [x + rear_axle_to_center_m * np.cos(heading), y + rear_axle_to_center_m * np.sin(heading)]
    )


def proximal_ids(
    nuplan_map: NuPlanMap, center_xy: FloatArray, radius_m: float, layers: tuple[str, ...]
) -> dict[str, StrArray]:
    """layer -> ids meeting the square patch of half-size ``radius_m`` [m] around ``center_xy``."""
    x, y = (float(v) for v in np.asarray(center_xy, dtype=np.float64)[:2])
    return {layer: nuplan_map.proximal_ids(x, y, radius_m, layer) for layer in layers}


def drivable_map(
    nuplan_map: NuPlanMap, ego_center_xy: FloatArray, radius_m: float = NAVSIM_MAP_RADIUS_M
) -> MapPolygons:
    """NavSim's ``PDMDrivableMap`` around the ego centre (x, y) [m]: ids, layers, polygons in its order."""
    x, y = (float(v) for v in np.asarray(ego_center_xy, dtype=np.float64)[:2])
    patch = square_patch(x, y, radius_m)
    layers = nuplan_map.layers
    blocks = layers["ROADBLOCK"].intersecting(patch)
    block_connectors = layers["ROADBLOCK_CONNECTOR"].intersecting(patch)
    graph = nuplan_map.graph
    lane_rows = [graph.roadblock_lanes[b] for b in blocks.tolist()]
    connector_rows = [graph.connector_block_lanes[c] for c in block_connectors.tolist()]
    lanes = np.concatenate([np.zeros(0, np.int64), *lane_rows])
    connectors = np.concatenate([np.zeros(0, np.int64), *connector_rows])
    areas = {name: layers[name].intersecting(patch) for name in AREA_LAYERS}
    parts = [
        ("ROADBLOCK", nuplan_map.roadblocks.ids[blocks], nuplan_map.roadblocks.polygons[blocks]),
        ("LANE", nuplan_map.lanes.ids[lanes], nuplan_map.lanes.polygons[lanes]),
        (
            "LANE_CONNECTOR",
            nuplan_map.lane_connectors.ids[connectors],
            nuplan_map.lane_connectors.polygons[connectors],
        ),
        *((name, layers[name].ids[rows], layers[name].geometries[rows]) for name, rows in areas.items()),
    ]
    tokens = [str(t) for _, ids, _ in parts for t in ids.tolist()]
    kinds = [name for name, ids, _ in parts for _ in range(ids.shape[0])]
    geometries = np.concatenate([np.zeros(0, dtype=object), *(g for _, _, g in parts)])
    missing = [tokens[i] for i, g in enumerate(geometries.tolist()) if g is None]
    if missing:
        raise ValueError(f"map {nuplan_map.location}: lane connector {missing[0]} has no polygon")
    return MapPolygons(str_array(tokens), str_array(kinds), polygons_from_shapely(geometries))


def polygons_from_shapely(geometries: ObjectArray) -> Polygons:
    """[M] shapely Polygons -> ragged ``Polygons`` (unclosed rings, exterior then holes, order kept)."""
    if len(geometries) == 0:
        return Polygons(np.zeros((0, 2)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    types = shapely.get_type_id(geometries)
    if not np.all(types == shapely.GeometryType.POLYGON):
        bad = int(np.flatnonzero(types != shapely.GeometryType.POLYGON)[0])
        raise ValueError(
            f"map geometry {bad} is a {shapely.get_type_id(geometries[bad])}, expected a Polygon"
        )
    _, coords, (ring_offsets, polygon_offsets) = shapely.to_ragged_array(geometries)
    keep = np.ones(coords.shape[0], dtype=bool)
    keep[ring_offsets[1:] - 1] = False  # each ring's closing vertex
    ring_lengths = np.diff(ring_offsets) - 1
    return Polygons(
        vertices=np.ascontiguousarray(coords[keep], dtype=np.float64),
        ring_offsets=np.concatenate([[0], np.cumsum(ring_lengths)]).astype(np.int64),
        polygon_offsets=np.asarray(polygon_offsets, dtype=np.int64),
    )
