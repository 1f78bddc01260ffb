"""nuPlan's vector map API over a ``map.gpkg``, without nuplan-devkit: tables, lane graph, spatial queries.

Facts follow nuplan-devkit ``nuplan/database/maps_db/gpkg_mapsdb.py`` and ``nuplan/common/maps/nuplan_map/``
(commit e9241677, ``nuplan-devkit-v1.2``); ``docs/nuplan_maps.md`` lists them. Every layer is read in fid
order and re-projected from its stored CRS (EPSG:4326) to ``meta.projectedCoordSystem`` (UTM) as nuPlan
does. Ids are fids as str. Query results keep nuPlan's table order; NavSim's drivable-area map depends on it.

Shape letters: ``N`` lanes, ``K`` lane connectors, ``B`` roadblocks, ``C`` roadblock connectors, ``P``
baseline paths, ``V`` baseline vertices, ``S`` stop lines.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import shapely

from dreamerad_data.maps.gpkg import FeatureTable, GeoPackage, GeoPackageError, ObjectArray, reproject

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.str_]

#: nuPlan's four map locations (gpkg_mapsdb.py ``MAP_LOCATIONS``).
MAP_LOCATIONS: tuple[str, ...] = (
    "sg-one-north",
    "us-ma-boston",
    "us-nv-las-vegas-strip",
    "us-pa-pittsburgh-hazelwood",
)
#: The map version NavSim uses; it names ``<root>/<version>.json``.
DEFAULT_MAP_VERSION = "nuplan-maps-v1.0"
MAP_FILE_NAME = "map.gpkg"
#: SemanticMapLayer name -> GeoPackage table (NuPlanMap ``_vector_layer_mapping``; LANE_CONNECTOR queries use
#: the connector line strings, their polygons come from ``LANE_CONNECTOR_POLYGON_TABLE``).
LAYER_TABLES: dict[str, str] = {
    "LANE": "lanes_polygons",
    "ROADBLOCK": "lane_groups_polygons",
    "INTERSECTION": "intersections",
    "STOP_LINE": "stop_polygons",
    "CROSSWALK": "crosswalks",
    "LANE_CONNECTOR": "lane_connectors",
    "ROADBLOCK_CONNECTOR": "lane_group_connectors",
    "BASELINE_PATHS": "baseline_paths",
    "BOUNDARIES": "boundaries",
    "WALKWAYS": "walkways",
    "CARPARK_AREA": "carpark_areas",
}
LANE_CONNECTOR_POLYGON_TABLE = "gen_lane_connectors_scaled_width_polygons"
#: nuPlan's DRIVABLE_AREA layer is these tables concatenated in this order (``_initialize_drivable_area``).
DRIVABLE_AREA_TABLES: tuple[str, ...] = (
    "road_segments",
    "intersections",
    "generic_drivable_areas",
    "carpark_areas",
)
#: Layers with map objects (``get_available_map_objects``): the ones ``get_proximal_map_objects`` accepts.
OBJECT_LAYERS: tuple[str, ...] = (
    "LANE",
    "LANE_CONNECTOR",
    "ROADBLOCK",
    "ROADBLOCK_CONNECTOR",
    "STOP_LINE",
    "CROSSWALK",
    "INTERSECTION",
    "WALKWAYS",
    "CARPARK_AREA",
)
#: ``stop_polygon_type_fid`` of a traffic-light stop line (nuPlan ``StopLineType.TRAFFIC_LIGHT``).
TRAFFIC_LIGHT_STOP_LINE_TYPE = 2


class MapError(ValueError):
    """A map that cannot be opened; one line naming the root, the location and what is missing."""


# ---------------------------------------------------------------- tables


@dataclass(frozen=True)
class SpatialLayer:
    """One layer's geometries in table order with a shapely STRtree.

    ``ids: [M] str``; ``geometries: [M] object`` projected [m], None where a feature has none.
    """

    name: str
    ids: StrArray
    geometries: ObjectArray
    tree: shapely.STRtree = field(repr=False, compare=False)

    @staticmethod
    def build(name: str, ids: StrArray, geometries: ObjectArray) -> SpatialLayer:
        """Index ``geometries`` (STRtree, node capacity 10)."""
        return SpatialLayer(name, ids, geometries, shapely.STRtree(geometries))

    def intersecting(self, geometry: shapely.Geometry) -> IntArray:
        """Rows whose geometry intersects ``geometry``, ascending (nuPlan: ``df[intersects(patch)]``)."""
        return np.sort(self.tree.query(geometry, predicate="intersects")).astype(np.int64)

    def containing(self, x: float, y: float) -> IntArray:
        """Rows whose geometry contains the point (x, y) [m], ascending (nuPlan ``get_all_map_objects``)."""
        # STRtree predicates read (query geometry, tree geometry): the point lies within the polygon.
        return np.sort(self.tree.query(shapely.Point(x, y), predicate="within")).astype(np.int64)


@dataclass(frozen=True)
class Lanes:
    """``lanes_polygons`` (LANE).

    ``ids [N]`` fid; ``roadblock_ids [N]`` lane_group_fid; ``lane_index [N] int64`` (0 = leftmost);
    ``speed_limit_mps [N] float64`` (NaN = none); ``left/right_boundary_ids [N]`` ('' = none);
    ``polygons [N]``.
    """

    ids: StrArray
    roadblock_ids: StrArray
    lane_index: IntArray
    speed_limit_mps: FloatArray
    left_boundary_ids: StrArray
    right_boundary_ids: StrArray
    polygons: ObjectArray


@dataclass(frozen=True)
class LaneConnectors:
    """``lane_connectors``, with polygons from ``gen_lane_connectors_scaled_width_polygons``.

    ``incoming_lane_ids [K]`` = ``exit_lane_fid`` (the lane it leaves, predecessor); ``outgoing_lane_ids
    [K]`` = ``entry_lane_fid`` (the lane it enters, successor); ``roadblock_connector_ids [K]``
    (lane_group_connector_fid); ``intersection_ids [K]`` ('' = none); ``turn_type [K] int64`` (turn_type_fid,
    -1 = none); ``speed_limit_mps [K]`` (NaN = none); ``traffic_light_stop_line_fids [K]`` the raw text;
    ``linestrings [K]``; ``polygons [K]`` and ``left/right_boundary_ids [K]`` by ``lane_connector_fid``
    (None / '' without a polygon row).
    """

    ids: StrArray
    incoming_lane_ids: StrArray
    outgoing_lane_ids: StrArray
    roadblock_connector_ids: StrArray
    intersection_ids: StrArray
    turn_type: IntArray
    speed_limit_mps: FloatArray
    traffic_light_stop_line_fids: StrArray
    linestrings: ObjectArray
    polygons: ObjectArray
    left_boundary_ids: StrArray
    right_boundary_ids: StrArray

    @property
    def has_traffic_lights(self) -> BoolArray:
        """[K] bool: a non-empty ``traffic_light_stop_line_fids`` (nuPlan ``has_traffic_lights``)."""
        return np.char.str_len(self.traffic_light_stop_line_fids) > 0

    def stop_line_ids(self, row: int) -> tuple[str, ...]:
        """Traffic-light stop-line ids of connector ``row`` (spaces removed, comma-split, empties dropped)."""
        text = str(self.traffic_light_stop_line_fids[row]).replace(" ", "")
        return tuple(part for part in text.split(",") if part)


@dataclass(frozen=True)
class Roadblocks:
    """``lane_groups_polygons`` (ROADBLOCK): ``ids [B]``, ``polygons [B]``."""

    ids: StrArray
    polygons: ObjectArray


@dataclass(frozen=True)
class RoadblockConnectors:
    """``lane_group_connectors`` (ROADBLOCK_CONNECTOR).

    ``ids [C]``; ``from_roadblock_ids [C]`` / ``to_roadblock_ids [C]`` (from/to_lane_group_fid);
    ``intersection_ids [C]`` ('' = none); ``polygons [C]``.
    """

    ids: StrArray
    from_roadblock_ids: StrArray
    to_roadblock_ids: StrArray
    intersection_ids: StrArray
    polygons: ObjectArray


@dataclass(frozen=True)
class BaselinePaths:
    """``baseline_paths``: lane and connector centre lines.

    ``ids [P]``; owner ``lane_ids [P]`` / ``lane_connector_ids [P]`` ('' = not that kind); ``linestrings
    [P]``; nuPlan's discrete path ``poses: [V, 3] float64`` (x, y [m], heading [rad] towards the next vertex,
    the last vertex repeating the heading before) with ``offsets: [P+1] int64``.
    """

    ids: StrArray
    lane_ids: StrArray
    lane_connector_ids: StrArray
    linestrings: ObjectArray
    poses: FloatArray
    offsets: IntArray

    def path(self, row: int) -> FloatArray:
        """Discrete path of baseline ``row``: [n, 3] float64 (x, y, heading)."""
        return self.poses[self.offsets[row] : self.offsets[row + 1]]


@dataclass(frozen=True)
class StopLines:
    """``stop_polygons`` (STOP_LINE).

    ``ids [S]``; ``stop_line_type [S] int64`` (stop_polygon_type_fid, 2 = TRAFFIC_LIGHT, -1 = none);
    ``polygons [S]``.
    """

    ids: StrArray
    stop_line_type: IntArray
    polygons: ObjectArray


@dataclass(frozen=True)
class MapGraph:
    """Graph edges as row-index arrays, each in nuPlan's table order.

    Per lane: ``lane_outgoing`` / ``lane_incoming`` connectors. Per roadblock: ``roadblock_lanes``,
    ``roadblock_outgoing`` / ``roadblock_incoming`` roadblock connectors. Per roadblock connector:
    ``connector_block_lanes`` (its lane connectors).
    """

    lane_outgoing: tuple[IntArray, ...]
    lane_incoming: tuple[IntArray, ...]
    roadblock_lanes: tuple[IntArray, ...]
    roadblock_outgoing: tuple[IntArray, ...]
    roadblock_incoming: tuple[IntArray, ...]
    connector_block_lanes: tuple[IntArray, ...]


@dataclass(frozen=True)
class NuPlanMap:
    """One nuPlan map, fully read: tables, graph edges and a ``SpatialLayer`` per SemanticMapLayer name.

    ``layers`` also holds DRIVABLE_AREA (road segments, intersections, generic drivable areas, car parks).
    """

    location: str
    version: str
    path: Path
    projected_crs: str
    lanes: Lanes
    lane_connectors: LaneConnectors
    roadblocks: Roadblocks
    roadblock_connectors: RoadblockConnectors
    baseline_paths: BaselinePaths
    stop_lines: StopLines
    boundaries: SpatialLayer
    intersections: SpatialLayer
    crosswalks: SpatialLayer
    walkways: SpatialLayer
    carpark_areas: SpatialLayer
    generic_drivable_areas: SpatialLayer
    road_segments: SpatialLayer
    layers: Mapping[str, SpatialLayer] = field(repr=False, compare=False)
    graph: MapGraph = field(repr=False, compare=False)
    rows: Mapping[str, Mapping[str, int]] = field(repr=False, compare=False)

    # ---- look-ups by id

    def row(self, layer: str, object_id: str) -> int:
        """Table row of ``object_id`` in ``layer`` (SemanticMapLayer name); ValueError if absent."""
        try:
            return self.rows[layer][str(object_id)]
        except KeyError:
            raise ValueError(f"map {self.location}: no {layer} with id {object_id!r}") from None

    def interior_lanes(self, roadblock_id: str) -> StrArray:
        """Lanes of a roadblock in table order (nuPlan ``NuPlanRoadBlock.interior_edges``)."""
        return self.lanes.ids[self.graph.roadblock_lanes[self.row("ROADBLOCK", roadblock_id)]]

    def interior_lane_connectors(self, roadblock_connector_id: str) -> StrArray:
        """Lane connectors of a roadblock connector, table order (nuPlan ``interior_edges``)."""
        rows = self.graph.connector_block_lanes[self.row("ROADBLOCK_CONNECTOR", roadblock_connector_id)]
        return self.lane_connectors.ids[rows]

    def outgoing_lane_connectors(self, lane_id: str) -> StrArray:
        """Connectors leaving a lane (their ``exit_lane_fid`` is the lane), table order."""
        return self.lane_connectors.ids[self.graph.lane_outgoing[self.row("LANE", lane_id)]]

    def incoming_lane_connectors(self, lane_id: str) -> StrArray:
        """Connectors entering a lane (their ``entry_lane_fid`` is the lane), table order."""
        return self.lane_connectors.ids[self.graph.lane_incoming[self.row("LANE", lane_id)]]

    def outgoing_roadblock_connectors(self, roadblock_id: str) -> StrArray:
        """Roadblock connectors whose ``from_lane_group_fid`` is the roadblock, table order."""
        return self.roadblock_connectors.ids[
            self.graph.roadblock_outgoing[self.row("ROADBLOCK", roadblock_id)]
        ]

    def incoming_roadblock_connectors(self, roadblock_id: str) -> StrArray:
        """Roadblock connectors whose ``to_lane_group_fid`` is the roadblock, table order."""
        return self.roadblock_connectors.ids[
            self.graph.roadblock_incoming[self.row("ROADBLOCK", roadblock_id)]
        ]

    def adjacent_lanes(self, lane_id: str) -> tuple[str | None, str | None]:
        """(left, right) neighbour in the same roadblock: lane_index - 1 / + 1 (nuPlan ``adjacent_edges``)."""
        row = self.row("LANE", lane_id)
        same = self.graph.roadblock_lanes[self.row("ROADBLOCK", str(self.lanes.roadblock_ids[row]))]
        index = self.lanes.lane_index[row]
        found = []
        for wanted in (index - 1, index + 1):
            hit = same[self.lanes.lane_index[same] == wanted]
            found.append(str(self.lanes.ids[hit[0]]) if hit.size else None)
        return found[0], found[1]

    def baseline_path(self, lane_or_connector_id: str) -> FloatArray:
        """[n, 3] (x, y, heading) centre line of a lane or connector (``baseline_path.discrete_path``)."""
        key = str(lane_or_connector_id)
        owners = (
            self.baseline_paths.lane_ids
            if key in self.rows["LANE"]
            else self.baseline_paths.lane_connector_ids
        )
        hits = np.flatnonzero(owners == key)
        if hits.size != 1:
            raise ValueError(f"map {self.location}: {hits.size} baseline paths for {key!r}, expected 1")
        path = self.baseline_paths.path(int(hits[0]))
        if path.shape[0] < 2:
            raise ValueError(f"map {self.location}: baseline path of {key!r} has length 0")
        return path

    def speed_limit_mps(self, lane_or_connector_id: str) -> float | None:
        """Speed limit [m/s] of a lane or lane connector (None where the map has none)."""
        key = str(lane_or_connector_id)
        if key in self.rows["LANE"]:
            value = float(self.lanes.speed_limit_mps[self.rows["LANE"][key]])
        else:
            value = float(self.lane_connectors.speed_limit_mps[self.row("LANE_CONNECTOR", key)])
        return None if np.isnan(value) else value

    def has_traffic_lights(self, lane_connector_id: str) -> bool:
        """True when the connector lists traffic-light stop lines (nuPlan ``has_traffic_lights``)."""
        return bool(self.lane_connectors.has_traffic_lights[self.row("LANE_CONNECTOR", lane_connector_id)])

    def polygon(self, layer: str, object_id: str) -> shapely.Geometry:
        """The map object's polygon (LANE_CONNECTOR: its scaled-width polygon, as nuPlan's ``polygon``)."""
        row = self.row(layer, object_id)
        if layer == "LANE_CONNECTOR":
            geometry = self.lane_connectors.polygons[row]
            if geometry is None:
                raise ValueError(f"map {self.location}: lane connector {object_id!r} has no polygon")
            return geometry
        return self.layers[layer].geometries[row]

    # ---- spatial queries

    def proximal_ids(self, x: float, y: float, radius_m: float, layer: str) -> StrArray:
        """Ids of ``layer`` objects meeting the square patch of half-size ``radius_m`` [m] around (x, y).

        Table order, as nuPlan's ``get_proximal_map_objects``; LANE_CONNECTOR tests connector line strings.
        """
        if layer not in OBJECT_LAYERS:
            raise ValueError(f"no map objects for layer {layer!r} (available: {', '.join(OBJECT_LAYERS)})")
        spatial = self.layers[layer]
        return spatial.ids[spatial.intersecting(square_patch(x, y, radius_m))]

    def ids_at(self, x: float, y: float, layer: str) -> StrArray:
        """Ids of ``layer`` objects whose geometry contains (x, y), table order (``get_all_map_objects``).

        LANE_CONNECTOR tests the connector polygons, in their own table's order, as nuPlan does.
        """
        spatial = self.layers[LANE_CONNECTOR_POLYGON_TABLE if layer == "LANE_CONNECTOR" else layer]
        return spatial.ids[spatial.containing(x, y)]

    def is_in_layer(self, x: float, y: float, layer: str) -> bool:
        """True when some ``layer`` geometry contains (x, y) (nuPlan ``is_in_layer``; DRIVABLE_AREA too)."""
        return bool(self.layers[layer].containing(x, y).size)


def square_patch(x: float, y: float, radius_m: float) -> shapely.Polygon:
    """nuPlan's query patch: the axis-aligned box [x - r, x + r] x [y - r, y + r] [m]."""
    return shapely.box(x - radius_m, y - radius_m, x + radius_m, y + radius_m)


