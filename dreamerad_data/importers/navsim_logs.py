"""NavSim logs read and cut into scenes as NavSim's metric caching does, without nuplan / navsim.

A NavSim log (``navsim_logs/<split>/<log_name>.pkl``, the files NavSim's ``SceneLoader`` reads) is a plain pickle
of a list of frame dicts at 2 Hz. ``read_log`` unpickles one through the allow-list (``unpickle.safe_loads``),
checks it and returns its frames as arrays (``LogFrames``); ``cut_scenes`` cuts it into scenes as NavSim's
``filter_scenes`` does and computes, per scene, every part of NavSim's ``MetricCache`` that needs no map
(``LogScene``). The map-dependent parts (drivable map, lane graph, route lanes and centerline, PDM-Closed's
reference) come from the map reader and ``dreamerad_data.prepare``; ``LogScene.scene_inputs`` joins the two.

What NavSim does, and so what this module computes (navsim @ 0a380a9, nuplan-devkit v1.2; ``h`` history frames,
``i0 = h - 1`` the current frame of a window, an *iteration* ``k`` is window frame ``i0 + k``):

1. Windows (``filter_scenes``): ``frames[i : i + h + f]`` for ``i = 0, frame_interval, ...``; windows shorter
   than ``h + f`` are dropped, and with ``has_route`` those whose current frame has no ``roadblock_ids``. The
   scene token is the current frame's token; log name, scene token and map location are read there too.
2. Ego status (``Scene._build_ego_status``): rear axle ``(x, y)`` from ``ego2global_translation``, heading
   ``Quaternion(*ego2global_rotation).yaw_pitch_roll[0]``, velocity ``ego_dynamic_state[:2]`` and acceleration
   ``[2:]`` as float32. As a nuPlan ``EgoState`` (``EgoState.build_from_rear_axle``; steering, yaw rate and their
   derivatives 0) the footprint stores the box centre, and the rear axle NavSim reads back is the centre moved
   back again (``CarFootprint.rear_axle``): that round trip is repeated here, so poses are the ones NavSim used.
3. ``ego_state`` = iteration 0; ``past_human_trajectory`` = iterations -3 ... 0 (-1.5 ... 0 s,
   ``sample_past_indices``); ``human_trajectory`` = the rear axles of iterations 1 ... 8 relative to iteration 0
   (nuPlan ``absolute_to_relative_poses``: 3x3 matrices, the inverse of the first, heading ``arctan2``).
4. Boxes (``annotations_to_detection_tracks``): each frame's ``gt_boxes`` are in that frame's ego rear-axle frame;
   the box centre is rotated by the ego heading and the rear axle added, its heading ``normalize_angle(heading +
   ego heading)`` (normalised twice, as NavSim does); vehicles, pedestrians and bicycles get their velocity rotated
   by the ego heading, other objects velocity 0. ``TrackedObjects`` sorts a frame's objects by type (stable).
5. ``past_detections_tracks`` = iterations -3, -2, -1 as they are (no interpolation).
6. Agents (``_interpolate_gt_observation``): iterations 0 ... 8 at relative times ``k * 0.5`` s, per track token
   the states ``(x, y, heading, vx, vy)`` of the frames it is in (type and box size from its first frame), the
   heading unwrapped (``np.unwrap``) and linearly interpolated (scipy ``interp1d``) at ``j * 0.1`` s,
   ``j = 0 ... 40``, wherever ``start <= t <= end`` (``5k * 0.1 == k * 0.5`` in floating point, so a track is
   there from the frame of its first to that of its last annotation); across a gap in the middle it is
   interpolated, not dropped; the heading is normalised again. A track seen in one frame only is copied unchanged
   into **all** 41 frames. Each frame lists the tracks in order of first appearance, then sorted by type (stable).
7. Traffic lights (``_interpolate_traffic_light_status``): the status of iteration ``k`` holds for 0.1 s frames
   ``5k ... 5k + 4`` (``j // 5``), 41 frames; ``is_red`` True is RED, False GREEN. NavSim keeps only the RED
   connectors on the route (``_get_traffic_light_geometries``; the map's part); here every reported connector.
8. Headings: ``sin``, ``cos`` and ``arctan2`` of single numbers use the C library (``math``), as NavSim's
   one-number-at-a-time numpy calls did; numpy 2's vectorised float64 ``sin`` / ``cos`` can differ in the last bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from dreamerad_data.importers import cached_state as cs
from dreamerad_data.importers import unpickle as up
from dreamerad_data.scene import SceneIdentity
from eval.pdm.frame_pairs import adjacent_frames
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    AGENT_TYPES,
    FRAME_INTERVAL_S,
    FRAME_INTERVAL_US,
    NUM_SCORING_FRAMES,
    NUM_TRAJECTORY_POSES,
    STATE_SIZE,
    TRACKED_OBJECT_TYPES,
    AgentIndex,
    AgentTracks,
    BoolArray,
    EgoStates,
    FloatArray,
    IntArray,
    LaneGraph,
    MapPolygons,
    Route,
    SceneInputs,
    StateIndex,
    StrArray,
    TrafficLights,
    TrafficLightStatus,
    VehicleParameters,
    str_array,
)

#: nuPlan's map locations (``gpkg_mapsdb.MAP_LOCATIONS``); ``Scene._build_map_api`` asserts one of them.
MAP_LOCATIONS: tuple[str, ...] = ("sg-one-north", "us-ma-boston", "us-nv-las-vegas-strip", "us-pa-pittsburgh-hazelwood")
#: Log box names -> nuPlan ``TrackedObjectType`` names (``navsim_scenario_utils.tracked_object_types``).
OBJECT_TYPES: Mapping[str, str] = {
    "vehicle": "VEHICLE",
    "pedestrian": "PEDESTRIAN",
    "bicycle": "BICYCLE",
    "traffic_cone": "TRAFFIC_CONE",
    "barrier": "BARRIER",
    "czone_sign": "CZONE_SIGN",
    "generic_object": "GENERIC_OBJECT",
    "ego": "EGO",
}
#: Cameras ``Cameras.from_camera_dict`` indexes in every frame, sensors on or off.
CAMERA_NAMES: tuple[str, ...] = ("CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2", "CAM_B0")
#: Frame keys NavSim reads while caching (``Scene.from_scene_dict_list``), and the annotation keys.
FRAME_KEYS: tuple[str, ...] = (
    "token", "timestamp", "log_name", "scene_token", "map_location", "roadblock_ids", "traffic_lights",
    "ego2global_translation", "ego2global_rotation", "ego_dynamic_state", "driving_command", "anns", "cams",
    "lidar_path",
)  # fmt: skip
ANNOTATION_KEYS: tuple[str, ...] = ("gt_boxes", "gt_names", "gt_velocity_3d", "instance_tokens", "track_tokens")

#: Log frame step [us] (``NavSimScenario.database_interval``, 0.5 s) and the gaps a log may have between frames:
#: more than 1.5 steps is a missing frame, less than half a step a duplicated one.
LOG_INTERVAL_US: int = 500_000
LOG_INTERVAL_S: float = 0.5
MAX_FRAME_GAP_US: int = 750_000
MIN_FRAME_GAP_US: int = 250_000
#: navtest / navtrain scene filter (``scene_filter/navtest.yaml``).
NUM_HISTORY_FRAMES: int = 4
NUM_FUTURE_FRAMES: int = 10
#: Past ego states of ``past_human_trajectory`` (-1.5 ... 0 s) and past detection frames (-1.5 ... -0.5 s).
NUM_PAST_STATES: int = 4
NUM_PAST_DETECTIONS: int = 3
#: Scoring horizon [s] (``proposal_sampling``: 40 poses at 0.1 s) and annotation frames it needs (0 ... 4 s).
HORIZON_S: float = 4.0
NUM_ANNOTATION_FRAMES: int = int(HORIZON_S / LOG_INTERVAL_S) + 1
#: 0.1 s frames per log frame (``int(0.5 / 0.1)``).
FRAMES_PER_LOG_FRAME: int = int(LOG_INTERVAL_S / FRAME_INTERVAL_S)
#: ``BoundingBoxIndex`` columns of ``gt_boxes``.
BOX_X, BOX_Y, BOX_LENGTH, BOX_WIDTH, BOX_HEIGHT, BOX_HEADING = 0, 1, 3, 4, 5, 6
#: ``pyquaternion``'s unit tolerance: a quaternion is normalised first when ``|1 - q.q| >= 1e-14``.
QUATERNION_UNIT_TOL: float = 1e-14


class LogError(ValueError):
    """A log that cannot be read or cut; the one-line message names the log, the frame (token, or index when the
    token is unknown) and the field."""

    def __init__(
        self, log_name: str, field_name: str, problem: str, token: str | None = None, frame: int | None = None
    ) -> None:
        where = f"log {log_name}"
        if token is not None:
            where += f", token {token}"
        elif frame is not None:
            where += f", frame {frame}"
        super().__init__(f"{where}: {field_name}: {problem}")
        self.log_name = log_name
        self.field_name = field_name
        self.token = token
        self.frame = frame


# ---------------------------------------------------------------- the log


@dataclass(frozen=True)
class LogFrames:
    """One NavSim log as arrays, ``F`` frames at 2 Hz in file order, ``N`` boxes of all frames.

    ``tokens: [F] str``; ``timestamps_us: [F] int64`` strictly increasing, 0.25 ... 0.75 s apart;
    ``ego_poses: [F, 3] float64`` rear axle x, y [m] and heading [rad] (global, as ``EgoStatus.ego_pose``);
    ``ego_velocity``, ``ego_acceleration: [F, 2] float32`` rear axle, ego frame; ``driving_command: [F, 4] int64``;
    the route ``route_ids: [R] str`` with ``route_offsets: [F + 1] int64`` (frame ``f``'s ``roadblock_ids`` are
    ``route_ids[route_offsets[f]:route_offsets[f + 1]]``); ``traffic_lights`` ``[K, F]`` RED / GREEN, UNKNOWN where
    a frame does not report a connector (connectors in order of first appearance); boxes ``box_offsets: [F + 1]
    int64``, ``boxes: [N, 7] float64`` as logged (ego frame, ``BoundingBoxIndex`` columns), ``box_types: [N] str``
    nuPlan TrackedObjectType names, ``box_velocity: [N, 3] float64`` (ego frame), ``instance_tokens``,
    ``track_tokens: [N] str``.
    """

    path: Path
    log_name: str
    scene_token: str
    map_location: str
    tokens: StrArray
    timestamps_us: IntArray
    ego_poses: FloatArray
    ego_velocity: npt.NDArray[np.float32]
    ego_acceleration: npt.NDArray[np.float32]
    driving_command: IntArray
    route_ids: StrArray
    route_offsets: IntArray
    traffic_lights: TrafficLights
    box_offsets: IntArray
    boxes: FloatArray
    box_types: StrArray
    box_velocity: FloatArray
    instance_tokens: StrArray
    track_tokens: StrArray

    @property
    def num_frames(self) -> int:
        """F."""
        return int(self.tokens.shape[0])

    def roadblock_ids(self, frame: int) -> StrArray:
        """``[R_f] str``: the route of frame ``frame`` (``roadblock_ids``, in log order)."""
        return self.route_ids[self.route_offsets[frame] : self.route_offsets[frame + 1]]

    def frame_boxes(self, frame: int) -> slice:
        """The rows of frame ``frame`` in the box arrays."""
        return slice(int(self.box_offsets[frame]), int(self.box_offsets[frame + 1]))


#: Builds the LogError of one frame from (field, problem).
Fail = Callable[[str, str], LogError]


def _error(log: str, index: int, token: str | None) -> Fail:
    def fail(field_name: str, problem: str) -> LogError:
        return LogError(log, field_name, problem, token, index)

    return fail


def _get(frame: Mapping[str, Any], key: str, fail: Fail) -> Any:
    if key not in frame:
        raise fail(key, "missing")
    return frame[key]


def _string(value: Any, field_name: str, fail: Fail) -> str:
    if not isinstance(value, str) or not value:
        raise fail(field_name, f"expected a non-empty str, got {type(value).__name__} {value!r}"[:120])
    return value


def _float_array(value: Any, field_name: str, shape: tuple[int | None, ...], fail: Fail) -> FloatArray:
    try:
        array = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything numpy cannot take is this field's problem
        raise fail(field_name, f"not numeric ({type(value).__name__})") from None
    if array.dtype.kind not in "fiu" or array.ndim != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape)
    ):
        raise fail(field_name, f"expected a numeric array of shape {shape}, got {array.dtype} {array.shape}")
    if array.size and not np.isfinite(array).all():
        raise fail(field_name, "non-finite value")
    return array


def _strings(value: Any, field_name: str, count: int | None, fail: Fail) -> list[str]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise fail(field_name, f"expected a list of non-empty str, got {type(value).__name__}")
    if count is not None and len(value) != count:
        raise fail(field_name, f"{len(value)} entries, gt_boxes has {count}")
    return list(value)


def quaternion_yaw(q: FloatArray) -> float:
    """``pyquaternion.Quaternion(*q).yaw_pitch_roll[0]`` of ``q = [w, x, y, z]``: normalised first unless
    ``|1 - q.q| < 1e-14``, then ``arctan2(2 (w z - x y), 1 - 2 (y^2 + z^2))``."""
    q = np.asarray([float(v) for v in q])
    squares = np.dot(q, q)
    if not abs(1.0 - squares) < QUATERNION_UNIT_TOL:
        norm = math.sqrt(squares)
        if norm > 0:
            q = q / norm
    return math.atan2(2 * (q[0] * q[3] - q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))


def _traffic_light_list(value: Any, fail: Fail) -> list[tuple[str, bool]]:
    if not isinstance(value, (list, tuple)):
        raise fail("traffic_lights", f"expected a list of (lane_connector_id, is_red), got {type(value).__name__}")
    lights: list[tuple[str, bool]] = []
    seen: set[str] = set()
    for entry in value:
        if not isinstance(entry, (list, tuple)) or len(entry) != 2:
            raise fail("traffic_lights", f"entry {entry!r} is not a (lane_connector_id, is_red) pair"[:120])
        connector, is_red = entry
        if isinstance(connector, (bool, np.bool_)) or not isinstance(connector, (int, np.integer, str)):
            raise fail("traffic_lights", f"lane connector id {connector!r} is not an int or str")
        if not isinstance(is_red, (bool, np.bool_)):
            raise fail("traffic_lights", f"is_red of connector {connector} is {type(is_red).__name__}, not bool")
        cid = str(connector)
        if cid in seen:
            raise fail("traffic_lights", f"connector {cid} reported twice")
        seen.add(cid)
        lights.append((cid, bool(is_red)))
    return lights


@dataclass
class _FrameParts:
    """One checked frame before the log's arrays are assembled."""

    token: str
    timestamp_us: int
    names: tuple[str, str, str]  # log_name, scene_token, map_location
    pose: tuple[float, float, float]
    velocity: npt.NDArray[np.float32]
    acceleration: npt.NDArray[np.float32]
    command: IntArray
    route: list[str]
    lights: list[tuple[str, bool]]
    boxes: FloatArray
    types: list[str]
    box_velocity: FloatArray
    instance_tokens: list[str]
    track_tokens: list[str]


