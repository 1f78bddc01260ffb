"""PDM-Closed as NavSim's metric caching runs it, on one ``SceneInputs``.

Steps (``PDMClosedPlanner.compute_planner_trajectory`` at iteration 0, ``abstract_pdm_closed_planner.py``):
route correction -> drivable map -> observation -> starting lane -> Dijkstra centreline -> 3 paths x 5 IDM policies
-> LQR + bicycle simulation -> ``eval.pdm`` scoring in batch mode against the planner's own forecast (no past
trajectory, so history comfort is 1) -> ``argmax`` -> the chosen proposal unrolled to 5 s (51 states, only x, y,
heading non-zero). NavSim's metric caching never calls ``PDMEmergencyBrake``; neither does this.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from eval.pdm.closed.config import DEFAULT_CLOSED_CONFIG, ClosedConfig
from eval.pdm.closed.drivable import StartingLane, drivable_map, drivable_subset, starting_lane
from eval.pdm.closed.graph_search import dijkstra_lanes
from eval.pdm.closed.lane_map import LaneMap, build_lane_map
from eval.pdm.closed.observation import Observation, build_observation, red_light_ids
from eval.pdm.closed.path import make_path, offset_poses
from eval.pdm.closed.proposals import Unrolled, extend_chosen, generate_proposals
from eval.pdm.closed.route import correct_route, load_route
from eval.pdm.closed.scoring import score_proposals
from eval.pdm.geometry import ego_coords
from eval.pdm.idm import target_velocities
from eval.pdm.inputs import (
    STATE_SIZE,
    EgoStates,
    FloatArray,
    InputError,
    MapPolygons,
    Route,
    SceneInputs,
    StrArray,
)
from eval.pdm.metrics.scorer import ScoreResult
from eval.pdm.simulate import SimulatorConfig, simulate_states


@dataclass(frozen=True)
class ClosedPlan:
    """PDM-Closed's outputs for one scene (``P`` = 15 proposals, ``C`` centreline vertices, ``M`` map objects).

    ``trajectory``: 51 timed global rear-axle states (x, y, heading; the rest 0); ``centerline: [C, 3]``;
    ``centerline_lane_ids``, ``path_found``, ``target_roadblock_id``; ``starting_lane_id`` and the candidates with
    heading errors; ``route_roadblock_ids`` (corrected), ``route_lane_ids``; ``red_light_lane_ids`` the interior
    lanes of the *uncorrected* route, where the metric cache's own observation takes its red lights (golden README
    surprise 13); ``drivable_map`` (``MapPolygons`` in
    ``PDMDrivableMap`` order); ``target_velocities_mps: [5]``; ``unrolled`` IDM arrays ``[P, 51, ...]`` (the chosen
    row extended to 51 steps); ``simulated_states: [P, 41, 11]``; ``scores`` (``ScoreResult`` of ``[P, 1]``);
    ``chosen``; ``observation_tokens``, ``collided_tokens``.
    """

    token: str
    trajectory: EgoStates
    centerline: FloatArray
    centerline_lane_ids: StrArray
    path_found: bool
    target_roadblock_id: str
    starting_lane_id: str
    starting_lane_candidates: StrArray
    starting_lane_heading_errors_rad: FloatArray
    starting_lane_speed_limit_mps: float | None
    route_roadblock_ids: StrArray
    route_lane_ids: StrArray
    red_light_lane_ids: StrArray
    drivable_map: MapPolygons
    target_velocities_mps: FloatArray
    unrolled: Unrolled
    simulated_states: FloatArray
    scores: ScoreResult
    chosen: int
    observation_tokens: StrArray
    collided_tokens: StrArray

    def metric_cache_route(self) -> Route:
        """The route metric caching stores beside this plan: corrected roadblocks and lanes, the centreline, and the
        uncorrected route's lanes for the red lights."""
        return Route(self.route_roadblock_ids, self.route_lane_ids, self.centerline, self.red_light_lane_ids)


def centerline_poses(lane_map: LaneMap, lanes: tuple[int, ...]) -> FloatArray:
    """Concatenated baselines of ``lanes`` (duplicate joint vertices kept) -> [C, 3]."""
    return np.concatenate([lane_map.baseline(lane) for lane in lanes], axis=0)


def select_proposal(pdm_scores: FloatArray) -> int:
    """NavSim's selection ``np.argmax`` of ``pdm_scores: [P]``: the first maximum (all zero -> proposal 0)."""
    return int(np.argmax(np.asarray(pdm_scores, dtype=np.float64)))