# ---------------------------------------------------------------- reading


def _ids(values: np.ndarray) -> StrArray:
    """An id column (int64, or float64 with NaN for NULL, or text) -> [M] str, '' where NULL."""
    if values.dtype.kind == "i":
        return values.astype(np.str_)
    if values.dtype.kind == "f":
        return np.array(["" if np.isnan(v) else str(int(v)) for v in values.tolist()], dtype=np.str_).reshape(
            -1
        )
    return values.astype(np.str_)


def _ints(values: np.ndarray, missing: int = -1) -> IntArray:
    """An integer column -> [M] int64 (``missing`` where NULL)."""
    if values.dtype.kind == "f":
        return np.where(np.isnan(values), missing, np.nan_to_num(values)).astype(np.int64)
    return values.astype(np.int64)


def _floats(values: np.ndarray) -> FloatArray:
    """A numeric column -> [M] float64 (NaN where NULL)."""
    return values.astype(np.float64)


def _groups(keys: StrArray, ids: StrArray) -> tuple[IntArray, ...]:
    """For each of ``ids``: the rows whose key equals it, ascending (one stable sort, no per-id scan)."""
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    starts = np.searchsorted(sorted_keys, ids, side="left")
    stops = np.searchsorted(sorted_keys, ids, side="right")
    return tuple(order[a:b].astype(np.int64) for a, b in zip(starts.tolist(), stops.tolist()))


