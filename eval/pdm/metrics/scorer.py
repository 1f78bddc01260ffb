"""One vectorised scorer call: every PDM / EPDMS sub-score of ``P`` proposals at ``H`` horizons.

Horizon ``h`` equals NavSim's ``PDMScorer`` run with ``num_poses = 10 h`` on the first ``10 h + 1`` states (and
LogReplay agents truncated alike); all horizons come from one set of shared intermediates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm import aggregate
from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.geometry import BBCoordsIndex, BoolArray, ego_coords, points_in_bounds
from eval.pdm.inputs import STATE_SIZE, FloatArray, InputError, IntArray, StateIndex, StrArray
from eval.pdm.metrics.collision import EventTable, MetricTrace, no_at_fault_collisions
from eval.pdm.metrics.comfort import COMFORT_BOUND_NAMES, history_comfort, v1_comfort
from eval.pdm.metrics.direction import driving_direction_compliance, oncoming_progress, window_sums
from eval.pdm.metrics.drivable import drivable_area_compliance, off_area_cause
from eval.pdm.metrics.ego_areas import EgoAreas, compute_ego_areas
from eval.pdm.metrics.lane_keeping import deviated_lane_cause, exceeds_where_needed, lane_keeping
from eval.pdm.metrics.overlaps import dense_box_overlaps, quad_bounds
from eval.pdm.metrics.progress import (
    normalise_progress,
    normalise_progress_alone,
    normalise_progress_pairwise,
    raw_progress,
)
from eval.pdm.metrics.traffic_light import traffic_light_compliance
from eval.pdm.metrics.ttc import time_to_collision, ttc_events
from eval.pdm.prepared import PreparedScene

#: Columns of ``ScoreResult.metrics_array`` (NavSim ``PDMResults`` names).
METRIC_NAMES: tuple[str, ...] = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "ego_progress",
    "time_to_collision_within_bound",
    "lane_keeping",
    "history_comfort",
    "multiplicative_metrics_prod",
    "pdm_score",
)
#: Horizons of NavSim's 4 s scorer at 0.5 s steps [s].
ALL_HORIZONS_S: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)


@dataclass(frozen=True)
class Intermediates:
    """Shared per-call arrays: ``coords [P, T, 5, 2]`` ego corners + centre, ``speeds [P, T]`` [m/s], ``areas``,
    ``box_events`` (ego box x obstacle, all frames), ``ttc_events`` + ``ttc_steps`` (projected boxes),
    ``lane_exceeds [P, T]`` centre beyond the LK limit (all False for proposals that cannot fail LK),
    ``direction_sums [P, T]`` DDC window sums [m]."""

    coords: FloatArray
    speeds: FloatArray
    areas: EgoAreas
    box_events: EventTable
    ttc_events: EventTable
    ttc_steps: IntArray
    lane_exceeds: BoolArray
    direction_sums: FloatArray


@dataclass(frozen=True)
class Explanation:
    """Why a metric failed: ``time_idx: [P, H]`` first failing 0.1 s frame (-1 none), ``cause: [P, H] str``: NC, TTC
    the agent track token; TLC ``red_light_<id>``; DDC the off-route polygon holding the centre; DAC
    ``"<corner>:<nearest drivable-area token or none>"``; LK the on-route lane the ego deviated from (or
    ``centerline``); HC the failed comfort bound; '' where it did not fail."""

    time_idx: IntArray
    cause: StrArray


@dataclass(frozen=True)
class ScoreResult:
    """Sub-scores ``[P, H]`` per metric (NavSim names), ``weighted_metrics [P, H, 5]`` (EP, TTC, LK, HC, EC = 0),
    ``progress_raw_m [P, H]``, ``comfort_v1 [P, H]`` (NavSim v1.1 C), ``history_comfort_bounds [P, H, 6]``,
    ``ego_areas`` (``[P, T]`` flags), ``explanations`` per metric name."""

    horizons_s: FloatArray
    no_at_fault_collisions: FloatArray
    drivable_area_compliance: FloatArray
    driving_direction_compliance: FloatArray
    traffic_light_compliance: FloatArray
    ego_progress: FloatArray
    time_to_collision_within_bound: FloatArray
    lane_keeping: FloatArray
    history_comfort: FloatArray
    multiplicative_metrics_prod: FloatArray
    pdm_score: FloatArray
    weighted_metrics: FloatArray
    progress_raw_m: FloatArray
    comfort_v1: FloatArray
    history_comfort_bounds: FloatArray
    ego_areas: EgoAreas
    explanations: dict[str, Explanation]

    def metrics_array(self) -> FloatArray:
        """``[P, H, len(METRIC_NAMES)]`` in METRIC_NAMES order."""
        return np.stack([getattr(self, name) for name in METRIC_NAMES], axis=-1)


def horizon_frames(horizons_s: tuple[float, ...], num_frames: int, interval_s: float) -> IntArray:
    """Horizons [s] -> last frame index ``N_h = round(h / interval)``; each must satisfy 1 <= N_h < num_frames."""
    frames = np.array([round(h / interval_s) for h in horizons_s], dtype=np.int64)
    if frames.size == 0 or (frames < 1).any() or (frames >= num_frames).any():
        raise InputError("horizons_s", f"need 1 <= h / {interval_s} < {num_frames} frames, got {horizons_s}")
    return frames


def compute_intermediates(prepared: PreparedScene, states: FloatArray, config: ScorerConfig) -> Intermediates:
    """Ego geometry, areas and the sparse collision tables of ``states [P, T, 11]``, built once per call."""
    num_t = states.shape[1]
    coords = ego_coords(states, prepared.vehicle)
    speeds = np.hypot(states[..., StateIndex.VELOCITY_X], states[..., StateIndex.VELOCITY_Y])
    areas = compute_ego_areas(prepared.drivable_map, coords, states[..., StateIndex.X : StateIndex.Y + 1])
    box_bounds = quad_bounds(coords[:, :, :4])
    box_events = EventTable(
        *dense_box_overlaps(
            prepared.obstacles, coords, np.arange(num_t, dtype=np.int64), box_bounds=box_bounds
        )
    )
    ttc_ev, ttc_steps = ttc_events(
        prepared.obstacles,
        coords,
        states[..., StateIndex.HEADING],
        speeds,
        config.ttc_future_frames,
        config.interval_s,
        config.ttc_stopped_speed_mps,
        box_bounds,
        box_events,
    )
    centers = coords[:, :, BBCoordsIndex.CENTER]
    exceeds = exceeds_where_needed(
        prepared.lane_keeping_band,
        centers,
        config.lane_keeping_deviation_limit_m,
        areas.center_in_intersection,
        config.lane_keeping_frames,
    )
    sums = window_sums(
        oncoming_progress(centers, areas.oncoming, areas.center_in_intersection),
        config.driving_direction_window_frames,
    )
    return Intermediates(coords, speeds, areas, box_events, ttc_ev, ttc_steps, exceeds, sums)


def off_route_cause(prepared: PreparedScene, centers: FloatArray, time_idx: IntArray) -> StrArray:
    """DDC causes ``[P, H] str``: the map polygon holding the ego centre ``centers [P, T, 2]`` at the first failing
    frame — an off-route lane / connector first, else any drivable polygon (carpark, roadblock); '' when none."""
    dmap = prepared.drivable_map
    cause = np.full(time_idx.shape, "", dtype=object)
    failing = np.argwhere(time_idx >= 0)
    if failing.size == 0:
        return cause.astype(str)
    points = centers[failing[:, 0], time_idx[failing[:, 0], failing[:, 1]]]
    is_lane = np.zeros(dmap.tokens.shape[0], dtype=bool)
    is_lane[dmap.lane_idx] = True
    off_route_mask, other_mask = is_lane.copy(), ~is_lane
    off_route_mask[dmap.on_route_lane_idx] = False
    other_mask[dmap.intersection_idx] = False
    off_route, others = np.flatnonzero(off_route_mask), np.flatnonzero(other_mask)
    in_box = points_in_bounds(points, dmap.bounds)  # [K, M]: only these can contain the point
    found = np.zeros(points.shape[0], dtype=bool)
    for group in (off_route, others):
        for m in group:
            cand = np.flatnonzero(in_box[:, m] & ~found)
            if cand.size == 0:
                continue
            inside = cand[shapely.contains_xy(dmap.polygons[m], points[cand, 0], points[cand, 1])]
            rows = failing[inside]
            cause[rows[:, 0], rows[:, 1]] = dmap.tokens[m]
            found[inside] = True
    return cause.astype(str)


def _explain(trace: MetricTrace, tokens: StrArray) -> Explanation:
    """The failing obstacle's token where ``trace.obstacle >= 0``, else ''."""
    hit = trace.obstacle >= 0
    if not hit.any():  # nothing failed: no string gather (the dtype np.where would give)
        return Explanation(trace.time_idx, np.full(hit.shape, "", dtype=tokens.dtype if tokens.size else "<U1"))
    cause = np.where(hit, tokens[np.maximum(trace.obstacle, 0)] if tokens.size else "", "")
    return Explanation(trace.time_idx, cause.astype(str))


