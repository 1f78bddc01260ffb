"""An allow-list unpickler for NavSim metric caches and submissions: no nuplan / navsim import, no foreign code.

``find_class`` maps exactly the globals NavSim's files contain to local stand-ins:

* NavSim and nuPlan classes -> small state holders (``PickledObject`` subclasses) that accept NEWOBJ + BUILD
  (dict state or ``(None, slots)`` state) and, for the REDUCE-built ones, the argument lists NavSim pickles;
* nuPlan / NavSim enums (REDUCE(int)) -> ``EnumMember`` value objects carrying the member name;
* numpy's reconstruction helpers (both ``numpy.core.*`` and ``numpy._core.*`` spellings) -> numpy's own
  data constructors; ``shapely.io.from_wkb`` / ``shapely.wkb.loads`` -> shapely's WKB reader;
* ``pathlib`` concrete paths -> pure paths (nothing touches the file system).

Any other global raises ``UnsafePickleError`` naming ``module.name``; nothing is imported or executed for it.
"""

from __future__ import annotations

import io
import pathlib
import pickle
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import IO, Any

import numpy as np
import shapely

from dreamerad_data.importers import cached_state as cs


class UnsafePickleError(ValueError):
    """A pickle names a global outside the allow-list, or feeds an allowed one state it cannot hold."""


# ---------------------------------------------------------------- stand-in classes


@dataclass(frozen=True)
class Cached:
    """A value a class derives from its own state and caches (a nuPlan ``cached_property``, or an attribute its
    constructor computes): ``derive(obj)`` builds it when the pickle lacks it, ``check(obj, value)`` returns what
    disagrees (None when the pickled value is the derived one)."""

    derive: Callable[[Any], Any]
    check: Callable[[Any, Any], str | None]


class PickledObject:
    """Holds the state of a pickled NavSim / nuPlan object as plain attributes (set by BUILD or the constructor).

    ``fields`` are the attributes the class stores; ``cached`` the values it derives and caches, each optional in
    a pickle: a present one is checked when BUILD sets it, an absent one is derived on first ``get``. Any other
    attribute is refused."""

    #: Fully-qualified name of the class this stands in for (``module.name``).
    qualified_name: str = ""
    #: Attributes the class stores (``__init__`` / dataclass fields / slots).
    fields: frozenset[str] = frozenset()
    #: Derived values the class caches, by attribute name.
    cached: Mapping[str, Cached] = MappingProxyType({})
    #: ``fields`` and the names of ``cached``: every attribute BUILD may set.
    allowed: frozenset[str] = frozenset()

    def __setstate__(self, state: Any) -> None:
        """BUILD: a state dict, or a ``(dict | None, slots dict | None)`` pair of known attribute names."""
        if isinstance(state, tuple) and len(state) == 2:
            parts = state
        else:
            parts = (state, None)
        for part in parts:
            if part is None:
                continue
            if not isinstance(part, dict):
                raise UnsafePickleError(
                    f"{self.qualified_name}: BUILD state must be a dict, got {type(part).__name__}"
                )
            if not part.keys() <= self.allowed:
                for key in part:
                    if not isinstance(key, str) or not key.isidentifier() or key.startswith("__"):
                        raise UnsafePickleError(f"{self.qualified_name}: refusing BUILD attribute {key!r}")
                    if key not in self.allowed:
                        raise UnsafePickleError(f"{self.qualified_name}: refusing unknown field {key!r}")
            self.__dict__.update(part)
        for name, spec in self.cached.items():
            if name in self.__dict__:
                problem = spec.check(self, self.__dict__[name])
                if problem is not None:
                    raise UnsafePickleError(
                        f"{self.qualified_name}: cached {name!r} disagrees with the state it derives from: {problem}"
                    )

    def get(self, name: str) -> Any:
        """The attribute ``name`` (a cached value the pickle lacks is derived as nuPlan derives it);
        ``UnsafePickleError`` naming the class when the pickle did not set a stored field."""
        try:
            return self.__dict__[name]
        except KeyError:
            spec = self.cached.get(name)
            if spec is None:
                raise UnsafePickleError(f"{self.qualified_name}: pickled state has no field {name!r}") from None
        value = spec.derive(self)
        self.__dict__[name] = value
        return value

    def __repr__(self) -> str:
        return f"<{self.qualified_name} {sorted(self.__dict__)}>"