def _pick(values: np.ndarray, take: IntArray, empty: object) -> np.ndarray:
    """``values[take]`` as an object array, ``empty`` where ``take`` is -1."""
    out = np.full(take.shape[0], empty, dtype=object)
    hit = take >= 0
    out[hit] = values[take[hit]]
    return out


def _discrete_paths(linestrings: ObjectArray) -> tuple[FloatArray, IntArray]:
    """[P] LineStrings -> ([V, 3] (x, y, heading), [P+1] offsets) (nuPlan ``compute_linestring_heading``).

    heading = atan2 of the step to the next vertex; the last vertex repeats the heading before it. Each atan2 is
    the C library's (``math.atan2``), as numpy 1.23 (NavSim's pin) computed it element by element; numpy 2's
    vectorised ``arctan2`` differs from it in the last bit for some steps (8 % of the fixture maps' steps).
    """
    coords, owner = shapely.get_coordinates(linestrings, return_index=True)
    counts = (
        np.bincount(owner, minlength=len(linestrings)) if owner.size else np.zeros(len(linestrings), np.int64)
    )
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    heading = np.zeros(coords.shape[0], dtype=np.float64)
    if coords.shape[0] > 1:
        step = np.diff(coords, axis=0)
        heading[:-1] = [math.atan2(dy, dx) for dx, dy in step.tolist()]
    last = offsets[1:][counts >= 2] - 1
    heading[last] = heading[last - 1]
    heading[offsets[:-1][counts == 1]] = 0.0
    return np.column_stack([coords, heading]).astype(np.float64), offsets


