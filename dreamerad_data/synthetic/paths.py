"""Ego paths that leave the road's reference line (turns through junction connectors) and the change of road frame
that lets the lane follower see the traffic along such a path.

A path is itself a ``ReferenceLine`` whose parallel at the ego lane's offset ``d`` is the driven lane centre: it
shares the road line's pieces up to the turn start (so road and path ``s`` agree on the approach), then an arc of
the reference radius that puts the parallel on the connector's quarter circle, then a straight exit.
Shapes: ``[N]`` points, ``[A, T]`` objects x frames, ``[P]`` line pieces.
"""

from __future__ import annotations

import math

import numpy as np

from dreamerad_data.synthetic.geometry import ReferenceLine, curvature_at, line_poses, reference_line
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from eval.pdm.inputs import FloatArray


def piece_lengths_m(line: ReferenceLine) -> FloatArray:
    """Length of each piece of ``line``: [P] [m]."""
    return np.diff(np.append(line.start_s_m, line.length_m))


#: Curvature steps of a turn's entry (and, mirrored, exit) transition, as fractions of its core curvature: drivers
#: wind the steering in and out instead of jumping onto the quarter circle.
TRANSITION_STEPS: tuple[float, ...] = (0.25, 0.5, 0.75)


def turn_pieces(extent_m: float, side: float, transition_share: float) -> tuple[list[float], list[float]]:
    """Lengths [m] and curvatures [1/m] of a symmetric 90-degree turn (stepped transitions around a core arc,
    ``transition_share`` of the angle in each transition) whose start-to-end offsets along and across are both
    ``extent_m``, as a quarter circle of that radius has."""
    steps = np.asarray(TRANSITION_STEPS)
    angle = math.pi / 2.0
    # Unit core curvature: each step of the transition turns an equal share of its angle.
    step_length = transition_share * angle / steps.sum()
    core_length = (1.0 - 2.0 * transition_share) * angle
    curvatures = [*steps.tolist(), 1.0, *steps[::-1].tolist()]
    lengths = [step_length] * steps.shape[0] + [core_length] + [step_length] * steps.shape[0]
    unit_extent = float(line_poses(reference_line(lengths, curvatures), np.array([sum(lengths)]))[0, 0])
    scale = extent_m / unit_extent
    return [length * scale for length in lengths], [side * k / scale for k in curvatures]


def turn_path_line(
    road_line: ReferenceLine,
    turn_start_s_m: float,
    lane_offset_m: float,
    lane_radius_m: float,
    side: float,
    exit_m: float,
    transition_share: float = 0.0,
) -> ReferenceLine:
    """The road line up to ``turn_start_s_m``, a 90-degree turn (``side`` +1 left, -1 right) whose parallel at
    ``lane_offset_m`` starts and ends where a quarter circle of radius ``lane_radius_m`` would (with stepped
    transitions carrying ``transition_share`` of the angle each), then ``exit_m`` straight.

    The transitions are laid out on the lane parallel (the path the ego drives), not on the reference line: a
    parallel ``d`` inside a reference piece of curvature ``k`` has curvature ``k / (1 - k d)``, so stepping the
    reference line's curvature would make the lane's core arc far tighter than the design wherever ``|d|`` is
    large (the curb lane of a wide road turning right)."""
    reference_radius = lane_radius_m + side * lane_offset_m
    if reference_radius <= 0.0:
        raise ValueError(f"turn radius {lane_radius_m} m is too tight for lane offset {lane_offset_m} m")
    keep = line_pieces_before(road_line, turn_start_s_m)
    lengths = piece_lengths_m(road_line)[:keep].copy()
    lengths[-1] = turn_start_s_m - road_line.start_s_m[keep - 1]
    curvatures = road_line.curvature_1pm[:keep]
    if transition_share > 0.0:
        lane_lengths, lane_curvatures = turn_pieces(lane_radius_m, side, transition_share)
        # A lane piece of length l and curvature c lies on a reference piece of curvature c / (1 + c d), length
        # l (1 + c d).
        stretch = [1.0 + c * lane_offset_m for c in lane_curvatures]
        if min(stretch) <= 0.0:
            raise ValueError(f"turn radius {lane_radius_m} m is too tight for lane offset {lane_offset_m} m")
        turn_lengths = [length * f for length, f in zip(lane_lengths, stretch)]
        turn_curvatures = [c / f for c, f in zip(lane_curvatures, stretch)]
    else:
        turn_lengths, turn_curvatures = [reference_radius * math.pi / 2.0], [side / reference_radius]
    return reference_line([*lengths.tolist(), *turn_lengths, exit_m], [*curvatures.tolist(), *turn_curvatures, 0.0])


