"""``eval.pdm.closed.path.project``: the numpy kernel (16 or more points) must give GEOS's arc lengths bit for bit.

The reference is shapely's own ``line_locate_point`` (GEOS ``LengthIndexOfPoint``), called directly here, so the
test fails if the kernel's arithmetic drifts from GEOS's by a single rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from eval.pdm.closed.path import make_path, project, project_many


def _geos(path_xy: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(shapely.line_locate_point(shapely.linestrings(path_xy), shapely.points(points)))


def _poses(xy: np.ndarray) -> np.ndarray:
    heading = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    return np.column_stack([xy, heading])


@pytest.mark.parametrize("seed", range(6))
def test_curved_path_at_map_coordinates_matches_geos_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 120.0, 121)
    # A UTM-like offset, a bend and a wiggle, as centerlines are.
    xy = np.column_stack([s, 8.0 * np.sin(s / 25.0) + 0.3 * np.sin(s)]) + [664_000.0 + seed, 3_996_000.0]
    path = make_path(_poses(xy))
    points = xy[rng.integers(0, len(xy), 200)] + rng.normal(0.0, 6.0, (200, 2))
    points = np.vstack([points, xy[:5], xy[-3:] + [40.0, 0.0], xy[:1] - [30.0, 0.0]])  # on vertices, past both ends
    got = project(path, points)
    np.testing.assert_array_equal(got, _geos(xy, points))


def test_repeated_points_and_zero_length_segments_match_geos() -> None:
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [0.0, 10.0], [0.0, 20.0]])
    path = make_path(_poses(xy))
    rng = np.random.default_rng(3)
    base = rng.uniform(-5.0, 15.0, (12, 2))
    points = np.vstack([base, base, xy, [[5.0, 5.0], [5.0, 5.0]]])  # duplicates, vertices, equidistant point
    assert points.shape[0] >= 16  # the numpy kernel's regime
    np.testing.assert_array_equal(project(path, points), _geos(xy, points))


def test_few_points_take_the_geos_path_with_the_same_answer() -> None:
    xy = np.array([[0.0, 0.0], [4.0, 3.0], [8.0, 0.0]])
    path = make_path(_poses(xy))
    points = np.array([[4.0, 0.0], [9.0, -1.0], [-1.0, 0.0]])
    got = project(path, points)
    # By hand: (4, 0) is equidistant (2.4 m) from both segments; GEOS keeps the first, at 0.64 of 5 m = 3.2 m.
    # (9, -1) lies past the end (10 m of path); (-1, 0) before the start.
    np.testing.assert_allclose(got, [3.2, 10.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(got, _geos(xy, points))


def test_project_many_equals_geos_per_path_with_repeated_points_and_empty_groups() -> None:
    rng = np.random.default_rng(11)
    s = np.linspace(0.0, 80.0, 81)
    base = np.column_stack([s, 5.0 * np.sin(s / 15.0)]) + [664_000.0, 3_996_000.0]
    paths_xy = [base, base + [0.0, 1.0], base[::-1] - [0.0, 1.0], base[:2]]
    paths = [make_path(_poses(xy)) for xy in paths_xy]
    static = base[40] + [0.5, 2.0]
    points = [
        np.vstack([base[rng.integers(0, 81, 30)] + rng.normal(0.0, 4.0, (30, 2)), np.repeat(static[None], 26, 0)]),
        np.zeros((0, 2)),  # an empty corridor
        base[rng.integers(0, 81, 3)] + rng.normal(0.0, 2.0, (3, 2)),  # fewer than 16 points
        base[:4] + [0.0, 3.0],
    ]
    got = project_many(paths, points)
    for xy, pts, values in zip(paths_xy, points, got):
        want = _geos(xy, pts)
        assert values.shape == (len(pts),)
        np.testing.assert_array_equal(values, want)
