"""Per-scene structures of the scorer, built once from a ``SceneInputs`` and reused for every proposal and horizon.

Shape letters: ``O`` obstacles (LogReplay agents, then red-light lane connectors), ``T`` frames (0.1 s),
``M`` drivable-map polygons (input order), ``C`` centerline points, ``Hh`` history-comfort padding states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
from scipy.interpolate import interp1d

from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.geometry import (
    BoolArray,
    ObjectArray,
    PolygonGrid,
    bounds_of_points,
    box_centroids,
    box_corners,
    build_polygon_grid,
    ego_coords,
    polygons_from_corners,
    sliding_window_reduce,
)
from eval.pdm.simulate.interpolate import LINEAR_COLUMNS
from eval.pdm.inputs import (
    AGENT_TYPES,
    STATE_SIZE,
    AgentIndex,
    FloatArray,
    InputError,
    IntArray,
    SceneInputs,
    StateIndex,
    StrArray,
    TrafficLightStatus,
    VehicleParameters,
    index_ranges,
    str_array,
)


@dataclass(frozen=True)
class Obstacles:
    """Occupancy of every 0.1 s frame: NavSim's per-frame occupancy maps as arrays.

    ``tokens: [O]`` (agent track tokens, then ``red_light_<id>``); ``is_red_light, is_agent_type, is_stopped: [O]
    bool`` (attributes of the *first* occurrence, as ``PDMObservation.unique_objects``); ``present: [O, T] bool``;
    ``polygons: [O, T] object`` (None where absent, prepared); ``bounds: [O, T, 4]`` (NaN where absent);
    ``centroids: [O, T, 2]`` polygon centroids [m]; ``corners: [O, T, 4, 2]`` box corners FL, RL, RR, FR (NaN for
    red lights and absent frames); ``removed_tokens`` objects LogReplay dropped at t = 0;
    ``ttc_window_bounds: [O, T - k, 4]`` union of each agent's bounds over frames t ... t + k (k = the largest TTC
    projection, NaN for red lights / never present), the TTC broad phase.
    """

    tokens: StrArray
    is_red_light: BoolArray
    is_agent_type: BoolArray
    is_stopped: BoolArray
    present: BoolArray
    polygons: ObjectArray
    bounds: FloatArray
    centroids: FloatArray
    corners: FloatArray
    removed_tokens: StrArray
    ttc_window_bounds: FloatArray

    @property
    def count(self) -> int:
        """O."""
        return int(self.tokens.shape[0])


@dataclass(frozen=True)
class DrivableMap:
    """NavSim's ``PDMDrivableMap`` in input order: ``polygons: [M]`` (prepared), ``bounds: [M, 4]``, ``tokens``,
    ``layers: [M] str``; index arrays of the layer groups the scorer uses."""

    tokens: StrArray
    layers: StrArray
    polygons: ObjectArray
    bounds: FloatArray
    area_idx: IntArray  # ROADBLOCK, INTERSECTION, DRIVABLE_AREA, CARPARK_AREA (drivable area for DAC)
    lane_idx: IntArray  # LANE, LANE_CONNECTOR (multiple-lanes flag)
    on_route_lane_idx: IntArray  # lanes / connectors whose token is in the route (oncoming flag)
    intersection_idx: IntArray  # INTERSECTION (DDC, LK and TTC exceptions)
    grid_cache: GridCache = field(default_factory=lambda: GridCache(), compare=False, repr=False)

    @cached_property
    def lane_in_area(self) -> BoolArray:
        """``[M]``: lane polygon covered by a drivable-area polygon, so that its interior points are drivable
        (computed on first use: only the containment grid's path reads it)."""
        return lanes_in_area(self.polygons, self.bounds, self.lane_idx, self.area_idx)

    def containment_grid(self, points: FloatArray) -> PolygonGrid | None:
        """The scene's containment raster (built on first use over the bounds of ``points [N, 2]``), or None when
        there are too few points to pay for it."""
        if points.shape[0] < _GRID_MIN_POINTS or self.polygons.shape[0] == 0:
            return None
        return self.grid_cache.get(self.polygons, self.bounds, points)


@dataclass(frozen=True)
class BandParts:
    """The lane-keeping band near some points: ``inner`` / ``outer`` prepared buffers of ``near`` at the limit -/+
    a margin, and ``near`` the centerline's whole segments that meet those points' bounds grown by limit + margin
    + pad. A point strictly inside ``inner`` is certainly within the limit, one outside ``outer`` certainly
    beyond it; for the points between them ``near`` gives GEOS's exact distance to the whole centerline (the
    nearest segment is among its segments, with their own end points)."""

    inner: object
    outer: object
    near: object


class LaneKeepingBand:
    """The lane-keeping pre-test of one centerline ``xy [C, 2]``, built on first use around the queried points
    (``around``) and rebuilt over the union when a later query reaches beyond their bounds."""

    def __init__(self, centerline_xy: FloatArray, limit_m: float) -> None:
        self.centerline_xy = centerline_xy
        self.limit_m = limit_m
        self._bounds: tuple[FloatArray, FloatArray] | None = None
        self._parts = BandParts(shapely.Polygon(), shapely.Polygon(), shapely.MultiLineString())

    def around(self, points: FloatArray) -> BandParts:
        """The band valid for every point of ``points [N, 2]`` (non-finite points lie in neither buffer)."""
        if points.shape[0] == 0:
            return self._parts
        lo, hi = np.fmin.reduce(points, axis=0), np.fmax.reduce(points, axis=0)  # NaN coordinates ignored
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            finite = points[np.isfinite(points).all(axis=1)]
            if finite.shape[0] == 0:
                return self._parts
            lo, hi = finite.min(axis=0), finite.max(axis=0)
        if self._bounds is not None:
            if (lo >= self._bounds[0]).all() and (hi <= self._bounds[1]).all():
                return self._parts
            lo, hi = np.minimum(lo, self._bounds[0]), np.maximum(hi, self._bounds[1])
        reach = self.limit_m + _LANE_KEEPING_BAND_MARGIN_M + _LANE_KEEPING_BAND_PAD_M
        near = _segments_near(self.centerline_xy, lo - reach, hi + reach)
        inner = shapely.buffer(near, max(self.limit_m - _LANE_KEEPING_BAND_MARGIN_M, 0.0), quad_segs=16)
        outer = shapely.buffer(near, self.limit_m + _LANE_KEEPING_BAND_MARGIN_M, quad_segs=16)
        shapely.prepare(inner)
        shapely.prepare(outer)
        self._bounds, self._parts = (lo, hi), BandParts(inner, outer, near)
        return self._parts


def _segments_near(xy: FloatArray, lo: FloatArray, hi: FloatArray) -> object:
    """The whole segments of polyline ``xy [C, 2]`` whose bounds meet the box ``lo .. hi``, with their original
    vertices: a LineString when they are consecutive, else a MultiLineString of the runs."""
    a, b = xy[:-1], xy[1:]
    meets = np.flatnonzero((np.minimum(a[:, 0], b[:, 0]) <= hi[0]) & (np.maximum(a[:, 0], b[:, 0]) >= lo[0])
                           & (np.minimum(a[:, 1], b[:, 1]) <= hi[1]) & (np.maximum(a[:, 1], b[:, 1]) >= lo[1]))
    if meets.size == 0:
        return shapely.MultiLineString()
    if meets[-1] - meets[0] + 1 == meets.size:  # one run
        return shapely.linestrings(xy[meets[0] : meets[-1] + 2])
    run_start = np.flatnonzero(np.concatenate([[True], np.diff(meets) > 1]))  # first selected segment of each run
    first = meets[run_start]
    last = meets[np.concatenate([run_start[1:], [meets.size]]) - 1]
    vertex = index_ranges(first, last + 2)  # runs are at least one segment apart: disjoint vertex ranges
    parts = shapely.linestrings(xy[vertex], indices=np.repeat(np.arange(first.size), last - first + 2))
    return shapely.multilinestrings(parts)


@dataclass(frozen=True)
class PreparedScene:
    """Everything per scene the metrics need, as arrays: obstacles, drivable map, centerline, padded history.

    ``centerline_xy: [C, 2]``, ``centerline: shapely LineString`` (NavSim ``PDMPath.linestring``);
    ``lane_keeping_band``: the lane-keeping pre-test around the centerline (``LaneKeepingBand``).
    ``history_states: [Hh, 11]`` human past at t = -1.5 ... -0.2 s (NavSim's history-comfort padding).
    """

    token: str
    vehicle: VehicleParameters
    num_frames: int
    obstacles: Obstacles
    drivable_map: DrivableMap
    centerline_xy: FloatArray
    centerline: object
    lane_keeping_band: LaneKeepingBand
    history_states: FloatArray | None


#: Margin around the lane-keeping limit for the buffered pre-test [m]; far above GEOS's buffer approximation
#: error (chords on arcs, <= 0.01 m at this radius and 16 segments per quadrant, input simplification 1 %).
_LANE_KEEPING_BAND_MARGIN_M = 0.05
#: The band is built over the centerline clipped to the queried points' bounds grown by the limit, the margin
#: and this pad [m]: every centerline point within the limit of a queried point lies inside that rectangle.
_LANE_KEEPING_BAND_PAD_M = 1.0

#: Containment raster of the drivable map: built when one call tests at least this many points, over their bounds
#: grown by a margin [m] (at most a square of the given size [m]), rebuilt over the union (once) when more than the
#: given fraction of a call's points lie off it; cell size [m] and the distance [m] within which a cell counts as
#: touching a polygon boundary (float error at map coordinates ~1e-9 m). Points off the raster are tested by GEOS.
_GRID_MIN_POINTS = 8192
_GRID_MAX_OFF_FRACTION = 0.02
_GRID_MAX_BUILDS = 2
_GRID_PAD_M = 20.0
_GRID_MAX_SIZE_M = 400.0
_GRID_CELL_M = 0.35
_GRID_MARGIN_M = 1e-6


class GridCache:
    """Per-scene holder of a lazily built containment raster, keyed by the identity of its polygons; rebuilt over
    the union when a call has many points off it (building it twice gives the same raster)."""

    def __init__(self) -> None:
        self._grid: PolygonGrid | None = None
        self._polygons: tuple[object, ...] = ()
        self._builds = 0

    def get(self, polygons: ObjectArray, bounds: FloatArray, points: FloatArray) -> PolygonGrid | None:
        """The raster of ``polygons [M]`` covering most of ``points [N, 2]`` (built over their bounds grown by a
        margin, or None without finite points)."""
        key = tuple(polygons.tolist())
        same = len(key) == len(self._polygons) and all(a is b for a, b in zip(key, self._polygons))
        x, y = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
        finite = np.isfinite(x) & np.isfinite(y)
        if not finite.all():
            x, y = x[finite], y[finite]
        if x.shape[0] == 0:
            return self._grid if same else None
        lo, hi = np.array([x.min(), y.min()]), np.array([x.max(), y.max()])
        grid = self._grid if same else None
        if grid is not None:
            g_lo = grid.origin
            g_hi = grid.origin + grid.cell_m * np.array([grid.nx, grid.ny])
            if (lo >= g_lo).all() and (hi < g_hi).all():
                return grid
            off = (x < g_lo[0]) | (x >= g_hi[0]) | (y < g_lo[1]) | (y >= g_hi[1])
            if off.mean() <= _GRID_MAX_OFF_FRACTION or self._builds >= _GRID_MAX_BUILDS:
                return grid
            lo, hi = np.minimum(lo, g_lo + _GRID_PAD_M), np.maximum(hi, g_hi - _GRID_PAD_M)
        center = 0.5 * (lo + hi)
        half = np.minimum(0.5 * (hi - lo) + _GRID_PAD_M, _GRID_MAX_SIZE_M / 2)
        self._grid = build_polygon_grid(
            polygons, bounds, center - half, center + half, _GRID_CELL_M, _GRID_MARGIN_M
        )
        self._polygons = key
        self._builds = self._builds + 1 if same else 1
        return self._grid


_AREA_LAYERS = ("ROADBLOCK", "INTERSECTION", "DRIVABLE_AREA", "CARPARK_AREA")
_LANE_LAYERS = ("LANE", "LANE_CONNECTOR")


def _prepared(polygons: ObjectArray) -> ObjectArray:
    """Prepare non-empty shapely geometries in place of use (GEOS prepared predicates); returns the array."""
    mask = ~shapely.is_missing(polygons) if polygons.size else np.zeros(0, dtype=bool)
    if mask.any():
        shapely.prepare(polygons[mask])
    return polygons


def build_obstacles(inputs: SceneInputs, config: ScorerConfig) -> Obstacles:
    """LogReplay agents (t = 0 overlaps with the ego removed from all frames) plus red on-route connectors."""
    return build_obstacles_many([inputs], config)[0]


def build_obstacles_many(scenes: Sequence[SceneInputs], config: ScorerConfig) -> list[Obstacles]:
    """``build_obstacles`` of every scene; the agents' boxes, polygons and bounds are computed in one pass over
    all scenes sharing a frame count and a vehicle (the same values as scene by scene)."""
    groups: dict[tuple[int, VehicleParameters], list[int]] = {}
    for k, inputs in enumerate(scenes):
        groups.setdefault((int(inputs.agents.time_us.shape[0]), inputs.vehicle), []).append(k)
    out: list[Obstacles | None] = [None] * len(scenes)
    for members in groups.values():
        group = [scenes[k] for k in members]
        agents = _agent_obstacles(group, config)
        for g, (k, inputs) in enumerate(zip(members, group)):
            out[k] = _scene_obstacles(inputs, config, agents, g)
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class _AgentObstacles:
    """The kept agents of several scenes (same frame count T and vehicle), stacked: ``scene: [K]`` scene of each
    kept row (ascending), ``keep: [K]`` its row in the scene's agents, the per-row arrays of ``Obstacles``
    (``valid, polygons, bounds, centroids, corners [K, T, ...]``, ``window_bounds [K, T - k, 4]``), and
    ``removed: [A] bool`` over the scenes' stacked agents with ``agent_offsets: [S + 1]``."""

    scene: IntArray
    keep: IntArray
    is_agent_type: BoolArray
    is_stopped: BoolArray
    valid: BoolArray
    polygons: ObjectArray
    bounds: FloatArray
    centroids: FloatArray
    corners: FloatArray
    window_bounds: FloatArray
    removed: BoolArray
    agent_offsets: IntArray

    def scene_rows(self, g: int) -> slice:
        """The kept rows of scene ``g``."""
        lo, hi = np.searchsorted(self.scene, [g, g + 1], side="left")
        return slice(int(lo), int(hi))


def _agent_obstacles(scenes: Sequence[SceneInputs], config: ScorerConfig) -> _AgentObstacles:
    """Steps 1-2 of ``build_obstacles`` over the stacked agents of ``scenes`` (one frame count, one vehicle)."""
    counts = np.array([s.agents.num_agents for s in scenes], dtype=np.int64)
    agent_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    agent_scene = np.repeat(np.arange(len(scenes)), counts)
    num_frames = int(scenes[0].agents.time_us.shape[0])
    states = np.concatenate([s.agents.states for s in scenes]) if len(scenes) > 1 else scenes[0].agents.states
    all_valid = np.concatenate([s.agents.valid for s in scenes]) if len(scenes) > 1 else scenes[0].agents.valid
    types = np.concatenate([s.agents.types for s in scenes]) if len(scenes) > 1 else scenes[0].agents.types
    num_agents = int(agent_offsets[-1])
    corners = box_corners(
        states[..., AgentIndex.X : AgentIndex.Y + 1],
        states[..., AgentIndex.HEADING],
        states[..., AgentIndex.LENGTH],
        states[..., AgentIndex.WIDTH],
    )  # [A, T, 4, 2]
    # 1. LogReplayTrafficAgents.simulate_environment: drop every object whose t = 0 box intersects the ego box.
    # The ego footprints at t = 0 (nuPlan ``car_footprint.oriented_box.geometry``), one per scene.
    initial = np.stack([s.initial_state for s in scenes])
    ego0 = polygons_from_corners(ego_coords(initial[:, None], scenes[0].vehicle)[:, 0])  # [S]
    valid0 = all_valid[:, 0] if num_frames else np.zeros(num_agents, dtype=bool)
    overlap0 = np.zeros(num_agents, dtype=bool)
    if valid0.any():
        overlap0[valid0] = shapely.intersects(polygons_from_corners(corners[valid0, 0]), ego0[agent_scene[valid0]])
    keep = np.flatnonzero(~overlap0)
    valid = all_valid[keep]
    # 2. First occurrence per token (PDMObservation.update_detections_tracks keeps the first frame's object).
    first = np.argmax(valid, axis=1) if keep.size else np.zeros(0, dtype=np.int64)
    first_states = states[keep, first] if keep.size else np.zeros((0, states.shape[-1]))
    first_speed = np.hypot(first_states[:, AgentIndex.VELOCITY_X], first_states[:, AgentIndex.VELOCITY_Y])
    kept_types = types[keep]
    is_moving_class = np.isin(kept_types, AGENT_TYPES)  # nuPlan ``Agent`` instances; static objects count as stopped
    kept_corners = corners[keep]
    polys = np.full((keep.size, num_frames), None, dtype=object)
    centroids = np.full((keep.size, num_frames, 2), np.nan)
    if valid.any():
        # A box equal to the one a frame before (a forecast held for two frames) shares that frame's polygon.
        repeat = np.zeros_like(valid)
        repeat[:, 1:] = valid[:, 1:] & valid[:, :-1] & (kept_corners[:, 1:] == kept_corners[:, :-1]).all(axis=(-2, -1))
        new = valid & ~repeat
        polys[new] = polygons_from_corners(kept_corners[new])
        centroids[new] = box_centroids(kept_corners[new])
        if repeat.any():
            source = np.maximum.accumulate(np.where(new, np.arange(num_frames), 0), axis=1)
            rows, cols = np.nonzero(repeat)
            polys[rows, cols] = polys[rows, source[rows, cols]]
            centroids[rows, cols] = centroids[rows, source[rows, cols]]
        _prepared(polys[new])
    bounds = np.full((keep.size, num_frames, 4), np.nan)
    bounds[valid] = bounds_of_points(kept_corners[valid])
    max_k = max(config.ttc_future_frames)
    if num_frames > max_k:
        window_bounds = np.concatenate(  # [K, T - k, 4]
            [
                sliding_window_reduce(bounds[:, :, :2], max_k + 1, np.fmin),
                sliding_window_reduce(bounds[:, :, 2:], max_k + 1, np.fmax),
            ],
            axis=-1,
        )
    else:
        window_bounds = np.zeros((keep.size, 0, 4))
    agent_start = agent_offsets[agent_scene[keep]]
    return _AgentObstacles(
        scene=agent_scene[keep],
        keep=keep - agent_start,
        is_agent_type=np.isin(kept_types, config.agent_types),
        is_stopped=~is_moving_class | (first_speed <= config.collision_stopped_speed_mps),
        valid=valid,
        polygons=polys,
        bounds=bounds,
        centroids=centroids,
        corners=np.where(valid[..., None, None], kept_corners, np.nan),
        window_bounds=window_bounds,
        removed=overlap0,
        agent_offsets=agent_offsets,
    )


def _scene_obstacles(inputs: SceneInputs, config: ScorerConfig, agents: _AgentObstacles, g: int) -> Obstacles:
    """The ``Obstacles`` of scene ``g`` of ``agents``' group: its kept agents plus red on-route connectors (step
    3)."""
    num_frames = int(inputs.agents.time_us.shape[0])
    tl = inputs.traffic_lights
    route_ids = set(inputs.route.red_light_lanes.tolist())  # NavSim: the uncorrected route's lanes
    red = tl.status == int(TrafficLightStatus.RED)
    lit = [
        k
        for k in range(tl.lane_connector_ids.shape[0])
        if str(tl.lane_connector_ids[k]) in route_ids and red[k].any()
    ]
    map_tokens = inputs.map.tokens.tolist()
    map_polys = inputs.map.polygons.to_shapely() if lit else None  # only red lights read the map
    rl_polys = np.full((len(lit), num_frames), None, dtype=object)
    rl_bounds = np.full((len(lit), num_frames, 4), np.nan)
    rl_present = np.zeros((len(lit), num_frames), dtype=bool)
    for row, k in enumerate(lit):
        cid = str(tl.lane_connector_ids[k])
        if cid not in map_tokens:
            raise InputError(
                "traffic_lights.lane_connector_ids",
                f"red on-route connector {cid!r} not in the map",
                inputs.token,
            )
        if tl.time_us.shape[0] != num_frames or not np.array_equal(tl.time_us, inputs.agents.time_us):
            raise InputError(
                "traffic_lights.time_us", "must match agents.time_us frame for frame", inputs.token
            )
        poly = map_polys[map_tokens.index(cid)]
        rl_present[row] = red[k]
        rl_polys[row, red[k]] = poly
        rl_bounds[row, red[k]] = np.asarray(shapely.bounds(poly))
    _prepared(rl_polys.reshape(-1))
    rl_tokens = [f"{config.red_light_token_prefix}_{tl.lane_connector_ids[k]}" for k in lit]
    n_rl = len(lit)
    rows = agents.scene_rows(g)
    num_kept = rows.stop - rows.start

    def both(agent_part: np.ndarray, light_part: np.ndarray) -> np.ndarray:
        return np.concatenate([agent_part[rows], light_part], axis=0)

    return Obstacles(
        tokens=str_array(list(inputs.agents.tokens[agents.keep[rows]].tolist()) + rl_tokens),
        is_red_light=np.concatenate([np.zeros(num_kept, dtype=bool), np.ones(n_rl, dtype=bool)]),
        is_agent_type=both(agents.is_agent_type, np.zeros(n_rl, dtype=bool)),
        is_stopped=both(agents.is_stopped, np.ones(n_rl, dtype=bool)),
        present=both(agents.valid, rl_present),
        polygons=both(agents.polygons, rl_polys),
        bounds=both(agents.bounds, rl_bounds),
        centroids=both(agents.centroids, np.full((n_rl, num_frames, 2), np.nan)),
        corners=both(agents.corners, np.full((n_rl, num_frames, 4, 2), np.nan)),
        removed_tokens=inputs.agents.tokens[agents.removed[agents.agent_offsets[g] : agents.agent_offsets[g + 1]]],
        ttc_window_bounds=both(agents.window_bounds, np.full((n_rl,) + agents.window_bounds.shape[1:], np.nan)),
    )


def build_drivable_map(inputs: SceneInputs, polygons: ObjectArray | None = None) -> DrivableMap:
    """The drivable map in input order with NavSim's layer groups; ``polygons: [M]`` the shapely polygons of
    ``inputs.map.drivable_subset()`` where the caller has them already (prepared in place), else built here."""
    sub = inputs.map.drivable_subset()
    if polygons is None:
        polygons = sub.polygons.to_shapely()
    elif polygons.shape != (sub.tokens.shape[0],):
        raise InputError(
            "map.polygons", f"{polygons.shape[0]} given polygons for {sub.tokens.shape[0]} drivable ones", inputs.token
        )
    polys = _prepared(polygons)
    bounds = np.asarray(shapely.bounds(polys)).reshape(-1, 4)
    layers = sub.layers
    lane = np.isin(layers, _LANE_LAYERS)
    on_route = lane & np.isin(sub.tokens, inputs.route.lane_ids)
    area_idx = np.flatnonzero(np.isin(layers, _AREA_LAYERS))
    return DrivableMap(
        tokens=sub.tokens,
        layers=layers,
        polygons=polys,
        bounds=bounds,
        area_idx=area_idx,
        lane_idx=np.flatnonzero(lane),
        on_route_lane_idx=np.flatnonzero(on_route),
        intersection_idx=np.flatnonzero(layers == "INTERSECTION"),
    )


def lanes_in_area(polygons: ObjectArray, bounds: FloatArray, lane_idx: IntArray, area_idx: IntArray) -> BoolArray:
    """``[M]``: the lane polygons (``lane_idx``) that some area polygon (``area_idx``) covers. Such an area's bounds
    contain the lane's bounds, so only those (area, lane) pairs go to GEOS, in one call."""
    lb, ab = bounds[lane_idx], bounds[area_idx]
    pair_l, pair_a = np.nonzero(
        (ab[None, :, 0] <= lb[:, None, 0]) & (ab[None, :, 1] <= lb[:, None, 1])
        & (ab[None, :, 2] >= lb[:, None, 2]) & (ab[None, :, 3] >= lb[:, None, 3])
    )
    out = np.zeros(polygons.shape[0], dtype=bool)
    if pair_l.size:
        covered = shapely.covers(polygons[area_idx[pair_a]], polygons[lane_idx[pair_l]])
        out[lane_idx[pair_l[covered]]] = True
    return out


def history_padding(inputs: SceneInputs, config: ScorerConfig) -> FloatArray:
    """Human past at ``arange(start, end, 0.1 s)[:-1]`` -> ``[Hh, 11]`` (NavSim ``_calculate_history_comfort``).

    Like nuPlan's ``InterpolatedTrajectory``: x, y, velocity, acceleration, steering linear in time, heading
    unwrapped then linear and wrapped; steering rate, angular velocity and angular acceleration 0.
    """
    past = inputs.past
    t = past.time_us.astype(np.float64)
    start, end = int(past.time_us[0]), int(past.time_us[-1])
    times = np.arange(start, end, config.history_interval_us, dtype=np.int64)
    times = np.clip(times, start, end)[:-1]
    out = np.zeros((times.shape[0], STATE_SIZE), dtype=np.float64)
    if times.shape[0] == 0:
        return out
    linear_cols = list(LINEAR_COLUMNS)
    linear = interp1d(t, past.states[:, linear_cols], axis=0)(times.astype(np.float64))
    heading = interp1d(t, np.unwrap(past.states[:, [StateIndex.HEADING]], axis=0), axis=0)(
        times.astype(np.float64)
    )
    heading = (heading + np.pi) % (2.0 * np.pi) - np.pi  # nuPlan principal_value
    out[:, linear_cols] = linear
    out[:, StateIndex.HEADING] = heading[:, 0]
    return out


def prepare_scene(
    inputs: SceneInputs,
    config: ScorerConfig = DEFAULT_CONFIG,
    with_history: bool = True,
    drivable_polygons: ObjectArray | None = None,
) -> PreparedScene:
    """Build the per-scene structures once (obstacles per frame, drivable map, centerline, history padding);
    ``drivable_polygons`` as in ``build_drivable_map``."""
    return prepare_scenes([inputs], config, with_history, [drivable_polygons])[0]


def prepare_scenes(
    scenes: Sequence[SceneInputs],
    config: ScorerConfig = DEFAULT_CONFIG,
    with_history: bool = True,
    drivable_polygons: Sequence[ObjectArray | None] | None = None,
) -> list[PreparedScene]:
    """``prepare_scene`` of every scene (``drivable_polygons``: one entry or None per scene); the obstacles and the
    centerlines of all scenes come from one pass each."""
    if drivable_polygons is None:
        drivable_polygons = [None] * len(scenes)
    if len(drivable_polygons) != len(scenes):
        raise ValueError(f"{len(drivable_polygons)} drivable polygon arrays for {len(scenes)} scenes")
    if not scenes:
        return []
    centerlines = [np.ascontiguousarray(s.route.centerline[:, :2], dtype=np.float64) for s in scenes]
    lengths = np.array([xy.shape[0] for xy in centerlines], dtype=np.int64)
    lines = shapely.linestrings(np.concatenate(centerlines), indices=np.repeat(np.arange(len(scenes)), lengths))
    limit = config.lane_keeping_deviation_limit_m
    shapely.prepare(lines)
    obstacles = build_obstacles_many(scenes, config)
    return [
        PreparedScene(
            token=inputs.token,
            vehicle=inputs.vehicle,
            num_frames=int(inputs.agents.time_us.shape[0]),
            obstacles=obstacles[k],
            drivable_map=build_drivable_map(inputs, drivable_polygons[k]),
            centerline_xy=centerlines[k],
            centerline=lines[k],
            lane_keeping_band=LaneKeepingBand(centerlines[k], limit),
            history_states=history_padding(inputs, config) if with_history else None,
        )
        for k, inputs in enumerate(scenes)
    ]
