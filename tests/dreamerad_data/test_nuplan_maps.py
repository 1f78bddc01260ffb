"""nuPlan GeoPackage maps read without nuplan-devkit: NavSim's 81 cached drivable-area maps are rebuilt
exactly from the map files, the README's map-API facts hold, and bad map roots fail with one-line errors."""

from __future__ import annotations

import json
import shutil
import struct
import time

import numpy as np
import pytest
import shapely

from conftest import NAVSIM_LOGS_FIXTURES
from dreamerad_data.importers.navsim import load_metric_cache, metric_cache_to_scene, read_cache_index
from dreamerad_data.maps import (
    MAP_LOCATIONS,
    MapError,
    NuPlanMaps,
    drivable_map,
    ego_center_xy,
    lane_graph,
    polygons_from_shapely,
)
from dreamerad_data.maps.gpkg import blob_srs_id, geometries_from_blobs, wkb_start
from dreamerad_data.maps.nuplan_map import TRAFFIC_LIGHT_STOP_LINE_TYPE

MAPS_ROOT = NAVSIM_LOGS_FIXTURES / "maps"
CACHE_ROOT = NAVSIM_LOGS_FIXTURES / "metric_cache"
TOWN_MAPS = {"us-nv-las-vegas-strip": "EPSG:32611", "us-pa-pittsburgh-hazelwood": "EPSG:32617"}
#: README §3: lane speed limits by arm [m/s]; turn connectors 8.94 (straight ones carry the lower arm limit).
ARM_SPEED_MPS = {"W": 13.41, "E": 15.65, "N": 11.18, "S": 11.18}
TURN_SPEED_MPS = 8.94
STRAIGHT = {("W", "E"), ("E", "W"), ("S", "N"), ("N", "S")}
COORD_TOL_M = 1e-9


@pytest.fixture(scope="module")
def maps() -> NuPlanMaps:
    if not (MAPS_ROOT / "nuplan-maps-v1.0.json").is_file():
        pytest.skip(f"nuPlan map fixtures not found at ../shared/fixtures/navsim_logs ({MAPS_ROOT.name})")
    return NuPlanMaps(MAPS_ROOT)


@pytest.fixture(scope="module")
def index() -> dict:
    path = NAVSIM_LOGS_FIXTURES / "maps_index.json"
    if not path.is_file():
        pytest.skip(f"map index not found at ../shared/fixtures/navsim_logs ({path.name})")
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def cached_scenes():
    """(location, cached ego centre [2], imported Scene) for every NavSim metric cache of the fixture."""
    if not (CACHE_ROOT / "metadata").is_dir():
        pytest.skip(f"NavSim metric caches not found at ../shared/fixtures/navsim_logs ({CACHE_ROOT.name})")
    out = []
    for entry in read_cache_index(CACHE_ROOT).entries:
        cache = load_metric_cache(entry.path, entry.token)
        location = cache.__dict__["map_parameters"].__dict__["map_name"]
        center = cache.get("ego_state").get("_car_footprint").__dict__["_center"].__dict__
        out.append(
            (
                location,
                np.array([center["x"], center["y"]], dtype=np.float64),
                metric_cache_to_scene(cache, entry),
            )
        )
    return out


# ---------------------------------------------------------------- the proof: NavSim's drivable maps


def _difference(ours, theirs) -> str | None:
    """None when two MapPolygons are equal (ids, layers, order, ragged layout, vertices to COORD_TOL_M)."""
    if ours.tokens.tolist() != theirs.tokens.tolist():
        return f"tokens differ: {ours.tokens.tolist()} vs {theirs.tokens.tolist()}"
    if ours.layers.tolist() != theirs.layers.tolist():
        return "layers differ"
    for name in ("ring_offsets", "polygon_offsets"):
        if not np.array_equal(getattr(ours.polygons, name), getattr(theirs.polygons, name)):
            return f"{name} differ"
    error = float(np.abs(ours.polygons.vertices - theirs.polygons.vertices).max(initial=0.0))
    return None if error <= COORD_TOL_M else f"vertices differ by {error} m"


