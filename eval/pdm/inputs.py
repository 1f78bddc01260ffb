"""The scorer's input arrays: the equivalent of one NavSim metric cache, as frozen dataclasses of arrays.

Shape letters: ``M`` map polygons, ``V`` vertices, ``N`` lanes, ``E`` lane-graph edges, ``B`` roadblocks,
``A`` agents, ``T`` frames, ``K`` traffic-lit connectors, ``C`` centerline points.
Global coordinates are float64 everywhere (float32 at y ~ 4e6 m steps by 0.25 m).
Nothing here imports any other package of this project.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.str_]

#: Frame step of simulation and scoring [s] and [us].
FRAME_INTERVAL_S: float = 0.1
FRAME_INTERVAL_US: int = 100_000
#: Scoring frames incl. t = 0 (4 s at 0.1 s).
NUM_SCORING_FRAMES: int = 41
#: Ego-frame trajectory handed to the toolkit: 8 poses at 0.5 s.
NUM_TRAJECTORY_POSES: int = 8
TRAJECTORY_INTERVAL_S: float = 0.5


class StateIndex(enum.IntEnum):
    """Column order of ego state arrays (NavSim ``StateIndex``); velocity/acceleration in the ego frame."""

    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3
    VELOCITY_Y = 4
    ACCELERATION_X = 5
    ACCELERATION_Y = 6
    STEERING_ANGLE = 7
    STEERING_RATE = 8
    ANGULAR_VELOCITY = 9
    ANGULAR_ACCELERATION = 10


STATE_SIZE: int = len(StateIndex)


class AgentIndex(enum.IntEnum):
    """Column order of agent box arrays: global box centre, heading, global velocity, box size [m]."""

    X = 0
    Y = 1
    HEADING = 2
    VELOCITY_X = 3
    VELOCITY_Y = 4
    LENGTH = 5
    WIDTH = 6
    HEIGHT = 7


AGENT_STATE_SIZE: int = len(AgentIndex)


class TrafficLightStatus(enum.IntEnum):
    """nuPlan ``TrafficLightStatusType`` codes."""

    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


#: nuPlan ``SemanticMapLayer`` names (nuplan/common/maps/maps_datatypes.py); any of them may be stored.
SEMANTIC_MAP_LAYERS: tuple[str, ...] = (
    "LANE",
    "INTERSECTION",
    "STOP_LINE",
    "TURN_STOP",
    "CROSSWALK",
    "DRIVABLE_AREA",
    "YIELD",
    "TRAFFIC_LIGHT",
    "STOP_SIGN",
    "EXTENDED_PUDO",
    "SPEED_BUMP",
    "LANE_CONNECTOR",
    "BASELINE_PATHS",
    "BOUNDARIES",
    "WALKWAYS",
    "CARPARK_AREA",
    "PUDO",
    "ROADBLOCK",
    "ROADBLOCK_CONNECTOR",
    "PRECEDENCE_AREA",
)
#: Layers that enter NavSim's ``PDMDrivableMap`` (``from_simulation``); others are stored and ignored.
DRIVABLE_MAP_LAYERS: tuple[str, ...] = (
    "ROADBLOCK",
    "LANE",
    "LANE_CONNECTOR",
    "INTERSECTION",
    "CARPARK_AREA",
    "DRIVABLE_AREA",
)

#: nuPlan ``TrackedObjectType`` names; the first three are ``Agent``s (moving), the rest static objects.
AGENT_TYPES: tuple[str, ...] = ("VEHICLE", "PEDESTRIAN", "BICYCLE")
TRACKED_OBJECT_TYPES: tuple[str, ...] = AGENT_TYPES + (
    "TRAFFIC_CONE",
    "BARRIER",
    "CZONE_SIGN",
    "GENERIC_OBJECT",
    "EGO",
)


#: What the reference trajectory (EP's normaliser) is: the human future, our PDM-Closed, the golden files'
#: conservative IDM plan, a NavSim metric cache's stored trajectory, or supplied by the user.
REFERENCE_KINDS: tuple[str, ...] = ("human", "pdm_closed", "safe_idm", "navsim_metric_cache", "external")


class InputError(ValueError):
    """Bad scorer input; the message names the scene token (where known) and the field."""

    def __init__(self, field_name: str, problem: str, token: str | None = None) -> None:
        where = f"scene {token}: " if token else ""
        super().__init__(f"{where}{field_name}: {problem}")
        self.field_name = field_name
        self.token = token


def _check(cond: bool, field_name: str, problem: str, token: str | None) -> None:
    if not cond:
        raise InputError(field_name, problem, token)


def _check_array(
    value: Any,
    field_name: str,
    token: str | None,
    *,
    dtype_kind: str,
    ndim: int,
    shape: tuple[int | None, ...] | None = None,
    finite: bool = False,
) -> None:
    """Check ndarray-ness, dtype kind ('f', 'i', 'b', 'U'), rank, fixed dims (None = any) and finiteness."""
    _check(isinstance(value, np.ndarray), field_name, f"expected a numpy array, got {type(value).__name__}", token)
    _check(value.dtype.kind == dtype_kind, field_name, f"expected dtype kind {dtype_kind!r}, got {value.dtype}", token)
    _check(value.ndim == ndim, field_name, f"expected {ndim} dimensions, got shape {value.shape}", token)
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None:
                _check(value.shape[axis] == want, field_name, f"expected shape {shape}, got {value.shape}", token)
    if finite and value.size:
        bad = ~np.isfinite(value)
        if bad.any():
            raise InputError(field_name, f"non-finite value at index {tuple(int(i) for i in np.argwhere(bad)[0])}", token)


def _check_offsets(offsets: IntArray, length: int, field_name: str, token: str | None) -> None:
    _check_array(offsets, field_name, token, dtype_kind="i", ndim=1)
    _check(offsets.size >= 1 and offsets[0] == 0, field_name, "offsets must start at 0", token)
    _check(bool(np.all(np.diff(offsets) >= 0)), field_name, "offsets must be non-decreasing", token)
    _check(int(offsets[-1]) == length, field_name, f"last offset {int(offsets[-1])} != {length} items", token)


def _check_unique(values: StrArray, field_name: str, token: str | None) -> None:
    uniq, counts = np.unique(values, return_counts=True)
    if (counts > 1).any():
        raise InputError(field_name, f"duplicate id {str(uniq[counts > 1][0])!r}", token)


def str_array(values: Any) -> StrArray:
    """Any iterable of strings -> 1-D unicode array (empty-safe)."""
    arr = np.asarray(list(values), dtype=np.str_)
    return arr.reshape(-1) if arr.size else np.zeros(0, dtype="<U1")


@dataclass(frozen=True)
class VehicleParameters:
    """Ego vehicle geometry [m]; defaults are nuPlan's ``get_pacifica_parameters()``."""

    width_m: float = 2.297
    front_length_m: float = 4.049
    rear_length_m: float = 1.127
    wheel_base_m: float = 3.089
    cog_position_from_rear_axle_m: float = 1.67
    height_m: float = 1.777
    vehicle_name: str = "pacifica"

    @property
    def length_m(self) -> float:
        """Bumper to bumper [m]."""
        return self.front_length_m + self.rear_length_m

    @property
    def rear_axle_to_center_m(self) -> float:
        """Rear axle to geometric box centre [m] (nuPlan: half length minus rear length)."""
        return self.length_m / 2.0 - self.rear_length_m

    def validate(self, token: str | None = None) -> None:
        """All dimensions positive and finite."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float):
                _check(math.isfinite(value) and value > 0, f"vehicle.{f.name}", f"must be > 0, got {value}", token)


@dataclass(frozen=True)
class EgoStates:
    """Timed ego states. ``time_us: [T] int64`` strictly increasing; ``states: [T, 11] float64, StateIndex order``."""

    time_us: IntArray
    states: FloatArray

    def validate(self, field_name: str, token: str | None = None) -> None:
        """Shapes, dtypes, finiteness and increasing timestamps."""
        _check_array(self.time_us, f"{field_name}.time_us", token, dtype_kind="i", ndim=1)
        _check_array(self.states, f"{field_name}.states", token, dtype_kind="f", ndim=2, shape=(None, STATE_SIZE), finite=True)
        _check(self.states.shape[0] == self.time_us.shape[0], f"{field_name}.states", "row count differs from time_us", token)
        _check(
            bool(np.all(np.diff(self.time_us) > 0)), f"{field_name}.time_us", "timestamps must be strictly increasing", token
        )


@dataclass(frozen=True)
class Polygons:
    """Ragged polygons (GeoArrow/shapely ragged layout): ring ``r`` is ``vertices[ring_offsets[r]:ring_offsets[r+1]]``
    (unclosed ring), polygon ``m`` owns rings ``polygon_offsets[m]:polygon_offsets[m+1]`` (exterior first, then holes).

    ``vertices: [V, 2] float64``, ``ring_offsets: [R+1] int64``, ``polygon_offsets: [M+1] int64``.
    """

    vertices: FloatArray
    ring_offsets: IntArray
    polygon_offsets: IntArray

    @property
    def count(self) -> int:
        """Number of polygons M."""
        return int(self.polygon_offsets.shape[0] - 1)

    def exterior(self, index: int) -> FloatArray:
        """Exterior ring of polygon ``index``: [n, 2] float64 (unclosed)."""
        ring = int(self.polygon_offsets[index])
        return self.vertices[self.ring_offsets[ring] : self.ring_offsets[ring + 1]]

    def to_shapely(self) -> npt.NDArray[np.object_]:
        """[M] shapely Polygons (rings closed by shapely)."""
        import shapely

        if self.count == 0:
            return np.zeros(0, dtype=object)
        closed_vertices, closed_ring_offsets = _close_rings(self.vertices, self.ring_offsets)
        return shapely.from_ragged_array(
            shapely.GeometryType.POLYGON, closed_vertices, (closed_ring_offsets, self.polygon_offsets)
        )

    @staticmethod
    def from_exteriors(rings: list[Any]) -> "Polygons":
        """Polygons without holes from a list of [n, 2] unclosed rings."""
        arrays = [np.asarray(r, dtype=np.float64).reshape(-1, 2) for r in rings]
        lengths = np.array([len(a) for a in arrays], dtype=np.int64)
        vertices = np.concatenate(arrays) if arrays else np.zeros((0, 2), dtype=np.float64)
        ring_offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        return Polygons(vertices, ring_offsets, np.arange(len(arrays) + 1, dtype=np.int64))

    def validate(self, field_name: str, token: str | None = None) -> None:
        """Ragged layout consistency, finiteness, >= 3 vertices per ring."""
        _check_array(self.vertices, f"{field_name}.vertices", token, dtype_kind="f", ndim=2, shape=(None, 2), finite=True)
        _check_offsets(self.ring_offsets, self.vertices.shape[0], f"{field_name}.ring_offsets", token)
        _check_offsets(self.polygon_offsets, self.ring_offsets.shape[0] - 1, f"{field_name}.polygon_offsets", token)
        ring_lengths = np.diff(self.ring_offsets)
        if ring_lengths.size:
            bad = np.flatnonzero(ring_lengths < 3)
            _check(bad.size == 0, f"{field_name}.ring_offsets", f"ring {bad[0] if bad.size else ''} has < 3 vertices", token)
        rings_per_polygon = np.diff(self.polygon_offsets)
        if rings_per_polygon.size:
            bad = np.flatnonzero(rings_per_polygon < 1)
            _check(bad.size == 0, f"{field_name}.polygon_offsets", f"polygon {bad[0] if bad.size else ''} has no ring", token)


def index_ranges(starts: IntArray, stops: IntArray) -> IntArray:
    """Concatenated ``arange(starts[k], stops[k])`` over k -> ``[sum(stops - starts)]`` int64."""
    lengths = stops - starts
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    shift = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return (np.arange(total, dtype=np.int64) + shift).astype(np.int64)


def _close_rings(vertices: FloatArray, ring_offsets: IntArray) -> tuple[FloatArray, IntArray]:
    """Append each ring's first vertex at its end (shapely's ragged input wants closed rings)."""
    starts = ring_offsets[:-1]
    lengths = np.diff(ring_offsets)
    insert_at = ring_offsets[1:]
    closed = np.insert(vertices, insert_at, vertices[starts], axis=0)
    closed_offsets = np.concatenate([[0], np.cumsum(lengths + 1)]).astype(np.int64)
    return closed, closed_offsets


@dataclass(frozen=True)
class MapPolygons:
    """Map polygons within the scoring radius, in input order (NavSim's drivable map is order-sensitive).

    ``tokens: [M] str`` map-object ids, ``layers: [M] str`` nuPlan ``SemanticMapLayer`` names.
    """

    tokens: StrArray
    layers: StrArray
    polygons: Polygons

    def drivable_subset(self) -> "MapPolygons":
        """The polygons of NavSim's ``PDMDrivableMap`` (layers in DRIVABLE_MAP_LAYERS), input order kept (this
        object itself when every polygon is drivable, e.g. an already prepared map)."""
        keep = np.isin(self.layers, DRIVABLE_MAP_LAYERS)
        if keep.all():
            return self
        return self.subset(np.flatnonzero(keep))

    def subset(self, indices: IntArray) -> "MapPolygons":
        """Polygons at ``indices`` (in that order)."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        p = self.polygons
        rings = index_ranges(p.polygon_offsets[indices], p.polygon_offsets[indices + 1])
        ring_lengths = p.ring_offsets[rings + 1] - p.ring_offsets[rings]
        verts = p.vertices[index_ranges(p.ring_offsets[rings], p.ring_offsets[rings + 1])]
        ring_offsets = np.concatenate([[0], np.cumsum(ring_lengths)]).astype(np.int64)
        rings_per_polygon = p.polygon_offsets[indices + 1] - p.polygon_offsets[indices]
        polygon_offsets = np.concatenate([[0], np.cumsum(rings_per_polygon)]).astype(np.int64)
        return MapPolygons(self.tokens[indices], self.layers[indices], Polygons(verts, ring_offsets, polygon_offsets))

    def validate(self, token: str | None = None) -> None:
        """Counts agree; every layer is a nuPlan SemanticMapLayer name."""
        _check_array(self.tokens, "map.tokens", token, dtype_kind="U", ndim=1)
        _check_array(self.layers, "map.layers", token, dtype_kind="U", ndim=1)
        self.polygons.validate("map.polygons", token)
        _check(self.tokens.shape == self.layers.shape, "map.layers", "length differs from map.tokens", token)
        _check(self.polygons.count == self.tokens.shape[0], "map.polygons", "polygon count differs from map.tokens", token)
        unknown = sorted(set(self.layers.tolist()) - set(SEMANTIC_MAP_LAYERS))
        _check(not unknown, "map.layers", f"unknown nuPlan SemanticMapLayer {unknown[0] if unknown else ''!r}", token)


