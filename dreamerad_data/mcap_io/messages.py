"""Foxglove protobuf messages of one scene (``foxglove-schemas-protobuf``, extra ``viz``): arrays in, messages out.

Every builder takes the log time in nanoseconds; positions are global (frame ``map``) except the ego box.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dreamerad_data.extras import require
from dreamerad_data.mcap_io.layout import FRAME_EGO, FRAME_MAP
from dreamerad_data.render.geometry import DRIVABLE_LAYERS
from eval.pdm.inputs import AgentIndex, FloatArray, SceneInputs, TrafficLightStatus

#: RGBA in [0, 1] of map layers, agent types and lights.
LAYER_RGBA: dict[str, tuple[float, float, float, float]] = {
    "ROADBLOCK": (0.55, 0.55, 0.55, 1.0), "ROADBLOCK_CONNECTOR": (0.5, 0.5, 0.5, 1.0),
    "LANE": (0.85, 0.85, 0.85, 1.0), "LANE_CONNECTOR": (0.7, 0.7, 0.7, 1.0),
    "INTERSECTION": (0.45, 0.45, 0.6, 1.0), "CROSSWALK": (0.9, 0.9, 0.9, 1.0),
}
DEFAULT_LAYER_RGBA = (0.6, 0.6, 0.6, 1.0)
DRIVABLE_RGBA = (0.27, 0.27, 0.29, 1.0)
TYPE_RGBA: dict[str, tuple[float, float, float, float]] = {
    "VEHICLE": (0.95, 0.56, 0.17, 0.9), "PEDESTRIAN": (0.69, 0.48, 0.63, 0.9), "BICYCLE": (0.35, 0.63, 0.31, 0.9),
    "EGO": (0.12, 0.23, 0.45, 0.9),
}
DEFAULT_TYPE_RGBA = (0.73, 0.69, 0.67, 0.9)
LIGHT_RGBA: dict[int, tuple[float, float, float, float]] = {
    int(TrafficLightStatus.GREEN): (0.17, 0.63, 0.17, 1.0), int(TrafficLightStatus.YELLOW): (0.93, 0.79, 0.28, 1.0),
    int(TrafficLightStatus.RED): (0.88, 0.19, 0.12, 1.0), int(TrafficLightStatus.UNKNOWN): (0.5, 0.5, 0.5, 1.0),
}
ROUTE_RGBA = (0.23, 0.48, 0.84, 0.6)
HUMAN_RGBA = (0.05, 0.05, 0.05, 1.0)
#: Agents slower than this get no motion arrow [m/s].
MIN_ARROW_SPEED_MPS = 0.3
#: Line widths [m].
MAP_LINE_M, LIGHT_LINE_M, ROUTE_LINE_M, CANDIDATE_LINE_M = 0.15, 0.5, 1.0, 0.25


def require_foxglove() -> Any:
    """Import foxglove_schemas_protobuf, or MissingPackageError naming the ``viz`` extra."""
    require("foxglove_schemas_protobuf", "MCAP export")
    require("mcap_protobuf", "MCAP export")
    import foxglove_schemas_protobuf

    return foxglove_schemas_protobuf


def score_rgba(value: float) -> tuple[float, float, float, float]:
    """Score in [0, 1] -> red (0) .. yellow (0.5) .. green (1) RGBA; grey for NaN."""
    if not np.isfinite(value):
        return (0.5, 0.5, 0.5, 1.0)
    v = float(np.clip(value, 0.0, 1.0))
    if v < 0.5:
        return (0.84, 0.19 + 1.3 * v, 0.15, 1.0)
    return (0.84 - 1.4 * (v - 0.5), 0.84 - 0.2 * (v - 0.5), 0.15 + 0.3 * (v - 0.5), 1.0)


def _ts(time_ns: int) -> Any:
    from google.protobuf.timestamp_pb2 import Timestamp

    return Timestamp(seconds=time_ns // 1_000_000_000, nanos=time_ns % 1_000_000_000)


def _colour(rgba: tuple[float, float, float, float]) -> Any:
    from foxglove_schemas_protobuf.Color_pb2 import Color

    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(x: float, y: float, z: float, yaw: float) -> Any:
    from foxglove_schemas_protobuf.Pose_pb2 import Pose
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)),
                orientation=Quaternion(x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))))


def _line(points: FloatArray, rgba: tuple[float, float, float, float], width_m: float, loop: bool = False) -> Any:
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.Point3_pb2 import Point3

    kind = LinePrimitive.Type.LINE_LOOP if loop else LinePrimitive.Type.LINE_STRIP
    return LinePrimitive(type=kind, pose=_pose(0, 0, 0, 0), thickness=width_m, scale_invariant=False,
                         points=[Point3(x=float(x), y=float(y), z=0.0) for x, y in points[:, :2]],
                         color=_colour(rgba))


def _kv(pairs: dict[str, str]) -> list[Any]:
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair

    return [KeyValuePair(key=k, value=v) for k, v in pairs.items()]


def _entity(entity_id: str, frame_id: str, time_ns: int, **fields: Any) -> Any:
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity

    return SceneEntity(timestamp=_ts(time_ns), frame_id=frame_id, id=entity_id, **fields)


def scene_update(time_ns: int, entities: list[Any], clear: bool = True) -> Any:
    """A foxglove.SceneUpdate of ``entities``, first deleting every earlier entity of its topic when ``clear``."""
    from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    deletions = [SceneEntityDeletion(timestamp=_ts(time_ns), type=SceneEntityDeletion.Type.ALL)] if clear else []
    return SceneUpdate(deletions=deletions, entities=entities)


def drivable_triangles(inputs: SceneInputs) -> FloatArray:
    """Constrained Delaunay triangles of the drivable polygons (holes respected): [N, 3, 2] global."""
    import shapely

    keep = np.flatnonzero(np.isin(inputs.map.layers, DRIVABLE_LAYERS))
    if keep.size == 0:
        return np.zeros((0, 3, 2))
    polygons = inputs.map.subset(keep).polygons.to_shapely()
    triangles = shapely.get_parts(shapely.get_parts(shapely.constrained_delaunay_triangles(polygons)))
    if triangles.size == 0:
        return np.zeros((0, 3, 2))
    rings = shapely.get_coordinates(shapely.get_exterior_ring(triangles)).reshape(-1, 4, 2)
    return rings[:, :3]


def _triangles(triangles: FloatArray, rgba: tuple[float, float, float, float]) -> Any:
    from foxglove_schemas_protobuf.Point3_pb2 import Point3
    from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

    return TriangleListPrimitive(pose=_pose(0, 0, -0.05, 0),
                                 points=[Point3(x=float(x), y=float(y), z=0.0) for x, y in triangles.reshape(-1, 2)],
                                 color=_colour(rgba))


def map_update(inputs: SceneInputs, time_ns: int) -> Any:
    """Drivable area as filled triangles, map polygons (one entity per layer, a line loop per exterior ring),
    lane baselines and the route."""
    polys, layers = inputs.map.polygons, inputs.map.layers
    entities = [_entity("drivable_area", FRAME_MAP, time_ns,
                        triangles=[_triangles(drivable_triangles(inputs), DRIVABLE_RGBA)])]
    for layer in sorted(set(layers.tolist())):
        rings = [polys.exterior(int(i)) for i in np.flatnonzero(layers == layer)]
        lines = [_line(r, LAYER_RGBA.get(layer, DEFAULT_LAYER_RGBA), MAP_LINE_M, loop=True) for r in rings]
        entities.append(_entity(f"map/{layer}", FRAME_MAP, time_ns, lines=lines,
                                metadata=_kv({"layer": layer, "count": str(len(rings))})))
    lanes = inputs.lanes
    for kind in ("LANE", "LANE_CONNECTOR"):
        index = np.flatnonzero(lanes.kinds == kind)
        lines = [_line(lanes.baseline_vertices[lanes.baseline_offsets[i] : lanes.baseline_offsets[i + 1]],
                       LAYER_RGBA[kind], MAP_LINE_M) for i in index]
        entities.append(_entity(f"baselines/{kind}", FRAME_MAP, time_ns, lines=lines))
    entities.append(_entity("route", FRAME_MAP, time_ns, lines=[_line(inputs.route.centerline, ROUTE_RGBA,
                                                                       ROUTE_LINE_M)]))
    return scene_update(time_ns, entities)


def lights_update(inputs: SceneInputs, frame: int, time_ns: int) -> Any:
    """Each lit connector's baseline coloured by its status at ``frame``; metadata holds the status name."""
    lights, lanes = inputs.traffic_lights, inputs.lanes
    entities = []
    lane_index = {str(lane): i for i, lane in enumerate(lanes.lane_ids.tolist())}
    for k, connector in enumerate(lights.lane_connector_ids.tolist()):
        code = int(lights.status[k, min(frame, lights.status.shape[1] - 1)])
        i = lane_index.get(str(connector))
        if i is None:
            continue
        points = lanes.baseline_vertices[lanes.baseline_offsets[i] : lanes.baseline_offsets[i + 1]]
        entities.append(_entity(f"light/{connector}", FRAME_MAP, time_ns,
                                lines=[_line(points, LIGHT_RGBA[code], LIGHT_LINE_M)],
                                metadata=_kv({"status": TrafficLightStatus(code).name})))
    return scene_update(time_ns, entities)


