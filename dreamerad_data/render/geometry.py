"""A scene's geometry in one ego frame, as arrays: what both the rasteriser and the figure drawing consume.

Ego frame (nuPlan): origin at the rear axle of ``ego_pose``, x forward, y left, metres. Shape letters as in
``eval.pdm.inputs``; ``R`` rings, ``Q`` agents present at the chosen frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.pdm.frames import ego_to_global
from eval.pdm.inputs import (
    FRAME_INTERVAL_S,
    NUM_SCORING_FRAMES,
    TRAJECTORY_INTERVAL_S,
    AgentIndex,
    FloatArray,
    IntArray,
    SceneInputs,
    StrArray,
    TrafficLightStatus,
)

#: Map layers drawn as drivable area (NavSim's drivable map) and as intersections.
DRIVABLE_LAYERS: tuple[str, ...] = ("ROADBLOCK", "ROADBLOCK_CONNECTOR", "LANE", "LANE_CONNECTOR", "CARPARK_AREA",
                                    "DRIVABLE_AREA", "INTERSECTION")
INTERSECTION_LAYERS: tuple[str, ...] = ("INTERSECTION",)
CROSSWALK_LAYERS: tuple[str, ...] = ("CROSSWALK", "WALKWAYS")


@dataclass(frozen=True)
class Rings:
    """Ragged rings of polygons in the ego frame: ``vertices: [V, 2]``, ``ring_offsets: [R+1]``,
    ``ring_polygon: [R]`` the polygon index owning each ring (exterior and holes share it)."""

    vertices: FloatArray
    ring_offsets: IntArray
    ring_polygon: IntArray

    @property
    def num_rings(self) -> int:
        """R."""
        return int(self.ring_offsets.shape[0] - 1)

    def ring(self, index: int) -> FloatArray:
        """Ring ``index``: [n, 2] (unclosed)."""
        return self.vertices[self.ring_offsets[index] : self.ring_offsets[index + 1]]


@dataclass(frozen=True)
class Polylines:
    """Ragged polylines in the ego frame: ``vertices: [V, 2]``, ``offsets: [L+1]``."""

    vertices: FloatArray
    offsets: IntArray

    @property
    def count(self) -> int:
        """L."""
        return int(self.offsets.shape[0] - 1)

    def line(self, index: int) -> FloatArray:
        """Polyline ``index``: [n, 2]."""
        return self.vertices[self.offsets[index] : self.offsets[index + 1]]


@dataclass(frozen=True)
class EgoFrameScene:
    """One frame of a scene in the ego frame of ``ego_pose: [3]`` (global x, y, heading of the rear axle).

    ``drivable`` / ``intersections`` / ``crosswalks`` map rings; ``lanes`` / ``connectors`` baselines;
    ``red_lights`` / ``green_lights`` baselines of lit connectors at the frame; ``route: [C, 2]``;
    ``agent_corners: [Q, 4, 2]``, ``agent_velocity: [Q, 2]`` (ego frame, m/s), ``agent_types: [Q] str``,
    ``agent_tokens: [Q] str``; ``ego_corners: [4, 2]`` the ego box at ``ego_pose``.
    """

    drivable: Rings
    intersections: Rings
    crosswalks: Rings
    lanes: Polylines
    connectors: Polylines
    red_lights: Polylines
    green_lights: Polylines
    route: FloatArray
    agent_corners: FloatArray
    agent_velocity: FloatArray
    agent_types: StrArray
    agent_tokens: StrArray
    ego_corners: FloatArray


def to_ego_xy(ego_pose: FloatArray, xy: FloatArray) -> FloatArray:
    """Global points ``[..., 2]`` -> ego frame of ``ego_pose: [3]``: [..., 2]."""
    c, s = np.cos(ego_pose[2]), np.sin(ego_pose[2])
    dx, dy = xy[..., 0] - ego_pose[0], xy[..., 1] - ego_pose[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def box_corners(center_xy: FloatArray, heading: FloatArray, length: FloatArray, width: FloatArray) -> FloatArray:
    """Oriented boxes -> corners ``[..., 4, 2]`` (front-left, front-right, rear-right, rear-left); inputs ``[...]``."""
    unit = np.array([[0.5, 0.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, 0.5]])
    local = unit * np.stack([length, width], axis=-1)[..., None, :]
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    x = c * local[..., 0] - s * local[..., 1] + center_xy[..., None, 0]
    y = s * local[..., 0] + c * local[..., 1] + center_xy[..., None, 1]
    return np.stack([x, y], axis=-1)


def ego_box_corners(inputs: SceneInputs, ego_pose: FloatArray) -> FloatArray:
    """Corners of the ego box at global rear-axle ``ego_pose: [3]``: [4, 2] global."""
    v = inputs.vehicle
    centre = ego_pose[:2] + v.rear_axle_to_center_m * np.array([np.cos(ego_pose[2]), np.sin(ego_pose[2])])
    return box_corners(centre, np.asarray(ego_pose[2]), np.asarray(v.length_m), np.asarray(v.width_m))


def _rings(inputs: SceneInputs, ego_pose: FloatArray, layers: tuple[str, ...]) -> Rings:
    """Every ring of the map polygons whose layer is in ``layers``, in the ego frame."""
    polys = inputs.map.polygons
    keep = np.flatnonzero(np.isin(inputs.map.layers, layers))
    first, last = polys.polygon_offsets[keep], polys.polygon_offsets[keep + 1]
    ring_index = np.concatenate([np.arange(a, b) for a, b in zip(first, last)]) if keep.size else np.zeros(0, int)
    ring_polygon = np.repeat(np.arange(keep.size), last - first)
    starts, ends = polys.ring_offsets[ring_index], polys.ring_offsets[ring_index + 1]
    take = np.concatenate([np.arange(a, b) for a, b in zip(starts, ends)]) if ring_index.size else np.zeros(0, int)
    offsets = np.concatenate([[0], np.cumsum(ends - starts)]).astype(np.int64)
    return Rings(to_ego_xy(ego_pose, polys.vertices[take].reshape(-1, 2)), offsets, ring_polygon.astype(np.int64))


def _baselines(inputs: SceneInputs, ego_pose: FloatArray, lane_indices: IntArray) -> Polylines:
    """Baselines of the given lanes, in the ego frame."""
    lanes = inputs.lanes
    starts, ends = lanes.baseline_offsets[lane_indices], lanes.baseline_offsets[lane_indices + 1]
    take = np.concatenate([np.arange(a, b) for a, b in zip(starts, ends)]) if lane_indices.size else np.zeros(0, int)
    offsets = np.concatenate([[0], np.cumsum(ends - starts)]).astype(np.int64)
    return Polylines(to_ego_xy(ego_pose, lanes.baseline_vertices[take, :2].reshape(-1, 2)), offsets)


def _lights(inputs: SceneInputs, frame_index: int, statuses: tuple[int, ...]) -> IntArray:
    """Lane indices of connectors whose light at ``frame_index`` has one of ``statuses``."""
    lights = inputs.traffic_lights
    if lights.status.size == 0:
        return np.zeros(0, dtype=np.int64)
    column = lights.status[:, min(frame_index, lights.status.shape[1] - 1)]
    lit = lights.lane_connector_ids[np.isin(column, statuses)]
    return np.flatnonzero(np.isin(inputs.lanes.lane_ids, lit))


def ego_frame_scene(
    inputs: SceneInputs, ego_pose: FloatArray, frame_index: int = 0, ego_box_pose: FloatArray | None = None
) -> EgoFrameScene:
    """The scene at scoring frame ``frame_index`` (0 ... 40, 0.1 s; later frames clamp to the last) in the ego frame
    of ``ego_pose: [3]`` global; the ego box stands at ``ego_box_pose: [3]`` global (default ``ego_pose``)."""
    ego_pose = np.asarray(ego_pose, dtype=np.float64)
    if ego_pose.shape != (3,) or not np.isfinite(ego_pose).all():
        raise ValueError(f"scene {inputs.token}: ego_pose must be 3 finite numbers (x, y, heading), got {ego_pose}")
    if frame_index < 0:
        raise ValueError(f"scene {inputs.token}: frame_index must be >= 0, got {frame_index}")
    box_pose = ego_pose if ego_box_pose is None else np.asarray(ego_box_pose, dtype=np.float64)
    kinds = inputs.lanes.kinds
    agents = inputs.agents
    t = min(frame_index, agents.time_us.shape[0] - 1)
    present = np.flatnonzero(agents.valid[:, t]) if agents.num_agents else np.zeros(0, dtype=np.int64)
    states = agents.states[present, t]
    centre = to_ego_xy(ego_pose, states[:, [AgentIndex.X, AgentIndex.Y]])
    heading = states[:, AgentIndex.HEADING] - ego_pose[2]
    c, s = np.cos(ego_pose[2]), np.sin(ego_pose[2])
    vx, vy = states[:, AgentIndex.VELOCITY_X], states[:, AgentIndex.VELOCITY_Y]
    return EgoFrameScene(
        drivable=_rings(inputs, ego_pose, DRIVABLE_LAYERS),
        intersections=_rings(inputs, ego_pose, INTERSECTION_LAYERS),
        crosswalks=_rings(inputs, ego_pose, CROSSWALK_LAYERS),
        lanes=_baselines(inputs, ego_pose, np.flatnonzero(kinds == "LANE")),
        connectors=_baselines(inputs, ego_pose, np.flatnonzero(kinds == "LANE_CONNECTOR")),
        red_lights=_baselines(inputs, ego_pose, _lights(inputs, frame_index, (int(TrafficLightStatus.RED),))),
        green_lights=_baselines(inputs, ego_pose, _lights(inputs, frame_index, (int(TrafficLightStatus.GREEN),))),
        route=to_ego_xy(ego_pose, inputs.route.centerline[:, :2]),
        agent_corners=box_corners(centre, heading, states[:, AgentIndex.LENGTH], states[:, AgentIndex.WIDTH]),
        agent_velocity=np.stack([c * vx + s * vy, -s * vx + c * vy], axis=-1),
        agent_types=agents.types[present],
        agent_tokens=agents.tokens[present],
        ego_corners=to_ego_xy(ego_pose, ego_box_corners(inputs, box_pose)),
    )


def ego_poses_over_horizon(
    inputs: SceneInputs, num_frames: int = NUM_SCORING_FRAMES, interval_s: float = FRAME_INTERVAL_S
) -> FloatArray:
    """The human ego pose at every scoring frame: [num_frames, 3] global, the 0.5 s human future interpolated
    linearly (x, y and unwrapped heading) from the initial pose."""
    origin = inputs.initial_state[:3]
    future = inputs.human_future
    times = np.concatenate([[0.0], TRAJECTORY_INTERVAL_S * np.arange(1, future.shape[0] + 1)])
    poses = np.concatenate([np.zeros((1, 3)), future], axis=0)
    heading = np.unwrap(poses[:, 2])
    query = np.minimum(np.arange(num_frames) * interval_s, times[-1])
    local = np.stack([np.interp(query, times, poses[:, 0]), np.interp(query, times, poses[:, 1]),
                      np.interp(query, times, heading)], axis=-1)
    return ego_to_global(origin, local)


__all__ = [
    "EgoFrameScene", "Polylines", "Rings", "box_corners", "ego_box_corners", "ego_frame_scene",
    "ego_poses_over_horizon", "to_ego_xy",
]
