"""PDM-Closed's scoring: ``eval.pdm`` in batch mode against the planner's own observation.

NavSim (``abstract_pdm_closed_planner._get_closed_loop_trajectory``) calls ``PDMScorer.score_proposals`` with the
planner's ``PDMObservation`` (constant-velocity forecast, occupancy map ``floor(i / 2)`` at step ``i``), the Dijkstra
centreline, the corrected route lanes and the drivable map, and no past trajectory (history comfort 1). Here the
forecast becomes 41 agent frames and the red lights a constant status, and ``eval.pdm.prepare_scene`` /
``score_states`` do the rest. Objects the ego overlaps at t = 0 are ignored by NavSim's collision and TTC checks;
``prepare_scene`` drops them likewise. Red lights always count for TLC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.lane_map import LaneMap
from eval.pdm.closed.observation import Observation
from eval.pdm.closed.route import RouteBlocks
from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    NUM_SCORING_FRAMES,
    AgentIndex,
    AgentTracks,
    FloatArray,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    TrafficLights,
    TrafficLightStatus,
    str_array,
)
from eval.pdm.metrics.scorer import ScoreResult, score_states
from eval.pdm.prepared import prepare_scenes

#: Non-drivable layer under which red-light connector polygons outside the drivable box are handed to the scorer.
_RED_LIGHT_LAYER = "TRAFFIC_LIGHT"


def forecast_tracks(inputs: SceneInputs, observation: Observation, num_frames: int, interval_s: float) -> AgentTracks:
    """The observed objects at 0.1 s frames ``0 ... num_frames - 1``: frame ``i`` holds the forecast of occupancy
    map ``floor(i / 2)`` (box heading and t = 0 velocity kept) -> ``AgentTracks`` ``[O, T, 8]``."""
    rows = observation.agent_rows
    frame0 = inputs.agents.states[rows, 0]
    times_s = observation.map_times_s[np.arange(num_frames) // observation.sample_res]  # [T]
    states = np.repeat(frame0[:, None, :], num_frames, axis=1) if rows.size else np.zeros((0, num_frames, AGENT_STATE_SIZE))
    if rows.size:
        states[:, :, AgentIndex.X] = frame0[:, None, AgentIndex.X] + times_s[None] * observation.dxy[:, None, 0]
        states[:, :, AgentIndex.Y] = frame0[:, None, AgentIndex.Y] + times_s[None] * observation.dxy[:, None, 1]
    step_us = round(interval_s * 1e6)
    return AgentTracks(
        tokens=inputs.agents.tokens[rows],
        types=inputs.agents.types[rows],
        time_us=inputs.time_us + step_us * np.arange(num_frames, dtype=np.int64),
        states=states,
        valid=np.ones((rows.size, num_frames), dtype=bool),
    )


def _concat(a: MapPolygons, b: MapPolygons) -> MapPolygons:
    """``a`` followed by ``b``."""
    pa, pb = a.polygons, b.polygons
    return MapPolygons(
        np.concatenate([a.tokens, b.tokens]).astype(str),
        np.concatenate([a.layers, b.layers]).astype(str),
        Polygons(
            np.concatenate([pa.vertices, pb.vertices]),
            np.concatenate([pa.ring_offsets, pb.ring_offsets[1:] + pa.ring_offsets[-1]]).astype(np.int64),
            np.concatenate([pa.polygon_offsets, pb.polygon_offsets[1:] + pa.polygon_offsets[-1]]).astype(np.int64),
        ),
    )


def scoring_inputs(
    inputs: SceneInputs,
    observation: Observation,
    centerline: FloatArray,
    route: RouteBlocks,
    lane_map: LaneMap,
    drivable: MapPolygons,
    config: ClosedConfig,
) -> SceneInputs:
    """The ``SceneInputs`` NavSim's scorer sees inside PDM-Closed (map = the drivable map, route = corrected)."""
    map_polygons = drivable
    missing = [c for c in observation.red_light_ids.tolist() if c not in set(drivable.tokens.tolist())]
    if missing:
        lane_pos = {str(t): k for k, t in enumerate(lane_map.lane_ids.tolist())}
        rows = np.array([lane_map.lane_map_rows[lane_pos[c]] for c in missing], dtype=np.int64)
        extra = inputs.map.subset(rows)
        both = _concat(drivable, MapPolygons(extra.tokens, str_array([_RED_LIGHT_LAYER] * len(missing)),
                                             extra.polygons))
        map_polygons = both
    agents = forecast_tracks(inputs, observation, NUM_SCORING_FRAMES, config.interval_s)
    num_l = observation.red_light_ids.shape[0]
    return dataclasses.replace(
        inputs,
        past=inputs.initial,
        reference=inputs.initial,
        map=map_polygons,
        lanes=LaneGraph.empty(),
        route=Route(lane_map.block_ids[route.blocks], lane_map.lane_ids[route.lanes], centerline),
        agents=agents,
        past_agents=AgentTracks.empty(inputs.initial.time_us),
        traffic_lights=TrafficLights(
            observation.red_light_ids, agents.time_us,
            np.full((num_l, NUM_SCORING_FRAMES), int(TrafficLightStatus.RED), dtype=np.int8),
        ),
    )


def score_proposals(
    inputs: SceneInputs,
    simulated: FloatArray,
    observation: Observation,
    centerline: FloatArray,
    route: RouteBlocks,
    lane_map: LaneMap,
    drivable: MapPolygons,
    config: ClosedConfig,
    scorer_config: ScorerConfig = DEFAULT_CONFIG,
    drivable_polygons: np.ndarray | None = None,
) -> ScoreResult:
    """Score ``simulated: [P, 41, 11]`` in one batch (EP normalised over the P proposals) -> ``[P, 1]`` results;
    ``drivable_polygons: [M]`` the planner's shapely polygons of ``drivable`` (built again when None)."""
    scene = scoring_inputs(inputs, observation, centerline, route, lane_map, drivable, config)
    return score_scenes([scene], [simulated], [drivable_polygons], scorer_config)[0]


def score_scenes(
    scenes: Sequence[SceneInputs],
    simulated: Sequence[FloatArray],
    drivable_polygons: Sequence[np.ndarray | None],
    scorer_config: ScorerConfig = DEFAULT_CONFIG,
) -> list[ScoreResult]:
    """``score_proposals`` of several scenes from their ``scoring_inputs``: the scenes are prepared together
    (``prepare_scenes``), then each scene's proposals are scored as one NavSim batch."""
    prepared = prepare_scenes(scenes, scorer_config, with_history=False, drivable_polygons=drivable_polygons)
    # The planner only ranks its proposals: no map-object causes (NavSim's scorer has none either), and no v1.1
    # comfort (NavSim's v2 scorer inside PDM-Closed computes none; ``comfort_v1`` stays NaN).
    return [
        score_states(p, states, scorer_config, (4.0,), pairwise=False, map_causes=False, with_v1_comfort=False)
        for p, states in zip(prepared, simulated)
    ]


__all__ = ["forecast_tracks", "score_proposals", "score_scenes", "scoring_inputs"]
