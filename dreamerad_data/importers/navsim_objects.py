"""Typed access to the unpickled NavSim / nuPlan stand-ins: ego states, tracked objects, map polygons as arrays.

Every function checks the class of what it reads and raises ``UnsafePickleError`` naming the field otherwise, so a
malformed pickle gives a clear message instead of an AttributeError.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
import shapely

from dreamerad_data.importers import unpickle as up
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    STATE_SIZE,
    AgentIndex,
    AgentTracks,
    EgoStates,
    FloatArray,
    IntArray,
    Polygons,
    StateIndex,
    VehicleParameters,
    str_array,
)


def expect(value: Any, kind: type | tuple[type, ...], what: str) -> Any:
    """``value`` if it is an instance of ``kind``; ``UnsafePickleError`` naming ``what`` otherwise."""
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise up.UnsafePickleError(f"{what}: expected {names}, got {type(value).__name__}")
    return value


def number(value: Any, what: str) -> float:
    """A Python/numpy real number as float (exact for float32 and float64)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise up.UnsafePickleError(f"{what}: expected a number, got {type(value).__name__}")
    return float(value)


def integer(value: Any, what: str) -> int:
    """A Python/numpy integer as int."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise up.UnsafePickleError(f"{what}: expected an integer, got {type(value).__name__}")
    return int(value)


def sequence(value: Any, what: str) -> list[Any]:
    """A list or tuple as a list."""
    return list(expect(value, (list, tuple), what))


def time_us(time_point: Any, what: str) -> int:
    """``TimePoint`` -> integer microseconds."""
    return integer(expect(time_point, up.TimePoint, what).get("time_us"), f"{what}.time_us")


def se2(state: Any, what: str) -> tuple[float, float, float]:
    """``StateSE2`` -> (x, y, heading)."""
    expect(state, up.StateSE2, what)
    return (
        number(state.get("x"), f"{what}.x"),
        number(state.get("y"), f"{what}.y"),
        number(state.get("heading"), f"{what}.heading"),
    )


def vector2d(vector: Any, what: str) -> tuple[float, float]:
    """``StateVector2D`` -> (x, y)."""
    expect(vector, up.StateVector2D, what)
    return number(vector.get("_x"), f"{what}.x"), number(vector.get("_y"), f"{what}.y")


def ego_state(ego: Any, what: str) -> tuple[int, FloatArray]:
    """``EgoState`` -> (time [us], [11] float64 StateIndex row: rear-axle pose, ego-frame rear-axle dynamics)."""
    expect(ego, up.EgoState, what)
    footprint = expect(ego.get("_car_footprint"), up.CarFootprint, f"{what}.car_footprint")
    dynamics = expect(ego.get("_dynamic_car_state"), up.DynamicCarState, f"{what}.dynamic_car_state")
    row = np.zeros(STATE_SIZE, dtype=np.float64)
    row[StateIndex.X : StateIndex.HEADING + 1] = se2(footprint.get("rear_axle"), f"{what}.rear_axle")
    row[StateIndex.VELOCITY_X : StateIndex.VELOCITY_Y + 1] = vector2d(
        dynamics.get("_rear_axle_velocity_2d"), f"{what}.rear_axle_velocity_2d"
    )
    row[StateIndex.ACCELERATION_X : StateIndex.ACCELERATION_Y + 1] = vector2d(
        dynamics.get("_rear_axle_acceleration_2d"), f"{what}.rear_axle_acceleration_2d"
    )
    row[StateIndex.STEERING_ANGLE] = number(ego.get("_tire_steering_angle"), f"{what}.tire_steering_angle")
    row[StateIndex.STEERING_RATE] = number(dynamics.get("_tire_steering_rate"), f"{what}.tire_steering_rate")
    row[StateIndex.ANGULAR_VELOCITY] = number(dynamics.get("_angular_velocity"), f"{what}.angular_velocity")
    row[StateIndex.ANGULAR_ACCELERATION] = number(
        dynamics.get("_angular_acceleration"), f"{what}.angular_acceleration"
    )
    return time_us(ego.get("_time_point"), f"{what}.time_point"), row


def ego_states(states: list[Any], what: str) -> EgoStates:
    """A list of ``EgoState`` -> EgoStates ([T] int64 us, [T, 11] float64)."""
    rows = [ego_state(s, f"{what}[{i}]") for i, s in enumerate(states)]
    return EgoStates(
        time_us=np.array([t for t, _ in rows], dtype=np.int64),
        states=np.array([r for _, r in rows], dtype=np.float64).reshape(-1, STATE_SIZE),
    )


def interpolated_trajectory(trajectory: Any, what: str) -> EgoStates:
    """``InterpolatedTrajectory`` of EgoStates -> EgoStates."""
    expect(trajectory, up.InterpolatedTrajectory, what)
    return ego_states(sequence(trajectory.get("trajectory"), f"{what}.trajectory"), what)


def vehicle_parameters(ego: Any, what: str) -> VehicleParameters:
    """The ego's nuPlan ``VehicleParameters`` -> ours (height falls back to the footprint's, then the default)."""
    footprint = expect(
        expect(ego, up.EgoState, what).get("_car_footprint"), up.CarFootprint, f"{what}.car_footprint"
    )
    params = expect(footprint.get("_vehicle_parameters"), up.VehicleParameters, f"{what}.vehicle_parameters")
    height = params.get("height")
    if height is None:
        height = footprint.__dict__.get("_height")
    where = f"{what}.vehicle_parameters"
    return VehicleParameters(
        width_m=number(params.get("width"), f"{where}.width"),
        front_length_m=number(params.get("front_length"), f"{where}.front_length"),
        rear_length_m=number(params.get("rear_length"), f"{where}.rear_length"),
        wheel_base_m=number(params.get("wheel_base"), f"{where}.wheel_base"),
        cog_position_from_rear_axle_m=number(
            params.get("cog_position_from_rear_axle"), f"{where}.cog_position_from_rear_axle"
        ),
        height_m=VehicleParameters.height_m if height is None else number(height, f"{where}.height"),
        vehicle_name=str(params.get("vehicle_name")),
    )


def enum_name(member: Any, enum: str, what: str) -> str:
    """An ``EnumMember`` of ``enum`` -> its member name."""
    expect(member, up.EnumMember, what)
    if member.enum != enum:
        raise up.UnsafePickleError(f"{what}: expected a {enum}, got a {member.enum}")
    return member.name


def tracked_objects(detections: Any, what: str) -> list[Any]:
    """``DetectionsTracks`` -> its list of Agent / StaticObject."""
    expect(detections, up.DetectionsTracks, what)
    objects = expect(detections.get("tracked_objects"), up.TrackedObjects, f"{what}.tracked_objects")
    return sequence(objects.get("tracked_objects"), f"{what}.tracked_objects")


def object_row(obj: Any, what: str) -> tuple[str, str, FloatArray]:
    """Agent / StaticObject -> (track token, TrackedObjectType name, [8] AgentIndex row: box centre, heading,
    global velocity (0 for static objects without one), length, width, height)."""
    expect(obj, (up.Agent, up.StaticObject), what)
    metadata = expect(obj.get("_metadata"), up.SceneObjectMetadata, f"{what}.metadata")
    token = expect(metadata.get("track_token"), str, f"{what}.metadata.track_token")
    kind = enum_name(obj.get("_tracked_object_type"), "TrackedObjectType", f"{what}.tracked_object_type")
    box = expect(obj.get("_box"), up.OrientedBox, f"{what}.box")
    row = np.zeros(AGENT_STATE_SIZE, dtype=np.float64)
    row[AgentIndex.X : AgentIndex.HEADING + 1] = se2(box.get("_center"), f"{what}.box.center")
    velocity = obj.get("_velocity") if isinstance(obj, up.Agent) else obj.__dict__.get("velocity")
    if velocity is not None or isinstance(obj, up.Agent):
        row[AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1] = vector2d(velocity, f"{what}.velocity")
    row[AgentIndex.LENGTH] = number(box.get("_length"), f"{what}.box.length")
    row[AgentIndex.WIDTH] = number(box.get("_width"), f"{what}.box.width")
    row[AgentIndex.HEIGHT] = number(box.get("_height"), f"{what}.box.height")
    return token, kind, row


def agent_tracks(frames: list[Any], times_us: IntArray, what: str) -> AgentTracks:
    """Frames of ``DetectionsTracks`` -> AgentTracks; tracks in order of first appearance (frame by frame, each
    frame in its stored order: NavSim's ``unique_objects`` order), invalid where a track is absent."""
    index: dict[str, int] = {}
    types: list[str] = []
    rows: list[tuple[int, int, FloatArray]] = []
    for t, frame in enumerate(frames):
        seen: set[str] = set()
        for k, obj in enumerate(tracked_objects(frame, f"{what}[{t}]")):
            token, kind, row = object_row(obj, f"{what}[{t}].tracked_objects[{k}]")
            if token in seen:
                raise up.UnsafePickleError(f"{what}[{t}]: track {token!r} appears twice in one frame")
            seen.add(token)
            if token not in index:
                index[token] = len(types)
                types.append(kind)
            elif types[index[token]] != kind:
                raise up.UnsafePickleError(f"{what}[{t}]: track {token!r} changes type to {kind}")
            rows.append((index[token], t, row))
    states = np.zeros((len(types), len(frames), AGENT_STATE_SIZE), dtype=np.float64)
    valid = np.zeros((len(types), len(frames)), dtype=bool)
    for a, t, row in rows:
        states[a, t] = row
        valid[a, t] = True
    return AgentTracks(str_array(index), str_array(types), times_us, states, valid)


def polygons(geometries: list[Any], what: str) -> Polygons:
    """shapely Polygons -> ragged Polygons (unclosed rings, exterior first, then holes, vertex order kept)."""
    vertices: list[FloatArray] = []
    ring_lengths: list[int] = []
    rings_per_polygon: list[int] = []
    for m, geometry in enumerate(geometries):
        expect(geometry, shapely.Polygon, f"{what}[{m}]")
        if geometry.is_empty:
            raise up.UnsafePickleError(f"{what}[{m}]: empty polygon")
        rings = [geometry.exterior, *geometry.interiors]
        for ring in rings:
            coords = shapely.get_coordinates(ring)[:-1]
            vertices.append(coords)
            ring_lengths.append(coords.shape[0])
        rings_per_polygon.append(len(rings))
    return Polygons(
        vertices=np.concatenate(vertices).astype(np.float64)
        if vertices
        else np.zeros((0, 2), dtype=np.float64),
        ring_offsets=np.concatenate([[0], np.cumsum(ring_lengths)]).astype(np.int64),
        polygon_offsets=np.concatenate([[0], np.cumsum(rings_per_polygon)]).astype(np.int64),
    )


def poses(trajectory: Any, what: str) -> FloatArray:
    """NavSim ``Trajectory`` -> its poses as a float64 copy [N, 3] (float32 upcast exactly)."""
    expect(trajectory, up.Trajectory, what)
    array = expect(trajectory.get("poses"), np.ndarray, f"{what}.poses")
    if array.dtype.kind != "f" or array.ndim != 2 or array.shape[1] != 3:
        raise up.UnsafePickleError(
            f"{what}.poses: expected a float [N, 3] array, got {array.dtype} {array.shape}"
        )
    return np.array(array, dtype=np.float64)
