"""NavSim's ``PDMPath`` as arrays: arc length, interpolation, projection, sub-lines and lateral offsets.

Sources: ``pdm_planner/utils/pdm_path.py`` (``PDMPath``), ``utils/pdm_geometry_utils.py``
(``parallel_discrete_path``, ``calculate_progress``, ``normalize_angle``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops

from eval.pdm.frames import normalize_angle
from eval.pdm.inputs import FloatArray, IntArray


@dataclass(frozen=True)
class Path:
    """A path of ``V`` poses: ``poses: [V, 3]`` (x, y, heading as given), ``unwrapped: [V, 3]`` (heading
    unwrapped), ``progress_m: [V]`` cumulative arc length, ``line`` the shapely LineString of the vertices."""

    poses: FloatArray
    unwrapped: FloatArray
    progress_m: FloatArray
    line: object

    @property
    def length_m(self) -> float:
        """Arc length [m] (``PDMPath.length``: the last cumulative progress)."""
        return float(self.progress_m[-1])


def segment_lengths(xy: FloatArray) -> FloatArray:
    """Lengths [m] of the segments between consecutive vertices ``[V, 2]`` -> ``[V - 1]``: sqrt(dx * dx + dy * dy),
    GEOS's and NavSim's arithmetic."""
    d = xy[1:] - xy[:-1]
    return np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])


def arc_length_m(xy: FloatArray) -> FloatArray:
    """Cumulative arc length of ``[V, 2]`` vertices -> [V] [m] (``calculate_progress``, duplicates give 0 steps)."""
    return np.cumsum(np.concatenate([[0.0], segment_lengths(xy)]), dtype=np.float64)


def polyline_lengths(vertices: FloatArray, offsets: IntArray) -> FloatArray:
    """Length [m] of each polyline ``vertices[offsets[i] : offsets[i + 1]]`` (``[V, 2]``, ``offsets [N + 1]``) ->
    ``[N]``, as GEOS's ``LineString.length``: ``segment_lengths`` summed in order (``arc_length_m``'s last value,
    for every polyline at once); 0 below two vertices."""
    num = offsets.shape[0] - 1
    segments = np.maximum(np.diff(offsets), 1) - 1  # [N]
    if num <= 0 or not segments.any():
        return np.zeros(max(num, 0), dtype=np.float64)
    seg_len = segment_lengths(vertices)  # [V - 1]; rows across polylines are not read
    starts = offsets[:-1]
    table = np.zeros((num, int(segments.max())), dtype=np.float64)  # zero padding keeps the running sums
    rows = np.repeat(np.arange(num), segments)
    cols = np.arange(rows.shape[0]) - np.repeat(np.cumsum(segments) - segments, segments)
    table[rows, cols] = seg_len[starts[rows] + cols]
    return np.cumsum(table, axis=1)[:, -1]  # running sums, left to right like GEOS


def make_path(poses: FloatArray, unwrapped_heading: FloatArray | None = None) -> Path:
    """``PDMPath(discrete_path)`` of ``poses: [V, 3]``; ``unwrapped_heading: [V]`` ``np.unwrap`` of its headings
    when already known (a lateral offset keeps the centreline's headings)."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    unwrapped = poses.copy()
    unwrapped[:, 2] = np.unwrap(poses[:, 2], axis=0) if unwrapped_heading is None else unwrapped_heading
    progress = arc_length_m(poses[:, :2])
    line = shapely.linestrings(poses[:, :2])
    shapely.prepare(line)
    return Path(poses, unwrapped, progress, line)


def interpolate_poses(path: Path, distances_m: FloatArray, min_distance_m: float = 1e-5) -> FloatArray:
    """Poses at ``distances_m: [K]`` along the path -> [K, 3] (clipped to [1e-5, length], heading wrapped by
    atan2, NaN -> 0 as ``PDMPath.interpolate``)."""
    clipped = np.minimum(np.maximum(np.asarray(distances_m, dtype=np.float64), min_distance_m), path.length_m)
    out = linear_interpolate(path.progress_m, path.unwrapped, clipped)
    out[..., 2] = normalize_angle(out[..., 2])
    out[np.isnan(out)] = 0.0
    return out


@dataclass(frozen=True)
class PathStack:
    """``L`` paths padded to one vertex count: ``progress_m: [L, V]`` (padding = +inf), ``unwrapped: [L, V, 3]``,
    ``count: [L]`` vertices, ``length_m: [L]``."""

    progress_m: FloatArray
    unwrapped: FloatArray
    count: IntArray
    length_m: FloatArray


def stack_paths(paths: tuple[Path, ...]) -> PathStack:
    """Pad ``paths`` to one vertex count (the planner gathers each proposal row's path from it)."""
    v = max(p.progress_m.shape[0] for p in paths)
    progress = np.full((len(paths), v), np.inf)
    unwrapped = np.zeros((len(paths), v, 3))
    for k, p in enumerate(paths):
        progress[k, : p.progress_m.shape[0]] = p.progress_m
        unwrapped[k, : p.progress_m.shape[0]] = p.unwrapped
    return PathStack(progress, unwrapped, np.array([p.progress_m.shape[0] for p in paths], dtype=np.int64),
                     np.array([p.length_m for p in paths]))


def linear_interpolate(x: FloatArray, y: FloatArray, x_new: FloatArray) -> FloatArray:
    """``scipy.interpolate.interp1d(x, y, axis=0)`` (linear, sorted ``x: [V]``, ``y: [V, D]``) at ``x_new: [K]``
    within range -> [K, D], with scipy's exact arithmetic (searchsorted, slope x offset + low value)."""
    hi = np.minimum(np.maximum(np.searchsorted(x, x_new), 1), x.shape[0] - 1)
    lo = hi - 1
    x_lo = x[lo]
    y_lo = y[lo]
    slope = (y[hi] - y_lo) / (x[hi] - x_lo)[:, None]
    return slope * (x_new - x_lo)[:, None] + y_lo


#: Below this many points ``project`` hands the points to GEOS; from it on it runs the pruned numpy kernel.
_NUMPY_PROJECT_MIN_POINTS = 16
#: Margin of the candidate-segment test in ``project`` [m] (far above rounding at map coordinates).
_PROJECT_MARGIN_M = 1e-6


def project(path: Path, points: FloatArray) -> FloatArray:
    """Arc length of the nearest path point to each of ``points: [K, 2]`` -> [K] [m] (shapely ``project``).

    From a few points on, GEOS ``LengthIndexOfPoint`` is computed in numpy with the same arithmetic on the segments
    that can be nearest (distance to the nearest vertex bounds the answer from above; a segment whose nearer end is
    farther than that plus half its length cannot be nearer; ``project_many``). Same results as shapely, bit for bit.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] < _NUMPY_PROJECT_MIN_POINTS or path.poses.shape[0] < 2:
        return np.asarray(shapely.line_locate_point(path.line, shapely.points(pts)), dtype=np.float64)
    return project_many([path], [pts])[0]


def project_many(paths: Sequence[Path], points: Sequence[FloatArray]) -> list[FloatArray]:
    """``project`` of ``points[g]: [K_g, 2]`` onto ``paths[g]`` for every ``g`` -> ``[K_g]`` each [m]: per path the
    candidate segments (repeated points once), then GEOS's measure on the candidates of all paths in one pass
    (``project``'s numpy kernel, so the same values as shapely, bit for bit). Paths of fewer than 2 vertices go to
    ``project``."""
    out: list[FloatArray | None] = [None] * len(paths)
    groups, distinct, inverses, cand_point, cand_vertex = [], [], [], [], []
    vertex_start = point_start = 0
    for g, (path, pts) in enumerate(zip(paths, points)):
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        xy = path.poses[:, :2]
        if pts.shape[0] == 0 or xy.shape[0] < 2:
            out[g] = project(path, pts)
            continue
        unique, inverse = _distinct_points(pts)
        # Candidate (point, segment) pairs: the nearest vertex bounds the distance from above; a segment whose
        # nearer end is farther than that plus half its length cannot be nearer.
        gx = unique[:, 0, None] - xy[None, :, 0]
        gy = unique[:, 1, None] - xy[None, :, 1]
        vertex_dist = np.sqrt(gx * gx + gy * gy)  # [K, V]
        upper = vertex_dist.min(axis=1) + _PROJECT_MARGIN_M
        seg_len = np.diff(path.progress_m)  # only for the bound; the kernel uses GEOS's own segment length
        lower = np.minimum(vertex_dist[:, :-1], vertex_dist[:, 1:]) - seg_len / 2.0
        point_idx, seg_idx = np.nonzero(lower <= upper[:, None])  # row-major: segments ascending per point
        groups.append(g)
        distinct.append(unique)
        inverses.append(inverse + point_start)
        cand_point.append(point_idx + point_start)
        cand_vertex.append(seg_idx + vertex_start)
        point_start += unique.shape[0]
        vertex_start += xy.shape[0]
    if not groups:
        return out  # type: ignore[return-value]
    xy = np.concatenate([paths[g].poses[:, :2] for g in groups])
    progress = np.concatenate([paths[g].progress_m for g in groups])
    measured = _segment_measure(xy, progress, np.concatenate(distinct), np.concatenate(cand_point),
                                np.concatenate(cand_vertex))
    for g, inverse in zip(groups, inverses):
        out[g] = measured[inverse]
    return out  # type: ignore[return-value]


def _distinct_points(pts: FloatArray) -> tuple[FloatArray, IntArray]:
    """``pts [K, 2]`` -> (distinct points [D, 2], ``inverse [K]`` with pts = distinct[inverse]); repeated points
    (static objects in every occupancy map) are projected once."""
    if pts.shape[0] < 2:
        return pts, np.arange(pts.shape[0])
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    ordered = pts[order]
    first = np.ones(pts.shape[0], dtype=bool)
    first[1:] = (ordered[1:, 0] != ordered[:-1, 0]) | (ordered[1:, 1] != ordered[:-1, 1])
    inverse = np.empty(pts.shape[0], dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return ordered[first], inverse


def _segment_measure(xy: FloatArray, progress: FloatArray, pts: FloatArray, point_idx: IntArray,
                     seg_idx: IntArray) -> FloatArray:
    """GEOS ``LengthIndexOfPoint`` over candidate (point, segment ``seg_idx -> seg_idx + 1`` of ``xy``) pairs,
    point-major with segments ascending (every point has one): per point the measure [m] on its first segment of
    minimal distance (GEOS keeps the first strictly smaller one) -> ``[N]``."""
    ax, ay = xy[seg_idx, 0], xy[seg_idx, 1]
    bx, by = xy[seg_idx + 1, 0], xy[seg_idx + 1, 1]
    px, py = pts[point_idx, 0], pts[point_idx, 1]
    dx, dy = bx - ax, by - ay
    len2 = dx * dx + dy * dy
    qx, qy = px - ax, py - ay
    ex, ey = px - bx, py - by
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (qx * dx + qy * dy) / len2  # NaN on zero-length segments
        s = ((ay - py) * dx - (ax - px) * dy) / len2
    dist = np.where(r <= 0.0, np.sqrt(qx * qx + qy * qy),
                    np.where(r >= 1.0, np.sqrt(ex * ex + ey * ey), np.abs(s) * np.sqrt(len2)))
    dist = np.where((dx == 0.0) & (dy == 0.0), np.sqrt(qx * qx + qy * qy), dist)
    starts = np.flatnonzero(np.diff(point_idx, prepend=-1))
    best = np.minimum.reduceat(dist, starts)
    first = np.flatnonzero(dist == best[point_idx])
    first = first[np.diff(point_idx[first], prepend=-1) != 0]
    r_best = r[first]
    r_best = np.where((qx[first] == 0.0) & (qy[first] == 0.0), 0.0,
                      np.where((ex[first] == 0.0) & (ey[first] == 0.0), 1.0, r_best))
    start = progress[seg_idx[first]]
    length = np.sqrt(len2[first])
    return np.where(r_best <= 0.0, start, np.where(r_best <= 1.0, start + r_best * length, start + length))


def substring(path: Path, start_m: float, end_m: float) -> object:
    """``PDMPath.substring``: the vertices with start <= progress <= end, else shapely's exact sub-line."""
    start = float(np.clip(start_m, 0.0, path.length_m))
    end = float(np.clip(end_m, 0.0, path.length_m))
    inside = (start <= path.progress_m) & (path.progress_m <= end)
    if int(inside.sum()) > 1:
        return shapely.linestrings(path.poses[inside, :2])
    return shapely.ops.substring(path.line, start, end)


def lateral_paths(centerline: FloatArray, offsets_m: Sequence[float]) -> tuple[Path, ...]:
    """The centreline's ``Path`` followed by one per lateral offset (``offset_poses``), the unwrapped headings
    computed once for all (the offsets keep the headings)."""
    center = make_path(centerline)
    heading = center.unwrapped[:, 2]
    return (center,) + tuple(make_path(offset_poses(centerline, o), heading) for o in offsets_m)


def offset_poses(poses: FloatArray, offset_m: float) -> FloatArray:
    """``parallel_discrete_path``: every vertex moved ``offset_m`` along heading + pi/2 (positive = left)."""
    theta = poses[:, 2] + np.pi / 2
    out = poses.copy()
    out[:, 0] = poses[:, 0] + np.cos(theta) * offset_m
    out[:, 1] = poses[:, 1] + np.sin(theta) * offset_m
    return out