def _frame_parts(frame: Any, index: int, log: str) -> _FrameParts:
    """Check one frame dict as NavSim reads it and take out its parts."""
    fail = _error(log, index, None)
    if not isinstance(frame, dict):
        raise fail("frame", f"expected a dict, got {type(frame).__name__}")
    token = frame.get("token")
    fail = _error(log, index, token if isinstance(token, str) and token else None)
    for key in FRAME_KEYS:
        _get(frame, key, fail)
    token = _string(token, "token", fail)
    timestamp = frame["timestamp"]
    if isinstance(timestamp, (bool, np.bool_)) or not isinstance(timestamp, (int, np.integer)):
        raise fail("timestamp", f"expected integer microseconds, got {type(timestamp).__name__}")
    names = tuple(_string(frame[k], k, fail) for k in ("log_name", "scene_token", "map_location"))
    if names[2] not in MAP_LOCATIONS:
        raise fail("map_location", f"{names[2]!r} is not a nuPlan map location (one of {', '.join(MAP_LOCATIONS)})")
    translation = _float_array(frame["ego2global_translation"], "ego2global_translation", (3,), fail)
    rotation = _float_array(frame["ego2global_rotation"], "ego2global_rotation", (4,), fail)
    dynamic = frame["ego_dynamic_state"]
    if isinstance(dynamic, np.ndarray):
        dynamic = dynamic.tolist()
    if not isinstance(dynamic, (list, tuple)) or len(dynamic) != 4:
        raise fail("ego_dynamic_state", "expected exactly 4 numbers [vx, vy, ax, ay]")
    _float_array(list(dynamic), "ego_dynamic_state", (4,), fail)
    command = _float_array(frame["driving_command"], "driving_command", (4,), fail)
    route = _strings(frame["roadblock_ids"], "roadblock_ids", None, fail)
    lights = _traffic_light_list(frame["traffic_lights"], fail)
    cams = frame["cams"]
    if not isinstance(cams, dict) or any(name not in cams for name in CAMERA_NAMES):
        raise fail("cams", f"must hold all of {', '.join(CAMERA_NAMES)}")
    if not isinstance(frame["lidar_path"], str):
        raise fail("lidar_path", f"expected a str, got {type(frame['lidar_path']).__name__}")
    anns = frame["anns"]
    if not isinstance(anns, dict):
        raise fail("anns", f"expected a dict, got {type(anns).__name__}")
    for key in ANNOTATION_KEYS:
        _get(anns, key, lambda k, p: fail(f"anns.{k}", p))
    boxes = _float_array(anns["gt_boxes"], "anns.gt_boxes", (None, 7), fail).astype(np.float64)
    count = boxes.shape[0]
    box_velocity = _float_array(anns["gt_velocity_3d"], "anns.gt_velocity_3d", (count, 3), fail).astype(np.float64)
    names_list = _strings(anns["gt_names"], "anns.gt_names", count, fail)
    unknown = sorted(set(names_list) - set(OBJECT_TYPES))
    if unknown:
        raise fail("anns.gt_names", f"unknown object name {unknown[0]!r} (NavSim knows {', '.join(OBJECT_TYPES)})")
    instance_tokens = _strings(anns["instance_tokens"], "anns.instance_tokens", count, fail)
    track_tokens = _strings(anns["track_tokens"], "anns.track_tokens", count, fail)
    if len(set(track_tokens)) != count:
        duplicate = next(t for t in track_tokens if track_tokens.count(t) > 1)
        raise fail("anns.track_tokens", f"track {duplicate} appears twice in the frame")
    pose = (float(translation[0]), float(translation[1]), quaternion_yaw(rotation))
    return _FrameParts(
        token=token,
        timestamp_us=int(timestamp),
        names=names,  # type: ignore[arg-type]
        pose=pose,
        velocity=np.array(dynamic[:2], dtype=np.float32),
        acceleration=np.array(dynamic[2:], dtype=np.float32),
        command=command.astype(np.int64),
        route=route,
        lights=lights,
        boxes=boxes,
        types=[OBJECT_TYPES[n] for n in names_list],
        box_velocity=box_velocity,
        instance_tokens=instance_tokens,
        track_tokens=track_tokens,
    )