def plan(
    inputs: SceneInputs,
    config: ClosedConfig = DEFAULT_CLOSED_CONFIG,
    simulator_config: SimulatorConfig | None = None,
) -> ClosedPlan:
    """Run PDM-Closed on ``inputs`` (lane graph, map polygons, agents frame 0, traffic lights frame 0).

    Raises ``InputError`` when the scene has no lane graph, the route names unknown roadblocks or has no lane, or
    no on-route lane is near the ego.
    """
    simulator_config = SimulatorConfig() if simulator_config is None else simulator_config
    token = inputs.token
    state = np.asarray(inputs.initial_state, dtype=np.float64)
    vehicle = inputs.vehicle
    lane_map = build_lane_map(inputs)
    # 1. Route correction and the route dictionaries.
    raw_route = load_route(lane_map, [str(r) for r in inputs.route.roadblock_ids.tolist()])
    corrected_ids = correct_route(lane_map, state[:3], raw_route, config)
    route = load_route(lane_map, corrected_ids)
    route_lane_ids = lane_map.lane_ids[route.lanes]
    # 2. Drivable map around the ego centre.
    center = ego_coords(state[None], vehicle)[0, 4]
    dmap = drivable_map(lane_map, center, config)
    # 3. Observation: forecast objects and red on-route connectors.
    red_ids = red_light_ids(inputs, route_lane_ids)
    lane_pos = {str(t): k for k, t in enumerate(lane_map.lane_ids.tolist())}
    red_polys = np.array([lane_map.lane_polygon(lane_pos[c], "red light") for c in red_ids.tolist()] + [None],
                         dtype=object)[:-1]
    observation = build_observation(inputs, red_ids, red_polys, config)
    # 4. Starting lane and the Dijkstra centreline over route lanes.
    start = starting_lane(lane_map, dmap, route.lanes, state, vehicle, config)
    blocks = route.blocks.tolist()
    start_idx = blocks.index(int(lane_map.lane_block[start.lane]))
    target_block = blocks[start_idx : start_idx + config.centerline_search_depth][-1]
    candidates = np.zeros(lane_map.lane_ids.shape[0], dtype=bool)
    candidates[route.lanes] = True
    search = dijkstra_lanes(start.lane, lane_map.lane_outgoing, lane_map.lane_length_m, candidates,
                            lane_map.lane_block, target_block)
    centerline = centerline_poses(lane_map, search.path)
    if centerline.shape[0] < 2:
        raise InputError("lanes.baseline_vertices", "the centreline has fewer than 2 vertices", token)
    paths = (make_path(centerline),) + tuple(make_path(offset_poses(centerline, o)) for o in config.lateral_offsets_m)
    # 5. IDM proposals with the starting lane's speed limit.
    limit = float(lane_map.lane_speed_limit_mps[start.lane])
    speed_limit = None if np.isnan(limit) else limit
    targets = target_velocities(speed_limit, np.asarray(config.idm.speed_limit_fractions),
                                config.idm.fallback_target_velocity_mps)
    unrolled, ctx = generate_proposals(paths, state, targets, observation, vehicle, config)
    # 6. Simulate and score; 7. argmax (first maximum) and the 5 s extension.
    num_states = config.proposal_num_poses + 1
    proposal_states = np.zeros(unrolled.poses.shape[:1] + (num_states, STATE_SIZE))
    proposal_states[..., :3] = unrolled.poses[:, :num_states]
    simulated = simulate_states(state, proposal_states, vehicle, simulator_config, token)
    drivable = drivable_subset(inputs.map, dmap)
    scores = score_proposals(inputs, simulated, observation, centerline, route, lane_map, drivable, config)
    chosen = select_proposal(scores.pdm_score[:, -1])
    extend_chosen(unrolled, ctx, chosen)
    traj_states = np.zeros((config.trajectory_num_poses + 1, STATE_SIZE))
    traj_states[:, :3] = unrolled.poses[chosen]
    step_us = round(config.interval_s * 1e6)
    times = inputs.time_us + step_us * np.arange(config.trajectory_num_poses + 1, dtype=np.int64)
    return ClosedPlan(
        token=token,
        trajectory=EgoStates(times, traj_states),
        centerline=centerline,
        centerline_lane_ids=lane_map.lane_ids[list(search.path)],
        path_found=search.found,
        target_roadblock_id=str(lane_map.block_ids[target_block]),
        starting_lane_id=str(lane_map.lane_ids[start.lane]),
        starting_lane_candidates=lane_map.lane_ids[start.candidates] if start.candidates.size else lane_map.lane_ids[:0],
        starting_lane_heading_errors_rad=start.heading_errors_rad,
        starting_lane_speed_limit_mps=speed_limit,
        route_roadblock_ids=lane_map.block_ids[route.blocks],
        route_lane_ids=route_lane_ids,
        red_light_lane_ids=lane_map.lane_ids[raw_route.lanes],
        drivable_map=drivable,
        target_velocities_mps=targets,
        unrolled=unrolled,
        simulated_states=simulated,
        scores=scores,
        chosen=chosen,
        observation_tokens=observation.tokens,
        collided_tokens=observation.collided_tokens,
    )


def with_reference(inputs: SceneInputs, closed: ClosedPlan) -> SceneInputs:
    """``inputs`` with the PDM-Closed trajectory as the reference (``reference_kind = "pdm_closed"``); map and route
    stay (``closed.metric_cache_route()`` is the route metric caching stores)."""
    return dataclasses.replace(inputs, reference=closed.trajectory, reference_kind="pdm_closed")


__all__ = ["ClosedPlan", "Observation", "StartingLane", "centerline_poses", "plan", "select_proposal", "with_reference"]