@dataclass(frozen=True)
class LaneGraph:
    """nuPlan-style lane graph: lanes and lane connectors with baselines, speed limits and successor edges.

    ``lane_ids: [N] str``; ``kinds: [N] str`` (LANE | LANE_CONNECTOR); ``roadblock_ids: [N] str`` owning roadblock
    (connector); ``speed_limit_mps: [N] float64`` (NaN = missing); ``baseline_vertices: [V, 3] float64`` (x, y, heading)
    with ``baseline_offsets: [N+1] int64``; ``successors: [E, 2] int64`` (from lane index, to lane index);
    ``has_traffic_light: [N] bool``; ``roadblock_table_ids: [B] str`` with ``roadblock_kinds: [B] str``
    (ROADBLOCK | ROADBLOCK_CONNECTOR).
    """

    lane_ids: StrArray
    kinds: StrArray
    roadblock_ids: StrArray
    speed_limit_mps: FloatArray
    baseline_vertices: FloatArray
    baseline_offsets: IntArray
    successors: IntArray
    has_traffic_light: BoolArray
    roadblock_table_ids: StrArray
    roadblock_kinds: StrArray

    @staticmethod
    def empty() -> "LaneGraph":
        """A graph with no lanes (metric caches carry no lane graph)."""
        e = np.zeros(0, dtype="<U1")
        return LaneGraph(
            e, e, e, np.zeros(0), np.zeros((0, 3)), np.zeros(1, dtype=np.int64), np.zeros((0, 2), dtype=np.int64),
            np.zeros(0, dtype=bool), e, e,
        )

    @property
    def predecessors(self) -> IntArray:
        """[E, 2] int64 (to lane index, from lane index): the successor edges reversed."""
        return self.successors[:, ::-1].copy()

    def baseline(self, index: int) -> FloatArray:
        """Baseline of lane ``index``: [n, 3] float64 (x, y, heading)."""
        return self.baseline_vertices[self.baseline_offsets[index] : self.baseline_offsets[index + 1]]

    def validate(self, token: str | None = None) -> None:
        """Consistent lengths, finite baselines, edges in range, known kinds and roadblocks."""
        n = self.lane_ids.shape[0]
        for name in ("lane_ids", "kinds", "roadblock_ids", "roadblock_table_ids", "roadblock_kinds"):
            _check_array(getattr(self, name), f"lanes.{name}", token, dtype_kind="U", ndim=1)
        _check_unique(self.lane_ids, "lanes.lane_ids", token)
        _check_unique(self.roadblock_table_ids, "lanes.roadblock_table_ids", token)
        for name in ("kinds", "roadblock_ids"):
            _check(getattr(self, name).shape[0] == n, f"lanes.{name}", "length differs from lanes.lane_ids", token)
        _check_array(self.speed_limit_mps, "lanes.speed_limit_mps", token, dtype_kind="f", ndim=1, shape=(n,))
        _check_array(self.has_traffic_light, "lanes.has_traffic_light", token, dtype_kind="b", ndim=1, shape=(n,))
        _check_array(self.baseline_vertices, "lanes.baseline_vertices", token, dtype_kind="f", ndim=2, shape=(None, 3), finite=True)
        _check_offsets(self.baseline_offsets, self.baseline_vertices.shape[0], "lanes.baseline_offsets", token)
        _check(self.baseline_offsets.shape[0] == n + 1, "lanes.baseline_offsets", f"expected {n + 1} offsets", token)
        _check_array(self.successors, "lanes.successors", token, dtype_kind="i", ndim=2, shape=(None, 2))
        if self.successors.size:
            _check(
                bool(((self.successors >= 0) & (self.successors < n)).all()), "lanes.successors", "lane index out of range", token
            )
        bad_kinds = sorted(set(self.kinds.tolist()) - {"LANE", "LANE_CONNECTOR"})
        _check(not bad_kinds, "lanes.kinds", f"unknown lane kind {bad_kinds[0] if bad_kinds else ''!r}", token)
        _check(self.roadblock_kinds.shape == self.roadblock_table_ids.shape, "lanes.roadblock_kinds", "length differs", token)
        bad_rb = sorted(set(self.roadblock_kinds.tolist()) - {"ROADBLOCK", "ROADBLOCK_CONNECTOR"})
        _check(not bad_rb, "lanes.roadblock_kinds", f"unknown roadblock kind {bad_rb[0] if bad_rb else ''!r}", token)
        missing = sorted(set(self.roadblock_ids.tolist()) - set(self.roadblock_table_ids.tolist()))
        _check(not missing, "lanes.roadblock_ids", f"roadblock {missing[0] if missing else ''!r} not in the roadblock table", token)


