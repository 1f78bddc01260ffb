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