def _read_layer(gpkg: GeoPackage, table: str, projected_crs: str) -> tuple[FeatureTable, ObjectArray]:
    """A feature table and its geometries re-projected to ``projected_crs``."""
    data = gpkg.read(table)
    if data.geometries is None or data.crs is None:
        raise GeoPackageError(f"{gpkg.path}: table {table!r} has no geometry column")
    return data, reproject(data.geometries, data.crs, projected_crs)


def _projected_crs(gpkg: GeoPackage) -> str:
    """``meta.projectedCoordSystem`` (e.g. ``EPSG:32611``)."""
    meta = gpkg.read("meta")
    keys, values = meta.column("key"), meta.column("value")
    hits = np.flatnonzero(keys == "projectedCoordSystem")
    if hits.size == 0:
        raise GeoPackageError(f"{gpkg.path}: table 'meta' has no projectedCoordSystem row")
    return str(values[hits[0]])


def read_nuplan_map(path: str | Path, location: str, version: str = "") -> NuPlanMap:
    """Read every vector layer of one ``map.gpkg`` (GeoPackageError naming file and table on a problem)."""
    with GeoPackage(path) as gpkg:
        crs = _projected_crs(gpkg)
        tables = {
            t: _read_layer(gpkg, t, crs) for t in (*LAYER_TABLES.values(), LANE_CONNECTOR_POLYGON_TABLE)
        }
        tables.update({t: _read_layer(gpkg, t, crs) for t in ("generic_drivable_areas", "road_segments")})
    return _assemble(Path(path), location, version, crs, tables)


