"""Every threshold and weight of the PDM / EPDMS scorer, in one frozen dataclass.

Sources (autonomousvision/navsim @ 0a380a9, motional/nuplan-devkit v1.2):
``S`` = navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py (``PDMScorerConfig``),
``U`` = .../scoring/pdm_scorer_utils.py (``get_collision_type``),
``C`` = .../scoring/pdm_comfort_metrics.py (module constants and function defaults),
``I`` = nuplan/planning/simulation/observation/idm/utils.py (``is_agent_ahead`` / ``is_agent_behind`` /
``is_track_stopped``), ``A`` = .../scoring/scene_aggregator.py (``_compute_two_frame_comfort``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from eval.pdm.inputs import AGENT_TYPES


@dataclass(frozen=True)
class ScorerConfig:
    """Thresholds [SI units in the names] and weights of the PDM / EPDMS scorer (NavSim defaults)."""

    # --- sampling -------------------------------------------------------------------------------------------
    interval_s: float = 0.1  # S: proposal_sampling.interval_length
    num_poses: int = 40  # S: proposal_sampling.num_poses (4 s)

    # --- weights of the weighted metrics ------------------------------------------------------------------
    progress_weight: float = 5.0  # S: PDMScorerConfig.progress_weight
    ttc_weight: float = 5.0  # S: ttc_weight
    lane_keeping_weight: float = 2.0  # S: lane_keeping_weight
    history_comfort_weight: float = 2.0  # S: history_comfort_weight
    two_frame_extended_comfort_weight: float = 2.0  # S: two_frame_extended_comfort_weight
    #: PDMS v1 (NavSim v1.1): PDMS = NC * DAC * (5 EP + 5 TTC + 2 C) / 12.
    v1_progress_weight: float = 5.0
    v1_ttc_weight: float = 5.0
    v1_comfort_weight: float = 2.0

    # --- collision ------------------------------------------------------------------------------------------
    collision_stopped_speed_mps: float = (
        5e-2  # U: get_collision_type(stopped_speed_threshold) / I: is_track_stopped
    )
    at_fault_agent_score: float = 0.0  # S: _calculate_no_at_fault_collision, AGENT_TYPES
    at_fault_object_score: float = 0.5  # S: other object types
    agent_types: tuple[str, ...] = AGENT_TYPES  # nuplan tracked_objects_types.AGENT_TYPES
    agent_ahead_angle_deg: float = 30.0  # I: is_agent_ahead(angle_tolerance)
    agent_behind_angle_deg: float = 150.0  # I: is_agent_behind(angle_tolerance)
    red_light_token_prefix: str = "red_light"  # observation/pdm_observation.py: _red_light_token

    # --- driving direction ------------------------------------------------------------------------------------
    driving_direction_horizon_s: float = 1.0  # S: driving_direction_horizon
    driving_direction_compliance_threshold_m: float = 2.0  # S: driving_direction_compliance_threshold
    driving_direction_violation_threshold_m: float = 6.0  # S: driving_direction_violation_threshold

    # --- time to collision ------------------------------------------------------------------------------------
    ttc_stopped_speed_mps: float = 5e-3  # S: stopped_speed_threshold
    ttc_horizon_s: float = 1.0  # S: future_collision_horizon_window
    ttc_step_frames: int = 3  # S: _calculate_ttc, np.arange(0, int(window * 10), 3)

    # --- progress ---------------------------------------------------------------------------------------------
    progress_distance_threshold_m: float = 5.0  # S: progress_distance_threshold

    # --- lane keeping -----------------------------------------------------------------------------------------
    lane_keeping_deviation_limit_m: float = 0.5  # S: lane_keeping_deviation_limit
    lane_keeping_horizon_s: float = 2.0  # S: lane_keeping_horizon_window

    # --- comfort (history comfort and PDMS v1 comfort) ----------------------------------------------------------
    max_abs_jerk_mps3: float = 8.37  # C: MAX_ABS_MAG_JERK
    max_abs_lat_accel_mps2: float = 4.89  # C: MAX_ABS_LAT_ACCEL
    max_lon_accel_mps2: float = 2.40  # C: MAX_LON_ACCEL
    min_lon_accel_mps2: float = -4.05  # C: MIN_LON_ACCEL
    max_abs_yaw_accel_rad_s2: float = 1.93  # C: MAX_ABS_YAW_ACCEL
    max_abs_lon_jerk_mps3: float = 4.13  # C: MAX_ABS_LON_JERK
    max_abs_yaw_rate_rad_s: float = 0.95  # C: MAX_ABS_YAW_RATE
    comfort_decimals: int = 8  # C: _extract_* (decimals)
    accel_window: int = 8  # C: _extract_ego_acceleration(window_length)
    accel_poly_order: int = 2  # C: _extract_ego_acceleration(poly_order)
    jerk_window: int = 15  # C: _extract_ego_jerk(window_length)
    jerk_poly_order: int = 2  # C: _extract_ego_jerk(poly_order)
    #: C: _extract_ego_yaw_rate never forwards its window_length, so _approximate_derivatives' default 5 applies.
    yaw_window: int = 5
    yaw_rate_poly_order: int = 2  # C: _compute_yaw_rate -> _extract_ego_yaw_rate(poly_order=2)
    yaw_accel_poly_order: int = (
        3  # C: _compute_yaw_accel -> _extract_ego_yaw_rate(deriv_order=2, poly_order=3)
    )
    ec_yaw_accel_poly_order: int = (
        2  # C: extract_features -> _extract_ego_yaw_rate(deriv_order=2), default poly 2
    )

    # --- two-frame extended comfort ---------------------------------------------------------------------------
    ec_accel_threshold_mps2: float = 0.7  # C: acceleration_threshold
    ec_jerk_threshold_mps3: float = 0.5  # C: jerk_threshold
    ec_yaw_rate_threshold_rad_s: float = 0.1  # C: yaw_rate_threshold
    ec_yaw_accel_threshold_rad_s2: float = 0.1  # C: yaw_accel_threshold
    ec_observation_interval_s: float = 0.5  # A: start times of consecutive plans (0.5 s apart in NavSim)

    # --- explanations (ours; no score depends on them) ---------------------------------------------------------
    explanation_radius_m: float = 10.0  # DAC: farthest drivable-area polygon named as nearest to the outside corner

    # --- history comfort padding ------------------------------------------------------------------------------
    history_interval_us: int = 100_000  # S: _calculate_history_comfort, int(0.1 * 1e6)

    @property
    def weights(self) -> tuple[float, float, float, float, float]:
        """Weights in NavSim ``WeightedMetricIndex`` order (EP, TTC, LK, HC, EC)."""
        return (
            self.progress_weight,
            self.ttc_weight,
            self.lane_keeping_weight,
            self.history_comfort_weight,
            self.two_frame_extended_comfort_weight,
        )

    @property
    def driving_direction_window_frames(self) -> int:
        """Frames looked back by DDC (NavSim: int(horizon / interval))."""
        return int(self.driving_direction_horizon_s / self.interval_s)

    @property
    def lane_keeping_frames(self) -> int:
        """Consecutive frames over the limit that fail LK (NavSim: ceil(window / interval))."""
        return math.ceil(self.lane_keeping_horizon_s / self.interval_s)

    @property
    def ttc_future_frames(self) -> tuple[int, ...]:
        """TTC projection offsets in frames (NavSim: arange(0, int(window * 10), 3) -> 0, 3, 6, 9)."""
        return tuple(range(0, int(self.ttc_horizon_s * 10), self.ttc_step_frames))


#: NavSim's defaults (``pdm_scorer.yaml``); the default argument of every scorer function.
DEFAULT_CONFIG = ScorerConfig()
