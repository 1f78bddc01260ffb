"""Reference lines of piecewise-constant curvature, the road frame (``s`` along the line, ``d`` to its left) and the
placement of the local scene into the global frame. Shapes: ``[...]`` any, ``[S]`` samples, ``[D]`` offsets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from eval.pdm.inputs import FloatArray


@dataclass(frozen=True)
class ReferenceLine:
    """Starts at the local origin heading +x. ``start_s_m: [P]`` piece starts (first 0), ``curvature_1pm: [P]``
    (positive = left), ``start_pose: [P, 3]`` (x, y, heading) of each piece, ``length_m`` total."""

    start_s_m: FloatArray
    curvature_1pm: FloatArray
    start_pose: FloatArray
    length_m: float


def reference_line(lengths_m: Sequence[float], curvatures_1pm: Sequence[float]) -> ReferenceLine:
    """Chain pieces of given length [m] and constant curvature [1/m] into one line."""
    lengths = np.asarray(lengths_m, dtype=np.float64)
    curvatures = np.asarray(curvatures_1pm, dtype=np.float64)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    poses = np.zeros((lengths.shape[0], 3))
    for p in range(1, lengths.shape[0]):
        poses[p] = _advance(poses[p - 1], lengths[p - 1], curvatures[p - 1])
    return ReferenceLine(starts, curvatures, poses, float(lengths.sum()))


def _advance(pose: FloatArray, u: FloatArray, curvature: FloatArray) -> FloatArray:
    """Pose after arc length ``u`` at constant curvature from ``pose [..., 3]`` -> [..., 3] (exact chord form)."""
    half = np.asarray(0.5 * curvature * u)
    sinc = np.divide(np.sin(half), half, out=np.ones_like(half), where=half != 0.0)
    chord = u * sinc
    direction = pose[..., 2] + half
    out = np.empty(np.shape(direction) + (3,))
    out[..., 0] = pose[..., 0] + chord * np.cos(direction)
    out[..., 1] = pose[..., 1] + chord * np.sin(direction)
    out[..., 2] = pose[..., 2] + 2.0 * half
    return out


def _piece(line: ReferenceLine, s: FloatArray) -> np.ndarray:
    """Index of the piece holding each ``s`` (first / last piece extrapolated): [...] int."""
    return np.searchsorted(line.start_s_m[1:], s, side="right")


def line_poses(line: ReferenceLine, s: FloatArray) -> FloatArray:
    """Reference-line poses at arc lengths ``s [...]`` -> [..., 3] (x, y, unwrapped heading), local frame."""
    p = _piece(line, s)
    return _advance(line.start_pose[p], s - line.start_s_m[p], line.curvature_1pm[p])


def curvature_at(line: ReferenceLine, s: FloatArray) -> FloatArray:
    """Reference-line curvature at ``s [...]`` -> [...] [1/m]."""
    return line.curvature_1pm[_piece(line, s)]


def heading_at(line: ReferenceLine, s: FloatArray) -> FloatArray:
    """Unwrapped reference-line heading at ``s [...]`` -> [...] [rad] (0 at s = 0)."""
    p = _piece(line, s)
    return line.start_pose[p, 2] + line.curvature_1pm[p] * (s - line.start_s_m[p])


def road_points(line: ReferenceLine, s: FloatArray, d: FloatArray) -> FloatArray:
    """Points at arc lengths ``s [S]`` and left offsets ``d [D]`` -> [D, S, 2]; one pose per ``s`` serves all offsets."""
    poses = line_poses(line, s)
    nx, ny = -np.sin(poses[:, 2]), np.cos(poses[:, 2])
    d = np.asarray(d, dtype=np.float64)[:, None]
    out = np.empty((d.shape[0], poses.shape[0], 2))
    out[..., 0] = poses[:, 0] + d * nx
    out[..., 1] = poses[:, 1] + d * ny
    return out


def road_point_pairs(line: ReferenceLine, s: FloatArray, d: FloatArray) -> FloatArray:
    """Points at paired ``s [...]`` and ``d [...]`` -> [..., 2]."""
    poses = line_poses(line, s)
    out = np.empty(poses.shape[:-1] + (2,))
    out[..., 0] = poses[..., 0] - d * np.sin(poses[..., 2])
    out[..., 1] = poses[..., 1] + d * np.cos(poses[..., 2])
    return out


def lane_length(line: ReferenceLine, s: FloatArray, d: float) -> FloatArray:
    """Arc length along the parallel at offset ``d`` up to ``s [...]`` -> [...] [m] (``s - d * heading(s)``)."""
    return s - d * heading_at(line, s)


def s_at_lane_length(line: ReferenceLine, ell: FloatArray, d: FloatArray) -> FloatArray:
    """Inverse of :func:`lane_length` (exact, extrapolated past both ends): ``ell [...]``, ``d`` broadcastable ->
    ``s [...]``. Within piece p, ``ell = s - d (h_p + k_p (s - s_p))`` is linear in s."""
    ell = np.asarray(ell, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    starts, k, h = line.start_s_m, line.curvature_1pm, line.start_pose[:, 2]
    ell_starts = starts - d[..., None] * h  # [..., P]
    piece = np.sum(ell[..., None] >= ell_starts[..., 1:], axis=-1)
    s_p, k_p, h_p = starts[piece], k[piece], h[piece]
    return (ell + d * (h_p - k_p * s_p)) / (1.0 - d * k_p)


def wrap_heading(angle: FloatArray) -> FloatArray:
    """Radians -> (-pi, pi] via atan2: [...] -> [...]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


