"""Every constant of the synthetic scene generator, one frozen config per part (ranges are ``(low, high)``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: nuPlan-style speed limits: 25, 30, 35, 40, 45 mph [m/s].
US_SPEED_LIMITS_MPS: tuple[float, ...] = (11.176, 13.4112, 15.6464, 17.8816, 20.1168)


@dataclass(frozen=True)
class RoadConfig:
    """Road geometry (see the golden README, "How the scenes were generated")."""

    kinds: tuple[str, ...] = ("straight", "curve", "s_curve", "junction4", "junction3")
    kind_weights: tuple[float, ...] = (0.25, 0.2, 0.15, 0.25, 0.15)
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
    #: Turning angle of each of the two opposite arcs of an S-curve [rad].
    s_curve_angle_rad: tuple[float, float] = (math.pi / 8.0, math.pi / 3.0)
    s_curve_radius_m: tuple[float, float] = (60.0, 200.0)
    #: nuPlan baselines have ~1 m vertex spacing.
    baseline_spacing_m: float = 1.0
    polygon_spacing_m: float = 2.0
    #: INTERSECTION polygons extend this far past each end of the roadblock connector they cover [m].
    intersection_margin_m: float = 0.5
    speed_limits_mps: tuple[float, ...] = US_SPEED_LIMITS_MPS
    road_speed_limit_missing_probability: float = 0.3
    element_speed_limit_missing_probability: float = 0.1
    #: Share of roads with oncoming lanes that have a non-drivable median, and its width [m].
    median_probability: float = 0.25
    median_m: tuple[float, float] = (0.5, 2.5)
    #: Car parks beside the forward curb of straight roads (with a driveway when behind a curb strip).
    carpark_probability: float = 0.35
    carpark_touching_probability: float = 0.5
    carpark_gap_m: tuple[float, float] = (0.5, 2.5)
    carpark_start_s_m: tuple[float, float] = (40.0, 160.0)
    carpark_length_m: tuple[float, float] = (20.0, 60.0)
    carpark_depth_m: tuple[float, float] = (12.0, 30.0)
    driveway_width_m: float = 6.0
    #: Map-object ids are decimal integers in [low, high), as in nuPlan GeoPackages.
    map_id_range: tuple[int, int] = (100_000, 1_000_000)


@dataclass(frozen=True)
class JunctionConfig:
    """Signalised 4-way / T junctions (``junctions.py``); the ego road is straight through the box."""

    oncoming_lanes: tuple[int, int] = (1, 2)  # inclusive
    cross_lanes: tuple[int, int] = (1, 2)  # inclusive, per direction
    #: Extra room between the crossing roads and the INTERSECTION box edges (curb radius) [m].
    setback_m: tuple[float, float] = (4.0, 8.0)
    #: Road s of the ego's stop line (the box's near edge) [m].
    stop_line_s_m: tuple[float, float] = (115.0, 165.0)
    #: Distance from the ego's front bumper to the stop line at t = 0 [m].
    approach_distance_m: tuple[float, float] = (6.0, 60.0)
    exit_length_m: tuple[float, float] = (60.0, 120.0)
    arm_length_m: tuple[float, float] = (70.0, 110.0)
    #: Urban speed limits (25, 30, 35 mph) [m/s].
    speed_limits_mps: tuple[float, ...] = US_SPEED_LIMITS_MPS[:3]
    #: Share of junction scenes with traffic lights.
    signalised_probability: float = 0.85
    #: Ego-axis signal patterns and their weights (``junctions.SIGNAL_PATTERNS``).
    patterns: tuple[str, ...] = ("green", "red", "green_to_red", "yellow_to_red", "red_to_green", "all_red")
    pattern_weights: tuple[float, ...] = (0.2, 0.2, 0.2, 0.1, 0.2, 0.1)
    change_at_s: tuple[float, float] = (0.5, 2.5)
    #: When a green turns yellow (``green_to_red``) [s].
    yellow_at_s: tuple[float, float] = (0.0, 1.0)
    yellow_s: tuple[float, float] = (3.0, 4.0)
    all_red_s: float = 1.0
    #: Deceleration the ego accepts to stop at a yellow / the red it sees coming [m/s^2].
    stop_decel_mps2: float = 3.0
    #: Ego speed is capped so it can stop before a red at this deceleration [m/s^2], plus spare distance [m].
    approach_decel_mps2: float = 2.0
    approach_spare_m: float = 4.0
    #: Share of red-light stops that end past the stop line (a late stop the human filter must forgive).
    late_stop_probability: float = 0.08
    late_stop_overshoot_m: tuple[float, float] = (4.5, 7.0)
    #: A late-stopping human starts this far before the line [m] at these speeds [m/s].
    late_stop_distance_m: tuple[float, float] = (2.0, 8.0)
    late_stop_speed_mps: tuple[float, float] = (2.0, 6.0)
    #: Share of stoppable yellows the human runs anyway.
    yellow_run_probability: float = 0.1
    #: Vehicles on the cross road (crossing on its green, waiting on its red).
    cross_vehicle_count: tuple[int, int] = (0, 3)  # inclusive
    cross_speed_mps: tuple[float, float] = (5.0, 12.0)
    #: Cross-road front bumpers wait this far before the box [m]; waiting vehicles start this long after their
    #: light turns green [s].
    cross_stop_gap_m: float = 1.0
    cross_start_delay_s: float = 1.0
    #: Share of cross-road vehicles (on a cross green) that turn right onto the ego road beyond the box.
    turning_probability: float = 0.4
    turning_speed_mps: tuple[float, float] = (3.0, 5.5)
    #: Distance before the cross road's stop line at t = 0 [m].
    turning_start_m: tuple[float, float] = (0.0, 15.0)
    #: Parked cars and shoulder objects keep this far from the box [m].
    keep_clear_m: float = 10.0
    #: Share of junction scenes whose approach road is curved (an arc ending this far before the stop line [m]).
    curved_approach_probability: float = 0.35
    curved_approach_end_m: tuple[float, float] = (15.0, 45.0)
    curved_approach_radius_m: tuple[float, float] = (60.0, 200.0)
    curved_approach_angle_rad: tuple[float, float] = (math.pi / 10.0, math.pi / 3.0)
    #: The ego's route through the box: straight, left (4-way only, from the innermost lane) or right (curb lane).
    ego_turns: tuple[str, ...] = ("straight", "left", "right")
    ego_turn_weights: tuple[float, ...] = (0.4, 0.3, 0.3)
    #: A turning ego starts closer to the line (front bumper to stop line at t = 0) [m], so that it turns within
    #: the horizon more often.
    turn_approach_distance_m: tuple[float, float] = (2.0, 20.0)
    #: Lateral acceleration a turning driver accepts on the connector's quarter circle [m/s^2], the deceleration
    #: it plans to reach that speed [m/s^2] and the one it starts braking at.
    turn_lateral_accel_mps2: tuple[float, float] = (1.5, 2.5)
    turn_decel_mps2: float = 2.0
    turn_brake_onset_mps2: float = 0.8
    #: Share of the turn's angle in each of the human's steering transitions (into and out of the turn).
    turn_transition_share: float = 0.4
    #: The turn path runs on this far past the end of the exit arm (stage-2 frames may drive it) [m].
    turn_path_overrun_m: float = 60.0
    #: Share of signalised scenes whose left-turn connectors stay red while the straight ones are green (a
    #: left arrow that is off): the left-turning ego waits although straight traffic flows.
    left_arrow_red_probability: float = 0.25
    #: Oncoming vehicles turning left across the ego's path on a permissive green.
    oncoming_left_turn_probability: float = 0.6
    oncoming_left_turn_speed_mps: tuple[float, float] = (3.0, 5.5)
    #: Their arc position on the connector at t = 0 [m] (< 0: before the oncoming stop line).
    oncoming_left_turn_start_m: tuple[float, float] = (-4.0, 6.0)
    #: Cross-road vehicles running their red while the ego axis is green.
    red_light_runner_probability: float = 0.4
    red_light_runner_speed_mps: tuple[float, float] = (8.0, 14.0)
    #: Distance of the runner's front before the box at t = 0 [m].
    red_light_runner_start_m: tuple[float, float] = (0.0, 20.0)
    #: Crossing objects may sweep the ego's path only if the ego can stop this far before the box at this
    #: deceleration [m], [m/s^2].
    crossing_yield_spare_m: float = 3.0
    crossing_yield_decel_mps2: float = 2.5


@dataclass(frozen=True)
class TrafficConfig:
    """The IDM that drives every vehicle of the traffic (``traffic.py``; NavSim ``BatchIDMPolicy`` formula with
    Treiber's exponent 4)."""

    idm_min_gap_m: float = 2.0
    idm_headway_s: float = 1.2
    idm_accel_max_mps2: float = 1.2
    idm_comfort_decel_mps2: float = 2.5
    idm_exponent: float = 4.0
    #: Emergency braking limit [m/s^2].
    idm_max_decel_mps2: float = 6.0
    #: Never closer than this to the leader's back [m].
    hard_min_gap_m: float = 1.0
    #: A vehicle stops at a closing light if it can at this deceleration [m/s^2].
    stop_decel_mps2: float = 3.0
    #: Boxes whose back is at most this far behind a vehicle's front still lead it (touching, not passed) [m].
    overlap_tolerance_m: float = 0.5
    #: The traffic is rolled out to this world time (stage-2 frames end 8 s after the world's t = 0) [s].
    horizon_s: float = 8.0


@dataclass(frozen=True)
class PlacementConfig:
    """Where and when the local scene is put: a nuPlan-UTM-like frame and nuPlan-like timestamps."""

    origin_x_m: float = 664_000.0
    origin_y_m: float = 3_997_000.0
    origin_spread_m: float = 3_000.0
    #: Share of scenes mirrored to left-hand traffic.
    left_hand_traffic_probability: float = 0.15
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
    curvature_steering_probability: float = 0.3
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
    ego_lane_role_weights: tuple[float, ...] = (0.25, 0.15, 0.2, 0.2, 0.2)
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
    #: A braking lead lowers its IDM desired speed at its brake start: to a standstill on this share of them, else
    #: to this fraction of its speed.
    lead_brake_stop_probability: float = 0.6
    lead_brake_target_fraction: tuple[float, float] = (0.15, 0.5)
    stopped_gap_m: tuple[float, float] = (8.0, 60.0)
    oncoming_speed_mps: tuple[float, float] = (5.0, 15.0)
    oncoming_ahead_m: tuple[float, float] = (20.0, 120.0)
    adjacent_offset_m: tuple[float, float] = (-25.0, 40.0)
    #: Adjacent-lane vehicles drive at this factor times max(ego speed, ``adjacent_min_speed_mps``).
    adjacent_speed_factor: tuple[float, float] = (0.7, 1.2)
    adjacent_min_speed_mps: float = 3.0
    #: A vehicle ahead in a neighbour lane that moves into the ego lane.
    cut_in_probability: float = 0.2
    cut_in_speed_factor: tuple[float, float] = (0.8, 1.1)
    cut_in_gap_m: tuple[float, float] = (8.0, 30.0)
    cut_in_start_s: tuple[float, float] = (0.0, 2.0)
    cut_in_duration_s: float = 2.5
    #: A cyclist riding along the forward curb.
    cyclist_probability: float = 0.15
    cyclist_speed_mps: tuple[float, float] = (3.0, 7.0)
    cyclist_ahead_m: tuple[float, float] = (5.0, 50.0)
    cyclist_curb_offset_m: float = 0.5
    cyclist_size_m: tuple[tuple[float, float], ...] = ((1.6, 1.9), (0.5, 0.7), (1.5, 1.9))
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
    #: A second, slower vehicle ahead of the adjacent-lane vehicle (which follows it by IDM).
    adjacent_queue_probability: float = 0.4
    adjacent_queue_gap_m: tuple[float, float] = (8.0, 30.0)
    adjacent_queue_speed_factor: tuple[float, float] = (0.3, 0.7)
    #: A lead in the ego lane closing up on a stopped vehicle ahead of it (``lead_queueing``).
    lead_queue_probability: float = 0.4
    #: A parked car pulling out of the curb into the curb lane (``pulling_out``).
    pull_out_probability: float = 0.2
    pull_out_start_s: tuple[float, float] = (0.0, 2.0)
    pull_out_target_speed_mps: tuple[float, float] = (5.0, 10.0)
    #: Distance along the road over which it moves from the curb to the lane centre [m].
    pull_out_merge_m: tuple[float, float] = (10.0, 18.0)
    pull_out_ahead_m: tuple[float, float] = (15.0, 60.0)
    #: An IDM vehicle behind the ego in its lane (``follower``): its gap to the ego's rear bumper [m] and its speed
    #: as a factor of the ego's; it treats the ego's t = 0 box, less ``follower_spare_m`` [m], as standing, starts
    #: at least its IDM desired gap plus ``follower_free_s`` [s] of driving behind it, and is dropped if it would
    #: brake harder than ``follower_max_decel_mps2`` within the world's 4 s.
    follower_probability: float = 0.4
    follower_gap_m: tuple[float, float] = (5.0, 35.0)
    follower_speed_factor: tuple[float, float] = (0.5, 0.95)
    follower_spare_m: float = 1.0
    follower_free_s: float = 4.0
    follower_max_decel_mps2: float = 2.0
    #: A cut-in whose IDM rollout needs the hard-gap hold (a step off its speeds by more than this [m]) is dropped.
    kinematic_tolerance_m: float = 0.005


@dataclass(frozen=True)
class ManoeuvreConfig:
    """The human's lateral manoeuvres (``manoeuvres.py``)."""

    #: Share of eligible scenes (ego in the innermost lane, oncoming lanes, a standing obstacle ahead) whose human
    #: overtakes through the oncoming lane.
    overtake_probability: float = 0.8
    #: Share of multi-lane scenes (not overtaking) whose human changes lane.
    lane_change_probability: float = 0.35
    min_speed_mps: float = 4.0
    start_delay_s: tuple[float, float] = (0.0, 0.6)
    lane_change_s: float = 3.0
    overtake_ramp_s: float = 2.2
    min_ramp_m: float = 15.0
    #: Room kept between the manoeuvring ego box and the road edge [m] (tracking overshoot, heading).
    edge_margin_m: float = 0.7
    overtake_clearance_m: float = 0.6
    #: The oncoming lanes must be free this far past the obstacle [m] (and over the whole horizon).
    oncoming_free_m: float = 40.0
    #: Room kept between an overtaking ego box (its centre line) and the far road edge [m].
    overtake_edge_margin_m: float = 0.2


@dataclass(frozen=True)
class TwoStageConfig:
    """Stage-2 starts: perturbations of the stage-1 human's end state (NavSim navhard_two_stage style)."""

    #: Stage-2 frames start this long after stage 1 [s] (the stage-1 horizon).
    time_offset_s: float = 4.0
    along_sigma_m: float = 1.5
    speed_factor: tuple[float, float] = (0.7, 1.2)
    lateral_sigma_m: float = 0.3
    lateral_max_m: float = 0.5
    heading_sigma_rad: float = 0.04
    heading_max_rad: float = 0.1


@dataclass(frozen=True)
class SynthConfig:
    """The whole generator's configuration."""

    road: RoadConfig = field(default_factory=RoadConfig)
    junction: JunctionConfig = field(default_factory=JunctionConfig)
    placement: PlacementConfig = field(default_factory=PlacementConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    agents: AgentConfig = field(default_factory=AgentConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    two_stage: TwoStageConfig = field(default_factory=TwoStageConfig)
    manoeuvre: ManoeuvreConfig = field(default_factory=ManoeuvreConfig)