def _assemble(
    path: Path, location: str, version: str, crs: str, tables: Mapping[str, tuple[FeatureTable, ObjectArray]]
) -> NuPlanMap:
    """Tables -> NuPlanMap with graph edges and spatial layers."""
    lane_t, lane_g = tables["lanes_polygons"]
    lanes = Lanes(
        ids=_ids(lane_t.fids),
        roadblock_ids=_ids(lane_t.column("lane_group_fid")),
        lane_index=_ints(lane_t.column("lane_index")),
        speed_limit_mps=_floats(lane_t.column("speed_limit_mps")),
        left_boundary_ids=_ids(lane_t.column("left_boundary_fid")),
        right_boundary_ids=_ids(lane_t.column("right_boundary_fid")),
        polygons=lane_g,
    )
    conn_t, conn_g = tables["lane_connectors"]
    poly_t, poly_g = tables[LANE_CONNECTOR_POLYGON_TABLE]
    conn_ids = _ids(conn_t.fids)
    poly_owner = _ids(poly_t.column("lane_connector_fid"))
    poly_row = {k: i for i, k in reversed(list(enumerate(poly_owner.tolist())))}  # first row per connector
    take = np.array([poly_row.get(k, -1) for k in conn_ids.tolist()], dtype=np.int64)
    connectors = LaneConnectors(
        ids=conn_ids,
        incoming_lane_ids=_ids(conn_t.column("exit_lane_fid")),
        outgoing_lane_ids=_ids(conn_t.column("entry_lane_fid")),
        roadblock_connector_ids=_ids(conn_t.column("lane_group_connector_fid")),
        intersection_ids=_ids(conn_t.column("intersection_fid")),
        turn_type=_ints(conn_t.column("turn_type_fid")),
        speed_limit_mps=_floats(conn_t.column("speed_limit_mps")),
        traffic_light_stop_line_fids=conn_t.column("traffic_light_stop_line_fids").astype(np.str_),
        linestrings=conn_g,
        polygons=_pick(poly_g, take, None),
        left_boundary_ids=_pick(_ids(poly_t.column("left_boundary_fid")), take, "").astype(np.str_),
        right_boundary_ids=_pick(_ids(poly_t.column("right_boundary_fid")), take, "").astype(np.str_),
    )
    rb_t, rb_g = tables["lane_groups_polygons"]
    roadblocks = Roadblocks(_ids(rb_t.fids), rb_g)
    rbc_t, rbc_g = tables["lane_group_connectors"]
    roadblock_connectors = RoadblockConnectors(
        ids=_ids(rbc_t.fids),
        from_roadblock_ids=_ids(rbc_t.column("from_lane_group_fid")),
        to_roadblock_ids=_ids(rbc_t.column("to_lane_group_fid")),
        intersection_ids=_ids(rbc_t.column("intersection_fid")),
        polygons=rbc_g,
    )
    bl_t, bl_g = tables["baseline_paths"]
    poses, offsets = _discrete_paths(bl_g)
    baselines = BaselinePaths(
        ids=_ids(bl_t.fids),
        lane_ids=_ids(bl_t.column("lane_fid")),
        lane_connector_ids=_ids(bl_t.column("lane_connector_fid")),
        linestrings=bl_g,
        poses=poses,
        offsets=offsets,
    )
    stop_t, stop_g = tables["stop_polygons"]
    stop_lines = StopLines(_ids(stop_t.fids), _ints(stop_t.column("stop_polygon_type_fid")), stop_g)

    def _plain(table: str) -> SpatialLayer:
        t, g = tables[table]
        return SpatialLayer.build(table, _ids(t.fids), g)

    plain = {t: _plain(t) for t in ("boundaries", "intersections", "crosswalks", "walkways", "carpark_areas")}
    plain.update({t: _plain(t) for t in ("generic_drivable_areas", "road_segments")})
    drivable = [plain[t] for t in DRIVABLE_AREA_TABLES]
    layers = {
        "LANE": SpatialLayer.build("LANE", lanes.ids, lanes.polygons),
        "LANE_CONNECTOR": SpatialLayer.build("LANE_CONNECTOR", connectors.ids, connectors.linestrings),
        LANE_CONNECTOR_POLYGON_TABLE: SpatialLayer.build(LANE_CONNECTOR_POLYGON_TABLE, poly_owner, poly_g),
        "ROADBLOCK": SpatialLayer.build("ROADBLOCK", roadblocks.ids, roadblocks.polygons),
        "ROADBLOCK_CONNECTOR": SpatialLayer.build(
            "ROADBLOCK_CONNECTOR", roadblock_connectors.ids, roadblock_connectors.polygons
        ),
        "STOP_LINE": SpatialLayer.build("STOP_LINE", stop_lines.ids, stop_lines.polygons),
        "BASELINE_PATHS": SpatialLayer.build("BASELINE_PATHS", baselines.ids, baselines.linestrings),
        "BOUNDARIES": plain["boundaries"],
        "INTERSECTION": plain["intersections"],
        "CROSSWALK": plain["crosswalks"],
        "WALKWAYS": plain["walkways"],
        "CARPARK_AREA": plain["carpark_areas"],
        "DRIVABLE_AREA": SpatialLayer.build(
            "DRIVABLE_AREA",
            np.concatenate([d.ids for d in drivable]).astype(np.str_),
            np.concatenate([d.geometries for d in drivable]),
        ),
    }
    graph = MapGraph(
        lane_outgoing=_groups(connectors.incoming_lane_ids, lanes.ids),
        lane_incoming=_groups(connectors.outgoing_lane_ids, lanes.ids),
        roadblock_lanes=_groups(lanes.roadblock_ids, roadblocks.ids),
        roadblock_outgoing=_groups(roadblock_connectors.from_roadblock_ids, roadblocks.ids),
        roadblock_incoming=_groups(roadblock_connectors.to_roadblock_ids, roadblocks.ids),
        connector_block_lanes=_groups(connectors.roadblock_connector_ids, roadblock_connectors.ids),
    )
    rows = {name: {k: i for i, k in enumerate(layer.ids.tolist())} for name, layer in layers.items()}
    return NuPlanMap(
        location=location,
        version=version,
        path=path,
        projected_crs=crs,
        lanes=lanes,
        lane_connectors=connectors,
        roadblocks=roadblocks,
        roadblock_connectors=roadblock_connectors,
        baseline_paths=baselines,
        stop_lines=stop_lines,
        boundaries=plain["boundaries"],
        intersections=plain["intersections"],
        crosswalks=plain["crosswalks"],
        walkways=plain["walkways"],
        carpark_areas=plain["carpark_areas"],
        generic_drivable_areas=plain["generic_drivable_areas"],
        road_segments=plain["road_segments"],
        layers=layers,
        graph=graph,
        rows=rows,
    )


