"""Per-scene structures: map subsets, the drivable map from the caller's polygons, several scenes prepared in one
pass, and the array helpers behind them checked against GEOS / plain numpy."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, make_scene, moving

from eval.pdm.config import DEFAULT_CONFIG
from eval.pdm.geometry import (
    bounds_of_points,
    box_centroids,
    box_corners,
    polygons_from_corners,
    sliding_window_reduce,
    translate_lon_lat,
)
from eval.pdm.inputs import InputError, MapPolygons, Polygons, VehicleParameters, str_array
from eval.pdm.prepared import PreparedScene, build_drivable_map, prepare_scene, prepare_scenes


def _three_polygons() -> MapPolygons:
    """A square with one hole (rings 0-1), a triangle (ring 2), a square with two holes (rings 3-5)."""
    rings = [
        [[0, 0], [10, 0], [10, 10], [0, 10]],
        [[2, 2], [4, 2], [4, 4]],
        [[20, 0], [25, 0], [20, 5]],
        [[30, 0], [40, 0], [40, 10], [30, 10]],
        [[31, 1], [33, 1], [33, 3]],
        [[35, 5], [37, 5], [37, 7], [35, 7]],
    ]
    vertices = np.array([v for ring in rings for v in ring], dtype=np.float64)
    ring_offsets = np.cumsum([0] + [len(r) for r in rings]).astype(np.int64)
    polygons = Polygons(vertices, ring_offsets, np.array([0, 2, 3, 6], dtype=np.int64))
    return MapPolygons(str_array(["a", "b", "c"]), str_array(["LANE"] * 3), polygons)


def test_subset_takes_every_ring_of_each_polygon_in_the_given_order() -> None:
    full = _three_polygons()
    sub = full.subset(np.array([2, 0, 2]))
    assert sub.tokens.tolist() == ["c", "a", "c"]
    # Polygon 2 has 3 rings of 4 + 3 + 4 vertices, polygon 0 has 2 rings of 4 + 3.
    assert sub.polygons.polygon_offsets.tolist() == [0, 3, 5, 8]
    assert sub.polygons.ring_offsets.tolist() == [0, 4, 7, 11, 15, 18, 22, 25, 29]
    assert sub.polygons.vertices[:4].tolist() == [[30, 0], [40, 0], [40, 10], [30, 10]]
    assert sub.polygons.vertices[11:18].tolist() == [[0, 0], [10, 0], [10, 10], [0, 10], [2, 2], [4, 2], [4, 4]]
    areas = shapely.area(sub.polygons.to_shapely())
    assert areas.tolist() == pytest.approx([100 - 2 - 4, 100 - 2, 100 - 2 - 4])
    empty = full.subset(np.zeros(0, dtype=np.int64))
    assert empty.polygons.count == 0 and empty.polygons.vertices.shape == (0, 2)


def test_drivable_map_from_given_polygons_equals_the_built_one() -> None:
    inputs = make_scene(intersection=True)
    built = build_drivable_map(inputs)
    given = inputs.map.drivable_subset().polygons.to_shapely()
    reused = build_drivable_map(inputs, given)
    assert reused.polygons[0] is given[0]
    assert shapely.equals_exact(reused.polygons, built.polygons, 0.0).all()
    for name in ("bounds", "area_idx", "lane_idx", "on_route_lane_idx", "intersection_idx", "lane_in_area"):
        assert np.array_equal(getattr(reused, name), getattr(built, name)), name
    with pytest.raises(InputError, match="map.polygons"):
        build_drivable_map(inputs, given[:-1])


def _same_objects(a: np.ndarray, b: np.ndarray) -> bool:
    """Object arrays of shapely geometries / None equal position by position (coordinates exactly)."""
    if a.shape != b.shape:
        return False
    missing_a, missing_b = shapely.is_missing(a), shapely.is_missing(b)
    if not np.array_equal(missing_a, missing_b):
        return False
    return bool(shapely.equals_exact(a[~missing_a], b[~missing_b], 0.0).all())


def _assert_same_prepared(got: PreparedScene, want: PreparedScene) -> None:
    for name in ("tokens", "is_red_light", "is_agent_type", "is_stopped", "present", "bounds", "centroids",
                 "corners", "removed_tokens", "ttc_window_bounds"):
        a, b = getattr(got.obstacles, name), getattr(want.obstacles, name)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    assert _same_objects(got.obstacles.polygons, want.obstacles.polygons)
    assert _same_objects(got.drivable_map.polygons, want.drivable_map.polygons)
    assert np.array_equal(got.drivable_map.lane_in_area, want.drivable_map.lane_in_area)
    assert np.array_equal(got.centerline_xy, want.centerline_xy)
    assert shapely.equals_exact(got.centerline, want.centerline, 0.0)
    points = got.centerline_xy + 0.3
    assert got.lane_keeping_band.limit_m == want.lane_keeping_band.limit_m
    g, w = got.lane_keeping_band.around(points), want.lane_keeping_band.around(points)
    for name in ("inner", "outer", "near"):
        assert shapely.equals_exact(getattr(g, name), getattr(w, name), 0.0), name
    assert np.array_equal(got.history_states, want.history_states)
    assert got.vehicle == want.vehicle and got.num_frames == want.num_frames


def test_scenes_prepared_together_equal_scene_by_scene() -> None:
    red = np.zeros(NUM_FRAMES, dtype=bool)
    red[10:30] = True
    overlap_and_lead = make_scene(
        (moving("overlap", "VEHICLE", 2.0, 0.0, 0.0), moving("lead", "VEHICLE", 40.0, 0.0, 5.0),
         moving("cone", "TRAFFIC_CONE", 60.0, 3.0, 0.0)),
        red_light_frames=red,
    )
    empty = make_scene(intersection=True)
    crossing = make_scene((moving("cross", "VEHICLE", 30.0, -10.0, 0.0, 4.0, heading=np.pi / 2),))
    small = VehicleParameters(width_m=1.5, front_length_m=2.5, rear_length_m=0.5, vehicle_name="small")
    other_vehicle = dataclasses.replace(overlap_and_lead, token="other", vehicle=small)
    scenes = [overlap_and_lead, empty, crossing, other_vehicle]
    together = prepare_scenes(scenes, DEFAULT_CONFIG)
    for got, scene in zip(together, scenes):
        _assert_same_prepared(got, prepare_scene(scene, DEFAULT_CONFIG))
    # What the batch must get right per scene: the t = 0 overlap removed in its own scene only, the red light.
    assert together[0].obstacles.removed_tokens.tolist() == ["overlap"]
    assert together[0].obstacles.tokens.tolist() == ["lead", "cone", "red_light_conn_1"]
    assert together[1].obstacles.count == 0
    assert together[2].obstacles.tokens.tolist() == ["cross"]
    # A rectangle's centroid is its centre: the lead at x = 40 + 5 t.
    assert together[0].obstacles.centroids[0, :, 0] == pytest.approx(40.0 + 5.0 * np.arange(NUM_FRAMES) * 0.1)
    assert prepare_scenes([], DEFAULT_CONFIG) == []
    with pytest.raises(ValueError, match="drivable polygon arrays"):
        prepare_scenes(scenes, DEFAULT_CONFIG, drivable_polygons=[None])


def test_box_centroids_equal_geos_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    n = 20000
    centers = rng.uniform(-1.0, 1.0, (n, 2)) * rng.choice([1.0, 1e3, 6e5], (n, 1)) + rng.choice([0.0, 4.6e6], (n, 1))
    corners = box_corners(centers, rng.uniform(-np.pi, np.pi, n), rng.uniform(0.3, 20.0, n), rng.uniform(0.2, 4.0, n))
    corners[:5] = box_corners(centers[:5], np.zeros(5), np.zeros(5), np.ones(5))  # zero length: GEOS fallback
    want = shapely.get_coordinates(shapely.centroid(polygons_from_corners(corners)))
    got = box_centroids(corners)
    assert np.array_equal(got, want)


def test_sliding_window_reduce_equals_a_direct_reduction() -> None:
    rng = np.random.default_rng(4)
    values = rng.normal(size=(7, 41, 3))
    values[rng.random(values.shape) < 0.2] = np.nan
    values[2] = np.nan
    for length in range(1, 14):
        windows = np.lib.stride_tricks.sliding_window_view(values, length, axis=1)
        for op in (np.fmin, np.fmax):
            with np.errstate(invalid="ignore"):
                want = op.reduce(windows, axis=-1)
            assert np.array_equal(sliding_window_reduce(values, length, op), want, equal_nan=True), (length, op)
    with pytest.raises(ValueError, match="window length"):
        sliding_window_reduce(values, 42, np.fmin)


def test_box_corners_and_bounds_equal_the_per_corner_formulas() -> None:
    rng = np.random.default_rng(5)
    centers, headings = rng.normal(0.0, 1e5, (30, 41, 2)), rng.uniform(-4.0, 4.0, (30, 41))
    lengths, widths = rng.uniform(1.0, 10.0, (30, 41)), rng.uniform(1.0, 3.0, (30, 41))
    hl, hw = lengths / 2.0, widths / 2.0
    want = np.stack([translate_lon_lat(centers, headings, lon, lat)
                     for lon, lat in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))], axis=-2)
    corners = box_corners(centers, headings, lengths, widths)
    assert np.array_equal(corners, want)
    one = box_corners(centers[0, 0], np.asarray(headings[0, 0]), np.asarray(lengths[0, 0]), np.asarray(widths[0, 0]))
    assert np.array_equal(one, want[0, 0])
    corners[0, 0, 1, 0] = np.nan
    assert np.array_equal(bounds_of_points(corners),
                          np.concatenate([corners.min(axis=-2), corners.max(axis=-2)], axis=-1), equal_nan=True)