def agents_update(inputs: SceneInputs, frame: int, time_ns: int) -> Any:
    """Agent boxes present at ``frame`` (cube at the box centre, z up from the ground) with type and speed, and an
    arrow of 1 s of motion above each moving agent."""
    from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    agents = inputs.agents
    entities = []
    if agents.num_agents:
        t = min(frame, agents.time_us.shape[0] - 1)
        for a in np.flatnonzero(agents.valid[:, t]):
            s = agents.states[a, t]
            kind = str(agents.types[a])
            height = float(s[AgentIndex.HEIGHT]) if s[AgentIndex.HEIGHT] > 0 else 1.5
            cube = CubePrimitive(pose=_pose(s[AgentIndex.X], s[AgentIndex.Y], height / 2, s[AgentIndex.HEADING]),
                                 size=Vector3(x=float(s[AgentIndex.LENGTH]), y=float(s[AgentIndex.WIDTH]), z=height),
                                 color=_colour(TYPE_RGBA.get(kind, DEFAULT_TYPE_RGBA)))
            speed = float(np.hypot(s[AgentIndex.VELOCITY_X], s[AgentIndex.VELOCITY_Y]))
            arrows = []
            if speed > MIN_ARROW_SPEED_MPS:
                yaw = float(np.arctan2(s[AgentIndex.VELOCITY_Y], s[AgentIndex.VELOCITY_X]))
                arrows.append(ArrowPrimitive(pose=_pose(s[AgentIndex.X], s[AgentIndex.Y], height + 0.2, yaw),
                                             shaft_length=speed * 0.8, shaft_diameter=0.15, head_length=speed * 0.2,
                                             head_diameter=0.5, color=_colour(TYPE_RGBA.get(kind, DEFAULT_TYPE_RGBA))))
            entities.append(_entity(f"agent/{agents.tokens[a]}", FRAME_MAP, time_ns, cubes=[cube], arrows=arrows,
                                    metadata=_kv({"type": kind, "speed_mps": f"{speed:.2f}"})))
    return scene_update(time_ns, entities)