def _standin(
    qualified_name: str,
    fields: str,
    init: Callable[..., None] | None = None,
    cached: Mapping[str, Cached] | None = None,
) -> type[PickledObject]:
    """A PickledObject subclass standing in for ``qualified_name`` with the stored ``fields`` (space-separated),
    its ``cached`` values, and ``init`` when the pickle REDUCEs it with constructor arguments."""
    namespace: dict[str, Any] = {
        "qualified_name": qualified_name,
        "__module__": __name__,
        "fields": frozenset(fields.split()),
        "cached": MappingProxyType(dict(cached or {})),
        "allowed": frozenset(fields.split()) | frozenset(cached or {}),
    }
    if init is not None:
        namespace["__init__"] = init
    return type(qualified_name.rsplit(".", 1)[1], (PickledObject,), namespace)


def _init_occupancy_map(self: PickledObject, tokens: Any, geometries: Any, node_capacity: int = 10) -> None:
    self.__dict__.update(tokens=tokens, geometries=geometries, node_capacity=node_capacity)


def _init_drivable_map(
    self: PickledObject, tokens: Any, map_types: Any, geometries: Any, node_capacity: int = 10
) -> None:
    self.__dict__.update(
        tokens=tokens, map_types=map_types, geometries=geometries, node_capacity=node_capacity
    )


def _init_path(self: PickledObject, discrete_path: Any) -> None:
    self.__dict__.update(discrete_path=discrete_path)


def _init_trajectory(self: PickledObject, trajectory: Any) -> None:
    self.__dict__.update(trajectory=trajectory)


def _init_vehicle(
    self: PickledObject,
    width: float,
    front_length: float,
    rear_length: float,
    cog_position_from_rear_axle: float,
    wheel_base: float,
    vehicle_name: str,
    vehicle_type: str,
    height: float | None = None,
) -> None:
    self.__dict__.update(
        width=width,
        front_length=front_length,
        rear_length=rear_length,
        cog_position_from_rear_axle=cog_position_from_rear_axle,
        wheel_base=wheel_base,
        vehicle_name=vehicle_name,
        vehicle_type=vehicle_type,
        height=height,
    )


# ---------------------------------------------------------------- cached values (nuPlan's derivations)


def _xyh(state: Any) -> tuple[float, float, float]:
    if not isinstance(state, StateSE2):
        raise UnsafePickleError(f"expected a StateSE2, got {type(state).__name__}")
    return state.get("x"), state.get("y"), state.get("heading")


def _xy(vector: Any) -> tuple[float, float]:
    if not isinstance(vector, StateVector2D):
        raise UnsafePickleError(f"expected a StateVector2D, got {type(vector).__name__}")
    return vector.get("_x"), vector.get("_y")


def _se2(x: float, y: float, heading: float) -> PickledObject:
    state = StateSE2.__new__(StateSE2)
    state.__dict__.update(x=x, y=y, heading=heading)
    return state


def _vector(x: float, y: float) -> PickledObject:
    vector = StateVector2D.__new__(StateVector2D)
    vector.__dict__.update(_x=x, _y=y)
    return vector


def _mismatch(what: str, cached: tuple[float, ...], derived: tuple[float, ...]) -> str | None:
    if len(cached) == len(derived) and all(cs.close(c, d) for c, d in zip(cached, derived)):
        return None
    return f"{what} {tuple(float(c) for c in cached)} but derived {tuple(float(d) for d in derived)}"


def _vehicle(footprint: Any) -> Any:
    params = footprint.get("_vehicle_parameters")
    if not isinstance(params, VehicleParameters):
        raise UnsafePickleError(f"{footprint.qualified_name}: _vehicle_parameters is {type(params).__name__}")
    return params


def _derive_rear_axle(footprint: Any) -> PickledObject:
    params = _vehicle(footprint)
    return _se2(*cs.rear_axle_pose(_xyh(footprint.get("_center")), params.get("front_length"),
                                   params.get("rear_length")))  # fmt: skip


def _check_rear_axle(footprint: Any, value: Any) -> str | None:
    return _mismatch("rear_axle", _xyh(value), _xyh(_derive_rear_axle(footprint)))


def _box_corners(box: Any) -> np.ndarray:
    return cs.box_corners(_xyh(box.get("_center")), box.get("_length"), box.get("_width"))


def _derive_geometry(box: Any) -> shapely.Polygon:
    return shapely.Polygon(_box_corners(box))


