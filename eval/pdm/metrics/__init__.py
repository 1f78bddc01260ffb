"""NavSim PDM / EPDMS sub-scores as small pure functions over arrays, plus one vectorised scorer entry point.

Typical use::

    prepared = prepare_scene(inputs, ScorerConfig())
    result = score_states(prepared, states, horizons_s=ALL_HORIZONS_S, pairwise=True)
    result.metrics_array()  # [P, H, len(METRIC_NAMES)]
"""

from eval.pdm.config import ScorerConfig
from eval.pdm.metrics.collision import EventTable, MetricTrace, collision_at_fault, no_at_fault_collisions
from eval.pdm.metrics.comfort import (
    COMFORT_BOUND_NAMES,
    comfort_within_bounds,
    history_comfort,
    two_frame_extended_comfort,
    v1_comfort,
)
from eval.pdm.metrics.direction import driving_direction_compliance, oncoming_progress, window_sums
from eval.pdm.metrics.drivable import drivable_area_compliance
from eval.pdm.metrics.ego_areas import EgoAreas, area_flags, compute_ego_areas
from eval.pdm.metrics.lane_keeping import (
    exceeds_limit,
    first_lane_keeping_failure,
    lane_keeping,
    lateral_deviation,
)
from eval.pdm.metrics.overlaps import OverlapPairs, box_obstacle_overlaps, points_in_map
from eval.pdm.metrics.progress import normalise_progress, normalise_progress_pairwise, raw_progress
from eval.pdm.metrics.scorer import (
    ALL_HORIZONS_S,
    METRIC_NAMES,
    Explanation,
    Intermediates,
    ScoreResult,
    compute_intermediates,
    horizon_frames,
    score_states,
)
from eval.pdm.metrics.traffic_light import traffic_light_compliance
from eval.pdm.metrics.ttc import time_to_collision, ttc_events
from eval.pdm.prepared import PreparedScene, prepare_scene, prepare_scenes

__all__ = [
    "ALL_HORIZONS_S",
    "COMFORT_BOUND_NAMES",
    "METRIC_NAMES",
    "EgoAreas",
    "EventTable",
    "Explanation",
    "Intermediates",
    "MetricTrace",
    "OverlapPairs",
    "PreparedScene",
    "ScoreResult",
    "ScorerConfig",
    "area_flags",
    "box_obstacle_overlaps",
    "collision_at_fault",
    "comfort_within_bounds",
    "compute_ego_areas",
    "compute_intermediates",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "exceeds_limit",
    "first_lane_keeping_failure",
    "history_comfort",
    "horizon_frames",
    "lane_keeping",
    "lateral_deviation",
    "no_at_fault_collisions",
    "normalise_progress",
    "normalise_progress_pairwise",
    "oncoming_progress",
    "points_in_map",
    "prepare_scene",
    "prepare_scenes",
    "raw_progress",
    "score_states",
    "time_to_collision",
    "traffic_light_compliance",
    "ttc_events",
    "two_frame_extended_comfort",
    "v1_comfort",
    "window_sums",
]