def line_pieces_before(line: ReferenceLine, s_m: float) -> int:
    """Number of pieces that start before ``s_m`` (at least 1)."""
    return max(1, int(np.searchsorted(line.start_s_m, s_m, side="left")))


def project_to_line(line: ReferenceLine, xy: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Local points ``[N, 2]`` -> (s [N], d [N]) on ``line``: the nearest piece whose span holds the foot point
    (the first piece extends backwards, the last forwards)."""
    lengths = piece_lengths_m(line)
    num = lengths.shape[0]
    best_s = np.full(xy.shape[0], np.nan)
    best_d = np.full(xy.shape[0], np.inf)
    for p in range(num):
        x0, y0, h0 = line.start_pose[p]
        k = float(line.curvature_1pm[p])
        tx, ty = math.cos(h0), math.sin(h0)
        rx, ry = xy[:, 0] - x0, xy[:, 1] - y0
        if k == 0.0:
            u = rx * tx + ry * ty
            d = -rx * ty + ry * tx
        else:
            cx, cy = -ty / k, tx / k  # centre relative to the piece start
            qx, qy = rx - cx, ry - cy
            r = np.hypot(qx, qy)
            sign = 1.0 if k > 0 else -1.0
            nx, ny = -sign * qx / r, -sign * qy / r  # left normal of the foot point
            heading = np.arctan2(-nx, ny)
            u = np.angle(np.exp(1j * (heading - h0))) / k
            d = 1.0 / k - sign * r
        low = -np.inf if p == 0 else 0.0
        high = np.inf if p == num - 1 else lengths[p]
        ok = (u >= low - 1e-9) & (u <= high + 1e-9) & (np.abs(d) < np.abs(best_d))
        best_s = np.where(ok, line.start_s_m[p] + u, best_s)
        best_d = np.where(ok, d, best_d)
    # Points in no span (outside a corner between pieces): the nearest piece end.
    missing = ~np.isfinite(best_d)
    if np.any(missing):
        ends = np.append(line.start_s_m, line.length_m)
        poses = line_poses(line, ends)
        dist = np.hypot(xy[missing, None, 0] - poses[None, :, 0], xy[missing, None, 1] - poses[None, :, 1])
        nearest = np.argmin(dist, axis=1)
        pose = poses[nearest]
        best_s[missing] = ends[nearest]
        rx, ry = xy[missing, 0] - pose[:, 0], xy[missing, 1] - pose[:, 1]
        best_d[missing] = -rx * np.sin(pose[:, 2]) + ry * np.cos(pose[:, 2])
    return best_s, best_d


def reframe_tracks(tracks: RoadFrameTracks, road_line: ReferenceLine, path_line: ReferenceLine) -> RoadFrameTracks:
    """Road-frame tracks of ``road_line`` expressed in the road frame of ``path_line`` (positions, rates and
    headings; sizes, types and validity unchanged)."""
    a, t = tracks.s_m.shape
    if not a:
        return tracks
    poses = line_poses(road_line, tracks.s_m)
    theta = poses[..., 2]
    tx, ty = np.cos(theta), np.sin(theta)
    x = poses[..., 0] - tracks.d_m * ty
    y = poses[..., 1] + tracks.d_m * tx
    along = (1.0 - curvature_at(road_line, tracks.s_m) * tracks.d_m) * tracks.ds_dt_mps
    vx = along * tx - tracks.dd_dt_mps * ty
    vy = along * ty + tracks.dd_dt_mps * tx
    s, d = project_to_line(path_line, np.stack([x.ravel(), y.ravel()], axis=1))
    s, d = s.reshape(a, t), d.reshape(a, t)
    path_theta = line_poses(path_line, s)[..., 2]
    px, py = np.cos(path_theta), np.sin(path_theta)
    k = curvature_at(path_line, s)
    return RoadFrameTracks(
        s_m=s,
        d_m=d,
        ds_dt_mps=(vx * px + vy * py) / (1.0 - k * d),
        dd_dt_mps=-vx * py + vy * px,
        rel_heading_rad=np.angle(np.exp(1j * (theta + tracks.rel_heading_rad - path_theta))),
        size_m=tracks.size_m,
        types=tracks.types,
        roles=tracks.roles,
        valid=tracks.valid,
    )