def _check_geometry(box: Any, value: Any) -> str | None:
    if not isinstance(value, shapely.Polygon):
        return f"geometry is a {type(value).__name__}, not a Polygon"
    exterior = shapely.get_coordinates(value)
    if cs.ring_is_box(exterior, _xyh(box.get("_center")), box.get("_length"), box.get("_width")):
        return None
    return f"geometry {exterior.tolist()} is not the box's corners {_box_corners(box).tolist()}"


def _derive_array(vector: Any) -> np.ndarray:
    return np.array([vector.get("_x"), vector.get("_y")], dtype=np.float64)


def _check_array(vector: Any, value: Any) -> str | None:
    if not isinstance(value, np.ndarray) or value.shape != (2,):
        return f"_array is not a [2] array ({type(value).__name__})"
    x, y = value.tolist()
    if cs.close(x, vector.get("_x")) and cs.close(y, vector.get("_y")):
        return None
    return f"_array {[x, y]} but derived {_derive_array(vector).tolist()}"


def _center_velocity(dynamics: Any) -> PickledObject:
    return _vector(*cs.velocity_shifted((dynamics.get("_rear_axle_to_center_dist"), 0.0),
                                        _xy(dynamics.get("_rear_axle_velocity_2d")),
                                        dynamics.get("_angular_velocity")))  # fmt: skip


def _center_acceleration(dynamics: Any) -> PickledObject:
    return _vector(*cs.acceleration_shifted((dynamics.get("_rear_axle_to_center_dist"), 0.0),
                                            _xy(dynamics.get("_rear_axle_acceleration_2d")),
                                            dynamics.get("_angular_velocity"),
                                            dynamics.get("_angular_acceleration")))  # fmt: skip


def _vector_cached(name: str, derive: Callable[[Any], PickledObject]) -> Cached:
    return Cached(derive, lambda obj, value: _mismatch(name, _xy(value), _xy(derive(obj))))


def _magnitude_cached(name: str, source: str) -> Cached:
    def derive(obj: Any) -> float:
        return cs.magnitude(*_xy(obj.get(source)))

    return Cached(derive, lambda obj, value: _mismatch(name, (value,), (derive(obj),)))


def _type_value(obj: Any) -> int:
    member = obj.get("_tracked_object_type")
    if not isinstance(member, EnumMember) or member.enum != "TrackedObjectType":
        raise UnsafePickleError(f"{obj.qualified_name}: _tracked_object_type is not a TrackedObjectType")
    return member.value


def _derive_ranges(objects: Any) -> dict[EnumMember, tuple[int, int]]:
    values = [_type_value(obj) for obj in objects.get("tracked_objects")]
    ranges = cs.ranges_per_type(values, len(TRACKED_OBJECT_TYPE_NAMES))
    return {TrackedObjectType(value): span for value, span in ranges.items()}


def _check_ranges(objects: Any, value: Any) -> str | None:
    derived = _derive_ranges(objects)
    if isinstance(value, dict) and {k: tuple(v) for k, v in value.items()} == derived:
        return None
    return f"_ranges_per_type {value!r} but derived {derived!r}"


def _ego_parts(ego: Any) -> tuple[Any, Any, Any]:
    footprint, dynamics = ego.get("_car_footprint"), ego.get("_dynamic_car_state")
    if not isinstance(footprint, CarFootprint) or not isinstance(dynamics, DynamicCarState):
        raise UnsafePickleError(f"{ego.qualified_name}: expected a CarFootprint and a DynamicCarState")
    return footprint, dynamics, ego.get("_time_point")


def _derive_waypoint(ego: Any) -> PickledObject:
    footprint, dynamics, time_point = _ego_parts(ego)
    waypoint = Waypoint.__new__(Waypoint)
    waypoint.__dict__.update(
        _time_point=time_point, _oriented_box=footprint, _velocity=dynamics.get("_rear_axle_velocity_2d")
    )
    return waypoint


def _derive_agent(ego: Any) -> PickledObject:
    footprint, dynamics, time_point = _ego_parts(ego)
    metadata = SceneObjectMetadata.__new__(SceneObjectMetadata)
    metadata.__dict__.update(
        timestamp_us=time_point.get("time_us"), token="ego", track_id=-1, track_token="ego", category_name=None
    )
    agent = AgentState.__new__(AgentState)
    agent.__dict__.update(
        _metadata=metadata, instance_token=None, _tracked_object_type=TrackedObjectType(7), _box=footprint,
        _velocity=dynamics.get("center_velocity_2d"), _angular_velocity=None,
    )  # fmt: skip
    return agent


