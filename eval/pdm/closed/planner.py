"""PDM-Closed as NavSim's metric caching runs it, on one ``SceneInputs``.

Steps (``PDMClosedPlanner.compute_planner_trajectory`` at iteration 0, ``abstract_pdm_closed_planner.py``):
route correction -> drivable map -> observation -> starting lane -> Dijkstra centreline -> 3 paths x 5 IDM policies
-> LQR + bicycle simulation -> ``eval.pdm`` scoring in batch mode against the planner's own forecast (no past
trajectory, so history comfort is 1) -> ``argmax`` -> the chosen proposal unrolled to 5 s (51 states, only x, y,
heading non-zero). NavSim's metric caching never calls ``PDMEmergencyBrake``; neither does this.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from eval.pdm.closed.config import DEFAULT_CLOSED_CONFIG, ClosedConfig
from eval.pdm.closed.drivable import StartingLane, drivable_map, drivable_subset, starting_lane
from eval.pdm.closed.graph_search import SearchResult, dijkstra_lanes
from eval.pdm.closed.lane_map import LaneMap, build_lane_map
from eval.pdm.closed.observation import Observation, build_observations, red_light_ids
from eval.pdm.closed.path import Path, lateral_paths
from eval.pdm.closed.proposals import (
    ProposalBatch,
    Unrolled,
    extend_chosen_rows,
    proposal_batch,
    scene_proposals_many,
    unroll_proposals,
)
from eval.pdm.closed.route import RouteBlocks, correct_route, load_route
from eval.pdm.closed.scoring import score_scenes, scoring_inputs
from eval.pdm.gc_pause import gc_paused
from eval.pdm.geometry import ego_centers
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
    VehicleParameters,
)
from eval.pdm.metrics.scorer import ScoreResult
from eval.pdm.simulate import SimulatorConfig, simulate_states
from eval.pdm.simulate.validate import check_initial_state

#: Scenes per ``plan_many`` batch: enough to pay numpy's and shapely's per-call cost once for many scenes, small
#: enough that the padded per-batch arrays stay a few MB.
DEFAULT_BATCH_SIZE = 64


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


@dataclass(frozen=True)
class _Setup:
    """One scene's planner state up to the observation and the proposals, which ``_plan_batch`` builds for a whole
    batch (everything ``plan`` computes scene by scene)."""

    inputs: SceneInputs
    lane_map: LaneMap
    raw_route: RouteBlocks
    route: RouteBlocks
    start: StartingLane
    target_block: int
    search: SearchResult
    centerline: FloatArray
    drivable: MapPolygons
    drivable_polygons: np.ndarray  # [M] shapely polygons of ``drivable`` (the lane map's)
    speed_limit_mps: float | None
    state: FloatArray  # [11] the checked initial state
    paths: tuple[Path, ...]
    targets_mps: FloatArray
    red_light_ids: StrArray  # the observation's red lights and their polygons
    red_light_polygons: np.ndarray


def _setup(inputs: SceneInputs, config: ClosedConfig) -> _Setup:
    """Steps 1-5 of one scene: route correction, drivable map, the observation's red lights, starting lane,
    centreline, paths and target speeds."""
    token = inputs.token
    state = check_initial_state(inputs.initial_state, token)
    vehicle = inputs.vehicle
    lane_map = build_lane_map(inputs)
    # 1. Route correction and the route dictionaries.
    raw_route = load_route(lane_map, [str(r) for r in inputs.route.roadblock_ids.tolist()])
    corrected_ids = correct_route(lane_map, state[:3], raw_route, config)
    route = load_route(lane_map, corrected_ids)
    route_lane_ids = lane_map.lane_ids[route.lanes]
    # 2. Drivable map around the ego centre.
    center = ego_centers(state, vehicle)
    dmap = drivable_map(lane_map, center, config)
    # 3. The red on-route connectors of the observation (the forecast objects follow per batch).
    red_ids = red_light_ids(inputs, route_lane_ids)
    lane_pos = {str(t): k for k, t in enumerate(lane_map.lane_ids.tolist())}
    red_polys = np.array([lane_map.lane_polygon(lane_pos[c], "red light") for c in red_ids.tolist()] + [None],
                         dtype=object)[:-1]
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
    paths = lateral_paths(centerline, config.lateral_offsets_m)
    # 5. IDM targets from the starting lane's speed limit; corridors and the objects in them.
    limit = float(lane_map.lane_speed_limit_mps[start.lane])
    speed_limit = None if np.isnan(limit) else limit
    targets = target_velocities(speed_limit, np.asarray(config.idm.speed_limit_fractions),
                                config.idm.fallback_target_velocity_mps)
    return _Setup(inputs, lane_map, raw_route, route, start, target_block, search, centerline,
                  drivable_subset(inputs.map, dmap), dmap.polygons, speed_limit, state, paths, targets, red_ids,
                  red_polys)


def _simulate(setups: list[_Setup], batch: ProposalBatch, config: ClosedConfig,
              simulator_config: SimulatorConfig) -> FloatArray:
    """Step 6 for every scene of ``batch`` in one simulator call -> [R, 41, 11]. The initial states were checked
    per scene in ``_setup``; the IDM poses are finite by construction (clipped to the path, NaN -> 0)."""
    num_states = config.proposal_num_poses + 1
    proposal_states = np.zeros(batch.poses.shape[:1] + (num_states, STATE_SIZE))
    proposal_states[..., :3] = batch.poses[:, :num_states]
    initial = np.stack([s.inputs.initial_state for s in setups]).astype(np.float64)[batch.row_scene]
    return simulate_states(initial, proposal_states, batch.vehicle, simulator_config)


def _plan_batch(setups: list[_Setup], config: ClosedConfig, simulator_config: SimulatorConfig) -> list[ClosedPlan]:
    """Steps 3 and 5-7 for scenes sharing one vehicle: the observations, the proposals' corridors and corridor
    tables, one unrolling and one simulation over all their proposals, then scoring, ``argmax`` and one extension
    of every chosen proposal."""
    vehicle = setups[0].inputs.vehicle
    observations = build_observations([(s.inputs, s.red_light_ids, s.red_light_polygons) for s in setups], config)
    proposals = scene_proposals_many([(s.paths, s.state, s.targets_mps, o) for s, o in zip(setups, observations)],
                                     vehicle, config)
    batch = proposal_batch(tuple(proposals), vehicle, config)
    unroll_proposals(batch)
    simulated = _simulate(setups, batch, config, simulator_config)
    per_scene = [simulated[batch.row_offset[k] : batch.row_offset[k + 1]].copy() for k in range(len(setups))]
    scenes = [scoring_inputs(s.inputs, o, s.centerline, s.route, s.lane_map, s.drivable, config)
              for s, o in zip(setups, observations)]
    scores = score_scenes(scenes, per_scene, [s.drivable_polygons for s in setups])
    chosen = [select_proposal(result.pdm_score[:, -1]) for result in scores]
    extend_chosen_rows(batch, np.array(chosen, dtype=np.int64))
    return [_closed_plan(s, observations[k], batch.unrolled(k), per_scene[k], scores[k], chosen[k], config)
            for k, s in enumerate(setups)]


def _closed_plan(s: _Setup, observation: Observation, unrolled: Unrolled, simulated: FloatArray,
                 scores: ScoreResult, chosen: int, config: ClosedConfig) -> ClosedPlan:
    """The ``ClosedPlan`` of one scene from its setup and its rows of the batch."""
    lane_map, inputs = s.lane_map, s.inputs
    traj_states = np.zeros((config.trajectory_num_poses + 1, STATE_SIZE))
    traj_states[:, :3] = unrolled.poses[chosen]
    step_us = round(config.interval_s * 1e6)
    times = inputs.time_us + step_us * np.arange(config.trajectory_num_poses + 1, dtype=np.int64)
    start = s.start
    return ClosedPlan(
        token=inputs.token,
        trajectory=EgoStates(times, traj_states),
        centerline=s.centerline,
        centerline_lane_ids=lane_map.lane_ids[list(s.search.path)],
        path_found=s.search.found,
        target_roadblock_id=str(lane_map.block_ids[s.target_block]),
        starting_lane_id=str(lane_map.lane_ids[start.lane]),
        starting_lane_candidates=(lane_map.lane_ids[start.candidates] if start.candidates.size
                                  else lane_map.lane_ids[:0]),
        starting_lane_heading_errors_rad=start.heading_errors_rad,
        starting_lane_speed_limit_mps=s.speed_limit_mps,
        route_roadblock_ids=lane_map.block_ids[s.route.blocks],
        route_lane_ids=lane_map.lane_ids[s.route.lanes],
        red_light_lane_ids=lane_map.lane_ids[s.raw_route.lanes],
        drivable_map=s.drivable,
        target_velocities_mps=s.targets_mps,
        unrolled=unrolled,
        simulated_states=simulated,
        scores=scores,
        chosen=chosen,
        observation_tokens=observation.tokens,
        collided_tokens=observation.collided_tokens,
    )


def plan_many(
    scenes: Iterable[SceneInputs],
    config: ClosedConfig = DEFAULT_CLOSED_CONFIG,
    simulator_config: SimulatorConfig | None = None,
    batch_size: int = DEFAULT_BATCH_SIZE,
) -> Iterator[ClosedPlan]:
    """PDM-Closed on every scene of ``scenes``, in order: the same plans as ``plan`` scene by scene, with the IDM
    unrolling, the simulation and the extension run once per ``batch_size`` scenes (grouped by vehicle) instead
    of once per scene. Scoring stays per scene. Raises ``InputError`` naming the scene as ``plan`` does."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    simulator_config = SimulatorConfig() if simulator_config is None else simulator_config
    chunk: list[_Setup] = []
    for inputs in scenes:
        chunk.append(_setup(inputs, config))
        if len(chunk) == batch_size:
            yield from _plan_chunk(chunk, config, simulator_config)
            chunk = []
    if chunk:
        yield from _plan_chunk(chunk, config, simulator_config)