def _check_sequence(parts: list[_FrameParts], log: str) -> None:
    """One log name / scene token / map location; unique tokens; no missing or duplicated frames."""
    first = parts[0]
    for index, part in enumerate(parts):
        fail = _error(log, index, part.token)
        for key, have, want in zip(("log_name", "scene_token", "map_location"), part.names, first.names):
            if have != want:
                raise fail(key, f"{have!r} differs from the log's first frame ({want!r})")
    seen: dict[str, int] = {}
    for index, part in enumerate(parts):
        if part.token in seen:
            raise LogError(log, "token", f"duplicated frame (frames {seen[part.token]} and {index})", part.token)
        seen[part.token] = index
    for index in range(1, len(parts)):
        gap = parts[index].timestamp_us - parts[index - 1].timestamp_us
        fail = _error(log, index, parts[index].token)
        if gap < MIN_FRAME_GAP_US:
            raise fail("timestamp", f"{gap} us after the previous frame: duplicated or out-of-order frame")
        if gap > MAX_FRAME_GAP_US:
            raise fail("timestamp", f"{gap} us after the previous frame (0.5 s expected): missing frame")


def _log_traffic_lights(parts: list[_FrameParts]) -> TrafficLights:
    ids: dict[str, int] = {}
    for part in parts:
        for cid, _ in part.lights:
            ids.setdefault(cid, len(ids))
    status = np.full((len(ids), len(parts)), int(TrafficLightStatus.UNKNOWN), dtype=np.int8)
    for f, part in enumerate(parts):
        for cid, is_red in part.lights:
            status[ids[cid], f] = int(TrafficLightStatus.RED if is_red else TrafficLightStatus.GREEN)
    times = np.array([p.timestamp_us for p in parts], dtype=np.int64)
    return TrafficLights(str_array(ids), times, status)