def _box_and_velocity(obj: Any, box: str) -> tuple[float, ...]:
    center = _xyh(obj.get(box).get("_center"))
    return (*center, *_xy(obj.get("_velocity")))


def _check_waypoint(ego: Any, value: Any) -> str | None:
    if not isinstance(value, Waypoint):
        return f"waypoint is a {type(value).__name__}"
    derived = _derive_waypoint(ego)
    if value.get("_time_point").get("time_us") != derived.get("_time_point").get("time_us"):
        return "waypoint time differs from the ego state's"
    return _mismatch("waypoint box centre and velocity", _box_and_velocity(value, "_oriented_box"),
                     _box_and_velocity(derived, "_oriented_box"))  # fmt: skip


def _check_agent(ego: Any, value: Any) -> str | None:
    if not isinstance(value, AgentState) or _type_value(value) != 7:
        return "agent is not an EGO AgentState"
    return _mismatch("agent box centre and velocity", _box_and_velocity(value, "_box"),
                     _box_and_velocity(_derive_agent(ego), "_box"))  # fmt: skip


def _derive_length(params: Any) -> float:
    return params.get("front_length") + params.get("rear_length")


_GEOMETRY = Cached(_derive_geometry, _check_geometry)
_VEHICLE_LENGTH = Cached(_derive_length, lambda p, value: _mismatch("length", (value,), (_derive_length(p),)))

_NAVSIM = "navsim.planning"
_PDM = f"{_NAVSIM}.simulation.planner.pdm_planner"
_ACTOR = "nuplan.common.actor_state"