def _plan_chunk(chunk: list[_Setup], config: ClosedConfig, simulator_config: SimulatorConfig) -> list[ClosedPlan]:
    """``_plan_batch`` per vehicle of ``chunk``, the plans back in ``chunk`` order."""
    groups: dict[VehicleParameters, list[int]] = {}
    for k, s in enumerate(chunk):
        groups.setdefault(s.inputs.vehicle, []).append(k)
    plans: dict[int, ClosedPlan] = {}
    with gc_paused():  # the batch's geometries hold no cycles (see gc_pause)
        for members in groups.values():
            plans.update(zip(members, _plan_batch([chunk[k] for k in members], config, simulator_config)))
    return [plans[k] for k in range(len(chunk))]


def plan(
    inputs: SceneInputs,
    config: ClosedConfig = DEFAULT_CLOSED_CONFIG,
    simulator_config: SimulatorConfig | None = None,
) -> ClosedPlan:
    """Run PDM-Closed on ``inputs`` (lane graph, map polygons, agents frame 0, traffic lights frame 0).

    Raises ``InputError`` when the scene has no lane graph, the route names unknown roadblocks or has no lane, or
    no on-route lane is near the ego.
    """
    return next(plan_many([inputs], config, simulator_config, batch_size=1))


def with_reference(inputs: SceneInputs, closed: ClosedPlan) -> SceneInputs:
    """``inputs`` with the PDM-Closed trajectory as the reference (``reference_kind = "pdm_closed"``); map and route
    stay (``closed.metric_cache_route()`` is the route metric caching stores)."""
    return dataclasses.replace(inputs, reference=closed.trajectory, reference_kind="pdm_closed")


__all__ = [
    "DEFAULT_BATCH_SIZE",
    "ClosedPlan",
    "Observation",
    "StartingLane",
    "centerline_poses",
    "plan",
    "plan_many",
    "select_proposal",
    "with_reference",
]
