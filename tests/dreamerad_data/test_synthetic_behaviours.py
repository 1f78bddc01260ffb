"""Synthetic world behaviours: IDM traffic, turning humans, pull-outs, oncoming left-turners, red-light runners and
junctions on curved roads."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from dreamerad_data.synthetic import generate_scenes
from dreamerad_data.synthetic.config import TrafficConfig
from dreamerad_data.synthetic.geometry import line_poses, reference_line, road_point_pairs
from dreamerad_data.synthetic.paths import project_to_line, turn_path_line
from dreamerad_data.synthetic.traffic import LaneGroup, StopLine, rollout
from eval.pdm.frames import ego_to_global
from eval.pdm.inputs import AgentIndex, TrafficLightStatus
from eval.pdm.metrics import ScorerConfig, prepare_scene, score_states
from eval.pdm.simulate import simulate

SEED = 11
NUM_SCENES = 500
#: 0 ... 8 s at 0.1 s.
GRID_S = np.arange(81) * 0.1
TRAFFIC = TrafficConfig()
GREEN, RED = int(TrafficLightStatus.GREEN), int(TrafficLightStatus.RED)


@pytest.fixture(scope="module")
def scenes():
    return list(generate_scenes(SEED, 0, NUM_SCENES, "train"))


def _tagged(scenes, tag: str) -> list:
    return [s for s in scenes if tag in s.provenance.tags]


def _box(state: np.ndarray) -> shapely.Polygon:
    x, y, h, length, width = state[0], state[1], state[2], state[AgentIndex.LENGTH], state[AgentIndex.WIDTH]
    c, s = math.cos(h), math.sin(h)
    corners = np.array([[length, width], [length, -width], [-length, -width], [-length, width]]) / 2.0
    xs, ys = x + c * corners[:, 0] - s * corners[:, 1], y + s * corners[:, 0] + c * corners[:, 1]
    return shapely.Polygon(np.stack([xs, ys], 1))


def _human_boxes(scene) -> list[shapely.Polygon]:
    inp, vehicle = scene.inputs, scene.inputs.vehicle
    out = []
    for x, y, h in ego_to_global(inp.initial_state[:3], inp.human_future):
        cx, cy = x + vehicle.rear_axle_to_center_m * math.cos(h), y + vehicle.rear_axle_to_center_m * math.sin(h)
        out.append(_box(np.array([cx, cy, h, 0, 0, vehicle.length_m, vehicle.width_m, 0])))
    return out


def _intersections(inp) -> shapely.Geometry:
    shapes = inp.map.polygons.to_shapely()
    return shapely.union_all([p for layer, p in zip(inp.map.layers.tolist(), shapes) if layer == "INTERSECTION"])


def _human_scores(scene):
    inp, config = scene.inputs, ScorerConfig()
    states = simulate(inp.initial_state, inp.time_us, inp.human_future[None], 0.5, inp.vehicle)
    return score_states(prepare_scene(inp, config, with_history=False), states, config)


# --- IDM traffic (pure functions, analytic expectations) ------------------------------------------------------


def test_idm_vehicle_at_its_target_speed_on_a_free_road_keeps_it():
    group = LaneGroup()
    group.add(10.0, 8.0, 8.0, 4.5)
    q, v = rollout(group, GRID_S, TRAFFIC)
    np.testing.assert_allclose(v[0], 8.0)
    np.testing.assert_allclose(q[0], 10.0 + 8.0 * GRID_S)


def test_idm_vehicle_stops_behind_a_standing_obstacle_without_touching_it():
    group = LaneGroup(obstacle_back_m=[60.0])
    group.add(0.0, 10.0, 12.0, 4.5)
    q, v = rollout(group, GRID_S, TRAFFIC)
    front = q[0] + 4.5 / 2.0
    assert np.all(front <= 60.0 - TRAFFIC.hard_min_gap_m + 1e-9)
    assert v[0, -1] < 2.5 and np.all(np.diff(q[0]) >= 0.0)
    assert np.min(np.diff(v[0])) / 0.1 >= -TRAFFIC.idm_max_decel_mps2 - 1e-9


@pytest.mark.parametrize("start_m, speed_mps, stops", [(0.0, 10.0, True), (27.0, 12.0, False)])
def test_idm_vehicle_stops_at_a_red_it_can_stop_for_and_goes_on_otherwise(start_m, speed_mps, stops):
    open_frames = GRID_S < 1.0  # turns red at t = 1 s
    group = LaneGroup(stop_line=StopLine(50.0, open_frames))
    group.add(start_m, speed_mps, speed_mps, 4.5)
    q, _ = rollout(group, GRID_S, TRAFFIC)
    front = q[0] + 4.5 / 2.0
    assert bool(np.all(front < 50.0)) == stops


def test_idm_follower_closes_up_on_a_slower_leader_and_never_overlaps_it():
    group = LaneGroup()
    group.add(0.0, 14.0, 14.0, 4.8)
    group.add(30.0, 5.0, 5.0, 4.4)
    q, v = rollout(group, GRID_S, TRAFFIC)
    gap = (q[1] - 4.4 / 2.0) - (q[0] + 4.8 / 2.0)
    assert np.all(gap >= TRAFFIC.hard_min_gap_m - 1e-9)
    np.testing.assert_allclose(v[1], 5.0)  # the leader is not affected by its follower
    assert abs(v[0, -1] - 5.0) < 1.5 and v[0, -1] < 14.0


def test_idm_rollout_is_causal_so_every_frame_of_a_world_sees_the_same_traffic():
    def rolled(frames: np.ndarray) -> np.ndarray:
        times = frames * 0.1
        group = LaneGroup(obstacle_back_m=[45.0], stop_line=StopLine(80.0, times < 2.0))
        group.add(0.0, 9.0, 11.0, 4.5)
        return rollout(group, times, TRAFFIC)[0]

    long_q, short_q = rolled(np.arange(-5, 81)), rolled(np.arange(0, 41))
    assert long_q[0, 5:46].tobytes() == short_q[0].tobytes()
    np.testing.assert_allclose(long_q[0, :5], 9.0 * np.arange(-5, 0) * 0.1)


# --- turn paths ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("side, lane_offset_m", [(1.0, -1.7), (-1.0, -5.1)])
def test_a_turn_path_keeps_the_road_approach_and_its_lane_parallel_has_the_turn_radius(side, lane_offset_m):
    road = reference_line([30.0, 40.0, 100.0], [0.0, 1.0 / 80.0, 0.0])
    path = turn_path_line(road, 85.0, lane_offset_m, 9.0, side, 40.0)
    s = np.linspace(0.0, 85.0, 50)
    np.testing.assert_array_equal(line_poses(path, s), line_poses(road, s))
    arc = 85.0 + np.linspace(0.0, path.length_m - 40.0 - 85.0, 20)
    lane = road_point_pairs(path, arc, np.full(arc.shape, lane_offset_m))
    # the lane points lie on a circle of radius 9 m about the centre on the turning side of the first one
    start_heading = float(line_poses(path, np.array([85.0]))[0, 2])
    centre = lane[0] + 9.0 * side * np.array([-math.sin(start_heading), math.cos(start_heading)])
    np.testing.assert_allclose(np.hypot(*(lane - centre).T), 9.0, atol=1e-9)
    end_heading = float(line_poses(path, np.array([path.length_m]))[0, 2])
    assert abs(end_heading - start_heading - side * math.pi / 2.0) < 1e-12


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_turn_with_steering_transitions_starts_and_ends_as_the_quarter_circle(side):
    road = reference_line([200.0], [0.0])
    d, radius = -1.8, 8.0
    arc = turn_path_line(road, 120.0, d, radius, side, 30.0)
    eased = turn_path_line(road, 120.0, d, radius, side, 30.0, transition_share=0.4)
    for line in (arc, eased):
        end = line_poses(line, np.array([line.start_s_m[-1]]))[0]
        lane_end = road_point_pairs(line, np.array([line.start_s_m[-1]]), np.array([d]))[0]
        np.testing.assert_allclose(lane_end, [120.0 + radius, d + side * radius], atol=1e-9)
        assert abs(end[2] - side * math.pi / 2.0) < 1e-12
    k = eased.curvature_1pm[1:-1]
    assert k.shape[0] == 7 and np.all(np.abs(np.diff(np.abs(k[:4]))) > 0.0)  # wound in stepwise ...
    np.testing.assert_allclose(k, k[::-1])  # ... and out symmetrically
    s = np.linspace(120.0, eased.start_s_m[-1], 200)
    centre = np.array([120.0, d + side * radius])
    deviation = np.hypot(*(road_point_pairs(eased, s, np.full(s.shape, d)) - centre).T) - radius
    assert 0.01 * radius < np.max(np.abs(deviation)) < 0.12 * radius


def test_projection_onto_a_path_inverts_its_road_frame():
    road = reference_line([20.0, 35.0, 60.0], [0.0, -1.0 / 50.0, 0.0])
    path = turn_path_line(road, 60.0, -1.8, 10.0, 1.0, 50.0)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, path.length_m, 400)
    d = rng.uniform(-4.0, 4.0, 400)
    s_back, d_back = project_to_line(path, road_point_pairs(path, s, d))
    np.testing.assert_allclose(s_back, s, atol=1e-7)
    np.testing.assert_allclose(d_back, d, atol=1e-7)


# --- generated scenes ----------------------------------------------------------------------------------------


def test_new_kinds_and_roles_occur(scenes):
    tags = {t for s in scenes for t in s.provenance.tags}
    for tag in (
        "ego_turn_left",
        "ego_turn_right",
        "curved_approach",
        "left_arrow_red",
        "pulling_out",
        "oncoming_left_turn",
        "red_light_runner",
        "lead_queueing",
        "adjacent_queue",
    ):
        assert tag in tags, tag


def test_turning_humans_follow_their_connector_inside_the_route_lanes(scenes):
    turned = 0
    for scene in scenes:
        tags = scene.provenance.tags
        if "ego_turn_left" not in tags and "ego_turn_right" not in tags:
            continue
        inp = scene.inputs
        on_route = set(inp.route.lane_ids.tolist())
        shapes = inp.map.polygons.to_shapely()
        lanes = shapely.union_all([p for t, p in zip(inp.map.tokens.tolist(), shapes) if t in on_route]).buffer(0.05)
        poses = ego_to_global(inp.initial_state[:3], inp.human_future)
        assert lanes.covers(shapely.points(poses[:, :2])).all(), scene.token
        heading_change = float(np.angle(np.exp(1j * (poses[-1, 2] - inp.initial_state[2]))))
        if abs(heading_change) > 0.5:
            turned += 1
            # it turns the way its route does (left: counter-clockwise, unless the world is mirrored)
            left = ("ego_turn_left" in tags) != ("left_hand_traffic" in tags)
            assert (heading_change > 0) == left, scene.token
            # mid-turn it cuts the quarter circle by at most 8.5 % of its radius (<= 17 m), then rejoins the lane
            line = shapely.LineString(inp.route.centerline[:, :2])
            offsets = line.distance(shapely.points(poses[:, :2]))
            assert offsets.max() < 1.5, scene.token
            if abs(heading_change) > 1.45:
                assert offsets[-1] < 0.6, scene.token
    assert turned >= 5


def test_turning_humans_keep_a_plausible_lateral_acceleration(scenes):
    worst = 0.0
    for scene in scenes:
        if not any(t.startswith("ego_turn_") for t in scene.provenance.tags):
            continue
        poses = np.vstack([[0.0, 0.0, 0.0], scene.inputs.human_future])
        speed = np.hypot(*np.diff(poses[:, :2], axis=0).T) / 0.5
        yaw_rate = np.diff(np.unwrap(poses[:, 2])) / 0.5
        worst = max(worst, float(np.max(np.abs(speed * yaw_rate))))
    assert 0.5 < worst <= 3.0  # the drivers accept 1.5 ... 2.5 m/s^2 on the quarter circle


def test_turning_and_crossing_scenes_let_the_human_pass_nc_dac_and_tlc(scenes):
    checked, passed = 0, 0
    for scene in scenes:
        tags = scene.provenance.tags
        if not any(t.startswith("ego_turn_") or t in ("oncoming_left_turn", "red_light_runner") for t in tags):
            continue
        if any(t.startswith("human_violation_") for t in tags):
            continue
        result = _human_scores(scene)
        checked += 1
        passed += all(
            float(getattr(result, name)[0, -1]) == 1.0
            for name in ("no_at_fault_collisions", "drivable_area_compliance", "traffic_light_compliance")
        )
    assert checked >= 50 and passed / checked >= 0.95, (passed, checked)


def test_humans_never_touch_crossers_pull_outs_or_queues(scenes):
    found = 0
    for scene in scenes:
        roles = {"pulling_out", "oncoming_left_turn", "red_light_runner", "lead_queueing", "adjacent_queue"}
        if not roles & set(scene.provenance.tags):
            continue
        found += 1
        agents = scene.inputs.agents
        for k, ego in enumerate(_human_boxes(scene)):
            frame = 5 * (k + 1)
            for a in np.flatnonzero((agents.types != "PEDESTRIAN") & agents.valid[:, frame]):
                assert not ego.intersects(_box(agents.states[a, frame])), (scene.token, k)
    assert found >= 30


def test_red_light_runners_cross_the_box_on_red_and_left_turners_on_green(scenes):
    for tag, expected in (("red_light_runner", RED), ("oncoming_left_turn", GREEN)):
        found = 0
        for scene in _tagged(scenes, tag):
            inp = scene.inputs
            box = _intersections(inp)
            moving = np.hypot(*inp.agents.states[:, 0, 3:5].T) > 0.5
            crossers = [a for a in np.flatnonzero(moving) if _crosses_box(inp.agents.states[a], box)]
            assert crossers, scene.token
            connectors = [
                (shapely.Polygon(inp.map.polygons.exterior(int(np.flatnonzero(inp.map.tokens == t)[0]))), k)
                for k, t in enumerate(inp.traffic_lights.lane_connector_ids.tolist())
            ]
            found += any(_light_under(inp, inp.agents.states[a], connectors) == expected for a in crossers)
        assert found >= 3, tag


def _crosses_box(track: np.ndarray, box) -> bool:
    """Whether the box centre is inside the intersection at some frame."""
    return bool(box.covers(shapely.points(track[:, :2])).any())


def _light_under(inp, track: np.ndarray, connectors) -> int | None:
    """The status of the lit connector whose polygon holds the track's centre for the most frames (its start frame)."""
    best, status = 0, None
    for polygon, k in connectors:
        inside = polygon.covers(shapely.points(track[:, :2]))
        if inside.sum() > best:
            best, status = int(inside.sum()), int(inp.traffic_lights.status[k, int(np.argmax(inside))])
    return status