def ego_update(inputs: SceneInputs, time_ns: int) -> Any:
    """The ego box in frame ``ego`` (rear axle origin), frame-locked so it follows ``/tf``."""
    from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    v = inputs.vehicle
    cube = CubePrimitive(pose=_pose(v.rear_axle_to_center_m, 0.0, v.height_m / 2, 0.0),
                         size=Vector3(x=v.length_m, y=v.width_m, z=v.height_m), color=_colour(TYPE_RGBA["EGO"]))
    return scene_update(time_ns, [_entity("ego", FRAME_EGO, time_ns, cubes=[cube], frame_locked=True,
                                          metadata=_kv({"vehicle": v.vehicle_name}))])


def frame_transform(ego_pose: FloatArray, time_ns: int) -> Any:
    """foxglove.FrameTransform ``map`` -> ``ego`` at global rear-axle ``ego_pose: [3]``."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

    pose = _pose(ego_pose[0], ego_pose[1], 0.0, ego_pose[2])
    return FrameTransform(timestamp=_ts(time_ns), parent_frame_id=FRAME_MAP, child_frame_id=FRAME_EGO,
                          translation=Vector3(x=pose.position.x, y=pose.position.y, z=0.0), rotation=pose.orientation)


def poses_in_frame(poses: FloatArray, time_ns: int) -> Any:
    """foxglove.PosesInFrame of global ``poses: [N, 3]`` in frame ``map``."""
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

    return PosesInFrame(timestamp=_ts(time_ns), frame_id=FRAME_MAP, poses=[_pose(x, y, 0.0, h) for x, y, h in poses])


def candidates_update(global_paths: FloatArray, values: FloatArray, metadata: list[dict[str, str]],
                      time_ns: int) -> Any:
    """Candidate paths ``[P, N, 3]`` global as lines coloured by ``values: [P]``, one entity each with its metrics."""
    entities = [
        _entity(f"candidate/{i}", FRAME_MAP, time_ns, lines=[_line(global_paths[i], score_rgba(values[i]),
                                                                   CANDIDATE_LINE_M)], metadata=_kv(metadata[i]))
        for i in range(global_paths.shape[0])
    ]
    return scene_update(time_ns, entities)
