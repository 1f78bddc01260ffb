"""Map subsets and the drivable map built from polygons the caller already holds."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from eval.pdm.inputs import InputError, MapPolygons, Polygons, str_array
from eval.pdm.prepared import build_drivable_map

from tests.eval.pdm.scene_builders import make_scene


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