@dataclass(frozen=True)
class Route:
    """The ego route. ``roadblock_ids: [R] str`` in order; ``lane_ids: [L] str`` every lane/connector of every on-route
    roadblock; ``centerline: [C, 3] float64`` (x, y, heading), duplicate consecutive points kept;
    ``red_light_lane_ids: [L'] str`` the lanes whose red connectors are obstacles, or None for ``lane_ids``. NavSim's
    metric cache takes them from the *uncorrected* route's roadblocks while ``lane_ids`` (``route_lane_ids``) come
    from PDM-Closed's corrected route."""

    roadblock_ids: StrArray
    lane_ids: StrArray
    centerline: FloatArray
    red_light_lane_ids: StrArray | None = None

    @property
    def red_light_lanes(self) -> StrArray:
        """``[L'] str``: ``red_light_lane_ids``, or ``lane_ids`` when there is no separate list."""
        return self.lane_ids if self.red_light_lane_ids is None else self.red_light_lane_ids

    def validate(self, token: str | None = None) -> None:
        """Dtypes and a finite centerline with at least 2 points."""
        _check_array(self.roadblock_ids, "route.roadblock_ids", token, dtype_kind="U", ndim=1)
        _check_array(self.lane_ids, "route.lane_ids", token, dtype_kind="U", ndim=1)
        if self.red_light_lane_ids is not None:
            _check_array(self.red_light_lane_ids, "route.red_light_lane_ids", token, dtype_kind="U", ndim=1)
        _check_array(self.centerline, "route.centerline", token, dtype_kind="f", ndim=2, shape=(None, 3), finite=True)
        _check(self.centerline.shape[0] >= 2, "route.centerline", "needs at least 2 points", token)