def _offsets(counts: Sequence[int]) -> IntArray:
    return np.concatenate([[0], np.cumsum(np.asarray(counts, dtype=np.int64))]).astype(np.int64)


def read_log(path: str | Path) -> LogFrames:
    """Read and check one NavSim log pickle (allow-list unpickler; ``LogError`` naming the log, the frame and the
    field for a truncated pickle, a missing key, a bad value, a map location NavSim rejects, or missing,
    duplicated or mixed-up frames)."""
    path = Path(path)
    log = path.name[: -len(".pkl")] if path.name.endswith(".pkl") else path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LogError(log, "file", f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        frames = up.safe_loads(data)
    except up.UnsafePickleError as exc:
        raise LogError(log, "pickle", str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - any failure of a malformed stream is this file's problem
        raise LogError(log, "pickle", f"truncated or corrupt pickle ({type(exc).__name__}: {exc})") from None
    if not isinstance(frames, list) or not frames:
        raise LogError(log, "frames", f"expected a non-empty list of frame dicts, got {type(frames).__name__}")
    parts = [_frame_parts(frame, index, log) for index, frame in enumerate(frames)]
    _check_sequence(parts, log)
    routes = [p.route for p in parts]
    return LogFrames(
        path=path,
        log_name=parts[0].names[0],
        scene_token=parts[0].names[1],
        map_location=parts[0].names[2],
        tokens=str_array(p.token for p in parts),
        timestamps_us=np.array([p.timestamp_us for p in parts], dtype=np.int64),
        ego_poses=np.array([p.pose for p in parts], dtype=np.float64),
        ego_velocity=np.array([p.velocity for p in parts], dtype=np.float32).reshape(-1, 2),
        ego_acceleration=np.array([p.acceleration for p in parts], dtype=np.float32).reshape(-1, 2),
        driving_command=np.array([p.command for p in parts], dtype=np.int64).reshape(-1, 4),
        route_ids=str_array(r for route in routes for r in route),
        route_offsets=_offsets([len(r) for r in routes]),
        traffic_lights=_log_traffic_lights(parts),
        box_offsets=_offsets([p.boxes.shape[0] for p in parts]),
        boxes=np.concatenate([p.boxes for p in parts]).reshape(-1, 7),
        box_types=str_array(t for p in parts for t in p.types),
        box_velocity=np.concatenate([p.box_velocity for p in parts]).reshape(-1, 3),
        instance_tokens=str_array(t for p in parts for t in p.instance_tokens),
        track_tokens=str_array(t for p in parts for t in p.track_tokens),
    )


def read_logs(directory: str | Path) -> list[LogFrames]:
    """Every ``*.pkl`` log of a folder (e.g. ``navsim_logs/test``), by file name."""
    return [read_log(p) for p in sorted(Path(directory).glob("*.pkl"))]


# ---------------------------------------------------------------- nuPlan's ego and box arithmetic


def _ego_rows(log: LogFrames, frames: IntArray, vehicle: VehicleParameters) -> FloatArray:
    """``[len(frames), 11]`` StateIndex rows of the log frames as NavSim's EgoStates hold them: the rear axle
    after the centre round trip (``build_from_rear_axle``, then ``CarFootprint.rear_axle``), float32 dynamics."""
    to_center = cs.rear_axle_to_center_m(vehicle.front_length_m, vehicle.rear_length_m)
    rows = np.zeros((frames.shape[0], STATE_SIZE), dtype=np.float64)
    for row, f in zip(rows, frames.tolist()):
        x, y, heading = (np.float64(v) for v in log.ego_poses[f])
        center = cs.translate_longitudinally(x, y, heading, to_center)
        row[StateIndex.X : StateIndex.HEADING + 1] = cs.rear_axle_pose(
            center, vehicle.front_length_m, vehicle.rear_length_m
        )
        row[StateIndex.VELOCITY_X : StateIndex.VELOCITY_Y + 1] = log.ego_velocity[f]
        row[StateIndex.ACCELERATION_X : StateIndex.ACCELERATION_Y + 1] = log.ego_acceleration[f]
    return rows


def normalize_angle(angle: float) -> float:
    """NavSim ``normalize_angle``: ``arctan2(sin, cos)``, in [-pi, pi]. Scalar C-library functions: NavSim applies
    it to one number at a time, and numpy's vectorised float64 ``sin`` may differ from them in the last bit."""
    return math.atan2(math.sin(angle), math.cos(angle))


def relative_poses(poses: FloatArray) -> FloatArray:
    """nuPlan ``absolute_to_relative_poses``: ``[n, 3]`` global poses -> ``[n, 3]`` in the frame of the first
    (3x3 matrices, ``np.linalg.inv`` of the first, heading ``arctan2(m10, m00)``)."""
    matrices = np.array(
        [[[math.cos(h), -math.sin(h), x], [math.sin(h), math.cos(h), y], [0, 0, 1]] for x, y, h in poses.tolist()]
    )
    relative = np.linalg.inv(matrices[0]) @ matrices
    return np.array([[m[0, 2], m[1, 2], math.atan2(m[1, 0], m[0, 0])] for m in relative], dtype=np.float64)


@dataclass(frozen=True)
class _FrameObjects:
    """A frame's objects in NavSim's order (sorted by type, stable): track tokens, type names, ``[n, 8]``
    AgentIndex rows (global)."""

    tokens: list[str]
    types: list[str]
    rows: FloatArray


def _frame_objects(log: LogFrames, frame: int, ego_row: FloatArray) -> _FrameObjects:
    """``annotations_to_detection_tracks`` of one log frame with that frame's ego state (module doc, step 4)."""
    rows_slice = log.frame_boxes(frame)
    boxes, velocity = log.boxes[rows_slice], log.box_velocity[rows_slice]
    types, tokens = log.box_types[rows_slice].tolist(), log.track_tokens[rows_slice].tolist()
    rear_x, rear_y, ego_heading = (float(v) for v in ego_row[: StateIndex.HEADING + 1])
    sin, cos = math.sin(ego_heading), math.cos(ego_heading)
    rows = np.zeros((len(tokens), AGENT_STATE_SIZE), dtype=np.float64)
    for row, box, vel, kind in zip(rows, boxes, velocity, types):
        local_x, local_y, local_heading = box[BOX_X], box[BOX_Y], box[BOX_HEADING]
        rotated_x = local_x * cos - local_y * sin
        rotated_y = local_x * sin + local_y * cos
        rotated_heading = normalize_angle(float(local_heading) + ego_heading)
        row[AgentIndex.X] = rotated_x + rear_x
        row[AgentIndex.Y] = rotated_y + rear_y
        row[AgentIndex.HEADING] = normalize_angle(rotated_heading)
        if kind in AGENT_TYPES:
            row[AgentIndex.VELOCITY_X] = vel[0] * cos - vel[1] * sin
            row[AgentIndex.VELOCITY_Y] = vel[0] * sin + vel[1] * cos
        row[AgentIndex.LENGTH : AgentIndex.HEIGHT + 1] = box[[BOX_LENGTH, BOX_WIDTH, BOX_HEIGHT]]
    order = sorted(range(len(tokens)), key=lambda k: TRACKED_OBJECT_TYPES.index(types[k]))
    return _FrameObjects([tokens[k] for k in order], [types[k] for k in order], rows[order])


def _tracks(frames: Sequence[_FrameObjects], times_us: IntArray) -> AgentTracks:
    """Frames of objects -> AgentTracks, tracks in order of first appearance frame by frame."""
    index: dict[str, int] = {}
    types: list[str] = []
    for frame in frames:
        for token, kind in zip(frame.tokens, frame.types):
            if token not in index:
                index[token] = len(types)
                types.append(kind)
    states = np.zeros((len(types), len(frames), AGENT_STATE_SIZE), dtype=np.float64)
    valid = np.zeros((len(types), len(frames)), dtype=bool)
    for t, frame in enumerate(frames):
        rows = [index[token] for token in frame.tokens]
        states[rows, t] = frame.rows
        valid[rows, t] = True
    return AgentTracks(str_array(index), str_array(types), times_us.astype(np.int64), states, valid)


def _interpolated_frames(objects: Sequence[_FrameObjects]) -> list[_FrameObjects]:
    """``_interpolate_gt_observation`` (module doc, step 6): objects of the 2 Hz iterations 0 ... 8 -> 41 frames
    at 0.1 s."""
    knot_times = np.arange(0, len(objects), 1, dtype=float) * LOG_INTERVAL_S
    times = np.arange(0, NUM_SCORING_FRAMES, 1, dtype=float) * FRAME_INTERVAL_S
    first: dict[str, tuple[str, FloatArray]] = {}
    knots: dict[str, list[float]] = {}
    states: dict[str, list[FloatArray]] = {}
    for time_s, frame in zip(knot_times.tolist(), objects):
        for token, kind, row in zip(frame.tokens, frame.types, frame.rows):
            if token not in first:
                first[token] = (kind, row)
                knots[token], states[token] = [], []
            knots[token].append(time_s)
            states[token].append(row[AgentIndex.X : AgentIndex.VELOCITY_Y + 1])
    per_frame: list[list[tuple[str, str, FloatArray]]] = [[] for _ in times]
    for token, (kind, initial) in first.items():
        x = np.array(knots[token])
        if x[0] == x[-1]:
            for entries in per_frame:
                entries.append((token, kind, initial))
            continue
        y = np.array(states[token])
        y[:, 2] = np.unwrap(y[:, 2], axis=0)
        inside = np.flatnonzero((x[0] <= times) & (times <= x[-1]))
        hi = np.searchsorted(x, times[inside]).clip(1, len(x) - 1)
        lo = hi - 1
        slope = (y[hi] - y[lo]) / (x[hi] - x[lo])[:, None]
        values = slope * (times[inside] - x[lo])[:, None] + y[lo]
        values[:, 2] = [normalize_angle(h) for h in values[:, 2].tolist()]
        for t, value in zip(inside.tolist(), values):
            row = initial.copy()
            row[AgentIndex.X : AgentIndex.VELOCITY_Y + 1] = value
            if kind not in AGENT_TYPES:
                row[AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1] = 0.0
            per_frame[t].append((token, kind, row))
    result = []
    for entries in per_frame:
        entries.sort(key=lambda e: TRACKED_OBJECT_TYPES.index(e[1]))
        rows = np.array([e[2] for e in entries], dtype=np.float64).reshape(-1, AGENT_STATE_SIZE)
        result.append(_FrameObjects([e[0] for e in entries], [e[1] for e in entries], rows))
    return result


# ---------------------------------------------------------------- scenes


@dataclass(frozen=True)
class LogScene:
    """One scene cut from a log: identity, route and the map-free parts of NavSim's metric cache, in the shapes of
    ``eval.pdm.inputs.SceneInputs``.

    ``frame_tokens: [h + f] str`` the window; ``roadblock_ids: [R] str`` the current frame's route (as logged,
    duplicates kept; NavSim dedups them when it loads the route); ``initial`` one state, ``past`` 4 states (-1.5 ...
    0 s), ``human_future: [8, 3] float64`` (0.5 ... 4 s, ego frame); ``agents`` 41 frames (0 ... 4 s at 0.1 s);
    ``past_agents`` 3 frames (-1.5 ... -0.5 s); ``traffic_lights`` every connector the scene's frames report,
    ``[K, 41]`` at the agents' times (RED / GREEN; UNKNOWN where a frame does not report it).
    ``previous_token`` the frame before it as NavSim pairs frames for extended comfort (None for the first).
    """

    token: str
    log_name: str
    scene_token: str
    map_location: str
    timestamp_us: int
    previous_token: str | None
    frame_tokens: StrArray
    roadblock_ids: StrArray
    initial: EgoStates
    past: EgoStates
    human_future: FloatArray
    agents: AgentTracks
    past_agents: AgentTracks
    traffic_lights: TrafficLights
    vehicle: VehicleParameters

    def identity(self, split: str = "test") -> SceneIdentity:
        """The scene's ``SceneIdentity`` (kind ``navsim``), as the metric-cache importer sets it."""
        return SceneIdentity(self.token, self.log_name, self.timestamp_us, split, "navsim", self.previous_token)

    def scene_inputs(
        self, map: MapPolygons, lanes: LaneGraph, route: Route, reference: EgoStates, reference_kind: str
    ) -> SceneInputs:
        """``SceneInputs`` from these parts and the map-dependent ones (the map reader's drivable map, lane graph
        and route; PDM-Closed's or another reference trajectory)."""
        return SceneInputs(
            token=self.token,
            initial=self.initial,
            past=self.past,
            human_future=self.human_future,
            reference=reference,
            reference_kind=reference_kind,
            map=map,
            lanes=lanes,
            route=route,
            agents=self.agents,
            past_agents=self.past_agents,
            traffic_lights=self.traffic_lights,
            vehicle=self.vehicle,
        )


def scene_windows(
    log: LogFrames,
    history: int = NUM_HISTORY_FRAMES,
    future: int = NUM_FUTURE_FRAMES,
    frame_interval: int = 1,
    has_route: bool = True,
) -> list[int]:
    """First frames of the windows ``filter_scenes`` keeps (module doc, step 1)."""
    size = history + future
    starts = range(0, log.num_frames, frame_interval)
    return [
        s
        for s in starts
        if s + size <= log.num_frames and not (has_route and log.roadblock_ids(s + history - 1).size == 0)
    ]


def selected_windows(
    window_tokens: Sequence[str], tokens: Collection[str] | None = None, limit: int | None = None
) -> list[int]:
    """Positions of the windows ``filter_scenes`` keeps of one log's windows (``window_tokens``: their current
    frames' tokens, in log order): with ``tokens`` those whose current frame is one of them, then the first
    ``limit`` of these (what is left of ``max_scenes``, which counts kept windows)."""
    kept = [k for k, token in enumerate(window_tokens) if tokens is None or token in tokens]
    return kept if limit is None else kept[:limit]

def _scene(log: LogFrames, start: int, history: int, future: int, vehicle: VehicleParameters) -> LogScene:
    current = start + history - 1
    frames = np.arange(current - NUM_PAST_STATES + 1, current + NUM_ANNOTATION_FRAMES, dtype=np.int64)
    rows = dict(zip(frames.tolist(), _ego_rows(log, frames, vehicle)))
    times = log.timestamps_us
    t0 = int(times[current])
    past_frames = frames[:NUM_PAST_STATES]
    future_frames = np.arange(current, current + NUM_ANNOTATION_FRAMES)
    objects = {f: _frame_objects(log, f, rows[f]) for f in frames.tolist()}
    scoring_times = t0 + FRAME_INTERVAL_US * np.arange(NUM_SCORING_FRAMES, dtype=np.int64)
    detection_frames = past_frames[:NUM_PAST_DETECTIONS].tolist()
    lights = log.traffic_lights
    light_frames = future_frames[np.arange(NUM_SCORING_FRAMES) // FRAMES_PER_LOG_FRAME]
    reported = (lights.status[:, future_frames] != int(TrafficLightStatus.UNKNOWN)).any(axis=1)
    human = relative_poses(np.array([rows[f][: StateIndex.HEADING + 1] for f in future_frames.tolist()]))
    return LogScene(
        token=str(log.tokens[current]),
        log_name=log.log_name,
        scene_token=log.scene_token,
        map_location=log.map_location,
        timestamp_us=t0,
        previous_token=None,
        frame_tokens=log.tokens[start : start + history + future].copy(),
        roadblock_ids=log.roadblock_ids(current).copy(),
        initial=EgoStates(times[[current]].copy(), rows[current][None, :].copy()),
        past=EgoStates(times[past_frames].copy(), np.array([rows[f] for f in past_frames.tolist()])),
        human_future=np.ascontiguousarray(human[1 : NUM_TRAJECTORY_POSES + 1]),
        agents=_tracks(_interpolated_frames([objects[f] for f in future_frames.tolist()]), scoring_times),
        past_agents=_tracks([objects[f] for f in detection_frames], times[detection_frames].copy()),
        traffic_lights=TrafficLights(
            lights.lane_connector_ids[reported].copy(),
            scoring_times.copy(),
            np.ascontiguousarray(lights.status[np.ix_(reported, light_frames)]),
        ),
        vehicle=vehicle,
    )


def cut_scenes(
    log: LogFrames,
    history: int = NUM_HISTORY_FRAMES,
    future: int = NUM_FUTURE_FRAMES,
    frame_interval: int = 1,
    has_route: bool = True,
    vehicle: VehicleParameters | None = None,
) -> list[LogScene]:
    """The scenes NavSim's scene filter (``history`` / ``future`` frames, ``frame_interval``, ``has_route``; the
    navtest defaults) cuts from ``log``, in log order, with their EC links. Metric caching needs 3 frames before
    and 8 after the current one, so ``history >= 4`` and ``future >= 8`` (``ValueError`` otherwise)."""
    if history < NUM_PAST_STATES or future < NUM_ANNOTATION_FRAMES - 1 or frame_interval < 1:
        raise ValueError(
            f"cut_scenes: need history >= {NUM_PAST_STATES}, future >= {NUM_ANNOTATION_FRAMES - 1} and "
            f"frame_interval >= 1 (got {history}, {future}, {frame_interval})"
        )
    vehicle = vehicle or VehicleParameters()
    starts = scene_windows(log, history, future, frame_interval, has_route)
    scenes = [_scene(log, start, history, future, vehicle) for start in starts]
    pairs = adjacent_frames([s.token for s in scenes], [s.log_name for s in scenes], [s.timestamp_us for s in scenes])
    return [
        dataclasses.replace(s, previous_token=pairs[s.token].previous if s.token in pairs else None) for s in scenes
    ]


def red_connectors(lights: TrafficLights) -> list[set[str]]:
    """Per frame, the connector ids whose status is RED."""
    red: BoolArray = lights.status == int(TrafficLightStatus.RED)
    return [set(lights.lane_connector_ids[red[:, t]].tolist()) for t in range(lights.time_us.shape[0])]
