"""Adapter from PDM-Closed golden records (``kind == "pdm_closed"``) to ``SceneInputs`` with a full lane graph.

Reads only what NavSim's PDM-Closed reads (map layers, route, ego state, agents, traffic lights) plus the human
past / future for a valid ``SceneInputs``; the generator's descriptive fields are never used for computation.
Record layout: the PDM-Closed golden README (one JSON object per line, gzip).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from eval.pdm.frames import global_to_ego, poses_to_ego_states
from eval.pdm.golden import iter_records, record_agents
from eval.pdm.inputs import (
    TRAJECTORY_INTERVAL_S,
    AgentTracks,
    EgoStates,
    FloatArray,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    TrafficLights,
    TrafficLightStatus,
    VehicleParameters,
    str_array,
)

KIND = "pdm_closed"
#: Traffic-light keyframe step of the record [us] (0.5 s).
_KEYFRAME_US = 500_000

__all__ = ["KIND", "baseline_headings", "is_closed_record", "iter_records", "record_to_inputs"]


def is_closed_record(record: dict[str, Any]) -> bool:
    """True for a PDM-Closed golden record (``kind == "pdm_closed"``)."""
    return record.get("kind") == KIND


def baseline_headings(xy: FloatArray) -> FloatArray:
    """nuPlan ``compute_linestring_heading``: atan2 towards the next vertex, the last repeating the previous -> [V]."""
    d = np.diff(xy, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    return np.append(heading, heading[-1]) if heading.size else np.zeros(xy.shape[0])


def _lane_graph(m: dict[str, Any], lit: set[str]) -> LaneGraph:
    lanes = [("LANE", e) for e in m["lanes"]] + [("LANE_CONNECTOR", e) for e in m["lane_connectors"]]
    ids = [str(e["id"]) for _, e in lanes]
    index = {lane_id: k for k, lane_id in enumerate(ids)}
    owners = [str(e["roadblock_id"]) if kind == "LANE" else str(e["roadblock_connector_id"]) for kind, e in lanes]
    baselines = []
    for _, e in lanes:
        xy = np.asarray(e["baseline_path"], dtype=np.float64).reshape(-1, 2)
        baselines.append(np.column_stack([xy, baseline_headings(xy)]))
    lengths = [b.shape[0] for b in baselines]
    edges = []
    for kind, e in lanes:
        for out in e["outgoing_ids"]:
            if str(out) in index:
                edges.append((index[str(e["id"])], index[str(out)]))
    speed = [np.nan if e.get("speed_limit_mps") is None else float(e["speed_limit_mps"]) for _, e in lanes]
    blocks = [("ROADBLOCK", b) for b in m["roadblocks"]] + [("ROADBLOCK_CONNECTOR", b) for b in m["roadblock_connectors"]]
    return LaneGraph(
        lane_ids=str_array(ids),
        kinds=str_array(kind for kind, _ in lanes),
        roadblock_ids=str_array(owners),
        speed_limit_mps=np.array(speed, dtype=np.float64),
        baseline_vertices=np.concatenate(baselines) if baselines else np.zeros((0, 3)),
        baseline_offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        successors=np.array(edges, dtype=np.int64).reshape(-1, 2),
        has_traffic_light=np.array([bool(e.get("has_traffic_light", False)) or i in lit for i, (_, e) in
                                    zip(ids, lanes)], dtype=bool),
        roadblock_table_ids=str_array(str(b["id"]) for _, b in blocks),
        roadblock_kinds=str_array(kind for kind, _ in blocks),
    )


def _map_polygons(m: dict[str, Any]) -> MapPolygons:
    layers = (("ROADBLOCK", "roadblocks"), ("ROADBLOCK_CONNECTOR", "roadblock_connectors"), ("LANE", "lanes"),
              ("LANE_CONNECTOR", "lane_connectors"), ("INTERSECTION", "intersections"),
              ("CARPARK_AREA", "carpark_areas"))
    tokens, names, rings = [], [], []
    for layer, key in layers:
        for e in m.get(key, []):
            tokens.append(str(e["id"]))
            names.append(layer)
            rings.append(e["polygon"])
    return MapPolygons(str_array(tokens), str_array(names), Polygons.from_exteriors(rings))


def _traffic_lights(record: dict[str, Any], time_us: int) -> TrafficLights:
    keyframes = record["traffic_lights"]["keyframes"]
    ids: list[str] = []
    for keyframe in keyframes:
        for entry in keyframe:
            if str(entry["lane_connector_id"]) not in ids:
                ids.append(str(entry["lane_connector_id"]))
    status = np.full((len(ids), len(keyframes)), int(TrafficLightStatus.UNKNOWN), dtype=np.int8)
    for k, keyframe in enumerate(keyframes):
        for entry in keyframe:
            status[ids.index(str(entry["lane_connector_id"])), k] = int(TrafficLightStatus[entry["status"]])
    times = time_us + _KEYFRAME_US * np.arange(len(keyframes), dtype=np.int64)
    return TrafficLights(str_array(ids), times, status)


def record_to_inputs(record: dict[str, Any]) -> SceneInputs:
    """One PDM-Closed golden record -> ``SceneInputs`` (lane graph, roadblock table, map polygons incl. roadblock
    connectors, agents, lights; reference = the human future, route centreline = the route's first lane)."""
    token = str(record["scene_id"])
    time_us = int(record["time_us"])
    initial = EgoStates(np.array([time_us], dtype=np.int64), np.array([record["ego_initial_state"]], dtype=np.float64))
    past = record["ego_past_states"]
    past_states = EgoStates(np.array([int(e["time_us"]) for e in past], dtype=np.int64),
                            np.array([e["state"] for e in past], dtype=np.float64).reshape(-1, 11))
    human_global = np.asarray(record["human_future_global"], dtype=np.float64).reshape(-1, 3)
    human = global_to_ego(initial.states[0, :3], human_global)
    lights = _traffic_lights(record, time_us)
    lanes = _lane_graph(record["map"], set(lights.lane_connector_ids.tolist()))
    first = lanes.baseline(0) if lanes.lane_ids.size else np.zeros((2, 3))
    inputs = SceneInputs(
        token=token,
        initial=initial,
        past=past_states,
        human_future=human,
        reference=poses_to_ego_states(initial, human, TRAJECTORY_INTERVAL_S),
        reference_kind="human",
        map=_map_polygons(record["map"]),
        lanes=lanes,
        route=Route(str_array(str(r) for r in record["route_roadblock_ids"]), str_array([]), first),
        agents=record_agents(record, time_us, None),
        past_agents=AgentTracks.empty(initial.time_us),
        traffic_lights=lights,
        vehicle=VehicleParameters(),
    )
    inputs.validate()
    return inputs