MetricCache = _standin(
    f"{_NAVSIM}.metric_caching.metric_cache.MetricCache",
    "file_path log_name timepoint scene_type trajectory human_trajectory past_human_trajectory ego_state "
    "observation centerline route_lane_ids drivable_area_map past_detections_tracks current_tracked_objects "
    "future_tracked_objects map_parameters",
)
MapParameters = _standin(f"{_NAVSIM}.metric_caching.metric_cache.MapParameters", "map_root map_version map_name")
Trajectory = _standin("navsim.common.dataclasses.Trajectory", "poses trajectory_sampling")
PDMObservation = _standin(
    f"{_PDM}.observation.pdm_observation.PDMObservation",
    "_sample_interval _observation_samples _map_radius _observation_sample_res _global_to_local_idcs "
    "_collided_track_ids _red_light_token _occupancy_maps _unique_objects _occupancy_maps_tl _detections_tracks "
    "_initialized",
)
PDMOccupancyMap = _standin(
    f"{_PDM}.observation.pdm_occupancy_map.PDMOccupancyMap", "tokens geometries node_capacity", _init_occupancy_map
)
PDMDrivableMap = _standin(
    f"{_PDM}.observation.pdm_occupancy_map.PDMDrivableMap", "tokens map_types geometries node_capacity",
    _init_drivable_map,
)  # fmt: skip
PDMPath = _standin(f"{_PDM}.utils.pdm_path.PDMPath", "discrete_path", _init_path)
InterpolatedTrajectory = _standin(
    "nuplan.planning.simulation.trajectory.interpolated_trajectory.InterpolatedTrajectory", "trajectory",
    _init_trajectory,
)  # fmt: skip
TrajectorySampling = _standin(
    "nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling",
    "num_poses time_horizon interval_length",
)
EgoState = _standin(
    f"{_ACTOR}.ego_state.EgoState",
    "_car_footprint _tire_steering_angle _is_in_auto_mode _time_point _dynamic_car_state",
    cached={
        "waypoint": Cached(_derive_waypoint, _check_waypoint),
        "agent": Cached(_derive_agent, _check_agent),
    },
)
CarFootprint = _standin(
    f"{_ACTOR}.car_footprint.CarFootprint",
    "_center _length _width _height _vehicle_parameters",
    cached={"rear_axle": Cached(_derive_rear_axle, _check_rear_axle), "geometry": _GEOMETRY},
)
DynamicCarState = _standin(
    f"{_ACTOR}.dynamic_car_state.DynamicCarState",
    "_rear_axle_to_center_dist _angular_velocity _angular_acceleration _rear_axle_velocity_2d "
    "_rear_axle_acceleration_2d _tire_steering_rate",
    cached={
        "center_velocity_2d": _vector_cached("center_velocity_2d", _center_velocity),
        "center_acceleration_2d": _vector_cached("center_acceleration_2d", _center_acceleration),
        "speed": _magnitude_cached("speed", "_rear_axle_velocity_2d"),
        "acceleration": _magnitude_cached("acceleration", "_rear_axle_acceleration_2d"),
    },
)
VehicleParameters = _standin(
    f"{_ACTOR}.vehicle_parameters.VehicleParameters",
    "width front_length rear_length cog_position_from_rear_axle wheel_base vehicle_name vehicle_type height",
    _init_vehicle,
    cached={"length": _VEHICLE_LENGTH},
)
StateSE2 = _standin(f"{_ACTOR}.state_representation.StateSE2", "x y heading")
StateVector2D = _standin(
    f"{_ACTOR}.state_representation.StateVector2D", "_x _y", cached={"_array": Cached(_derive_array, _check_array)}
)
TimePoint = _standin(f"{_ACTOR}.state_representation.TimePoint", "time_us")
Agent = _standin(
    f"{_ACTOR}.agent.Agent",
    "_initial_time_stamp _predictions _past_trajectory _metadata instance_token _tracked_object_type _box "
    "_velocity _angular_velocity",
)
AgentState = _standin(
    f"{_ACTOR}.agent_state.AgentState",
    "_metadata instance_token _tracked_object_type _box _velocity _angular_velocity",
)
Waypoint = _standin(f"{_ACTOR}.waypoint.Waypoint", "_time_point _oriented_box _velocity")
StaticObject = _standin(
    f"{_ACTOR}.static_object.StaticObject",
    "_metadata instance_token _tracked_object_type _box predictions past_trajectory velocity",
)
OrientedBox = _standin(
    f"{_ACTOR}.oriented_box.OrientedBox", "_center _length _width _height", cached={"geometry": _GEOMETRY}
)
SceneObjectMetadata = _standin(
    f"{_ACTOR}.scene_object.SceneObjectMetadata", "timestamp_us token track_id track_token category_name"
)
TrackedObjects = _standin(
    f"{_ACTOR}.tracked_objects.TrackedObjects",
    "tracked_objects",
    cached={"_ranges_per_type": Cached(_derive_ranges, _check_ranges)},
)
DetectionsTracks = _standin(
    "nuplan.planning.simulation.observation.observation_type.DetectionsTracks", "tracked_objects"
)


# ---------------------------------------------------------------- enums


@dataclass(frozen=True)
class EnumMember:
    """One member of a pickled enum: the enum's short name, the member name and its integer value."""

    enum: str
    name: str
    value: int


@dataclass(frozen=True)
class EnumStandIn:
    """Stands in for an enum class that the pickle rebuilds by value (REDUCE(int)); unknown values are refused."""

    qualified_name: str
    names: tuple[str, ...]

    def __call__(self, value: Any) -> EnumMember:
        """The member with integer ``value``."""
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < len(self.names):
            raise UnsafePickleError(f"{self.qualified_name}: no member with value {value!r}")
        return EnumMember(self.qualified_name.rsplit(".", 1)[1], self.names[value], value)


#: nuPlan ``SemanticMapLayer`` members by value (nuplan/common/maps/maps_datatypes.py).
SEMANTIC_MAP_LAYER_NAMES: tuple[str, ...] = (
    "LANE", "INTERSECTION", "STOP_LINE", "TURN_STOP", "CROSSWALK", "DRIVABLE_AREA", "YIELD", "TRAFFIC_LIGHT",
    "STOP_SIGN", "EXTENDED_PUDO", "SPEED_BUMP", "LANE_CONNECTOR", "BASELINE_PATHS", "BOUNDARIES", "WALKWAYS",
    "CARPARK_AREA", "PUDO", "ROADBLOCK", "ROADBLOCK_CONNECTOR", "PRECEDENCE_AREA",
)  # fmt: skip
#: nuPlan ``TrackedObjectType`` members by value.
TRACKED_OBJECT_TYPE_NAMES: tuple[str, ...] = (
    "VEHICLE", "PEDESTRIAN", "BICYCLE", "TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT", "EGO",
)  # fmt: skip
#: NavSim ``SceneFrameType`` members by value.
SCENE_FRAME_TYPE_NAMES: tuple[str, ...] = ("ORIGINAL", "SYNTHETIC")

