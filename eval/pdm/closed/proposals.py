"""PDM-Closed's proposals: IDM unrolled along each path with the leader taken from the planner's observation.

Sources: ``pdm_planner/proposal/pdm_generator.py`` (``PDMGenerator``), ``proposal/batch_idm_policy.py``
(``BatchIDMPolicy``; here ``eval.pdm.idm``), ``proposal/pdm_proposal.py`` (proposal order lateral x longitudinal).
Shape letters: ``P`` proposals (= paths x policies), ``T`` steps incl. t = 0 (51 for the 5 s trajectory).
NavSim's quirks are kept: the leader is searched at even steps only (step 1 copies the zero row of step 0); within a
path and step the 5 policies share one leader buffer, so a field a proposal does not write keeps the previous
proposal's value; the corridor is built once per path.

The unrolling runs over a ``ProposalBatch`` of one or many scenes (``R`` rows in scene order): every step is the
same row-wise arithmetic, so one batch of many scenes gives each scene's numbers bit for bit and pays the per-call
cost of numpy and shapely once per step instead of once per scene and step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.observation import Observation
from eval.pdm.closed.path import (
    Path,
    PathStack,
    interpolate_poses,
    project_many,
    stack_paths,
    substring,
)
from eval.pdm.frames import normalize_angle
from eval.pdm.geometry import ObjectArray
from eval.pdm.idm import idm_step
from eval.pdm.inputs import BoolArray, FloatArray, IntArray, VehicleParameters

#: Leader array columns (NavSim ``LeadingAgentIndex``): progress [m], velocity [m/s], rear length [m].
LEAD_PROGRESS, LEAD_VELOCITY, LEAD_LENGTH_REAR = 0, 1, 2


@dataclass(frozen=True)
class Unrolled:
    """IDM unrolling of ``P`` proposals: ``poses: [P, T, 3]`` path poses, ``idm: [P, T, 2]`` (progress [m],
    velocity [m/s]), ``lead: [P, T, 3]`` leader arrays; ``lateral_idx, longitudinal_idx: [P]``; ``targets_mps: [K]``;
    rows beyond the proposal horizon stay 0 until ``extend_chosen_rows`` fills them for one proposal."""

    poses: FloatArray
    idm: FloatArray
    lead: FloatArray
    lateral_idx: IntArray
    longitudinal_idx: IntArray
    targets_mps: FloatArray


def proposal_indices(num_paths: int, num_policies: int) -> tuple[IntArray, IntArray]:
    """``PDMProposalManager`` order: proposal ``l * K + k`` -> (lateral idx [P], longitudinal idx [P])."""
    lateral = np.repeat(np.arange(num_paths), num_policies)
    longitudinal = np.tile(np.arange(num_policies), num_paths)
    return lateral.astype(np.int64), longitudinal.astype(np.int64)


@dataclass(frozen=True)
class CorridorTable:
    """Objects in the paths' corridors per occupancy map, found once per scene: ``cols[m]`` observation columns in
    any corridor of map ``m`` (collided ones removed, ascending) and ``progress[m]: [L, len(cols[m])]`` their
    centroids' arc length along each path [m], -inf where the object is not in that path's corridor (never ahead)."""

    cols: tuple[IntArray, ...]
    progress: tuple[FloatArray, ...]


def corridor_tables(scenes: Sequence[tuple[tuple[Path, ...], tuple[object, ...], Observation]],
                    node_capacity: int) -> list[CorridorTable]:
    """The ``CorridorTable`` of every (paths, corridors, observation): per scene one STRtree over every occupancy
    map's polygons, queried with the corridors; the centroids of all scenes projected on their paths in one
    ``project_many`` call."""
    found = []  # per scene: (union, the union entries in each path's corridor) or None without objects
    groups: list[tuple[Path, FloatArray]] = []
    for paths, corridors, obs in scenes:
        num_maps, num_cols = obs.polygons.shape
        if num_cols == 0:
            found.append(None)
            continue
        flat = obs.polygons.reshape(-1)
        pairs = _corridor_pairs(obs, corridors, node_capacity)
        pairs = pairs[:, ~obs.collided[pairs[1] % num_cols]]
        union = np.unique(pairs[1])  # flat indices, map-major then column
        # Box centroids from the observation (GEOS's arithmetic, bit for bit); red lights' lane polygons by GEOS.
        num_objects = obs.centroids.shape[1]
        union_map, union_col = union // num_cols, union % num_cols
        centroids = np.zeros((union.size, 2))
        is_box = union_col < num_objects
        centroids[is_box] = obs.centroids[union_map[is_box], union_col[is_box]]
        if not is_box.all():
            centroids[~is_box] = shapely.get_coordinates(shapely.centroid(flat[union[~is_box]]))
        mine = [np.zeros(union.size, dtype=bool) for _ in range(len(paths))]
        for lateral in range(len(paths)):  # every pair's flat index is in the union: its sorted position
            mine[lateral][np.searchsorted(union, pairs[1, pairs[0] == lateral])] = True
        groups += [(path, centroids[m]) for path, m in zip(paths, mine)]
        found.append((union, mine))
    projected = iter(project_many([g[0] for g in groups], [g[1] for g in groups]))
    tables = []
    for (paths, _, obs), hit in zip(scenes, found):
        num_maps, num_cols = obs.polygons.shape
        num_l = len(paths)
        if hit is None:
            tables.append(CorridorTable(tuple(np.zeros(0, dtype=np.int64) for _ in range(num_maps)),
                                        tuple(np.zeros((num_l, 0)) for _ in range(num_maps))))
            continue
        union, mine = hit
        progress = np.full((num_l, union.size), -np.inf)
        for lateral in range(num_l):
            values = next(projected)
            if values.size:
                progress[lateral, mine[lateral]] = values
        bounds = np.searchsorted(union // num_cols, np.arange(num_maps + 1))
        spans = [slice(bounds[m], bounds[m + 1]) for m in range(num_maps)]
        tables.append(CorridorTable(tuple(union[span] % num_cols for span in spans),
                                    tuple(progress[:, span] for span in spans)))
    return tables


def _corridor_pairs(obs: Observation, corridors: Sequence[object], node_capacity: int) -> IntArray:
    """(corridor, flat index ``map * columns + column``) pairs ``[2, K]`` of the occupancy-map polygons meeting a
    corridor. A column whose polygon is the same in every map (a static or standing object, a red light) is
    tested once and its hits repeated for every map; the pair set is the one of testing every map."""
    num_maps, num_cols = obs.polygons.shape
    num_objects = obs.dxy.shape[0]
    constant = np.ones(num_cols, dtype=bool)
    constant[:num_objects] = (obs.dxy == 0.0).all(axis=1)
    moving = np.flatnonzero(~constant)
    still = np.flatnonzero(constant)
    moving_flat = (np.arange(num_maps)[:, None] * num_cols + moving[None]).reshape(-1)
    tested = np.concatenate([moving_flat, still])  # flat indices of the tree's entries (still ones: map 0)
    tree = shapely.STRtree(obs.polygons.reshape(-1)[tested], node_capacity=node_capacity)
    hits = np.asarray(tree.query(np.asarray(corridors, dtype=object), predicate="intersects"), dtype=np.int64)
    flat = tested[hits[1]]
    is_still = hits[1] >= moving_flat.size
    repeated = flat[is_still][None] + num_cols * np.arange(num_maps)[:, None]  # [maps, still hits]
    return np.concatenate(
        [np.stack([hits[0, ~is_still], flat[~is_still]]),
         np.stack([np.broadcast_to(hits[0, is_still], repeated.shape).reshape(-1), repeated.reshape(-1)])], axis=1)


@dataclass(frozen=True)
class SceneProposals:
    """One scene's inputs of the unrolling, built once: ``paths`` (``L``), their driving ``corridors``, the
    corridor ``table``, the ``observation``, ``targets_mps: [K]``, and the start on each path: ``progress0_m: [L]``
    (the rear axle's projection) and ``poses0: [L, 3]``; ``speed0_mps`` the ego speed."""

    paths: tuple[Path, ...]
    corridors: tuple[object, ...]
    table: CorridorTable
    observation: Observation
    targets_mps: FloatArray
    progress0_m: FloatArray
    poses0: FloatArray
    speed0_mps: float

    @property
    def num_proposals(self) -> int:
        """``P = L * K``."""
        return len(self.paths) * self.targets_mps.shape[0]


def scene_proposals(
    paths: tuple[Path, ...],
    initial_state: FloatArray,
    targets_mps: FloatArray,
    observation: Observation,
    vehicle: VehicleParameters,
    config: ClosedConfig,
) -> SceneProposals:
    """The per-scene part of ``PDMGenerator.generate_proposals``: start projections, corridors (max target speed x
    5 s from the start), and the objects in them. ``initial_state: [11]`` rear axle; ``targets_mps: [K]``."""
    return scene_proposals_many([(paths, initial_state, targets_mps, observation)], vehicle, config)[0]


def scene_proposals_many(
    scenes: Sequence[tuple[tuple[Path, ...], FloatArray, FloatArray, Observation]],
    vehicle: VehicleParameters,
    config: ClosedConfig,
) -> list[SceneProposals]:
    """``scene_proposals`` of every (paths, initial state, target speeds, observation) with one vehicle: the start
    projections, the corridor buffers and the centroid projections of all scenes each in one call."""
    paths = [path for scene in scenes for path in scene[0]]
    path_scene = np.repeat(np.arange(len(scenes)), [len(scene[0]) for scene in scenes])
    rear = np.stack([np.asarray(scene[1], dtype=np.float64)[:2] for scene in scenes])[path_scene]
    lines = np.array([path.line for path in paths] + [None], dtype=object)[:-1]
    progress0 = np.asarray(shapely.line_locate_point(lines, shapely.points(rear)), dtype=np.float64)
    targets = [np.asarray(scene[2], dtype=np.float64) for scene in scenes]
    reach = np.array([abs(float(np.max(t))) for t in targets])[path_scene] * config.trajectory_num_poses \
        * config.interval_s
    # ``_get_driving_corridor``: the path from the start over max target speed x 5 s, buffered by half the ego width
    # with square caps.
    centerlines = [substring(path, float(progress0[k]), float(progress0[k] + reach[k])) for k, path in enumerate(paths)]
    corridors = shapely.buffer(np.array(centerlines + [None], dtype=object)[:-1], vehicle.width_m / 2,
                               cap_style="square")
    offsets = np.concatenate([[0], np.cumsum([len(scene[0]) for scene in scenes])]).astype(np.int64)
    per_scene = [tuple(corridors[offsets[k] : offsets[k + 1]]) for k in range(len(scenes))]
    tables = corridor_tables([(scene[0], per_scene[k], scene[3]) for k, scene in enumerate(scenes)],
                             config.strtree_node_capacity)
    out = []
    for k, (scene_paths, initial_state, _, observation) in enumerate(scenes):
        start = progress0[offsets[k] : offsets[k + 1]]
        poses0 = np.stack([interpolate_poses(path, start[j : j + 1], config.path_min_distance_m)[0]
                           for j, path in enumerate(scene_paths)])
        out.append(SceneProposals(tuple(scene_paths), per_scene[k], tables[k], observation, targets[k], start,
                                  poses0, float(initial_state[3])))
    return out


@dataclass(frozen=True)
class _MapTable:
    """Occupancy map ``m``'s corridor table over a batch of ``S`` scenes (``G`` paths), padded to ``C`` columns:
    ``progress: [G, C]`` (-inf = padding or another corridor), ``cols: [S, C]`` the scene's observation columns
    (padding 0), ``polygons: [S, C]`` their polygons (padding None)."""

    progress: FloatArray
    cols: IntArray
    polygons: ObjectArray


@dataclass(frozen=True)
class ProposalBatch:
    """The unrolling of ``S`` scenes' proposals at once (one vehicle, one config): global rows ``R = sum P_s`` in
    scene order, global paths ``G = sum L_s``. ``row_offset, path_offset: [S + 1]``; ``row_scene, row_path: [R]``
    (global path index), ``row_targets_mps: [R]``; ``stack`` every path padded to one vertex count; ``maps`` one
    ``_MapTable`` per occupancy map; the scenes' observation columns concatenated at ``col_offset: [S]`` into
    ``headings``, ``is_agent_class``, ``speed_mps``, with ``num_objects: [S]`` (columns from it on are red lights).
    ``slope: [G, V, 3]`` the interpolation slope of the segment starting at each path vertex (``interp1d``'s
    ``(y_hi - y_lo) / (x_hi - x_lo)``, computed once instead of per step); ``poses, idm, lead: [R, T, ...]`` are
    the ``Unrolled`` arrays of every row, filled in place; ``tie_orders`` NavSim's object order per (scene, path,
    map), found on a leader tie."""

    scenes: tuple[SceneProposals, ...]
    vehicle: VehicleParameters
    config: ClosedConfig
    row_offset: IntArray
    path_offset: IntArray
    row_scene: IntArray
    row_path: IntArray
    row_longitudinal: IntArray
    row_targets_mps: FloatArray
    stack: PathStack
    maps: tuple[_MapTable, ...]
    col_offset: IntArray
    num_objects: IntArray
    headings: FloatArray
    is_agent_class: BoolArray
    speed_mps: FloatArray
    slope: FloatArray
    poses: FloatArray
    idm: FloatArray
    lead: FloatArray
    tie_orders: dict[tuple[int, int, int], list[int]] = field(default_factory=dict, compare=False, repr=False)

    def unrolled(self, s: int) -> Unrolled:
        """Scene ``s``'s ``Unrolled`` (copies of its rows, scene-local path indices)."""
        rows = slice(int(self.row_offset[s]), int(self.row_offset[s + 1]))
        scene = self.scenes[s]
        return Unrolled(self.poses[rows].copy(), self.idm[rows].copy(), self.lead[rows].copy(),
                        self.row_path[rows] - self.path_offset[s], self.row_longitudinal[rows].copy(),
                        scene.targets_mps)


def _segment_slopes(stack: PathStack) -> FloatArray:
    """``[G, V, 3]``: per path vertex the slope of the unwrapped pose over the segment it starts (0 at the last)."""
    progress, unwrapped = stack.progress_m, stack.unwrapped
    slope = np.zeros_like(unwrapped)
    if progress.shape[1] > 1:
        with np.errstate(invalid="ignore", divide="ignore"):  # padding (inf - inf) and repeated vertices
            slope[:, :-1] = (unwrapped[:, 1:] - unwrapped[:, :-1]) / (progress[:, 1:] - progress[:, :-1])[..., None]
    return slope


def _map_tables(scenes: tuple[SceneProposals, ...], path_offset: IntArray) -> tuple[_MapTable, ...]:
    """Each occupancy map's corridor tables of ``scenes`` stacked (see ``_MapTable``)."""
    num_maps = len(scenes[0].table.cols)
    if any(len(s.table.cols) != num_maps for s in scenes):
        raise ValueError("scenes of one batch need the same number of occupancy maps (one ClosedConfig)")
    tables = []
    for m in range(num_maps):
        width = max(s.table.cols[m].shape[0] for s in scenes)
        progress = np.full((int(path_offset[-1]), width), -np.inf)
        cols = np.zeros((len(scenes), width), dtype=np.int64)
        polygons = np.full((len(scenes), width), None, dtype=object)
        for s, scene in enumerate(scenes):
            n = scene.table.cols[m].shape[0]
            progress[path_offset[s] : path_offset[s + 1], :n] = scene.table.progress[m]
            cols[s, :n] = scene.table.cols[m]
            polygons[s, :n] = scene.observation.polygons[m][scene.table.cols[m]]
        tables.append(_MapTable(progress, cols, polygons))
    return tuple(tables)


def proposal_batch(scenes: tuple[SceneProposals, ...], vehicle: VehicleParameters,
                   config: ClosedConfig) -> ProposalBatch:
    """Stack ``scenes`` into one batch, step 0 filled (the start projections and the ego speed)."""
    if not scenes:
        raise ValueError("a proposal batch needs at least one scene")
    num_p = np.array([s.num_proposals for s in scenes], dtype=np.int64)
    num_l = np.array([len(s.paths) for s in scenes], dtype=np.int64)
    row_offset = np.concatenate([[0], np.cumsum(num_p)])
    path_offset = np.concatenate([[0], np.cumsum(num_l)])
    row_path, row_longitudinal, row_targets = [], [], []
    for s, scene in enumerate(scenes):
        lateral, longitudinal = proposal_indices(len(scene.paths), scene.targets_mps.shape[0])
        row_path.append(lateral + path_offset[s])
        row_longitudinal.append(longitudinal)
        row_targets.append(scene.targets_mps[longitudinal])
    observations = [s.observation for s in scenes]
    stack = stack_paths(tuple(p for s in scenes for p in s.paths))
    num_cols = np.array([o.headings.shape[0] for o in observations], dtype=np.int64)
    num_r, num_t = int(row_offset[-1]), config.trajectory_num_poses + 1
    batch = ProposalBatch(
        scenes=tuple(scenes),
        vehicle=vehicle,
        config=config,
        row_offset=row_offset,
        path_offset=path_offset,
        row_scene=np.repeat(np.arange(len(scenes)), num_p),
        row_path=np.concatenate(row_path),
        row_longitudinal=np.concatenate(row_longitudinal),
        row_targets_mps=np.concatenate(row_targets),
        stack=stack,
        maps=_map_tables(tuple(scenes), path_offset),
        col_offset=np.concatenate([[0], np.cumsum(num_cols)[:-1]]).astype(np.int64),
        num_objects=np.array([o.agent_rows.shape[0] for o in observations], dtype=np.int64),
        headings=np.concatenate([o.headings for o in observations]),
        is_agent_class=np.concatenate([o.is_agent_class for o in observations]),
        speed_mps=np.concatenate([o.speed_mps for o in observations]),
        slope=_segment_slopes(stack),
        poses=np.zeros((num_r, num_t, 3)),
        idm=np.zeros((num_r, num_t, 2)),
        lead=np.zeros((num_r, num_t, 3)),
    )
    batch.idm[:, 0, 0] = np.concatenate([s.progress0_m for s in scenes])[batch.row_path]
    batch.idm[:, 0, 1] = np.array([s.speed0_mps for s in scenes])[batch.row_scene]
    batch.poses[:, 0] = np.concatenate([s.poses0 for s in scenes])[batch.row_path]
    return batch


@dataclass(frozen=True)
class _Rows:
    """Per-call constants of the rows being unrolled (hoisted out of the step loop): ``rows: [R]`` batch rows,
    ``scene: [R]``, ``lateral: [R]`` global path index, ``targets_mps: [R]``, the rows' padded path arrays
    ``progress_m: [R, V]`` / ``last: [R]`` (vertex count - 1) / ``length_m: [R]``, the flattened ``[R * V]`` path
    arrays ``progress_flat``, ``unwrapped_flat`` (poses, heading unwrapped) and ``slope_flat`` (the rows' segment
    slopes, ``ProposalBatch.slope``) with ``flat_offset: [R]`` each row's start in them, and ``arange: [R]``;
    ``progress_keys: [R * V]`` complex (row + i progress): one sorted array for the vertex search of every row."""

    rows: IntArray
    scene: IntArray
    lateral: IntArray
    targets_mps: FloatArray
    progress_m: FloatArray
    last: IntArray
    length_m: FloatArray
    arange: IntArray
    progress_flat: FloatArray
    unwrapped_flat: FloatArray
    flat_offset: IntArray
    slope_flat: FloatArray
    progress_keys: np.ndarray


def _row_keys(row: IntArray, value: FloatArray) -> np.ndarray:
    """Complex keys ``row + i value`` (built part by part: no arithmetic on infinite values). numpy orders
    complex numbers by real part, then imaginary part, so the keys of rows with sorted values are sorted."""
    keys = np.empty(np.broadcast_shapes(np.shape(row), np.shape(value)), dtype=np.complex128)
    keys.real = row
    keys.imag = value
    return keys


def _rows(b: ProposalBatch, rows: IntArray) -> _Rows:
    """The constants of batch ``rows`` for ``_step``."""
    lateral = b.row_path[rows]
    progress = b.stack.progress_m[lateral]
    num_r, num_v = progress.shape
    return _Rows(rows, b.row_scene[rows], lateral, b.row_targets_mps[rows], progress, b.stack.count[lateral] - 1,
                 b.stack.length_m[lateral], np.arange(num_r), progress.reshape(-1),
                 b.stack.unwrapped[lateral].reshape(-1, 3), np.arange(num_r) * num_v,
                 b.slope[lateral].reshape(-1, 3), _row_keys(np.arange(num_r)[:, None], progress).reshape(-1))


def _navsim_first(b: ProposalBatch, s: int, lateral: int, m: int, tied_cols: IntArray) -> int:
    """Among equally near objects, the one NavSim meets first: order of the STRtree of map ``m`` alone (batch
    scene ``s``, ``lateral`` its own path index); each (scene, path, map) order is kept in ``b.tie_orders``."""
    scene, orders, key = b.scenes[s], b.tie_orders, (s, lateral, m)
    if key not in orders:
        tree = shapely.STRtree(scene.observation.polygons[m], node_capacity=b.config.strtree_node_capacity)
        hits = tree.query(scene.corridors[lateral], predicate="intersects")
        orders[key] = np.asarray(hits, dtype=np.int64).tolist()
    return min(tied_cols.tolist(), key=orders[key].index)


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


def _update_leaders(b: ProposalBatch, r: _Rows, time_idx: int) -> None:
    """``_update_leading_agents`` at step ``time_idx`` for rows ``r.rows`` (in place); rows sharing a path
    share one leader buffer, visited in proposal order."""
    rows = r.rows
    if time_idx % b.config.leading_agent_update_rate != 0:
        b.lead[rows, time_idx] = b.lead[rows, time_idx - 1]
        return
    m = time_idx // b.config.observation_sample_res  # Observation.map_index
    table = b.maps[m]
    current = b.idm[rows, time_idx - 1, 0]
    num = r.arange.shape[0]
    has_ahead = np.zeros(num, dtype=bool)
    is_object = has_ahead
    reached = current
    velocity = np.zeros(num)
    if table.progress.shape[1]:
        # Objects in the row's corridor whose centroid projects ahead of it; the nearest by polygon distance.
        ahead = table.progress[r.lateral] > current[:, None]  # -inf (other corridor, padding) -> False
        has_ahead = ahead.any(axis=1)
        if has_ahead.any():
            poses = b.poses[rows, time_idx - 1]
            pair_row, pair_col = np.nonzero(ahead)  # distances only where an object is ahead (the rest are masked)
            searching = np.flatnonzero(has_ahead)
            ego_polys = np.empty(num, dtype=object)
            ego_polys[searching] = _ego_footprints(poses[searching], b.vehicle)
            masked = np.full(ahead.shape, np.inf)
            masked[pair_row, pair_col] = shapely.distance(ego_polys[pair_row],
                                                          table.polygons[r.scene[pair_row], pair_col])
            j = np.argmin(masked, axis=1)
            nearest_dist = masked[r.arange, j]
            nearest_col = table.cols[r.scene, j]
            for k in np.flatnonzero(has_ahead & ((masked == nearest_dist[:, None]).sum(axis=1) > 1)):
                s = int(r.scene[k])
                tied = table.cols[s][masked[k] == nearest_dist[k]]
                nearest_col[k] = _navsim_first(b, s, int(r.lateral[k] - b.path_offset[s]), m, tied)
            is_object = has_ahead & (nearest_col < b.num_objects[r.scene])
            if is_object.any():
                col = np.where(is_object, nearest_col + b.col_offset[r.scene], 0)
                rel = normalize_angle(b.headings[col] - poses[:, 2])
                velocity = np.where(b.is_agent_class[col], np.cos(rel) * b.speed_mps[col], 0.0)
            reached = current + nearest_dist  # inf where nothing is ahead (not read)
    b.lead[rows, time_idx] = _shared_buffers(r, has_ahead, is_object, reached, velocity,
                                             b.stack.length_m, b.vehicle.length_m / 2)


def _shared_buffers(r: _Rows, has_ahead: BoolArray, is_object: BoolArray, reached_m: FloatArray,
                    velocity_mps: FloatArray, path_length_m: FloatArray, half_length_m: float) -> FloatArray:
    """NavSim's one leader buffer per path and step, written row by row in proposal order -> [R, 3] leader arrays.

    A path's buffer starts at 0. A row with an object ahead writes the progress it reaches and, for an object (not
    a red light), the object's speed along the ego heading; a row with nothing ahead writes the path length and
    half the ego length as rear length. Fields a row does not write keep the previous row's values. In arrays:
    each field holds the value of the last row of the same path (up to this one) that wrote it, else 0.
    """
    order = r.arange
    lateral = r.lateral
    first = np.ones(order.shape[0], dtype=bool)
    first[1:] = lateral[1:] != lateral[:-1]
    group_start = np.maximum.accumulate(np.where(first, order, 0))
    last_object = np.maximum.accumulate(np.where(has_ahead & is_object, order, -1))
    last_free = np.maximum.accumulate(np.where(~has_ahead, order, -1))
    out = np.empty((order.shape[0], 3))
    out[:, LEAD_PROGRESS] = np.where(has_ahead, reached_m, path_length_m[lateral])
    out[:, LEAD_VELOCITY] = np.where(last_object >= group_start, velocity_mps[np.maximum(last_object, 0)], 0.0)
    out[:, LEAD_LENGTH_REAR] = np.where(last_free >= group_start, half_length_m, 0.0)
    return out


def _interpolate_rows(r: _Rows, distances_m: FloatArray, min_distance_m: float) -> FloatArray:
    """``interpolate_poses`` of each row's path at ``distances_m: [R]`` or ``[R, K]`` -> [R, 3] or [R, K, 3] (same
    arithmetic: the insertion index is the count of vertices with smaller progress, the slope ``interp1d``'s; the
    rows' path arrays are gathered once per unrolling)."""
    batch = distances_m.ndim == 2
    length, last, offset, row = (r.length_m[:, None], r.last[:, None], r.flat_offset[:, None], r.arange[:, None]) \
        if batch else (r.length_m, r.last, r.flat_offset, r.arange)
    clipped = np.minimum(np.maximum(distances_m, min_distance_m), length)
    # Vertices of the row's path with smaller progress: a left search in the row's part of the sorted keys (NaN
    # distances give NaN poses either way, set to 0 below).
    below = np.searchsorted(r.progress_keys, _row_keys(row, clipped), side="left") - offset
    hi = np.minimum(np.maximum(below, 1), last) + offset
    lo = hi - 1
    x_lo = r.progress_flat[lo]
    out = r.slope_flat[lo] * (clipped - x_lo)[..., None] + r.unwrapped_flat[lo]
    out[..., 2] = normalize_angle(out[..., 2])
    nan = np.isnan(out)
    if nan.any():
        out[nan] = 0.0
    return out


def _step(b: ProposalBatch, r: _Rows, time_idx: int, with_pose: bool) -> None:
    """Leader, IDM and (``with_pose``) pose update of rows ``r.rows`` at ``time_idx`` (all paths at once)."""
    _update_leaders(b, r, time_idx)
    prev = b.idm[r.rows, time_idx - 1]
    lead = b.lead[r.rows, time_idx]
    x, v = idm_step(prev[:, 0], prev[:, 1], lead[:, LEAD_PROGRESS], lead[:, LEAD_VELOCITY], lead[:, LEAD_LENGTH_REAR],
                    r.targets_mps, b.config.interval_s, b.config.idm)
    b.idm[r.rows, time_idx, 0] = x
    b.idm[r.rows, time_idx, 1] = v
    if with_pose:
        b.poses[r.rows, time_idx] = _interpolate_rows(r, x, b.config.path_min_distance_m)


def _unroll(b: ProposalBatch, r: _Rows, first: int, last: int) -> None:
    """Steps ``first ... last`` of rows ``r.rows``. Only the leader search reads poses (of the step before a
    search step), so only those are interpolated inside the loop; the others follow in one batch at the end."""
    rate = b.config.leading_agent_update_rate
    deferred = []
    for time_idx in range(first, last + 1):
        with_pose = time_idx < last and (time_idx + 1) % rate == 0
        _step(b, r, time_idx, with_pose)
        if not with_pose:
            deferred.append(time_idx)
    if deferred:
        cells = np.ix_(r.rows, deferred)
        b.poses[cells] = _interpolate_rows(r, b.idm[cells][..., 0], b.config.path_min_distance_m)


def unroll_proposals(b: ProposalBatch) -> None:
    """``PDMGenerator.generate_proposals`` for every scene of ``b``: every policy on every path over the
    proposal horizon (in place)."""
    _unroll(b, _rows(b, np.arange(b.row_path.shape[0])), 1, b.config.proposal_num_poses)


def extend_chosen_rows(b: ProposalBatch, chosen: IntArray) -> None:
    """``PDMGenerator.generate_trajectory`` for every scene: its proposal ``chosen[s]`` alone, unrolled to the
    trajectory horizon (in place)."""
    rows = b.row_offset[:-1] + np.asarray(chosen, dtype=np.int64)
    _unroll(b, _rows(b, rows), b.config.proposal_num_poses + 1, b.config.trajectory_num_poses)