@dataclass(frozen=True)
class AgentTracks:
    """Tracked objects over frames. ``tokens: [A] str`` track tokens; ``types: [A] str`` nuPlan TrackedObjectType names;
    ``time_us: [T] int64``; ``states: [A, T, 8] float64, AgentIndex order`` (zeros where invalid);
    ``valid: [A, T] bool``."""

    tokens: StrArray
    types: StrArray
    time_us: IntArray
    states: FloatArray
    valid: BoolArray

    @staticmethod
    def empty(time_us: IntArray) -> "AgentTracks":
        """No objects over the given frames."""
        t = time_us.shape[0]
        e = np.zeros(0, dtype="<U1")
        return AgentTracks(e, e, time_us, np.zeros((0, t, AGENT_STATE_SIZE)), np.zeros((0, t), dtype=bool))

    @property
    def num_agents(self) -> int:
        """A."""
        return int(self.tokens.shape[0])

    def validate(self, field_name: str, token: str | None = None) -> None:
        """Shapes, known types, unique tokens, finite valid states with positive sizes."""
        _check_array(self.tokens, f"{field_name}.tokens", token, dtype_kind="U", ndim=1)
        _check_array(self.types, f"{field_name}.types", token, dtype_kind="U", ndim=1, shape=self.tokens.shape)
        _check_array(self.time_us, f"{field_name}.time_us", token, dtype_kind="i", ndim=1)
        a, t = self.tokens.shape[0], self.time_us.shape[0]
        _check_array(self.states, f"{field_name}.states", token, dtype_kind="f", ndim=3, shape=(a, t, AGENT_STATE_SIZE))
        _check_array(self.valid, f"{field_name}.valid", token, dtype_kind="b", ndim=2, shape=(a, t))
        _check(bool(np.all(np.diff(self.time_us) > 0)), f"{field_name}.time_us", "must be strictly increasing", token)
        _check_unique(self.tokens, f"{field_name}.tokens", token)
        unknown = sorted(set(self.types.tolist()) - set(TRACKED_OBJECT_TYPES))
        _check(not unknown, f"{field_name}.types", f"unknown TrackedObjectType {unknown[0] if unknown else ''!r}", token)
        valid_states = self.states[self.valid]
        if valid_states.size:
            bad = ~np.isfinite(valid_states).all(axis=1)
            _check(not bad.any(), f"{field_name}.states", "non-finite value in a valid frame", token)
            sizes = valid_states[:, AgentIndex.LENGTH : AgentIndex.HEIGHT + 1]
            _check(bool((sizes[:, :2] > 0).all()), f"{field_name}.states", "box length and width must be > 0", token)