SceneFrameType = EnumStandIn("navsim.common.enums.SceneFrameType", SCENE_FRAME_TYPE_NAMES)
TrackedObjectType = EnumStandIn(
    f"{_ACTOR}.tracked_objects_types.TrackedObjectType", TRACKED_OBJECT_TYPE_NAMES
)
SemanticMapLayer = EnumStandIn("nuplan.common.maps.maps_datatypes.SemanticMapLayer", SEMANTIC_MAP_LAYER_NAMES)


# ---------------------------------------------------------------- numpy / shapely / pathlib


def _numpy_helpers() -> dict[str, Callable[..., Any]]:
    """numpy's pickle reconstruction functions (they build arrays, dtypes and scalars from data only)."""
    try:
        from numpy._core import multiarray, numeric  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1.x
        from numpy.core import multiarray, numeric  # type: ignore[no-redef]
    return {
        "multiarray._reconstruct": multiarray._reconstruct,
        "multiarray.scalar": multiarray.scalar,
        "numeric._frombuffer": numeric._frombuffer,
    }


def _from_wkb(data: Any) -> Any:
    """shapely's WKB reader for one geometry (bytes only)."""
    if not isinstance(data, (bytes, bytearray)):
        raise UnsafePickleError(f"shapely.io.from_wkb: expected WKB bytes, got {type(data).__name__}")
    return shapely.from_wkb(bytes(data))


def _allowed_globals() -> Mapping[tuple[str, str], Any]:
    """(module, name) -> the local object that stands in for it."""
    table: dict[tuple[str, str], Any] = {}
    for standin in (
        MetricCache, MapParameters, Trajectory, PDMObservation, PDMOccupancyMap, PDMDrivableMap, PDMPath,
        InterpolatedTrajectory, TrajectorySampling, EgoState, CarFootprint, DynamicCarState, VehicleParameters,
        StateSE2, StateVector2D, TimePoint, Agent, AgentState, Waypoint, StaticObject, OrientedBox,
        SceneObjectMetadata, TrackedObjects, DetectionsTracks, SceneFrameType, TrackedObjectType, SemanticMapLayer,
    ):  # fmt: skip
        module, name = standin.qualified_name.rsplit(".", 1)
        table[(module, name)] = standin
    for prefix in ("numpy.core", "numpy._core"):
        for suffix, function in _numpy_helpers().items():
            module, name = f"{prefix}.{suffix}".rsplit(".", 1)
            table[(module, name)] = function
    table[("numpy", "dtype")] = np.dtype
    table[("numpy", "ndarray")] = np.ndarray
    table[("shapely.io", "from_wkb")] = _from_wkb
    table[("shapely.wkb", "loads")] = _from_wkb
    table[("pathlib", "PosixPath")] = pathlib.PurePosixPath
    table[("pathlib", "PurePosixPath")] = pathlib.PurePosixPath
    table[("pathlib", "WindowsPath")] = pathlib.PureWindowsPath
    table[("pathlib", "PureWindowsPath")] = pathlib.PureWindowsPath
    return table


#: The complete allow-list (read-only mapping).
ALLOWED_GLOBALS: Mapping[tuple[str, str], Any] = _allowed_globals()


class SafeUnpickler(pickle.Unpickler):
    """``pickle.Unpickler`` whose ``find_class`` only resolves ``ALLOWED_GLOBALS``; persistent ids are refused."""

    def find_class(self, module: str, name: str) -> Any:
        """The stand-in for ``module.name``; ``UnsafePickleError`` naming it otherwise."""
        try:
            return ALLOWED_GLOBALS[(module, name)]
        except (KeyError, TypeError):
            raise UnsafePickleError(
                f"refusing to unpickle global {module}.{name} (not on the allow-list)"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        """Persistent ids never occur in NavSim files."""
        raise UnsafePickleError(f"refusing persistent id {pid!r}")


def safe_load(handle: IO[bytes]) -> Any:
    """Unpickle one object from a binary stream through the allow-list."""
    return SafeUnpickler(handle).load()


def safe_loads(data: bytes) -> Any:
    """Unpickle one object from bytes through the allow-list."""
    return safe_load(io.BytesIO(data))