@dataclass(frozen=True)
class Placement:
    """Transform local -> global: mirror ``y`` if ``mirrored`` (right-hand traffic becomes left-hand), rotate by
    ``rotation_rad`` about the local origin, then add ``origin_xy_m``."""

    rotation_rad: float
    origin_x_m: float
    origin_y_m: float
    mirrored: bool = False

    @property
    def handedness(self) -> float:
        """+1, or -1 when mirrored (the sign of every left/right quantity: curvature, yaw rate, steering)."""
        return -1.0 if self.mirrored else 1.0

    def points(self, xy: FloatArray) -> FloatArray:
        """Local points ``[..., 2]`` -> global [..., 2] (elementwise, so equal inputs give bit-equal outputs)."""
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        x, y = xy[..., 0], xy[..., 1] * self.handedness
        out = np.empty(xy.shape)
        out[..., 0] = (c * x - s * y) + self.origin_x_m
        out[..., 1] = (s * x + c * y) + self.origin_y_m
        return out

    def vectors(self, vxy: FloatArray) -> FloatArray:
        """Local vectors ``[..., 2]`` -> global [..., 2] (rotation only)."""
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        x, y = vxy[..., 0], vxy[..., 1] * self.handedness
        out = np.empty(vxy.shape)
        out[..., 0] = c * x - s * y
        out[..., 1] = s * x + c * y
        return out

    def headings(self, heading: FloatArray) -> FloatArray:
        """Local headings ``[...]`` -> global, wrapped to (-pi, pi]."""
        return wrap_heading(self.handedness * heading + self.rotation_rad)


def polyline_headings(xy: FloatArray, offsets: np.ndarray) -> FloatArray:
    """nuPlan ``compute_linestring_heading`` for each polyline ``xy[offsets[i]:offsets[i+1]]`` (>= 2 vertices):
    direction to the next vertex, the last repeating the previous. ``xy: [V, 2]``, ``offsets: [N+1]`` -> [V]."""
    delta = np.diff(xy, axis=0)
    heading = np.empty(xy.shape[0])
    heading[:-1] = np.arctan2(delta[:, 1], delta[:, 0])
    last = offsets[1:] - 1
    heading[last] = heading[last - 1]
    return heading