# ---------------------------------------------------------------- map roots


class NuPlanMaps:
    """The maps under one nuPlan map root, each location read once and kept (an explicit cache).

    Layout: ``<root>/<map_version>.json`` and ``<root>/<location>/<version>/map.gpkg``.
    """

    def __init__(self, root: str | Path, map_version: str = DEFAULT_MAP_VERSION) -> None:
        self.root = Path(root)
        self.map_version = map_version
        self._versions: dict[str, str] | None = None
        self._maps: dict[str, NuPlanMap] = {}
        self._lock = threading.Lock()

    def _error(self, location: str, problem: str) -> MapError:
        return MapError(f"nuPlan maps root {self.root}, location {location!r}: {problem}")

    def versions(self, location: str = "*") -> dict[str, str]:
        """location -> map version, from ``<root>/<map_version>.json`` (read once)."""
        if self._versions is None:
            index = self.root / f"{self.map_version}.json"
            if not index.is_file():
                raise self._error(location, f"missing {index.name}")
            try:
                raw = json.loads(index.read_text(encoding="utf-8"))
                self._versions = {
                    str(k): str(v["version"])
                    for k, v in raw.items()
                    if isinstance(v, dict) and "version" in v
                }
            except (OSError, ValueError, AttributeError) as exc:
                raise self._error(location, f"unreadable {index.name} ({exc})") from None
        return dict(self._versions)

    def map_path(self, location: str) -> Path:
        """``<root>/<location>/<version>/map.gpkg``; MapError if the location, version or file is missing."""
        if location not in MAP_LOCATIONS:
            raise self._error(
                location, f"not a nuPlan map location (expected one of {', '.join(MAP_LOCATIONS)})"
            )
        versions = self.versions(location)
        if location not in versions:
            raise self._error(location, f"no version for it in {self.map_version}.json")
        path = self.root / location / versions[location] / MAP_FILE_NAME
        if not path.is_file():
            raise self._error(location, f"missing map file {location}/{versions[location]}/{MAP_FILE_NAME}")
        return path

    def get(self, location: str) -> NuPlanMap:
        """The map of ``location``, read on first use and cached."""
        with self._lock:
            if location not in self._maps:
                path = self.map_path(location)
                try:
                    self._maps[location] = read_nuplan_map(path, location, self.versions(location)[location])
                except GeoPackageError as exc:
                    raise self._error(location, str(exc)) from None
            return self._maps[location]

    def loaded(self) -> tuple[str, ...]:
        """Locations read so far."""
        return tuple(self._maps)
