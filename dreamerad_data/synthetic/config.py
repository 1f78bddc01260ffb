"""Every constant of the synthetic scene generator, one frozen config per part (ranges are ``(low, high)``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: nuPlan-style speed limits: 25, 30, 35, 40, 45 mph [m/s].
US_SPEED_LIMITS_MPS: tuple[float, ...] = (11.176, 13.4112, 15.6464, 17.8816, 20.1168)


@dataclass(frozen=True)
class RoadConfig:
    """Road geometry (see the golden README, "How the scenes were generated")."""

    kinds: tuple[str, ...] = ("straight", "curve")
    length_m: tuple[float, float] = (260.0, 320.0)
    lane_width_m: tuple[float, float] = (3.0, 3.9)
    forward_lanes: tuple[int, int] = (1, 3)  # inclusive
    oncoming_lanes: tuple[int, int] = (0, 2)  # inclusive
    roadblocks: tuple[int, int] = (2, 4)  # inclusive
    connector_length_m: tuple[float, float] = (4.0, 10.0)
    min_roadblock_length_m: float = 25.0
    curve_radius_m: tuple[float, float] = (25.0, 180.0)
    #: Curvature radius of the innermost lane edge is kept at least this [m].
    min_edge_radius_m: float = 12.0
    curve_lead_in_m: tuple[float, float] = (0.0, 80.0)
    curve_angle_rad: tuple[float, float] = (math.pi / 4.0, 0.75 * math.pi)
    #: nuPlan baselines have ~1 m vertex spacing.
    baseline_spacing_m: float = 1.0
    polygon_spacing_m: float = 2.0
    #: INTERSECTION polygons extend this far past each end of the roadblock connector they cover [m].
    intersection_margin_m: float = 0.5
    speed_limits_mps: tuple[float, ...] = US_SPEED_LIMITS_MPS
    road_speed_limit_missing_probability: float = 0.3
    element_speed_limit_missing_probability: float = 0.1
    #: Map-object ids are decimal integers in [low, high), as in nuPlan GeoPackages.
    map_id_range: tuple[int, int] = (100_000, 1_000_000)


@dataclass(frozen=True)
class PlacementConfig:
    """Where and when the local scene is put: a nuPlan-UTM-like frame and nuPlan-like timestamps."""

    origin_x_m: float = 664_000.0
    origin_y_m: float = 3_997_000.0
    origin_spread_m: float = 3_000.0
    timestamp_us: tuple[int, int] = (1_620_000_000_000_000, 1_635_000_000_000_000)
    #: Seconds between the log start (its name) and the planning frame.
    log_elapsed_s: tuple[int, int] = (20, 1_200)
    vehicle_number: tuple[int, int] = (10, 60)  # inclusive
    #: Log-name scene index range: first in [low, high), last = first + a draw from ``log_index_span``.
    log_first_index: tuple[int, int] = (0, 5_000)
    log_index_span: tuple[int, int] = (200, 2_000)


@dataclass(frozen=True)
class EgoConfig:
    """Initial ego state, its past, and the IDM-like lane follower that drives the human future."""

    rear_axle_s_m: tuple[float, float] = (50.0, 110.0)
    lateral_offset_sigma_m: float = 0.15
    lateral_offset_max_m: float = 0.45
    #: The offset is also capped so that the ego box keeps this clearance to its lane's edges [m].
    lane_edge_clearance_m: float = 0.25
    heading_error_sigma_rad: float = 0.015
    heading_error_max_rad: float = 0.045
    speed_mps: tuple[float, float] = (0.0, 20.0)
    stationary_probability: float = 0.08
    acceleration_mps2: tuple[float, float] = (-1.5, 1.0)
    #: Each driver's lateral-acceleration limit on curves (speed <= sqrt(limit / curvature)) [m/s^2].
    lateral_acceleration_limit_mps2: tuple[float, float] = (1.5, 3.0)
    #: Share of scenes whose initial steering angle / yaw rate match the lane curvature (NavSim logs give 0).
    curvature_steering_probability: float = 0.2
    #: Human past sample times (NavSim ``get_ego_past_trajectory(0, 1.5)`` at 2 Hz), the last is t = 0 [s].
    past_times_s: tuple[float, ...] = (-1.5, -1.0, -0.5, 0.0)
    #: Desired speed = current speed + this, at least ``min_desired_speed_mps`` [m/s].
    desired_speed_delta_mps: tuple[float, float] = (-2.0, 3.0)
    min_desired_speed_mps: float = 3.0
    #: Drivers keep under this factor times a known speed limit.
    speed_limit_factor: float = 1.1
    #: Lateral offset and heading error settle (critically damped) over this distance driven [m].
    offset_settle_m: float = 12.0
    # IDM (Treiber et al. 2000) parameters of the human driver.
    idm_max_accel_mps2: float = 1.5
    idm_comfort_decel_mps2: float = 2.0
    idm_max_decel_mps2: float = 6.0
    idm_min_gap_m: float = 2.0
    idm_headway_s: float = 1.5
    idm_exponent: float = 4.0
    #: The follower never gets closer than this to an obstacle in its swath (emergency stop) [m].
    hard_min_gap_m: float = 1.0
    #: Objects whose lateral extent comes this close to the ego's swath block it [m].
    swath_margin_m: float = 0.3
    #: Objects that will enter the swath within this many 0.1 s frames already block it.
    block_lookahead_frames: int = 15


@dataclass(frozen=True)
class AgentConfig:
    """Traffic roles, their probabilities and sizes; sizes are (length, width, height) ranges [m]."""

    #: Role of the object ahead in the ego lane (one at most) and its probability.
    ego_lane_roles: tuple[str, ...] = (
        "lead_const",
        "lead_braking",
        "stopped_vehicle",
        "static_in_lane",
        "none",
    )
    ego_lane_role_weights: tuple[float, ...] = (0.3, 0.2, 0.2, 0.1, 0.2)
    oncoming_probability: float = 0.7
    adjacent_lane_probability: float = 0.5
    parked_probability: float = 0.3
    crossing_pedestrian_probability: float = 0.2
    sidewalk_pedestrian_probability: float = 0.4
    shoulder_object_probability: float = 0.3
    #: Ego decelerations the placement assumes when putting obstacles ahead [m/s^2], plus spare gap [m].
    placement_decel_mps2: float = 2.5
    placement_spare_gap_m: float = 4.0
    lead_gap_m: tuple[float, float] = (6.0, 40.0)
    lead_speed_mps: tuple[float, float] = (2.0, 15.0)
    lead_brake_decel_mps2: tuple[float, float] = (1.5, 4.0)
    lead_brake_start_s: tuple[float, float] = (0.0, 1.5)
    stopped_gap_m: tuple[float, float] = (8.0, 60.0)
    oncoming_speed_mps: tuple[float, float] = (5.0, 15.0)
    oncoming_ahead_m: tuple[float, float] = (20.0, 120.0)
    adjacent_offset_m: tuple[float, float] = (-25.0, 40.0)
    #: Adjacent-lane vehicles drive at this factor times max(ego speed, ``adjacent_min_speed_mps``).
    adjacent_speed_factor: tuple[float, float] = (0.7, 1.2)
    adjacent_min_speed_mps: float = 3.0
    parked_count: tuple[int, int] = (1, 3)  # inclusive
    parked_ahead_m: tuple[float, float] = (5.0, 60.0)
    #: Bumper-to-bumper clearance between consecutive parked cars [m].
    parked_clearance_m: tuple[float, float] = (1.0, 3.5)
    #: How far a parked car reaches into the curb lane [m].
    parked_intrusion_m: tuple[float, float] = (0.2, 0.9)
    pedestrian_speed_mps: tuple[float, float] = (0.8, 1.6)
    crossing_ahead_m: tuple[float, float] = (10.0, 50.0)
    #: Distance from the road edge of sidewalk pedestrians and crossing-pedestrian starts [m].
    sidewalk_offset_m: tuple[float, float] = (0.5, 3.0)
    sidewalk_ahead_m: tuple[float, float] = (-20.0, 60.0)
    static_types: tuple[str, ...] = ("TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT")
    static_cone_count: tuple[int, int] = (1, 4)  # inclusive
    static_cone_spacing_m: float = 2.0
    #: Objects in the ego lane sit up to this fraction of the lane width off its centre.
    static_in_lane_lateral_fraction: float = 0.3
    shoulder_offset_m: tuple[float, float] = (0.3, 1.5)
    shoulder_ahead_m: tuple[float, float] = (5.0, 70.0)
    vehicle_size_m: tuple[tuple[float, float], ...] = ((4.2, 5.3), (1.75, 2.1), (1.4, 1.9))
    pedestrian_size_m: tuple[tuple[float, float], ...] = ((0.5, 0.9), (0.5, 0.75), (1.5, 1.9))
    cone_size_m: tuple[tuple[float, float], ...] = ((0.35, 0.5), (0.35, 0.5), (0.6, 0.9))
    barrier_size_m: tuple[tuple[float, float], ...] = ((1.8, 2.6), (0.35, 0.55), (0.85, 1.1))
    sign_size_m: tuple[tuple[float, float], ...] = ((0.5, 0.7), (0.25, 0.45), (1.0, 1.5))
    generic_size_m: tuple[tuple[float, float], ...] = ((0.4, 1.5), (0.4, 1.2), (0.3, 1.2))
    #: An object whose swept box (all frames) comes closer than this to an earlier one is dropped [m].
    swept_clearance_m: float = 0.5


@dataclass(frozen=True)
class SynthConfig:
    """The whole generator's configuration."""

    road: RoadConfig = field(default_factory=RoadConfig)
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    agents: AgentConfig = field(default_factory=AgentConfig)