def test_junctions_on_curved_roads_curve_before_a_straight_box(scenes):
    curved = _tagged(scenes, "curved_approach")
    assert len(curved) >= 20
    for scene in curved:
        inp = scene.inputs
        assert scene.identity.kind in ("junction3", "junction4")
        box = _intersections(inp)
        centre = inp.route.centerline
        first_in_box = int(np.argmax(box.covers(shapely.points(centre[:, :2]))))
        approach = np.unwrap(centre[:first_in_box, 2])
        assert first_in_box > 0 and np.ptp(approach) > 0.3, scene.token  # the approach bends (>= 18 degrees)
        assert np.ptp(approach[-10:]) < 1e-9, scene.token  # ... and is straight at the box


def test_left_arrow_red_holds_the_left_connectors_red_while_straight_is_green(scenes):
    found = 0
    for scene in _tagged(scenes, "left_arrow_red"):
        lights = scene.inputs.traffic_lights
        always_red = np.all(lights.status == RED, axis=1)
        if "signal_green" in scene.provenance.tags:
            assert always_red.any() and np.any(lights.status == GREEN), scene.token
            found += 1
        obeys = not any(t.startswith("human_violation_") for t in scene.provenance.tags)
        if "ego_turn_left" in scene.provenance.tags and obeys:
            result = _human_scores(scene)
            assert float(result.traffic_light_compliance[0, -1]) == 1.0, scene.token
    assert found >= 3


def test_the_scalar_idm_is_the_batch_idm_formula():
    from eval.pdm.idm import IDMConfig, idm_acceleration, idm_acceleration_scalar

    rng = np.random.default_rng(3)
    config = IDMConfig(min_gap_m=2.0, headway_s=1.2, accel_max_mps2=1.2, decel_max_mps2=2.5, acceleration_exponent=4.0)
    for x, v, lead, lead_v, target in rng.uniform([0, 0, 0, 0, 1], [50, 20, 80, 15, 20], size=(200, 5)).tolist():
        batch = float(idm_acceleration(x, v, lead, lead_v, 0.0, target, config, brake_limit_mps2=6.0))
        scalar = idm_acceleration_scalar(x, v, lead, lead_v, target, config, 6.0)
        assert scalar == pytest.approx(batch, rel=1e-12, abs=1e-12)
    free = float(idm_acceleration(0.0, 5.0, np.inf, 5.0, 0.0, 10.0, config))
    assert idm_acceleration_scalar(0.0, 5.0, math.inf, 5.0, 10.0, config) == pytest.approx(free)
