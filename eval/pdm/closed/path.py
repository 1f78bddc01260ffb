"""NavSim's ``PDMPath`` as arrays: arc length, interpolation, projection, sub-lines and lateral offsets.

Sources: ``pdm_planner/utils/pdm_path.py`` (``PDMPath``), ``utils/pdm_geometry_utils.py``
(``parallel_discrete_path``, ``calculate_progress``, ``normalize_angle``).
"""

from __future__ import annotations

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


def arc_length_m(xy: FloatArray) -> FloatArray:
    """Cumulative arc length of ``[V, 2]`` vertices -> [V] [m] (``calculate_progress``, duplicates give 0 steps)."""
    d = np.diff(xy, axis=0)
    steps = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    return np.cumsum(np.append(0.0, steps), dtype=np.float64)


def make_path(poses: FloatArray) -> Path:
    """``PDMPath(discrete_path)`` of ``poses: [V, 3]``."""
    poses = np.ascontiguousarray(poses, dtype=np.float64)
    unwrapped = poses.copy()
    unwrapped[:, 2] = np.unwrap(poses[:, 2], axis=0)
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


def project(path: Path, points: FloatArray) -> FloatArray:
    """Arc length of the nearest path point to each of ``points: [K, 2]`` -> [K] [m] (shapely ``project``)."""
    return np.asarray(shapely.line_locate_point(path.line, shapely.points(points)), dtype=np.float64)


def substring(path: Path, start_m: float, end_m: float) -> object:
    """``PDMPath.substring``: the vertices with start <= progress <= end, else shapely's exact sub-line."""
    start = float(np.clip(start_m, 0.0, path.length_m))
    end = float(np.clip(end_m, 0.0, path.length_m))
    inside = (start <= path.progress_m) & (path.progress_m <= end)
    if int(inside.sum()) > 1:
        return shapely.linestrings(path.poses[inside, :2])
    return shapely.ops.substring(path.line, start, end)


def offset_poses(poses: FloatArray, offset_m: float) -> FloatArray:
    """``parallel_discrete_path``: every vertex moved ``offset_m`` along heading + pi/2 (positive = left)."""
    theta = poses[:, 2] + np.pi / 2
    out = poses.copy()
    out[:, 0] = poses[:, 0] + np.cos(theta) * offset_m
    out[:, 1] = poses[:, 1] + np.sin(theta) * offset_m
    return out
