"""Per-metric unit tests on hand-built scenes (see scene_builders.py for the road layout).

Ego reminders (Pacifica, heading +x, rear axle at (x, y)): box x in [x - 1.127, x + 4.049], y in [y - 1.1485,
y + 1.1485]; centre at x + 1.461. ``constant_speed(v)`` puts the rear axle at x = v * 0.1 * i in frame i.
Horizon columns follow ALL_HORIZONS_S = 0.5, 1.0, ..., 4.0 s (last frames N = 5, 10, ..., 40).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, TIMES_S, constant_speed, ego_states, make_scene, moving

from eval.pdm import aggregate
from eval.pdm.config import ScorerConfig
from eval.pdm.inputs import StateIndex
from eval.pdm.metrics import (
    ALL_HORIZONS_S,
    COMFORT_BOUND_NAMES,
    METRIC_NAMES,
    area_flags,
    collision_at_fault,
    first_lane_keeping_failure,
    normalise_progress,
    prepare_scene,
    score_states,
    two_frame_extended_comfort,
)
from eval.pdm.prepared import DrivableMap, history_padding

CFG = ScorerConfig()


def _score(scene, *trajectories, pairwise=False, horizons=ALL_HORIZONS_S):
    prepared = prepare_scene(scene, CFG)
    return score_states(prepared, np.stack(trajectories), CFG, horizons_s=horizons, pairwise=pairwise)


# --- no at-fault collisions ----------------------------------------------------------------------------------


def test_collision_with_stopped_vehicle_is_at_fault():
    # Lead vehicle box x in [18, 22]. Front bumper i + 4.049 >= 18 first at i = 14 -> stopped track, agent -> 0.
    scene = make_scene((moving("lead", "VEHICLE", 20.0, 0.0, 0.0),))
    res = _score(scene, constant_speed(10.0))
    nc = res.explanations["no_at_fault_collisions"]
    assert res.no_at_fault_collisions[0].tolist() == [1, 1, 0, 0, 0, 0, 0, 0]  # N = 10 < 14 <= 15
    assert nc.time_idx[0, -1] == 14 and nc.cause[0, -1] == "lead"


def test_collision_with_static_object_scores_half():
    # Cone 0.5 x 0.5 at x = 20: box x in [19.75, 20.25]; i + 4.049 >= 19.75 first at i = 16 -> 0.5 (not an agent).
    scene = make_scene((moving("cone", "TRAFFIC_CONE", 20.0, 0.0, 0.0, length=0.5, width=0.5),))
    res = _score(scene, constant_speed(10.0))
    assert res.no_at_fault_collisions[0, -1] == 0.5
    assert res.explanations["no_at_fault_collisions"].time_idx[0, -1] == 16


def test_collision_while_ego_stopped_is_not_at_fault():
    # Ego at rest; follower from x = -10 at 5 m/s: front -8 + 0.5 i reaches the ego rear -1.127 at i = 14.
    scene = make_scene((moving("follower", "VEHICLE", -10.0, 0.0, 5.0),), initial_speed=0.0)
    res = _score(scene, constant_speed(0.0))
    assert res.no_at_fault_collisions[0, -1] == 1.0
    assert res.time_to_collision_within_bound[0, -1] == 1.0  # ego slower than 5e-3 m/s: TTC skips it


def test_rear_collision_is_not_at_fault():
    # Ego 5 m/s (rear axle 0.5 i); follower centre -10 + i at 10 m/s, front -8 + i >= 0.5 i - 1.127 at i = 14.
    # Then the follower centroid (4, 0) lies 180 deg behind the rear axle (7, 0) -> rear collision.
    scene = make_scene((moving("follower", "VEHICLE", -10.0, 0.0, 10.0),), initial_speed=5.0)
    res = _score(scene, constant_speed(5.0))
    assert res.no_at_fault_collisions[0, -1] == 1.0


def test_ttc_compares_the_current_ego_with_the_projected_track():
    # NavSim quirk: TTC takes the ego rear axle at frame t but the track centroid at frame t + k. Same follower as
    # above: projected ego rear 0.5 t + 0.5 k - 1.127 meets the follower front -8 + t + k first at t = 5, k = 9
    # (5.873 <= 6); the follower centroid then is x = 4, ahead of the rear axle at x = 2.5 -> TTC 0 at frame 5.
    scene = make_scene((moving("follower", "VEHICLE", -10.0, 0.0, 10.0),), initial_speed=5.0)
    res = _score(scene, constant_speed(5.0))
    assert res.time_to_collision_within_bound[0, -1] == 0.0
    assert res.explanations["time_to_collision_within_bound"].time_idx[0, -1] == 5


def test_first_occurrence_speed_makes_rear_collision_at_fault():
    # Same follower, but its frame-0 velocity is 0: NavSim keeps the first occurrence -> stopped track, at fault.
    follower = moving("follower", "VEHICLE", -10.0, 0.0, 10.0)
    follower.velocity[0] = 0.0
    res = _score(make_scene((follower,), initial_speed=5.0), constant_speed(5.0))
    assert res.no_at_fault_collisions[0, -1] == 0.0
    assert res.explanations["no_at_fault_collisions"].time_idx[0, -1] == 14


def test_lateral_collision_depends_on_multiple_lanes():
    # Merger abreast of the ego centre (x = 1.461 + i), y = y0 - 0.1 i, box half width 1.
    # (a) ego at y = 0, merger y0 = 3.5: bottom 2.5 - 0.1 i <= 1.1485 at i = 14; centroid 55 deg off, front bumper
    #     x = 18.049 > merger box x_max 17.461 -> lateral; ego inside one lane -> not at fault.
    res = _score(make_scene((moving("merger", "VEHICLE", 1.461, 3.5, 10.0, -1.0),)), constant_speed(10.0))
    assert res.no_at_fault_collisions[0, -1] == 1.0
    # (b) ego at y = 1.0 straddles lane_fwd / lane_onc (2 corners each) -> multiple lanes; merger y0 = 4.5 meets
    #     the ego top 2.1485 at i = 14 -> lateral collision at fault.
    scene = make_scene((moving("merger", "VEHICLE", 1.461, 4.5, 10.0, -1.0),), initial_y=1.0)
    res = _score(scene, constant_speed(10.0, y=1.0))
    assert res.ego_areas.multiple_lanes[0].all()
    assert res.no_at_fault_collisions[0, -1] == 0.0
    assert res.explanations["no_at_fault_collisions"].time_idx[0, -1] == 14


def test_log_replay_drops_objects_overlapping_ego_at_start():
    # Vehicle centred at (2, 0) overlaps the ego box at t = 0 -> removed from every frame; the lead stays.
    scene = make_scene(
        (moving("overlap", "VEHICLE", 2.0, 0.0, 0.0), moving("lead", "VEHICLE", 80.0, 0.0, 0.0))
    )
    prepared = prepare_scene(scene, CFG)
    assert prepared.obstacles.removed_tokens.tolist() == ["overlap"]
    assert prepared.obstacles.tokens.tolist() == ["lead"]
    res = score_states(prepared, constant_speed(10.0)[None], CFG)
    assert res.no_at_fault_collisions[0, 0] == 1.0


def test_collision_type_kernel():
    # stopped ego | stopped track | behind | front hit | lateral at fault  -> at fault
    ego_stopped = np.array([1, 0, 0, 0, 0, 0], bool)
    track_stopped = np.array([1, 1, 0, 0, 0, 0], bool)
    behind = np.array([0, 0, 1, 0, 0, 0], bool)
    front = np.array([1, 0, 0, 1, 0, 0], bool)
    lateral = np.array([1, 0, 1, 0, 0, 1], bool)
    got = collision_at_fault(ego_stopped, track_stopped, behind, front, lateral)
    assert got.tolist() == [False, True, False, True, False, True]


# --- drivable area, driving direction, traffic lights ----------------------------------------------------------


def test_drivable_area_fails_when_a_corner_leaves_the_road():
    # Rear axle y = -0.1 i: lower corners at -0.1 i - 1.1485 leave y >= -1.75 first at i = 7 (i = 6: -1.7485).
    traj = ego_states(TIMES_S * 10.0, -0.1 * np.arange(NUM_FRAMES), vx=np.full(NUM_FRAMES, 10.0))
    res = _score(make_scene(), traj)
    assert res.ego_areas.non_drivable[0].tolist().index(True) == 7
    assert res.drivable_area_compliance[0].tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    assert res.explanations["drivable_area_compliance"].time_idx[0, -1] == 7


def test_driving_direction_counts_progress_in_the_oncoming_lane():
    # Centre at y = 3.5 (lane_onc, off route): 1 m per frame at 10 m/s. Window of frames t-10..t:
    # N = 5 -> max 5 m (0.5); N >= 10 -> 10 m >= 6 (0).
    res = _score(make_scene(initial_y=3.5), constant_speed(10.0, y=3.5))
    assert res.ego_areas.oncoming[0].all()
    assert res.driving_direction_compliance[0].tolist() == [0.5] + [0.0] * 7
    # At 5 m/s: at most 11 frames x 0.5 m = 5.5 m -> 0.5 at every horizon; the 2 m level is reached at t = 4.
    res = _score(make_scene(initial_y=3.5, initial_speed=5.0), constant_speed(5.0, y=3.5))
    assert res.driving_direction_compliance[0].tolist() == [0.5] * 8
    assert res.explanations["driving_direction_compliance"].time_idx[0, -1] == 4


def test_traffic_light_fails_on_red_connector_and_is_no_collision():
    # conn_1 spans x in [30, 40]; front bumper i + 4.049 >= 30 first at i = 26.
    red = np.ones(NUM_FRAMES, dtype=bool)
    res = _score(make_scene(red_light_frames=red), constant_speed(10.0))
    assert res.traffic_light_compliance[0].tolist() == [1, 1, 1, 1, 1, 0, 0, 0]  # N = 25 < 26 <= 30
    tl = res.explanations["traffic_light_compliance"]
    assert tl.time_idx[0, -1] == 26 and tl.cause[0, -1] == "red_light_conn_1"
    assert res.no_at_fault_collisions[0, -1] == 1.0 and res.time_to_collision_within_bound[0, -1] == 1.0
    # Red only before frame 20 (ego still short of the connector) -> compliant.
    res = _score(make_scene(red_light_frames=np.arange(NUM_FRAMES) < 20), constant_speed(10.0))
    assert res.traffic_light_compliance[0, -1] == 1.0


# --- progress ---------------------------------------------------------------------------------------------------


def test_progress_is_normalised_by_best_masked_proposal():
    # Raw progress of the centre: 10 m/s -> 40 m, 5 m/s -> 20 m; EP = raw / 40.
    scene = make_scene()
    res = _score(scene, constant_speed(10.0), constant_speed(5.0), horizons=(4.0,))
    np.testing.assert_allclose(res.progress_raw_m[:, 0], [40.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(res.ego_progress[:, 0], [1.0, 0.5], atol=1e-12)
    # Mask: a failing (product 0) 40 m proposal does not set the norm -> the 20 m one gets 1, the 40 m one clips.
    ep = normalise_progress(np.array([40.0, 20.0]), np.array([0.0, 1.0]), 5.0)
    assert ep.tolist() == [1.0, 1.0]
    # 5 m floor: best masked progress 4 m -> everyone 1.
    assert normalise_progress(np.array([4.0, 1.0]), np.array([1.0, 1.0]), 5.0).tolist() == [1.0, 1.0]


def test_pairwise_mode_equals_separate_pair_calls():
    rng = np.random.default_rng(0)
    ref = constant_speed(8.0)
    props = [constant_speed(v, y=y) for v, y in ((10.0, 0.3), (3.0, -0.2), (12.0, 1.2))]
    scene = make_scene(
        (
            moving("lead", "VEHICLE", 45.0, 0.0, 2.0),
            moving("cone", "BARRIER", 30.0, 1.5, 0.0, length=1.0, width=0.5),
        )
    )
    prepared = prepare_scene(scene, CFG)
    for p in props:
        p[:, StateIndex.HEADING] += rng.normal(0, 0.005, NUM_FRAMES)
    pair = score_states(prepared, np.stack([ref] + props), CFG, horizons_s=ALL_HORIZONS_S, pairwise=True)
    for i, p in enumerate(props, start=1):
        single = score_states(prepared, np.stack([ref, p]), CFG, horizons_s=ALL_HORIZONS_S)
        np.testing.assert_array_equal(pair.metrics_array()[i], single.metrics_array()[1])


# --- time to collision ------------------------------------------------------------------------------------------


def test_ttc_projects_towards_a_stopped_vehicle():
    # Lead box x in [18, 22]. Projection by k frames adds k m at 10 m/s: first event at t = 5, k = 9
    # (5 + 4.049 + 9 = 18.049 >= 18); t = 4 gives 17.049. Ahead (0 deg) -> TTC 0 at frame 5.
    # Horizons evaluate t <= N - 9: N = 5 none, N = 10 -> t <= 1, N = 15 -> t <= 6 (fails).
    res = _score(make_scene((moving("lead", "VEHICLE", 20.0, 0.0, 0.0),)), constant_speed(10.0))
    assert res.time_to_collision_within_bound[0].tolist() == [1, 1, 0, 0, 0, 0, 0, 0]
    ttc = res.explanations["time_to_collision_within_bound"]
    assert ttc.time_idx[0, -1] == 5 and ttc.cause[0, -1] == "lead"


def test_ttc_ignores_objects_beside_a_lane_keeping_ego():
    # A vehicle in the neighbouring lane abreast, 1.35 m of clearance, never intersects -> TTC 1.
    res = _score(make_scene((moving("side", "VEHICLE", 1.461, 3.5, 10.0),)), constant_speed(10.0))
    assert res.time_to_collision_within_bound[0, -1] == 1.0


# --- lane keeping -----------------------------------------------------------------------------------------------


def test_lane_keeping_needs_twenty_frames_over_the_limit():
    # 0.6 m off the centerline in every frame: the run reaches 20 at frame 19 -> N = 15 passes, N = 20 fails.
    res = _score(make_scene(initial_y=0.6), constant_speed(10.0, y=0.6))
    assert res.lane_keeping[0].tolist() == [1, 1, 1, 0, 0, 0, 0, 0]
    assert res.explanations["lane_keeping"].time_idx[0, -1] == 19


def test_lane_keeping_intersection_frames_do_not_count():
    # Kernel: frames 0..13 inside an intersection are skipped, counting starts at 14 -> 20th counted frame is 33.
    exceeds = np.ones((1, NUM_FRAMES), dtype=bool)
    inside = (np.arange(NUM_FRAMES) <= 13)[None]
    assert first_lane_keeping_failure(exceeds, inside, 20).tolist() == [33]
    # An in-limit frame resets the run; an intersection frame does not.
    exceeds[0, 10] = False
    inside = (np.arange(NUM_FRAMES) == 25)[None]
    assert first_lane_keeping_failure(exceeds, inside, 20).tolist() == [31]  # frames 11..31 minus 25


# --- comfort ----------------------------------------------------------------------------------------------------


def test_history_padding_drops_the_last_sample():
    # Past at -1.5, -1.0, -0.5, 0 s with vx 1, 2, 3, 4 m/s: 14 samples at -1.5 ... -0.2 s, vx = 3.6 at -0.2 s.
    scene = make_scene()
    past = scene.past.states.copy()
    past[:, StateIndex.VELOCITY_X] = [1.0, 2.0, 3.0, 4.0]
    past[:, StateIndex.ANGULAR_VELOCITY] = 0.3
    from dataclasses import replace

    scene = replace(scene, past=replace(scene.past, states=past))
    pad = history_padding(scene, CFG)
    assert pad.shape == (14, 11)
    np.testing.assert_allclose(pad[-1, StateIndex.VELOCITY_X], 3.6, atol=1e-12)
    assert (pad[:, StateIndex.ANGULAR_VELOCITY] == 0).all()


def test_history_comfort_passes_smooth_and_fails_yaw_oscillation():
    scene = make_scene()
    res = _score(scene, constant_speed(10.0))
    assert res.history_comfort[0].tolist() == [1.0] * 8 and res.comfort_v1[0, -1] == 1.0
    # heading 0.3 sin(2 pi t): yaw rate up to 1.88 rad/s (> 0.95), yaw accel up to 11.8 rad/s^2 (> 1.93).
    wobble = constant_speed(10.0)
    wobble[:, StateIndex.HEADING] = 0.3 * np.sin(2 * np.pi * TIMES_S)
    res = _score(scene, wobble)
    bounds = dict(zip(COMFORT_BOUND_NAMES, res.history_comfort_bounds[0, -1]))
    assert not bounds["yaw_rate"] and not bounds["yaw_accel"] and bounds["lon_accel"] and bounds["lat_accel"]
    assert res.history_comfort[0, -1] == 0.0 and res.comfort_v1[0, -1] == 0.0
    assert (
        res.explanations["history_comfort"].cause[0, -1] == "yaw_accel"
    )  # first failing bound in NavSim order
    # Without v1 comfort (PDM-Closed's internal scoring) that column is NaN and every other sub-score unchanged.
    without = score_states(prepare_scene(scene, CFG), wobble[None], CFG, ALL_HORIZONS_S, with_v1_comfort=False)
    assert np.isnan(without.comfort_v1).all() and without.comfort_v1.shape == res.comfort_v1.shape
    np.testing.assert_array_equal(without.metrics_array(), res.metrics_array())


def test_two_frame_comfort_consistent_and_changed_plans():
    # The previous plan started 0.5 s earlier on the same motion: overlapping states identical -> RMS 0 -> 1.
    current = constant_speed(10.0)
    previous = ego_states(10.0 * (TIMES_S - 0.5), vx=np.full(NUM_FRAMES, 10.0))
    assert two_frame_extended_comfort(current[None], previous[None]).tolist() == [1.0]
    # Accelerations 1 m/s^2 apart everywhere: filtered magnitudes differ by 1 -> RMS 1 > 0.7 -> 0.
    changed = previous.copy()
    changed[:, StateIndex.ACCELERATION_X] = 1.0
    assert two_frame_extended_comfort(current[None], changed[None]).tolist() == [0.0]


# --- ego areas ----------------------------------------------------------------------------------------------------


def test_area_flags_kernel():
    # Polygons: 0 = roadblock (area), 1 and 2 = lanes, lane 1 on route. One pose per row.
    corners_in = np.zeros((3, 4, 3), dtype=bool)
    center_in = np.zeros((3, 3), dtype=bool)
    corners_in[0, :, [0, 1]] = True  # all corners in lane 1 -> single lane, drivable
    center_in[0, [0, 1]] = True
    corners_in[1, :, 0] = True  # straddles lanes 1 and 2 (2 corners each) -> multiple lanes
    corners_in[1, :2, 1] = True
    corners_in[1, 2:, 2] = True
    center_in[1, 2] = True  # centre only in the off-route lane -> oncoming
    corners_in[2, :3, 0] = True  # one corner outside every area polygon -> non-drivable
    ml, nd, onc = area_flags(corners_in, center_in, np.array([1, 2]), np.array([0]), np.array([1]))
    assert ml.tolist() == [False, True, False]
    assert nd.tolist() == [False, False, True]
    assert onc.tolist() == [False, True, True]


# --- aggregation ----------------------------------------------------------------------------------------------------


def test_aggregation_by_hand():
    # NC 1, DAC 1, DDC 0.5, TLC 1 -> product 0.5; EP 0.8, TTC 1, LK 0, HC 1:
    # pdm_score = 0.5 (5*0.8 + 5 + 0 + 2) / 14 = 0.5 * 11/14; EPDMS with EC 1 = 0.5 (4 + 5 + 0 + 2 + 2) / 16.
    prod = aggregate.multiplicative_product(np.array(1.0), np.array(1.0), np.array(0.5), np.array(1.0))
    wm = aggregate.weighted_metrics(np.array(0.8), np.array(1.0), np.array(0.0), np.array(1.0))
    assert prod == 0.5 and wm.tolist() == [0.8, 1.0, 0.0, 1.0, 0.0]
    assert aggregate.pdm_score_without_ec(prod, wm) == pytest.approx(0.5 * 11 / 14, abs=1e-15)
    assert aggregate.epdms(prod, wm, 1.0) == pytest.approx(0.5 * 13 / 16, abs=1e-15)
    assert aggregate.epdms(prod, wm, 0.0) == pytest.approx(0.5 * 11 / 16, abs=1e-15)


def test_pdms_v1_by_hand():
    # NavSim v1.1: PDMS = NC x DAC x (5 EP + 5 TTC + 2 C) / 12. NC 0.5, DAC 1, EP 0.8, TTC 1, C 0 -> 0.5 * 9 / 12.
    assert aggregate.pdms_v1(0.5, 1.0, 0.8, 1.0, 0.0) == pytest.approx(0.375, abs=1e-15)
    # v1 EP: masked raw / max masked = [40, 20, 0] / 40; under the 5 m floor: 1, or 0 where NC x DAC = 0.
    ep = aggregate.normalise_progress_v1(
        np.array([40.0, 20.0, 30.0]), np.array([1.0, 1.0, 0.0]), np.ones(3), 5.0
    )
    assert ep.tolist() == [1.0, 0.5, 0.0]
    ep = aggregate.normalise_progress_v1(np.array([4.0, 3.0]), np.array([1.0, 0.0]), np.ones(2), 5.0)
    assert ep.tolist() == [1.0, 0.0]


def test_result_layout():
    res = _score(make_scene(), constant_speed(10.0), constant_speed(5.0))
    assert res.metrics_array().shape == (2, len(ALL_HORIZONS_S), len(METRIC_NAMES))
    assert res.weighted_metrics.shape == (2, 8, 5) and (res.weighted_metrics[..., 4] == 0).all()


def test_sparse_ego_areas_equal_dense_kernel():
    # compute_ego_areas (sparse, short-circuiting) must equal area_flags on the dense containment table.
    from eval.pdm.geometry import ego_coords
    from eval.pdm.metrics import compute_ego_areas, points_in_map

    rng = np.random.default_rng(3)
    scene = make_scene(red_light_frames=np.ones(NUM_FRAMES, dtype=bool), intersection=True)
    prepared = prepare_scene(scene, CFG)
    states = np.zeros((64, NUM_FRAMES, 11))
    states[..., StateIndex.X] = rng.uniform(-20, 90, (64, 1)) + 10 * TIMES_S
    states[..., StateIndex.Y] = rng.uniform(-3, 7, (64, 1)) + rng.normal(0, 0.5, (64, NUM_FRAMES))
    states[..., StateIndex.HEADING] = rng.normal(0, 0.3, (64, NUM_FRAMES))
    coords = ego_coords(states, prepared.vehicle)
    dm = prepared.drivable_map
    sparse = compute_ego_areas(dm, coords, states[..., :2])
    inside = points_in_map(dm, coords.reshape(-1, 2)).reshape(64, NUM_FRAMES, 5, -1)
    ml, nd, onc = area_flags(
        inside[:, :, :4], inside[:, :, 4], dm.lane_idx, dm.area_idx, dm.on_route_lane_idx
    )
    np.testing.assert_array_equal(sparse.multiple_lanes, ml)
    np.testing.assert_array_equal(sparse.non_drivable, nd)
    np.testing.assert_array_equal(sparse.oncoming, onc)
    assert ml.any() and nd.any() and onc.any() and (~ml).any()


def _box_map(lanes: list, area) -> DrivableMap:
    """A DrivableMap of lane polygons (all on route) and one drivable-area polygon, in that order."""
    polygons = np.array([*lanes, area], dtype=object)
    shapely.prepare(polygons)
    m = polygons.shape[0]
    lane_idx = np.arange(m - 1)
    return DrivableMap(tokens=np.array([f"p{k}" for k in range(m)]), layers=np.array(["LANE"] * (m - 1) + ["ROADBLOCK"]),
                       polygons=polygons, bounds=shapely.bounds(polygons), area_idx=np.array([m - 1]),
                       lane_idx=lane_idx, on_route_lane_idx=lane_idx, intersection_idx=np.zeros(0, dtype=np.int64))


@pytest.mark.parametrize("third, expected", [
    ("whole", False),  # a third lane holds all four corners: not in multiple lanes
    ("all_but_front_left", True),  # it misses corner 0 only
    ("front_left_only", True),  # it holds corner 0 only
])
def test_multiple_lanes_after_two_lanes_are_touched(third, expected):
    # A pose straddles lanes A (its centre lane, y 0..3.5) and B (y 3.5..7); a third lane C, after both in map order,
    # decides the flag by whether it holds all four corners. Corners (heading +x, centre (10, 3), 4 x 2 m):
    # FL (12, 4), RL (8, 4), RR (8, 2), FR (12, 2): A holds RR, FR; B holds FL, RL. NavSim: flag = corners in more
    # than one lane and no lane holding all four.
    from eval.pdm.metrics import compute_ego_areas, points_in_map

    lane_a, lane_b = shapely.box(0, 0, 20, 3.5), shapely.box(0, 3.5, 20, 7)
    notch = shapely.box(11.5, 3.5, 12.5, 4.5)
    lane_c = {"whole": shapely.box(5, 1, 15, 6), "all_but_front_left": shapely.box(5, 1, 15, 6).difference(notch),
              "front_left_only": notch}[third]
    dm = _box_map([lane_a, lane_b, lane_c], shapely.box(-10, -10, 30, 20))
    corners = np.array([[12, 4], [8, 4], [8, 2], [12, 2], [10, 3]], dtype=float)
    coords = np.broadcast_to(corners, (1, 3, 5, 2)).copy()
    areas = compute_ego_areas(dm, coords, coords[:, :, 4])
    assert areas.multiple_lanes.tolist() == [[expected] * 3]
    inside = points_in_map(dm, coords.reshape(-1, 2)).reshape(1, 3, 5, -1)
    ml, nd, onc = area_flags(inside[:, :, :4], inside[:, :, 4], dm.lane_idx, dm.area_idx, dm.on_route_lane_idx)
    np.testing.assert_array_equal(areas.multiple_lanes, ml)
    assert not nd.any() and not onc.any() and not areas.non_drivable.any()


def test_lane_keeping_band_matches_exact_distance():
    # The buffered pre-test must agree with the exact GEOS distance, also right at the 0.5 m limit.
    from eval.pdm.metrics import exceeds_limit, lateral_deviation

    prepared = prepare_scene(make_scene(), CFG)
    rng = np.random.default_rng(7)
    centers = np.stack(
        [rng.uniform(-40, 130, (50, NUM_FRAMES)), rng.uniform(-1.2, 1.2, (50, NUM_FRAMES))], axis=-1
    )
    centers[0, :, 1] = np.linspace(0.49, 0.51, NUM_FRAMES)  # straddles the limit
    centers[1, :, 0] = np.linspace(-20.0, 110.0, NUM_FRAMES)
    centers[1, :, 1] = 0.5  # exactly at the limit beside the line: not beyond it
    got = exceeds_limit(prepared.lane_keeping_band, centers, 0.5)
    np.testing.assert_array_equal(got, lateral_deviation(prepared.centerline, centers) > 0.5)
    assert not got[1].any()


def test_window_sums_equal_navsim_slices_and_skip_zero_rows():
    # NavSim sums progress[max(0, t - w) : t + 1] per proposal and frame; rows of zeros (most proposals) are not
    # looped over, and every other row must keep that slice's summation bit for bit.
    from eval.pdm.metrics import window_sums

    rng = np.random.default_rng(11)
    progress = rng.exponential(0.3, (9, 41)) * (rng.random((9, 41)) < 0.6)
    progress[[0, 4, 8]] = 0.0
    got = window_sums(progress, 10)
    want = np.array([[progress[p, max(0, t - 10) : t + 1].sum() for t in range(41)] for p in range(9)])
    assert got.dtype == np.float64 and got.shape == (9, 41)
    np.testing.assert_array_equal(got, want)
    assert (got[[0, 4, 8]] == 0).all() and (got[1:4] > 0).any()
    np.testing.assert_array_equal(window_sums(np.zeros((3, 41)), 10), np.zeros((3, 41)))
    assert window_sums(np.zeros((0, 41)), 10).shape == (0, 41)


def test_lane_keeping_band_clipped_to_the_queried_points_keeps_the_exact_answer():
    # The band is built over the centerline near the queried points only. On a hairpin whose two legs pass 1.2 m
    # apart, points near one leg are also near the other; queries far along the line must grow the band, queries
    # inside its bounds reuse it, and every answer equals the exact distance test.
    import shapely

    from eval.pdm.metrics import exceeds_limit, lateral_deviation
    from eval.pdm.prepared import LaneKeepingBand

    t = np.linspace(0.0, np.pi, 60)
    leg = np.linspace(0.0, 200.0, 120)
    xy = np.concatenate([np.column_stack([leg, np.zeros_like(leg)]),
                         np.column_stack([200.0 + 0.6 * np.sin(t), 0.6 - 0.6 * np.cos(t)])[1:],
                         np.column_stack([leg[::-1], np.full_like(leg, 1.2)])[1:]]) + np.array([5.0e5, 4.0e6])
    line = shapely.linestrings(xy)
    band = LaneKeepingBand(xy, 0.5)
    rng = np.random.default_rng(2)

    def centers_near(x0, x1):
        c = np.stack([rng.uniform(x0, x1, (20, 41)), rng.uniform(-1.5, 2.7, (20, 41))], axis=-1)
        c[0, :, 1] = np.linspace(0.45, 0.75, 41)  # around the limit of both legs (0.5 from y = 0, 0.7 from 1.2)
        return c + np.array([5.0e5, 4.0e6])

    first = centers_near(20.0, 40.0)
    got = exceeds_limit(band, first, 0.5)
    np.testing.assert_array_equal(got, lateral_deviation(line, first) > 0.5)
    assert got.any() and (~got).any()
    built = band.around(first.reshape(-1, 2))
    # Between the buffers the exact distance comes from the band's whole segments: GEOS's value, bit for bit.
    pts = shapely.points(first.reshape(-1, 2))
    full = shapely.distance(pts, line)
    close = full <= 0.6
    np.testing.assert_array_equal(shapely.distance(pts[close], built.near), full[close])
    assert close.sum() > 50 and shapely.get_num_coordinates(built.near) < xy.shape[0] / 3
    inside = first[3:9, 10:30]
    assert band.around(inside.reshape(-1, 2)) is built  # reused
    far = centers_near(150.0, 205.0)
    np.testing.assert_array_equal(exceeds_limit(band, far, 0.5), lateral_deviation(line, far) > 0.5)
    assert band.around(far.reshape(-1, 2)) is not built  # grown over both regions
    np.testing.assert_array_equal(exceeds_limit(band, first, 0.5), got)
    nan = np.full((1, 3, 2), np.nan)
    assert exceeds_limit(band, nan, 0.5).all()  # as the exact test: NaN is never within the limit
    with pytest.raises(ValueError, match="limit"):
        exceeds_limit(band, first, 0.6)