def test_every_cached_drivable_map_is_rebuilt_from_the_map_files(maps, cached_scenes):
    assert len(cached_scenes) == 81
    problems, max_error, layers_seen = [], 0.0, set()
    for location, center, scene in cached_scenes:
        ours = drivable_map(maps.get(location), center, radius_m=100.0)
        ours.validate(scene.token)
        theirs = scene.inputs.map
        problem = _difference(ours, theirs)
        if problem:
            problems.append(f"{scene.token}: {problem}")
            continue
        max_error = max(max_error, float(np.abs(ours.polygons.vertices - theirs.polygons.vertices).max()))
        layers_seen.update(ours.layers.tolist())
    assert not problems, problems
    assert max_error <= COORD_TOL_M
    assert layers_seen == {"ROADBLOCK", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA"}


def test_the_ego_centre_from_the_scene_rear_axle_gives_the_same_drivable_map(maps, cached_scenes):
    for location, center, scene in cached_scenes[::10]:
        rear_axle = scene.inputs.initial.states[0, :3]
        derived = ego_center_xy(rear_axle, scene.inputs.vehicle.rear_axle_to_center_m)
        assert np.abs(derived - center).max() < 1e-9
        assert _difference(drivable_map(maps.get(location), derived), scene.inputs.map) is None


def test_cached_centerlines_are_chains_of_baseline_discrete_paths(maps, cached_scenes):
    # PDM-Closed's centerline concatenates nuPlan's ``baseline_path.discrete_path`` along successor lanes.
    for location, _, scene in cached_scenes:
        nuplan_map = maps.get(location)
        centerline, route = scene.inputs.route.centerline, set(scene.inputs.route.lane_ids.tolist())
        position, candidates, chain = 0, sorted(route), []
        while position < centerline.shape[0]:
            found = None
            for lane_id in candidates:
                path = nuplan_map.baseline_path(lane_id)
                piece = centerline[position : position + path.shape[0]]
                if (
                    lane_id in route
                    and piece.shape == path.shape
                    and np.abs(piece - path).max() <= COORD_TOL_M
                ):
                    found = lane_id
                    break
            assert found is not None, (
                f"{scene.token}: no route lane continues the centerline at {position} ({chain})"
            )
            chain.append(found)
            position += nuplan_map.baseline_path(found).shape[0]
            if found in nuplan_map.rows["LANE"]:
                candidates = nuplan_map.outgoing_lane_connectors(found).tolist()
            else:
                row = nuplan_map.row("LANE_CONNECTOR", found)
                candidates = [str(nuplan_map.lane_connectors.outgoing_lane_ids[row])]


# ---------------------------------------------------------------- README §3 facts


@pytest.mark.usefixtures("maps")
def test_maps_load_fast_once_per_root_in_the_projected_crs():
    fresh = NuPlanMaps(MAPS_ROOT)
    start = time.perf_counter()
    first = fresh.get("us-nv-las-vegas-strip")
    assert time.perf_counter() - start < 1.0
    assert fresh.get("us-nv-las-vegas-strip") is first
    assert fresh.loaded() == ("us-nv-las-vegas-strip",)
    for location, crs in TOWN_MAPS.items():
        assert fresh.get(location).projected_crs == crs
    x, y = shapely.get_coordinates(first.lanes.polygons).mean(axis=0)
    assert 6.6e5 < x < 6.7e5 and 3.99e6 < y < 4.0e6  # UTM 11N metres, not degrees


@pytest.mark.parametrize("location", sorted(TOWN_MAPS))
def test_proximal_objects_near_the_intersection_match_nuplans_counts(maps, index, location):
    nuplan_map = maps.get(location)
    center = nuplan_map.polygon("INTERSECTION", str(index[location]["intersection"])).centroid
    counts = {
        layer: nuplan_map.proximal_ids(center.x, center.y, 30.0, layer).shape[0]
        for layer in (
            "LANE",
            "LANE_CONNECTOR",
            "ROADBLOCK",
            "ROADBLOCK_CONNECTOR",
            "STOP_LINE",
            "CROSSWALK",
            "INTERSECTION",
            "WALKWAYS",
        )
    }
    assert counts == {
        "LANE": 12,
        "LANE_CONNECTOR": 14,
        "ROADBLOCK": 8,
        "ROADBLOCK_CONNECTOR": 12,
        "STOP_LINE": 4,
        "CROSSWALK": 4,
        "INTERSECTION": 1,
        "WALKWAYS": 7,
    }
    ids = nuplan_map.proximal_ids(center.x, center.y, 30.0, "LANE_CONNECTOR")
    assert ids.tolist() == sorted(ids.tolist(), key=int)  # table (fid) order


@pytest.mark.parametrize("location", sorted(TOWN_MAPS))
def test_every_designed_edge_and_attribute_is_present(maps, index, location):
    nuplan_map, names = maps.get(location), index[location]
    lane, group, conn, gconn = names["lane"], names["group"], names["conn"], names["gconn"]
    for name, fid in conn.items():
        before, after = name.split(">")
        row = nuplan_map.row("LANE_CONNECTOR", str(fid))
        connectors = nuplan_map.lane_connectors
        assert connectors.incoming_lane_ids[row] == str(lane[before])  # exit_lane_fid: the lane it leaves
        assert connectors.outgoing_lane_ids[row] == str(lane[after])  # entry_lane_fid: the lane it enters
        assert str(fid) in nuplan_map.outgoing_lane_connectors(str(lane[before])).tolist()
        assert str(fid) in nuplan_map.incoming_lane_connectors(str(lane[after])).tolist()
        block_connector = str(gconn[f"{before.split('.')[0]}>{after.split('.')[0]}"])
        assert connectors.roadblock_connector_ids[row] == block_connector
        assert str(fid) in nuplan_map.interior_lane_connectors(block_connector).tolist()
        assert nuplan_map.has_traffic_lights(str(fid))
        assert connectors.stop_line_ids(row) == (str(names["stop"][before.split(".")[0]]),)
        arms = (before[0], after[0])
        expected = min(ARM_SPEED_MPS[a] for a in arms) if arms in STRAIGHT else TURN_SPEED_MPS
        assert nuplan_map.speed_limit_mps(str(fid)) == pytest.approx(expected)
        assert nuplan_map.polygon("LANE_CONNECTOR", str(fid)).is_valid
    for name, fid in gconn.items():
        source, target = name.split(">")
        row = nuplan_map.row("ROADBLOCK_CONNECTOR", str(fid))
        assert nuplan_map.roadblock_connectors.from_roadblock_ids[row] == str(group[source])
        assert nuplan_map.roadblock_connectors.to_roadblock_ids[row] == str(group[target])
        assert str(fid) in nuplan_map.outgoing_roadblock_connectors(str(group[source])).tolist()
        assert str(fid) in nuplan_map.incoming_roadblock_connectors(str(group[target])).tolist()
    for name, fid in lane.items():
        group_name, lane_index = name.split(".")
        row = nuplan_map.row("LANE", str(fid))
        assert nuplan_map.lanes.roadblock_ids[row] == str(group[group_name])
        assert nuplan_map.lanes.lane_index[row] == int(lane_index)
        assert str(fid) in nuplan_map.interior_lanes(str(group[group_name])).tolist()
        assert nuplan_map.speed_limit_mps(str(fid)) == pytest.approx(ARM_SPEED_MPS[name[0]])
        left = lane.get(f"{group_name}.{int(lane_index) - 1}")
        right = lane.get(f"{group_name}.{int(lane_index) + 1}")
        assert nuplan_map.adjacent_lanes(str(fid)) == (
            None if left is None else str(left),
            None if right is None else str(right),
        )
    for fid in names["stop"].values():
        row = nuplan_map.row("STOP_LINE", str(fid))
        assert nuplan_map.stop_lines.stop_line_type[row] == TRAFFIC_LIGHT_STOP_LINE_TYPE
    baselines = nuplan_map.baseline_paths
    for name, fid in names["bl"].items():
        row = nuplan_map.row("BASELINE_PATHS", str(fid))
        owner = conn[name] if ">" in name else lane[name]
        assert str(owner) in (baselines.lane_ids[row], baselines.lane_connector_ids[row])
        np.testing.assert_array_equal(nuplan_map.baseline_path(str(owner)), baselines.path(row))


@pytest.mark.parametrize("location", sorted(TOWN_MAPS))
def test_point_queries_find_the_lane_and_the_drivable_area(maps, index, location):
    nuplan_map, names = maps.get(location), index[location]
    for name, fid in names["lane"].items():
        middle = nuplan_map.baseline_paths.linestrings[
            nuplan_map.baseline_paths.lane_ids.tolist().index(str(fid))
        ].interpolate(0.5, normalized=True)
        assert nuplan_map.ids_at(middle.x, middle.y, "LANE").tolist() == [str(fid)], name
        assert nuplan_map.is_in_layer(middle.x, middle.y, "DRIVABLE_AREA")
    for layer, fid in (("INTERSECTION", names["intersection"]), ("CARPARK_AREA", names["carpark"])):
        inside = nuplan_map.polygon(layer, str(fid)).representative_point()
        assert nuplan_map.is_in_layer(inside.x, inside.y, "DRIVABLE_AREA")
    bus_bay = nuplan_map.generic_drivable_areas.geometries[0].representative_point()
    assert nuplan_map.is_in_layer(bus_bay.x, bus_bay.y, "DRIVABLE_AREA")
    walkway = nuplan_map.walkways.geometries[0].representative_point()
    assert not nuplan_map.is_in_layer(walkway.x, walkway.y, "DRIVABLE_AREA")
    far = nuplan_map.polygon("INTERSECTION", str(names["intersection"])).centroid
    assert not nuplan_map.is_in_layer(far.x + 5000.0, far.y, "DRIVABLE_AREA")
    connector = names["conn"]["W_EB.0>E_EB.0"]
    inside = nuplan_map.polygon("LANE_CONNECTOR", str(connector)).representative_point()
    assert str(connector) in nuplan_map.ids_at(inside.x, inside.y, "LANE_CONNECTOR").tolist()


def test_the_lane_graph_has_nuplans_edges_and_validates(maps, index):
    location = "us-nv-las-vegas-strip"
    nuplan_map, names = maps.get(location), index[location]
    graph = lane_graph(nuplan_map)
    graph.validate()
    assert graph.lane_ids.shape[0] == nuplan_map.lanes.ids.shape[0] + nuplan_map.lane_connectors.ids.shape[0]
    position = {k: i for i, k in enumerate(graph.lane_ids.tolist())}
    edges = {tuple(e) for e in graph.successors.tolist()}
    for name, fid in names["conn"].items():
        before, after = name.split(">")
        assert (position[str(names["lane"][before])], position[str(fid)]) in edges
        assert (position[str(fid)], position[str(names["lane"][after])]) in edges
        assert graph.has_traffic_light[position[str(fid)]]
    assert not graph.has_traffic_light[graph.kinds == "LANE"].any()
    route = [str(names["lane"]["W_EB.0"]), str(names["conn"]["W_EB.0>E_EB.0"]), str(names["lane"]["E_EB.0"])]
    small = lane_graph(nuplan_map, route)
    small.validate()
    assert small.lane_ids.tolist() == [route[0], route[2], route[1]]  # lanes, then connectors
    assert small.successors.tolist() == [[0, 2], [2, 1]]
    assert small.roadblock_kinds.tolist() == ["ROADBLOCK", "ROADBLOCK", "ROADBLOCK_CONNECTOR"]


@pytest.mark.parametrize("location", ["us-ma-boston", "sg-one-north"])
def test_placeholder_maps_load_empty(maps, location):
    nuplan_map = maps.get(location)
    assert nuplan_map.lanes.ids.shape == (0,) and nuplan_map.lane_connectors.ids.shape == (0,)
    empty = drivable_map(nuplan_map, np.array([0.0, 0.0]))
    empty.validate()
    assert empty.polygons.count == 0


# ---------------------------------------------------------------- bad input


def _root_copy(tmp_path, locations=TOWN_MAPS):
    """A map root holding the index JSON and the map files of ``locations``."""
    root = tmp_path / "maps"
    root.mkdir()
    shutil.copy(MAPS_ROOT / "nuplan-maps-v1.0.json", root / "nuplan-maps-v1.0.json")
    versions = json.loads((MAPS_ROOT / "nuplan-maps-v1.0.json").read_text())
    for location in locations:
        target = root / location / versions[location]["version"]
        target.mkdir(parents=True)
        shutil.copy(MAPS_ROOT / location / versions[location]["version"] / "map.gpkg", target / "map.gpkg")
    return root


@pytest.mark.usefixtures("maps")
@pytest.mark.parametrize(
    "case, location, expected",
    [
        ("unknown location", "las_vegas", "not a nuPlan map location"),
        ("missing map file", "us-ma-boston", "missing map file us-ma-boston/9.12.1817/map.gpkg"),
        ("location not indexed", "sg-one-north", "no version for it in nuplan-maps-v1.0.json"),
        ("missing index", "us-nv-las-vegas-strip", "missing nuplan-maps-v1.0.json"),
    ],
)
def test_bad_map_roots_fail_with_one_line_naming_root_location_and_what_is_missing(
    tmp_path, case, location, expected
):
    root = _root_copy(tmp_path)
    index_file = root / "nuplan-maps-v1.0.json"
    if case == "location not indexed":
        versions = json.loads(index_file.read_text())
        del versions["sg-one-north"]
        index_file.write_text(json.dumps(versions))
    if case == "missing index":
        index_file.unlink()
    with pytest.raises(MapError) as caught:
        NuPlanMaps(root).get(location)
    message = str(caught.value)
    assert isinstance(caught.value, ValueError) and "\n" not in message
    assert str(root) in message and repr(location) in message and expected in message


def test_a_corrupt_map_file_names_the_file(maps, tmp_path):
    root = _root_copy(tmp_path, locations=())
    bad = root / "us-ma-boston" / "9.12.1817" / "map.gpkg"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(MapError, match="us-ma-boston.*map.gpkg"):
        NuPlanMaps(root).get("us-ma-boston")


def test_the_four_nuplan_locations():
    assert set(MAP_LOCATIONS) == {
        "us-nv-las-vegas-strip",
        "us-pa-pittsburgh-hazelwood",
        "us-ma-boston",
        "sg-one-north",
    }


# ---------------------------------------------------------------- GeoPackage binary header


def _blob(geometry, little_endian: bool, envelope: int, srs_id: int = 4326) -> bytes:
    flags = (envelope << 1) | int(little_endian)
    order = "<" if little_endian else ">"
    sizes = {0: 0, 1: 4, 2: 6, 3: 6, 4: 8}
    header = b"GP" + bytes([0, flags]) + struct.pack(f"{order}i", srs_id)
    return (
        header
        + struct.pack(f"{order}{sizes[envelope]}d", *([0.0] * sizes[envelope]))
        + shapely.to_wkb(geometry)
    )


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("envelope, offset", [(0, 8), (1, 40), (2, 56), (3, 56), (4, 72)])
def test_gpkg_header_is_stripped_for_every_envelope_and_byte_order(little_endian, envelope, offset):
    square = shapely.Polygon([(0, 0), (2, 0), (2, 1), (0, 1)])
    blob = _blob(square, little_endian, envelope, srs_id=32611)
    assert wkb_start(blob) == offset and blob_srs_id(blob) == 32611
    parsed = geometries_from_blobs([blob, None])
    assert parsed[0].equals_exact(square, 0.0) and parsed[1] is None


def test_bad_gpkg_blobs_are_refused():
    with pytest.raises(ValueError, match="not a GeoPackage geometry blob"):
        wkb_start(b"XX" + bytes(30))
    with pytest.raises(ValueError, match="extended"):
        wkb_start(b"GP" + bytes([0, 0b0010_0001]) + bytes(4))
    with pytest.raises(ValueError, match="envelope"):
        wkb_start(b"GP" + bytes([0, 0b0000_1011]) + bytes(4))


def test_polygons_keep_vertex_order_and_holes():
    outer = [(0, 0), (4, 0), (4, 4), (0, 4)]
    hole = [(1, 1), (1, 2), (2, 2), (2, 1)]
    polygons = polygons_from_shapely(np.array([shapely.Polygon(outer, [hole]), shapely.box(5, 5, 6, 6)]))
    polygons.validate("map.polygons")
    assert polygons.polygon_offsets.tolist() == [0, 2, 3]
    np.testing.assert_array_equal(polygons.vertices[:4], outer)
    np.testing.assert_array_equal(polygons.vertices[4:8], hole)
    assert polygons.to_shapely()[0].equals_exact(shapely.Polygon(outer, [hole]), 0.0)


# ---------------------------------------------------------------- order rules on a hand-built GeoPackage

#: table -> (columns, rows of (fid, geometry, *values)); EPSG:32611 throughout, so nothing is re-projected.
_TINY_TABLES = {
    "lane_groups_polygons": (
        (),
        [
            (1, shapely.box(0, -2, 20, 2)),
            (2, shapely.box(50, -2, 60, 2)),  # outside the patch
            # roadblock 3: its bounding box reaches into the patch, the triangle itself does not
            (3, shapely.Polygon([(9, 30), (30, 30), (30, 9)])),
            (4, shapely.box(-20, -1, -5, 1)),
        ],
    ),
    "lanes_polygons": (
        ("lane_group_fid", "lane_index", "speed_limit_mps", "left_boundary_fid", "right_boundary_fid"),
        [
            (5, shapely.box(-20, -1, -5, 0), 4, 0, 10.0, None, None),
            (6, shapely.box(0, -2, 10, 2), 1, 0, 10.0, None, None),
            (7, shapely.box(15, -2, 20, 2), 1, 1, None, None, None),  # in roadblock 1 but outside the patch
            (8, shapely.box(-20, 0, -5, 1), 4, 1, 10.0, None, None),
        ],
    ),
    "lane_group_connectors": (
        ("from_lane_group_fid", "to_lane_group_fid", "intersection_fid"),
        [
            (20, shapely.box(-5, -1, 0, 1), 4, 1, 50),
            (21, shapely.box(70, 0, 80, 1), 2, 1, None),
        ],
    ),
    "lane_connectors": (
        (
            "exit_lane_fid",
            "entry_lane_fid",
            "lane_group_connector_fid",
            "intersection_fid",
            "turn_type_fid",
            "speed_limit_mps",
            "traffic_light_stop_line_fids",
        ),
        [
            (30, shapely.LineString([(-5, 0), (0, 0)]), 5, 6, 20, 50, 0, 8.0, "90, 91"),
            (31, shapely.LineString([(70, 0), (80, 0)]), 7, 6, 21, None, None, None, None),
        ],
    ),
    "gen_lane_connectors_scaled_width_polygons": (
        ("lane_connector_fid", "left_boundary_fid", "right_boundary_fid"),
        [
            (41, shapely.box(70, 0, 80, 1), 31, None, None),
            (42, shapely.box(-5, -1, 0, 1), 30, 95, 96),
        ],
    ),
    "intersections": ((), [(50, shapely.box(-3, -3, 3, 3))]),
    "carpark_areas": ((), [(61, shapely.box(80, 80, 90, 90)), (60, shapely.box(8, 8, 12, 12))]),
    "baseline_paths": (
        ("lane_fid", "lane_connector_fid"),
        [
            (70, shapely.LineString([(0, 0), (5, 0), (5, 5), (5, 5)]), 6, None),
        ],
    ),
    **{
        t: ((), [])
        for t in ("boundaries", "crosswalks", "walkways", "generic_drivable_areas", "road_segments")
    },
    "stop_polygons": (("stop_polygon_type_fid",), []),
}


def _tiny_gpkg(path):
    """A minimal GeoPackage holding ``_TINY_TABLES`` (what the reader needs of the GeoPackage schema)."""
    import sqlite3

    con = sqlite3.connect(path)
    con.execute(
        "CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY, organization TEXT,"
        " organization_coordsys_id INTEGER, definition TEXT, description TEXT)"
    )
    con.execute(
        "INSERT INTO gpkg_spatial_ref_sys VALUES ('WGS 84 / UTM zone 11N', 32611, 'EPSG', 32611, '', '')"
    )
    con.execute("CREATE TABLE gpkg_contents (table_name TEXT PRIMARY KEY, data_type TEXT)")
    con.execute(
        "CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, geometry_type_name TEXT,"
        " srs_id INTEGER, z INTEGER, m INTEGER)"
    )
    con.execute("CREATE TABLE meta (fid INTEGER PRIMARY KEY, key TEXT, value TEXT)")
    con.execute("INSERT INTO meta VALUES (1, 'projectedCoordSystem', 'EPSG:32611')")
    con.execute("INSERT INTO gpkg_contents VALUES ('meta', 'attributes')")
    for table, (columns, rows) in _TINY_TABLES.items():
        kinds = [
            "TEXT" if c.endswith("_fids") else "REAL" if c == "speed_limit_mps" else "INTEGER"
            for c in columns
        ]
        declared = "".join(f', "{c}" {k}' for c, k in zip(columns, kinds))
        con.execute(f'CREATE TABLE "{table}" (fid INTEGER PRIMARY KEY, geom BLOB{declared})')
        con.execute("INSERT INTO gpkg_contents VALUES (?, 'features')", (table,))
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', 'GEOMETRY', 32611, 0, 0)", (table,))
        for fid, geometry, *values in reversed(rows):  # inserted out of order: rows come back in fid order
            marks = ", ?" * len(values)
            con.execute(
                f'INSERT INTO "{table}" VALUES (?, ?{marks})', (fid, _blob(geometry, True, 1), *values)
            )
    con.commit()
    con.close()
    return path


def test_drivable_map_follows_nuplans_order_rules_on_a_hand_built_map(tmp_path):
    from dreamerad_data.maps import read_nuplan_map

    nuplan_map = read_nuplan_map(_tiny_gpkg(tmp_path / "map.gpkg"), "us-nv-las-vegas-strip")
    result = drivable_map(nuplan_map, np.array([0.0, 0.0]), radius_m=10.0)
    result.validate()
    # Roadblocks meeting the patch (not 3), then each one's lanes in table order (lane 7 lies outside the
    # patch and still enters), then the connectors of roadblock connectors, then the areas.
    assert list(zip(result.tokens.tolist(), result.layers.tolist())) == [
        ("1", "ROADBLOCK"),
        ("4", "ROADBLOCK"),
        ("6", "LANE"),
        ("7", "LANE"),
        ("5", "LANE"),
        ("8", "LANE"),
        ("30", "LANE_CONNECTOR"),
        ("50", "INTERSECTION"),
        ("60", "CARPARK_AREA"),
    ]
    connector = result.subset(np.array([6]))
    np.testing.assert_array_equal(
        connector.polygons.vertices, shapely.get_coordinates(shapely.box(-5, -1, 0, 1))[:-1]
    )
    connectors = nuplan_map.lane_connectors
    assert connectors.incoming_lane_ids.tolist() == ["5", "7"]
    assert connectors.outgoing_lane_ids.tolist() == ["6", "6"]
    assert connectors.intersection_ids.tolist() == ["50", ""]
    assert connectors.turn_type.tolist() == [0, -1]
    assert connectors.has_traffic_lights.tolist() == [True, False]
    assert connectors.stop_line_ids(0) == ("90", "91")
    assert connectors.left_boundary_ids.tolist() == ["95", ""]
    assert nuplan_map.incoming_lane_connectors("6").tolist() == ["30", "31"]
    assert nuplan_map.speed_limit_mps("7") is None and nuplan_map.speed_limit_mps("31") is None
    assert nuplan_map.adjacent_lanes("6") == (None, "7")
    assert nuplan_map.proximal_ids(0.0, 0.0, 10.0, "ROADBLOCK").tolist() == ["1", "4"]
    # nuPlan's discrete path: heading towards the next vertex, the last repeats the one before (also after a
    # repeated vertex, whose step has heading atan2(0, 0) = 0).
    np.testing.assert_allclose(
        nuplan_map.baseline_path("6"), [[0, 0, 0], [5, 0, np.pi / 2], [5, 5, 0], [5, 5, 0]], atol=1e-15
    )
    with pytest.raises(ValueError, match="no ROADBLOCK with id '99'"):
        nuplan_map.interior_lanes("99")
