"""PDM-Closed's proposals: IDM unrolled along each path with the leader taken from the planner's observation.

Sources: ``pdm_planner/proposal/pdm_generator.py`` (``PDMGenerator``), ``proposal/batch_idm_policy.py``
(``BatchIDMPolicy``; here ``eval.pdm.idm``), ``proposal/pdm_proposal.py`` (proposal order lateral x longitudinal).
Shape letters: ``P`` proposals (= paths x policies), ``T`` steps incl. t = 0 (51 for the 5 s trajectory).
NavSim's quirks are kept: the leader is searched at even steps only (step 1 copies the zero row of step 0); within a
path and step the 5 policies share one leader buffer, so a field a proposal does not write keeps the previous
proposal's value; the corridor is built once per path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.observation import Observation
from eval.pdm.closed.path import (
    Path,
    PathStack,
    interpolate_poses,
    project,
    stack_paths,
    substring,
)
from eval.pdm.frames import normalize_angle
from eval.pdm.geometry import ObjectArray
from eval.pdm.idm import idm_step
from eval.pdm.inputs import FloatArray, IntArray, VehicleParameters

#: Leader array columns (NavSim ``LeadingAgentIndex``): progress [m], velocity [m/s], rear length [m].
LEAD_PROGRESS, LEAD_VELOCITY, LEAD_LENGTH_REAR = 0, 1, 2


@dataclass(frozen=True)
class Unrolled:
    """IDM unrolling of ``P`` proposals: ``poses: [P, T, 3]`` path poses, ``idm: [P, T, 2]`` (progress [m],
    velocity [m/s]), ``lead: [P, T, 3]`` leader arrays; ``lateral_idx, longitudinal_idx: [P]``; ``targets_mps: [K]``;
    rows beyond the proposal horizon stay 0 until ``extend_chosen`` fills them for one proposal."""

    poses: FloatArray
    idm: FloatArray
    lead: FloatArray
    lateral_idx: IntArray
    longitudinal_idx: IntArray
    targets_mps: FloatArray


@dataclass(frozen=True)
class _Context:
    """Per-scene pieces the leader search reads (paths, corridors, observation, vehicle)."""

    paths: tuple[Path, ...]
    corridors: tuple[object, ...]
    table: CorridorTable
    stack: PathStack
    observation: Observation
    vehicle: VehicleParameters
    config: ClosedConfig


def proposal_indices(num_paths: int, num_policies: int) -> tuple[IntArray, IntArray]:
    """``PDMProposalManager`` order: proposal ``l * K + k`` -> (lateral idx [P], longitudinal idx [P])."""
    lateral = np.repeat(np.arange(num_paths), num_policies)
    longitudinal = np.tile(np.arange(num_policies), num_paths)
    return lateral.astype(np.int64), longitudinal.astype(np.int64)


def driving_corridor(path: Path, start_m: float, max_target_mps: float, vehicle: VehicleParameters,
                     config: ClosedConfig) -> object:
    """``_get_driving_corridor``: the path from ``start_m`` over max target speed x 5 s, buffered by half the ego
    width with square caps."""
    end_m = start_m + abs(max_target_mps) * config.trajectory_num_poses * config.interval_s
    return shapely.buffer(substring(path, start_m, end_m), vehicle.width_m / 2, cap_style="square")


@dataclass(frozen=True)
class CorridorTable:
    """Objects in the paths' corridors per occupancy map, found once per scene: ``cols[m]`` observation columns in
    any corridor of map ``m`` (collided ones removed, ascending) and ``progress[m]: [L, len(cols[m])]`` their
    centroids' arc length along each path [m], -inf where the object is not in that path's corridor (never ahead)."""

    cols: tuple[IntArray, ...]
    progress: tuple[FloatArray, ...]


def corridor_table(paths: tuple[Path, ...], corridors: tuple[object, ...], observation: Observation,
                   node_capacity: int) -> CorridorTable:
    """One STRtree over every occupancy map's polygons, queried with the corridors; centroids projected per path."""
    obs = observation
    num_maps, num_cols = obs.polygons.shape
    num_l = len(paths)
    if num_cols == 0:
        return CorridorTable(tuple(np.zeros(0, dtype=np.int64) for _ in range(num_maps)),
                             tuple(np.zeros((num_l, 0)) for _ in range(num_maps)))
    flat = obs.polygons.reshape(-1)
    tree = shapely.STRtree(flat, node_capacity=node_capacity)
    pairs = np.asarray(tree.query(np.asarray(corridors, dtype=object), predicate="intersects"), dtype=np.int64)
    pairs = pairs[:, ~obs.collided[pairs[1] % num_cols]]
    union = np.unique(pairs[1])  # flat indices, map-major then column
    progress = np.full((num_l, union.size), -np.inf)
    centroids = shapely.get_coordinates(shapely.centroid(flat[union])) if union.size else np.zeros((0, 2))
    for lateral, path in enumerate(paths):
        mine = np.isin(union, pairs[1, pairs[0] == lateral])
        if mine.any():
            progress[lateral, mine] = project(path, centroids[mine])
    bounds = np.searchsorted(union // num_cols, np.arange(num_maps + 1))
    spans = [slice(bounds[m], bounds[m + 1]) for m in range(num_maps)]
    return CorridorTable(tuple(union[span] % num_cols for span in spans), tuple(progress[:, span] for span in spans))


@dataclass(frozen=True)
class _Rows:
    """Per-call constants of the proposals being unrolled (hoisted out of the step loop): ``rows`` a slice of the
    proposal axis, ``lateral: [R]`` path index, ``targets_mps: [R]``, the rows' padded path arrays
    ``progress_m: [R, V]`` / ``unwrapped: [R, V, 3]`` / ``last: [R]`` (vertex count - 1) / ``length_m: [R]``,
    ``flat_offset: [R]`` (row start in the flattened ``[R * V]`` path arrays), ``slope_flat: [R * V, 3]`` the
    interpolation slope of the segment starting at each vertex (``interp1d``'s ``(y_hi - y_lo) / (x_hi - x_lo)``,
    computed once instead of per step), and ``arange: [R]``."""

    rows: slice
    lateral: IntArray
    lateral_list: list[int]
    targets_mps: FloatArray
    progress_m: FloatArray
    unwrapped: FloatArray
    last: IntArray
    length_m: FloatArray
    arange: IntArray
    progress_flat: FloatArray
    unwrapped_flat: FloatArray
    flat_offset: IntArray
    slope_flat: FloatArray


def _rows(ctx: _Context, u: Unrolled, start: int, stop: int) -> _Rows:
    """The constants of proposals ``start:stop`` for ``_step``."""
    lateral = u.lateral_idx[start:stop]
    stack = ctx.stack
    progress = stack.progress_m[lateral]
    unwrapped = stack.unwrapped[lateral]
    num_v = progress.shape[1]
    slope = np.zeros_like(unwrapped)
    if num_v > 1:
        with np.errstate(invalid="ignore", divide="ignore"):  # padding (inf - inf) and repeated vertices
            slope[:, :-1] = (unwrapped[:, 1:] - unwrapped[:, :-1]) / (progress[:, 1:] - progress[:, :-1])[..., None]
    return _Rows(slice(start, stop), lateral, lateral.tolist(), u.targets_mps[u.longitudinal_idx[start:stop]],
                 progress, unwrapped, stack.count[lateral] - 1, stack.length_m[lateral], np.arange(stop - start),
                 progress.reshape(-1), unwrapped.reshape(-1, 3), np.arange(stop - start) * num_v,
                 slope.reshape(-1, 3))


def _navsim_first(ctx: _Context, lateral: int, m: int, tied_cols: IntArray) -> int:
    """Among equally near objects, the one NavSim meets first: order of the STRtree of map ``m`` alone."""
    tree = shapely.STRtree(ctx.observation.polygons[m], node_capacity=ctx.config.strtree_node_capacity)
    order = np.asarray(tree.query(ctx.corridors[lateral], predicate="intersects"), dtype=np.int64).tolist()
    return min(tied_cols.tolist(), key=order.index)


def _ego_footprints(poses: FloatArray, vehicle: VehicleParameters) -> ObjectArray:
    """Ego polygons at rear-axle ``poses: [R, 3]`` -> [R] (ring FL, RL, RR, FR, FL; the arithmetic of
    ``ego_coords`` + ``polygons_from_corners``, corners broadcast in one expression)."""
    headings = poses[:, 2]
    r2c = vehicle.rear_axle_to_center_m
    cos_h, sin_h = np.cos(headings)[:, None], np.sin(headings)[:, None]
    cos_l, sin_l = np.cos(headings + np.pi / 2.0)[:, None], np.sin(headings + np.pi / 2.0)[:, None]
    half_length, half_width = vehicle.length_m / 2.0, vehicle.width_m / 2.0
    lon = np.array([half_length, -half_length, -half_length, half_length, half_length])
    lat = np.array([half_width, half_width, -half_width, -half_width, half_width])
    ring = np.empty((poses.shape[0], 5, 2))
    ring[..., 0] = (poses[:, 0] + r2c * cos_h[:, 0])[:, None] + ((lat * cos_l) + (lon * cos_h))
    ring[..., 1] = (poses[:, 1] + r2c * sin_h[:, 0])[:, None] + ((lat * sin_l) + (lon * sin_h))
    return shapely.polygons(ring)


def _update_leaders(ctx: _Context, u: Unrolled, r: _Rows, time_idx: int) -> None:
    """``_update_leading_agents`` at step ``time_idx`` for proposals ``r.rows`` (in place); rows sharing a path
    share one leader buffer, visited in proposal order."""
    rows = r.rows
    if time_idx % ctx.config.leading_agent_update_rate != 0:
        u.lead[rows, time_idx] = u.lead[rows, time_idx - 1]
        return
    obs = ctx.observation
    m = obs.map_index(time_idx)
    cols = ctx.table.cols[m]
    current = u.idm[rows, time_idx - 1, 0]
    num = r.arange.shape[0]
    has_ahead_list = [False] * num
    reached = current.tolist()
    velocity_list = [0.0] * num
    object_list = [False] * num
    if cols.size:
        # Objects in the row's corridor whose centroid projects ahead of it; the nearest by polygon distance.
        ahead = ctx.table.progress[m][r.lateral] > current[:, None]  # -inf (other corridor) -> False
        has_ahead = ahead.any(axis=1)
        if has_ahead.any():
            poses = u.poses[rows, time_idx - 1]
            pair_row, pair_col = np.nonzero(ahead)  # distances only where an object is ahead (the rest are masked)
            ego_polys = _ego_footprints(poses, ctx.vehicle)
            masked = np.full(ahead.shape, np.inf)
            masked[pair_row, pair_col] = shapely.distance(ego_polys[pair_row], obs.polygons[m][cols[pair_col]])
            j = np.argmin(masked, axis=1)
            nearest_dist = masked[r.arange, j]
            nearest_col = cols[j]
            for k in np.flatnonzero(has_ahead & ((masked == nearest_dist[:, None]).sum(axis=1) > 1)):
                nearest_col[k] = _navsim_first(ctx, r.lateral_list[k], m, cols[masked[k] == nearest_dist[k]])
            is_object = has_ahead & (nearest_col < obs.agent_rows.shape[0])
            if is_object.any():
                col = np.where(is_object, nearest_col, 0)
                rel = normalize_angle(obs.headings[col] - poses[:, 2])
                velocity_list = np.where(obs.is_agent_class[col], np.cos(rel) * obs.speed_mps[col], 0.0).tolist()
            has_ahead_list = has_ahead.tolist()
            object_list = is_object.tolist()
            reached = (current + nearest_dist).tolist()  # inf where nothing is ahead (not read)
    # One buffer per path and step, written proposal by proposal (fields not written carry over).
    half_length = ctx.vehicle.length_m / 2
    lengths = ctx.stack.length_m.tolist()
    buffers = []
    previous_lateral = -1
    progress_b = velocity_b = rear_b = 0.0
    for lat, ahead_k, object_k, reached_k, velocity_k in zip(r.lateral_list, has_ahead_list, object_list, reached,
                                                             velocity_list):
        if lat != previous_lateral:
            progress_b = velocity_b = rear_b = 0.0
            previous_lateral = lat
        if ahead_k:
            progress_b = reached_k
            if object_k:
                velocity_b = velocity_k
        else:
            progress_b, rear_b = lengths[lat], half_length
        buffers.append((progress_b, velocity_b, rear_b))
    u.lead[rows, time_idx] = buffers


def _interpolate_rows(r: _Rows, distances_m: FloatArray, min_distance_m: float) -> FloatArray:
    """``interpolate_poses`` of each row's path at ``distances_m: [R]`` or ``[R, K]`` -> [R, 3] or [R, K, 3] (same
    arithmetic: the insertion index is the count of vertices with smaller progress, the slope ``interp1d``'s; the
    rows' path arrays are gathered once per unrolling)."""
    batch = distances_m.ndim == 2
    length, last, offset = (r.length_m[:, None], r.last[:, None], r.flat_offset[:, None]) if batch else (
        r.length_m, r.last, r.flat_offset)
    progress = r.progress_m[:, None, :] if batch else r.progress_m
    clipped = np.minimum(np.maximum(distances_m, min_distance_m), length)
    hi = np.minimum(np.maximum((progress < clipped[..., None]).sum(axis=-1), 1), last) + offset
    lo = hi - 1
    x_lo = r.progress_flat[lo]
    out = r.slope_flat[lo] * (clipped - x_lo)[..., None] + r.unwrapped_flat[lo]
    out[..., 2] = normalize_angle(out[..., 2])
    nan = np.isnan(out)
    if nan.any():
        out[nan] = 0.0
    return out


def _step(ctx: _Context, u: Unrolled, r: _Rows, time_idx: int, with_pose: bool) -> None:
    """Leader, IDM and (``with_pose``) pose update of proposals ``r.rows`` at ``time_idx`` (all paths at once)."""
    _update_leaders(ctx, u, r, time_idx)
    prev = u.idm[r.rows, time_idx - 1]
    lead = u.lead[r.rows, time_idx]
    x, v = idm_step(prev[:, 0], prev[:, 1], lead[:, LEAD_PROGRESS], lead[:, LEAD_VELOCITY], lead[:, LEAD_LENGTH_REAR],
                    r.targets_mps, ctx.config.interval_s, ctx.config.idm)
    u.idm[r.rows, time_idx, 0] = x
    u.idm[r.rows, time_idx, 1] = v
    if with_pose:
        u.poses[r.rows, time_idx] = _interpolate_rows(r, x, ctx.config.path_min_distance_m)


def _unroll(ctx: _Context, u: Unrolled, r: _Rows, first: int, last: int) -> None:
    """Steps ``first ... last`` of proposals ``r.rows``. Only the leader search reads poses (of the step before a
    search step), so only those are interpolated inside the loop; the others follow in one batch at the end."""
    rate = ctx.config.leading_agent_update_rate
    deferred = []
    for time_idx in range(first, last + 1):
        with_pose = time_idx < last and (time_idx + 1) % rate == 0
        _step(ctx, u, r, time_idx, with_pose)
        if not with_pose:
            deferred.append(time_idx)
    if deferred:
        u.poses[r.rows, deferred] = _interpolate_rows(r, u.idm[r.rows][:, deferred, 0], ctx.config.path_min_distance_m)


def generate_proposals(
    paths: tuple[Path, ...],
    initial_state: FloatArray,
    targets_mps: FloatArray,
    observation: Observation,
    vehicle: VehicleParameters,
    config: ClosedConfig,
) -> tuple[Unrolled, _Context]:
    """``PDMGenerator.generate_proposals``: every policy on every path over the proposal horizon.

    ``initial_state: [11]`` rear axle; ``targets_mps: [K]``. Returns the unrolled arrays (``T`` = trajectory
    steps + 1, filled up to the proposal horizon) and the context ``extend_chosen`` continues with.
    """
    num_k = targets_mps.shape[0]
    lateral, longitudinal = proposal_indices(len(paths), num_k)
    num_p, num_t = lateral.shape[0], config.trajectory_num_poses + 1
    u = Unrolled(np.zeros((num_p, num_t, 3)), np.zeros((num_p, num_t, 2)), np.zeros((num_p, num_t, 3)),
                 lateral, longitudinal, np.asarray(targets_mps, dtype=np.float64))
    corridors = []
    max_target = float(np.max(targets_mps))
    for l_idx, path in enumerate(paths):
        rows = np.flatnonzero(lateral == l_idx)
        progress0 = float(project(path, initial_state[None, :2])[0])
        u.idm[rows, 0, 0] = progress0
        u.idm[rows, 0, 1] = initial_state[3]
        u.poses[rows, 0] = interpolate_poses(path, np.array([progress0]), config.path_min_distance_m)[0]
        corridors.append(driving_corridor(path, progress0, max_target, vehicle, config))
    table = corridor_table(tuple(paths), tuple(corridors), observation, config.strtree_node_capacity)
    ctx = _Context(tuple(paths), tuple(corridors), table, stack_paths(tuple(paths)), observation, vehicle, config)
    _unroll(ctx, u, _rows(ctx, u, 0, num_p), 1, config.proposal_num_poses)
    return u, ctx


def extend_chosen(u: Unrolled, ctx: _Context, chosen: int) -> None:
    """``PDMGenerator.generate_trajectory``: unroll proposal ``chosen`` alone to the trajectory horizon (in place)."""
    config = ctx.config
    _unroll(ctx, u, _rows(ctx, u, chosen, chosen + 1), config.proposal_num_poses + 1, config.trajectory_num_poses)
