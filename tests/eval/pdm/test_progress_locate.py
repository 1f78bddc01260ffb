"""``locate_on_polyline`` equals GEOS ``line_locate_point`` on both candidate paths (all segments, KD-tree)."""

import numpy as np
import shapely

from eval.pdm.metrics import progress
from eval.pdm.metrics.progress import locate_on_polyline


def _cases(seed: int, count: int):
    """Random polylines (some with repeated vertices, some straight with points exactly above vertices: ties)."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        n_v = int(rng.integers(2, 300))
        if k % 4 == 0:
            xy = np.column_stack([np.arange(n_v, dtype=np.float64), np.zeros(n_v)])
        else:
            t = np.sort(rng.uniform(0.0, 300.0, n_v))
            xy = np.column_stack([t, 10.0 * np.sin(t / rng.uniform(5.0, 40.0))])
        if k % 5 == 1 and n_v > 3:
            xy[2] = xy[1]
        n = int(rng.integers(1, 120))
        points = np.column_stack([rng.uniform(-20.0, xy[-1, 0] + 20.0, n), rng.normal(0.0, 8.0, n)])
        if k % 4 == 0:
            points[:, 0] = np.round(points[:, 0])  # above a vertex of a straight line: two segments equally near
        yield xy, points


def test_locate_on_polyline_equals_geos():
    paths = set()
    for xy, points in _cases(7, 200):
        line = shapely.linestrings(xy)
        expected = shapely.line_locate_point(line, shapely.points(points))
        np.testing.assert_array_equal(locate_on_polyline(line, xy, points), expected)
        paths.add(points.shape[0] * (xy.shape[0] - 1) <= progress._ALL_PAIRS_MAX)
    assert paths == {True, False}  # both the all-segments tables and the KD-tree candidates were compared


def test_raw_progress_with_a_shared_start_equals_geos_per_proposal():
    # Proposals from one initial state locate that start once; the result must equal GEOS proposal by proposal,
    # and proposals with different starts go the general way.
    from eval.pdm.metrics.progress import raw_progress

    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 200.0, 180)
    xy = np.column_stack([t, 6.0 * np.sin(t / 25.0)])
    line = shapely.linestrings(xy)
    horizons = np.array([5, 10, 40])
    for shared in (True, False):
        centers = np.cumsum(rng.normal([1.0, 0.0], 0.3, (15, 41, 2)), axis=1) + np.array([10.0, 0.0])
        centers[:, 0] = [10.0, 0.0] if shared else rng.normal([10.0, 0.0], 1.0, (15, 2))
        got = raw_progress(line, xy, centers, horizons)
        along = shapely.line_locate_point(line, shapely.points(centers[:, np.r_[0, horizons]]))
        np.testing.assert_array_equal(got, np.clip(along[:, 1:] - along[:, :1], 0.0, None))
        assert got.shape == (15, 3) and (got > 0).any()
