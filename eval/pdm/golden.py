"""Adapter from the golden-vector JSON records (real NavSim scorer outputs) to ``eval.pdm`` inputs.

Reads only scorer inputs; the generator's descriptive fields (scene_id, seed, tags, description, family, role,
name) are never read for computation. Record layout: the golden README (one JSON object per line, gzip).
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from eval.pdm.frames import poses_to_ego_states
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    FRAME_INTERVAL_US,
    NUM_SCORING_FRAMES,
    TRAJECTORY_INTERVAL_S,
    AgentIndex,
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

#: Keyframe step of the golden traffic lights (0.5 s) in 0.1 s frames; NavSim uses keyframe floor(i / 5).
_FRAMES_PER_KEYFRAME = 5
#: Past detection frames a metric cache holds (t = -1.5, -1.0, -0.5 s); the golden file does not store them.
_PAST_DETECTION_OFFSETS_US = (-1_500_000, -1_000_000, -500_000)


def iter_records(path: str | Path) -> Iterator[dict[str, Any]]:
    """Yield the JSON records of a ``.jsonl.gz`` (or plain ``.jsonl``) golden file."""
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt", encoding="utf-8") as handle:
        for line in handle:
            if line.strip():
                yield json.loads(line)


def record_token(record: dict[str, Any]) -> str:
    """Token used for a golden record: its ``scene_id`` (the only identity the file has)."""
    return str(record["scene_id"])


def _ego_states(entries: list[dict[str, Any]]) -> EgoStates:
    return EgoStates(
        time_us=np.array([int(e["time_us"]) for e in entries], dtype=np.int64),
        states=np.array([e["state"] for e in entries], dtype=np.float64).reshape(-1, 11),
    )


def record_agents(record: dict[str, Any], time_us: int, num_frames: int | None = NUM_SCORING_FRAMES) -> AgentTracks:
    """A record's ``agents`` (frames at 0.1 s from ``time_us``, null = absent) -> AgentTracks; every agent must have
    exactly ``num_frames`` frames (None: as many as the longest, shorter tracks padded as absent)."""
    entries = record["agents"]
    strict = num_frames is not None
    if num_frames is None:
        num_frames = max((len(a["frames"]) for a in entries), default=1)
    times = time_us + FRAME_INTERVAL_US * np.arange(num_frames, dtype=np.int64)
    states = np.zeros((len(entries), num_frames, AGENT_STATE_SIZE), dtype=np.float64)
    valid = np.zeros((len(entries), num_frames), dtype=bool)
    for a, agent in enumerate(entries):
        frames = agent["frames"]
        if strict and len(frames) != num_frames:
            raise ValueError(f"scene {record_token(record)}: agents[{a}].frames: expected {num_frames} frames")
        for t, frame in enumerate(frames):
            if frame is None:
                continue
            valid[a, t] = True
            states[a, t, : AgentIndex.VELOCITY_Y + 1] = frame
            states[a, t, AgentIndex.LENGTH] = agent["length"]
            states[a, t, AgentIndex.WIDTH] = agent["width"]
            states[a, t, AgentIndex.HEIGHT] = agent["height"]
    return AgentTracks(
        tokens=str_array(str(a["token"]) for a in entries),
        types=str_array(a["type"] for a in entries),
        time_us=times,
        states=states,
        valid=valid,
    )


def _traffic_lights(record: dict[str, Any], time_us: int) -> TrafficLights:
    keyframes = record["traffic_lights"]["keyframes"]
    ids: list[str] = []
    for keyframe in keyframes:
        for entry in keyframe:
            cid = str(entry["lane_connector_id"])
            if cid not in ids:
                ids.append(cid)
    index = {cid: k for k, cid in enumerate(ids)}
    status = np.full((len(ids), NUM_SCORING_FRAMES), int(TrafficLightStatus.UNKNOWN), dtype=np.int8)
    for frame in range(NUM_SCORING_FRAMES):
        for entry in keyframes[frame // _FRAMES_PER_KEYFRAME]:
            status[index[str(entry["lane_connector_id"])], frame] = int(TrafficLightStatus[entry["status"]])
    times = time_us + FRAME_INTERVAL_US * np.arange(NUM_SCORING_FRAMES, dtype=np.int64)
    return TrafficLights(lane_connector_ids=str_array(ids), time_us=times, status=status)


def _lane_graph(record: dict[str, Any], lit_connectors: set[str]) -> LaneGraph:
    roadblocks = record["map"]["roadblocks"]
    lane_ids, kinds, owners = [], [], []
    for rb in roadblocks:
        for lane_id in rb["lane_ids"]:
            lane_ids.append(str(lane_id))
            kinds.append("LANE" if rb["kind"] == "ROADBLOCK" else "LANE_CONNECTOR")
            owners.append(str(rb["id"]))
    n = len(lane_ids)
    return LaneGraph(
        lane_ids=str_array(lane_ids),
        kinds=str_array(kinds),
        roadblock_ids=str_array(owners),
        speed_limit_mps=np.full(n, np.nan),
        baseline_vertices=np.zeros((0, 3)),
        baseline_offsets=np.zeros(n + 1, dtype=np.int64),
        successors=np.zeros((0, 2), dtype=np.int64),
        has_traffic_light=np.array([lid in lit_connectors for lid in lane_ids], dtype=bool),
        roadblock_table_ids=str_array(str(rb["id"]) for rb in roadblocks),
        roadblock_kinds=str_array(rb["kind"] for rb in roadblocks),
    )


def record_to_inputs(record: dict[str, Any]) -> SceneInputs:
    """One golden record -> ``SceneInputs`` (reference converted from its ego-frame poses as NavSim does)."""
    token = record_token(record)
    time_us = int(record["time_us"])
    initial = EgoStates(np.array([time_us], dtype=np.int64), np.array([record["ego_initial_state"]], dtype=np.float64))
    reference_poses = np.array(record["reference"]["poses"], dtype=np.float64).reshape(-1, 3)
    polygons = record["map"]["drivable_polygons"]
    traffic_lights = _traffic_lights(record, time_us)
    inputs = SceneInputs(
        token=token,
        initial=initial,
        past=_ego_states(record["ego_past_states"]),
        human_future=np.array(record["human_future"], dtype=np.float64).reshape(-1, 3),
        reference=poses_to_ego_states(initial, reference_poses, TRAJECTORY_INTERVAL_S),
        reference_kind=str(record["reference"]["kind"]),
        map=MapPolygons(
            tokens=str_array(str(p["token"]) for p in polygons),
            layers=str_array(p["layer"] for p in polygons),
            polygons=Polygons.from_exteriors([p["polygon"] for p in polygons]),
        ),
        lanes=_lane_graph(record, set(traffic_lights.lane_connector_ids.tolist())),
        route=Route(
            roadblock_ids=str_array(str(r) for r in record["map"]["route_roadblock_ids"]),
            lane_ids=str_array(str(r) for r in record["route_lane_ids"]),
            centerline=np.array(record["centerline"], dtype=np.float64).reshape(-1, 3),
        ),
        agents=record_agents(record, time_us),
        past_agents=AgentTracks.empty(np.array([time_us + o for o in _PAST_DETECTION_OFFSETS_US], dtype=np.int64)),
        traffic_lights=traffic_lights,
        vehicle=VehicleParameters(),
    )
    inputs.validate()
    return inputs


def proposal_poses(record: dict[str, Any]) -> FloatArray:
    """All proposals' ego-frame poses of a record: [P, N, 3] float64, N poses covering 4 s at the record's interval
    (8 at 0.5 s, 40 at 0.1 s); ValueError naming the record and the proposal for any other shape (never reshaped)."""
    interval = proposal_interval_s(record)
    expected = (int(round(4.0 / interval)), 3)
    poses = []
    for i, proposal in enumerate(record["proposals"]):
        array = np.asarray(proposal["poses"], dtype=np.float64)
        if array.shape != expected:
            raise ValueError(f"{record.get('scene_id')}: proposal {i}: poses of shape {array.shape}, expected "
                             f"{expected} at {interval} s")
        poses.append(array)
    return np.stack(poses)


def proposal_interval_s(record: dict[str, Any]) -> float:
    """The pose interval [s] of a record's proposals (``interval_s``, 0.5 when a proposal does not give one); one
    interval per record."""
    intervals = {float(p.get("interval_s", 0.5)) for p in record["proposals"]}
    if len(intervals) != 1:
        raise ValueError(f"{record.get('scene_id')}: proposals mix pose intervals {sorted(intervals)}")
    return intervals.pop()


def stored_states(record: dict[str, Any]) -> FloatArray:
    """NavSim's simulated states of every proposal: [P, 41, 11] float64 (for comparisons only)."""
    return np.array([p["results"]["simulated_states"] for p in record["proposals"]], dtype=np.float64)