def score_states(
    prepared: PreparedScene,
    states: FloatArray,
    config: ScorerConfig = DEFAULT_CONFIG,
    horizons_s: tuple[float, ...] = (4.0,),
    pairwise: bool = False,
    alone_rows: int = 0,
    map_causes: bool = True,
    with_v1_comfort: bool = True,
) -> ScoreResult:
    """Score ``states [P, T, 11]`` (rear axle, global, 0.1 s) at each horizon -> ``ScoreResult`` of ``[P, H]``.

    ``pairwise=False``: one NavSim batch (EP normalised over all P rows). ``pairwise=True``: row 0 is the
    reference; row ``i >= 1`` equals NavSim scoring ``[states[0], states[i]]`` (row 0 is normalised alone).
    ``alone_rows``: the last rows are each scored as NavSim's human-penalty filter scores the human, alone (EP
    normalised by itself) and without the past trajectory (HC 1); the other rows are scored as if they were absent.
    ``map_causes=False`` leaves the map-object causes of DAC, DDC and LK empty (their frames stay).
    ``with_v1_comfort=False`` leaves ``comfort_v1`` NaN (NavSim v1.1's comfort, which nothing in the v2 score reads).
    """
    if states.ndim != 3 or states.shape[2] != STATE_SIZE:
        raise InputError("states", f"expected [P, T, {STATE_SIZE}], got {states.shape}", prepared.token)
    num_p, num_t = states.shape[:2]
    if num_t > prepared.num_frames:
        raise InputError("states", f"{num_t} frames but the scene has {prepared.num_frames}", prepared.token)
    if not 0 <= alone_rows <= num_p:
        raise InputError("alone_rows", f"must be in 0 ... {num_p}, got {alone_rows}", prepared.token)
    num_main = num_p - alone_rows
    if pairwise and num_main < 1:
        raise InputError("states", "pairwise mode needs the reference in row 0", prepared.token)
    hf = horizon_frames(tuple(horizons_s), num_t, config.interval_s)
    inter = compute_intermediates(prepared, states, config)
    obstacles = prepared.obstacles
    areas = inter.areas
    xy = states[..., StateIndex.X : StateIndex.Y + 1]
    heading = states[..., StateIndex.HEADING]
    nc = no_at_fault_collisions(
        obstacles,
        inter.box_events,
        xy,
        heading,
        inter.speeds,
        inter.coords,
        areas.lateral_at_fault,
        hf,
        config.collision_stopped_speed_mps,
        config.agent_behind_angle_deg,
        config.at_fault_agent_score,
        config.at_fault_object_score,
    )
    dac = drivable_area_compliance(areas.non_drivable, hf)
    tlc = traffic_light_compliance(obstacles, inter.box_events, num_p, hf)
    ddc = driving_direction_compliance(
        inter.direction_sums,
        hf,
        config.driving_direction_compliance_threshold_m,
        config.driving_direction_violation_threshold_m,
    )
    ttc = time_to_collision(
        obstacles,
        inter.ttc_events,
        inter.ttc_steps,
        config.ttc_future_frames,
        xy,
        heading,
        areas.lateral_at_fault | areas.rear_axle_in_intersection,
        hf,
        config.agent_ahead_angle_deg,
        config.agent_behind_angle_deg,
    )
    lk = lane_keeping(inter.lane_exceeds, areas.center_in_intersection, hf, config.lane_keeping_frames)
    r2c = prepared.vehicle.rear_axle_to_center_m
    history = prepared.history_states if num_main else None  # no main rows: nothing to pad
    hc, hc_bounds = history_comfort(states[:num_main], history, hf, r2c, config)
    if alone_rows:
        hc_alone, bounds_alone = history_comfort(states[num_main:], None, hf, r2c, config)
        hc, hc_bounds = np.concatenate([hc, hc_alone]), np.concatenate([hc_bounds, bounds_alone])
    comfort_c = v1_comfort(states, hf, r2c, config) if with_v1_comfort else np.full((num_p, hf.shape[0]), np.nan)
    raw = raw_progress(
        prepared.centerline, prepared.centerline_xy, inter.coords[:, :, BBCoordsIndex.CENTER], hf
    )
    product = aggregate.multiplicative_product(nc.score, dac.score, ddc.score, tlc.score)
    threshold = config.progress_distance_threshold_m
    main = slice(0, num_main)
    if num_main == 0:
        ep = np.zeros((0,) + raw.shape[1:])
    elif pairwise:
        ep = normalise_progress_pairwise(raw[main], product[main], threshold)
    else:
        ep = normalise_progress(raw[main], product[main], threshold)
    if alone_rows:
        ep = np.concatenate([ep, normalise_progress_alone(raw[num_main:], product[num_main:], threshold)])
    weighted = aggregate.weighted_metrics(ep, ttc.score, lk.score, hc)
    score = aggregate.pdm_score_without_ec(product, weighted, config)
    tokens = obstacles.tokens
    failed_bound = np.where(
        hc_bounds.all(axis=-1), "", np.asarray(COMFORT_BOUND_NAMES)[np.argmin(hc_bounds, axis=-1)]
    )
    centers = inter.coords[:, :, BBCoordsIndex.CENTER]
    if map_causes:
        dmap = prepared.drivable_map
        dac_cause = off_area_cause(dmap, inter.coords, dac.time_idx, config.explanation_radius_m)
        ddc_cause = off_route_cause(prepared, centers, ddc.time_idx)
        lk_cause = deviated_lane_cause(dmap, prepared.centerline, centers, lk.time_idx, prepared.centerline_xy)
    else:
        dac_cause = ddc_cause = lk_cause = np.full(dac.time_idx.shape, "")
    explanations = {
        "no_at_fault_collisions": _explain(nc, tokens),
        "drivable_area_compliance": Explanation(dac.time_idx, dac_cause),
        "driving_direction_compliance": Explanation(ddc.time_idx, ddc_cause),
        "traffic_light_compliance": _explain(tlc, tokens),
        "time_to_collision_within_bound": _explain(ttc, tokens),
        "lane_keeping": Explanation(lk.time_idx, lk_cause),
        "history_comfort": Explanation(np.full(hc.shape, -1, dtype=np.int64), failed_bound.astype(str)),
    }
    return ScoreResult(
        horizons_s=np.asarray(horizons_s, dtype=np.float64),
        no_at_fault_collisions=nc.score,
        drivable_area_compliance=dac.score,
        driving_direction_compliance=ddc.score,
        traffic_light_compliance=tlc.score,
        ego_progress=ep,
        time_to_collision_within_bound=ttc.score,
        lane_keeping=lk.score,
        history_comfort=hc,
        multiplicative_metrics_prod=product,
        pdm_score=score,
        weighted_metrics=weighted,
        progress_raw_m=raw,
        comfort_v1=comfort_c,
        history_comfort_bounds=hc_bounds,
        ego_areas=areas,
        explanations=explanations,
    )
