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
from typing import IO, Any

import numpy as np
import shapely


class UnsafePickleError(ValueError):
    """A pickle names a global outside the allow-list, or feeds an allowed one state it cannot hold."""


# ---------------------------------------------------------------- stand-in classes


class PickledObject:
    """Holds the state of a pickled NavSim / nuPlan object as plain attributes (set by BUILD or the constructor)."""

    #: Fully-qualified name of the class this stands in for (``module.name``).
    qualified_name: str = ""

    def __setstate__(self, state: Any) -> None:
        """BUILD: a state dict, or a ``(dict | None, slots dict | None)`` pair; keys must be plain attribute names."""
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
            for key, value in part.items():
                if not isinstance(key, str) or not key.isidentifier() or key.startswith("__"):
                    raise UnsafePickleError(f"{self.qualified_name}: refusing BUILD attribute {key!r}")
                self.__dict__[key] = value

    def get(self, name: str) -> Any:
        """The attribute ``name``; ``UnsafePickleError`` naming the class when the pickle did not set it."""
        try:
            return self.__dict__[name]
        except KeyError:
            raise UnsafePickleError(f"{self.qualified_name}: pickled state has no field {name!r}") from None

    def __repr__(self) -> str:
        return f"<{self.qualified_name} {sorted(self.__dict__)}>"


def _standin(qualified_name: str, init: Callable[..., None] | None = None) -> type[PickledObject]:
    """A PickledObject subclass standing in for ``qualified_name`` (with ``init`` when the pickle REDUCEs it)."""
    namespace: dict[str, Any] = {"qualified_name": qualified_name, "__module__": __name__}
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


_NAVSIM = "navsim.planning"
_PDM = f"{_NAVSIM}.simulation.planner.pdm_planner"
_ACTOR = "nuplan.common.actor_state"

MetricCache = _standin(f"{_NAVSIM}.metric_caching.metric_cache.MetricCache")
MapParameters = _standin(f"{_NAVSIM}.metric_caching.metric_cache.MapParameters")
Trajectory = _standin("navsim.common.dataclasses.Trajectory")
PDMObservation = _standin(f"{_PDM}.observation.pdm_observation.PDMObservation")
PDMOccupancyMap = _standin(f"{_PDM}.observation.pdm_occupancy_map.PDMOccupancyMap", _init_occupancy_map)
PDMDrivableMap = _standin(f"{_PDM}.observation.pdm_occupancy_map.PDMDrivableMap", _init_drivable_map)
PDMPath = _standin(f"{_PDM}.utils.pdm_path.PDMPath", _init_path)
InterpolatedTrajectory = _standin(
    "nuplan.planning.simulation.trajectory.interpolated_trajectory.InterpolatedTrajectory", _init_trajectory
)
TrajectorySampling = _standin("nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling")
EgoState = _standin(f"{_ACTOR}.ego_state.EgoState")
CarFootprint = _standin(f"{_ACTOR}.car_footprint.CarFootprint")
DynamicCarState = _standin(f"{_ACTOR}.dynamic_car_state.DynamicCarState")
VehicleParameters = _standin(f"{_ACTOR}.vehicle_parameters.VehicleParameters", _init_vehicle)
StateSE2 = _standin(f"{_ACTOR}.state_representation.StateSE2")
StateVector2D = _standin(f"{_ACTOR}.state_representation.StateVector2D")
TimePoint = _standin(f"{_ACTOR}.state_representation.TimePoint")
Agent = _standin(f"{_ACTOR}.agent.Agent")
StaticObject = _standin(f"{_ACTOR}.static_object.StaticObject")
OrientedBox = _standin(f"{_ACTOR}.oriented_box.OrientedBox")
SceneObjectMetadata = _standin(f"{_ACTOR}.scene_object.SceneObjectMetadata")
TrackedObjects = _standin(f"{_ACTOR}.tracked_objects.TrackedObjects")
DetectionsTracks = _standin("nuplan.planning.simulation.observation.observation_type.DetectionsTracks")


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
        StateSE2, StateVector2D, TimePoint, Agent, StaticObject, OrientedBox, SceneObjectMetadata, TrackedObjects,
        DetectionsTracks, SceneFrameType, TrackedObjectType, SemanticMapLayer,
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