@dataclass(frozen=True)
class TrafficLights:
    """Traffic-light status per lane connector per frame. ``lane_connector_ids: [K] str``; ``time_us: [T] int64``;
    ``status: [K, T] int8, TrafficLightStatus codes`` (UNKNOWN where a connector has no reported status)."""

    lane_connector_ids: StrArray
    time_us: IntArray
    status: npt.NDArray[np.int8]

    def validate(self, token: str | None = None) -> None:
        """Shapes and known status codes."""
        _check_array(self.lane_connector_ids, "traffic_lights.lane_connector_ids", token, dtype_kind="U", ndim=1)
        _check_array(self.time_us, "traffic_lights.time_us", token, dtype_kind="i", ndim=1)
        k, t = self.lane_connector_ids.shape[0], self.time_us.shape[0]
        _check_array(self.status, "traffic_lights.status", token, dtype_kind="i", ndim=2, shape=(k, t))
        _check_unique(self.lane_connector_ids, "traffic_lights.lane_connector_ids", token)
        if self.status.size:
            ok = (self.status >= 0) & (self.status <= int(TrafficLightStatus.UNKNOWN))
            _check(bool(ok.all()), "traffic_lights.status", "unknown status code", token)


@dataclass(frozen=True)
class SceneInputs:
    """Everything the scorer and PDM-Closed need for one planning frame (NavSim's metric cache as arrays).

    ``initial`` holds one state (the planning frame, rear axle, global); ``past`` the human past incl. the current
    state (NavSim's ``past_human_trajectory``); ``human_future: [8, 3] float64`` ego-frame poses at 0.5 s;
    ``reference`` the timed global trajectory playing PDM-Closed's role (row 0 = the initial state);
    ``agents`` the scoring frames (t = 0 ... 4 s at 0.1 s); ``past_agents`` past detections.
    """

    token: str
    initial: EgoStates
    past: EgoStates
    human_future: FloatArray
    reference: EgoStates
    reference_kind: str
    map: MapPolygons
    lanes: LaneGraph
    route: Route
    agents: AgentTracks
    past_agents: AgentTracks
    traffic_lights: TrafficLights
    vehicle: VehicleParameters = field(default_factory=VehicleParameters)

    @property
    def time_us(self) -> int:
        """Timestamp of the planning frame [us]."""
        return int(self.initial.time_us[0])

    @property
    def initial_state(self) -> FloatArray:
        """[11] float64, StateIndex order."""
        return self.initial.states[0]

    def validate(self) -> None:
        """Validate every part; errors name this token and the field."""
        tok = self.token
        _check(isinstance(tok, str) and len(tok) > 0, "token", "must be a non-empty string", None)
        self.initial.validate("initial", tok)
        _check(self.initial.states.shape[0] == 1, "initial.states", "must hold exactly one state", tok)
        self.past.validate("past", tok)
        _check(self.past.states.shape[0] >= 1, "past.states", "needs at least the current state", tok)
        _check(int(self.past.time_us[-1]) == self.time_us, "past.time_us", "last past state must be the initial state", tok)
        _check_array(self.human_future, "human_future", tok, dtype_kind="f", ndim=2, shape=(None, 3), finite=True)
        self.reference.validate("reference", tok)
        _check(int(self.reference.time_us[0]) == self.time_us, "reference.time_us", "must start at the initial state", tok)
        _check(self.reference_kind in REFERENCE_KINDS, "reference_kind", f"unknown kind {self.reference_kind!r}", tok)
        self.map.validate(tok)
        self.lanes.validate(tok)
        self.route.validate(tok)
        self.agents.validate("agents", tok)
        self.past_agents.validate("past_agents", tok)
        _check(int(self.agents.time_us[0]) == self.time_us if self.agents.time_us.size else False, "agents.time_us",
               "frame 0 must be at the initial state's time", tok)
        self.traffic_lights.validate(tok)
        self.vehicle.validate(tok)
