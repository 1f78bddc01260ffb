"""PDM-Closed's own observation: constant-velocity forecast of the t = 0 objects, red lights, collided tokens.

Sources: ``pdm_planner/observation/pdm_observation.py`` (``PDMObservation.update``) and
``observation/pdm_object_manager.py`` (``PDMObjectManager``). Shape letters: ``O`` observed objects (static first,
then vehicles, pedestrians, bicycles, each nearest-first), ``S`` occupancy maps (t = 0, 0.2, ... 5.0 s),
``L`` red lights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.frames import normalize_angle
from eval.pdm.geometry import box_centroids, box_corners, ego_coords, polygons_from_corners
from eval.pdm.inputs import (
    AGENT_TYPES,
    AgentIndex,
    BoolArray,
    FloatArray,
    IntArray,
    SceneInputs,
    StrArray,
    TrafficLightStatus,
    str_array,
)

ObjectArray = np.ndarray


@dataclass(frozen=True)
class Observation:
    """The planner's occupancy maps as arrays.

    ``agent_rows: [O]`` rows of ``inputs.agents``; ``tokens: [O + L]`` (objects, then ``red_light_<id>``);
    ``is_dynamic: [O]``; ``corners0: [O, 4, 2]`` box corners at t = 0 (FL, RL, RR, FR); ``dxy: [O, 2]`` forecast
    velocity [m/s] (0 for static objects); ``red_light_ids: [L]`` connector ids; ``red_light_polygons: [L]``;
    ``polygons: [S, O + L]`` per occupancy map (an object that does not move has one polygon for every map);
    ``centroids: [S, O, 2]`` the objects' box centroids per map [m] (GEOS's arithmetic); ``collided: [O + L]
    bool`` overlapped at t = 0 (red lights only when the ego is fully inside); ``map_times_s: [S]``.
    """

    agent_rows: IntArray
    tokens: StrArray
    is_dynamic: BoolArray
    is_agent_class: BoolArray
    corners0: FloatArray
    dxy: FloatArray
    speed_mps: FloatArray
    headings: FloatArray
    red_light_ids: StrArray
    red_light_polygons: ObjectArray
    polygons: ObjectArray
    centroids: FloatArray
    collided: BoolArray
    map_times_s: FloatArray
    sample_res: int

    def map_index(self, time_idx: int) -> int:
        """Occupancy map used at 0.1 s step ``time_idx`` (``_global_to_local_idcs``: floor(i / 2))."""
        return time_idx // self.sample_res

    @property
    def collided_tokens(self) -> StrArray:
        """``collided_track_ids`` in occupancy-map order."""
        return self.tokens[self.collided]


def forecast_velocity(headings: FloatArray, velocities: FloatArray) -> FloatArray:
    """``PDMObjectManager.add_object``: |v| along the box heading, flipped by pi when v points backwards ->
    [O, 2] [m/s]."""
    vel_angle = np.arctan2(velocities[:, 1], velocities[:, 0])
    forward = np.abs(normalize_angle(headings - vel_angle)) < np.pi / 2
    track_heading = np.where(forward, headings, normalize_angle(headings + np.pi))
    speed = np.hypot(velocities[:, 0], velocities[:, 1])
    return np.stack([np.cos(track_heading) * speed, np.sin(track_heading) * speed], axis=-1)


def _nearest(rows: IntArray, centers: FloatArray, ego_center: FloatArray, limit: int) -> IntArray:
    """Rows sorted by centre distance to the ego centre (``np.argsort``), first ``limit``."""
    if rows.size == 0:
        return rows
    d = ((centers[rows] - ego_center[None]) ** 2.0).sum(axis=-1) ** 0.5
    return rows[np.argsort(d)][:limit]


def red_light_ids(inputs: SceneInputs, route_lane_ids: StrArray) -> StrArray:
    """RED connectors of frame 0 that are on the route, in traffic-light order (``_get_traffic_light_geometries``)."""
    tl = inputs.traffic_lights
    if tl.status.size == 0:
        return str_array([])
    red = tl.status[:, 0] == int(TrafficLightStatus.RED)
    on_route = np.isin(tl.lane_connector_ids, route_lane_ids)
    return tl.lane_connector_ids[red & on_route]


def build_observation(
    inputs: SceneInputs,
    red_ids: StrArray,
    red_polygons: ObjectArray,
    config: ClosedConfig,
) -> Observation:
    """``PDMObservation.update`` at the initial state: objects of frame 0 within the radius, forecast at constant
    velocity to every occupancy map, the red-light polygons, and the tokens the ego already overlaps."""
    return build_observations([(inputs, red_ids, red_polygons)], config)[0]


def _selected_rows(inputs: SceneInputs, ego_center: FloatArray, config: ClosedConfig) -> tuple[IntArray, BoolArray]:
    """Step 1: rows of the objects of frame 0 within the radius, per class nearest first (static objects first, then
    vehicles, pedestrians, bicycles), and which of them are dynamic."""
    agents = inputs.agents
    valid = agents.valid[:, 0] if agents.valid.size else np.zeros(agents.num_agents, dtype=bool)
    frame0 = agents.states[:, 0] if agents.states.size else np.zeros((0, 8))
    centers = frame0[:, :2]
    dist = ((centers - ego_center[None]) ** 2).sum(axis=-1) ** 0.5
    keep = valid & (agents.types != "EGO") & ~(dist > config.map_radius_m)
    rows_static = _nearest(np.flatnonzero(keep & ~np.isin(agents.types, AGENT_TYPES)), centers, ego_center,
                           config.max_static_objects)
    dynamic = [
        _nearest(np.flatnonzero(keep & (agents.types == kind)), centers, ego_center, limit)
        for kind, limit in config.max_dynamic_objects
    ]
    rows = np.concatenate([rows_static] + dynamic).astype(np.int64)
    is_dynamic = np.concatenate([np.zeros(rows_static.size, dtype=bool), np.ones(rows.size - rows_static.size, bool)])
    return rows, is_dynamic


def build_observations(
    scenes: Sequence[tuple[SceneInputs, StrArray, ObjectArray]], config: ClosedConfig
) -> list[Observation]:
    """``build_observation`` of every (inputs, red-light ids, red-light polygons): the objects of all scenes are
    forecast, turned into polygons and tested against their ego in one pass."""
    num_s = len(scenes)
    if num_s == 0:
        return []
    # The ego boxes, one call per vehicle.
    egos = np.zeros((num_s, 5, 2))
    by_vehicle: dict[object, list[int]] = {}
    for k, (inputs, _, _) in enumerate(scenes):
        by_vehicle.setdefault(inputs.vehicle, []).append(k)
    for vehicle, members in by_vehicle.items():
        states = np.stack([scenes[k][0].initial_state for k in members])
        egos[members] = ego_coords(states, vehicle)  # [n, 5, 2]
    selected = [_selected_rows(inputs, egos[k, 4], config) for k, (inputs, _, _) in enumerate(scenes)]
    counts = np.array([rows.size for rows, _ in selected], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    boxes = np.concatenate([scenes[k][0].agents.states[rows, 0] if rows.size else np.zeros((0, 8))
                            for k, (rows, _) in enumerate(selected)])
    is_dynamic = np.concatenate([d for _, d in selected])
    headings = boxes[:, AgentIndex.HEADING]
    corners0 = box_corners(boxes[:, :2], headings, boxes[:, AgentIndex.LENGTH], boxes[:, AgentIndex.WIDTH])
    dxy = np.zeros((boxes.shape[0], 2))
    if is_dynamic.any():
        dxy[is_dynamic] = forecast_velocity(headings[is_dynamic], boxes[is_dynamic, 3:5])
    # 2. One occupancy map per 0.2 s up to the trajectory horizon (+ one sample, as NavSim's ``arange``). Every map's
    # boxes: corners0 + t * dxy per map (t a float64 scalar per map); an object with dxy = 0 has the same box in
    # every map, made once.
    samples = np.arange(0, config.trajectory_num_poses + config.observation_sample_res, config.observation_sample_res)
    times = samples * config.interval_s
    moved = corners0[None] + (times[:, None, None] * dxy[None])[:, :, None, :]  # [S, O, 4, 2]
    still = (dxy == 0.0).all(axis=1)
    object_polys = np.empty((samples.size, boxes.shape[0]), dtype=object)
    if still.any():
        object_polys[:, np.flatnonzero(still)] = polygons_from_corners(moved[0, still])[None]
    if (~still).any():
        object_polys[:, np.flatnonzero(~still)] = polygons_from_corners(moved[:, ~still].reshape(-1, 4, 2)).reshape(
            samples.size, int((~still).sum()))
    centroids = box_centroids(moved.reshape(-1, 4, 2)).reshape(samples.size, boxes.shape[0], 2)
    # 3. Collided: intersects the ego footprint at t = 0 (red lights: the ego fully inside).
    ego_polys = polygons_from_corners(egos)
    object_scene = np.repeat(np.arange(num_s), counts)
    collided_objects = shapely.intersects(object_polys[0], ego_polys[object_scene]) if boxes.shape[0] else \
        np.zeros(0, dtype=bool)
    out = []
    for k, (inputs, red_ids, red_polygons) in enumerate(scenes):
        rows = selected[k][0]
        part = slice(int(offsets[k]), int(offsets[k + 1]))
        num_l = red_ids.shape[0]
        polys = np.empty((samples.size, rows.size + num_l), dtype=object)
        polys[:, : rows.size] = object_polys[:, part]
        polys[:, rows.size :] = red_polygons
        collided = np.zeros(rows.size + num_l, dtype=bool)
        collided[: rows.size] = collided_objects[part]
        if num_l:
            hit = shapely.intersects(red_polygons, ego_polys[k])
            collided[rows.size :] = hit & shapely.within(ego_polys[k], red_polygons)
        agents = inputs.agents
        tokens = np.concatenate([agents.tokens[rows],
                                 str_array(f"{config.red_light_token_prefix}_{c}" for c in red_ids)])
        box = boxes[part]
        out.append(Observation(
            agent_rows=rows,
            tokens=str_array(tokens.tolist()),
            is_dynamic=is_dynamic[part],
            is_agent_class=np.isin(agents.types[rows], AGENT_TYPES),
            corners0=corners0[part],
            dxy=dxy[part],
            speed_mps=np.hypot(box[:, 3], box[:, 4]),
            headings=headings[part],
            red_light_ids=red_ids,
            red_light_polygons=red_polygons,
            polygons=polys,
            centroids=centroids[:, part],
            collided=collided,
            map_times_s=times.astype(np.float64),
            sample_res=config.observation_sample_res,
        ))
    return out
