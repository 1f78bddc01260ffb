"""Synthetic traffic driven by the IDM: braking leads, leader tracks (cut-ins), cross-road vehicles at their lights,
followers behind the ego, and turn paths whose lane keeps its designed curvature on wide roads."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from dreamerad_data.synthetic import generate_scenes
from dreamerad_data.synthetic.config import AgentConfig, JunctionConfig, RoadConfig, TrafficConfig
from dreamerad_data.synthetic.cross_traffic import cross_vehicles
from dreamerad_data.synthetic.geometry import curvature_at, reference_line, road_point_pairs
from dreamerad_data.synthetic.junctions import sample_junction
from dreamerad_data.synthetic.paths import turn_path_line
from dreamerad_data.synthetic.traffic import LaneGroup, SlowDown, rollout
from eval.pdm.frames import ego_to_global
from eval.pdm.inputs import AgentIndex
from eval.pdm.simulate import simulate

SEED = 23
NUM_SCENES = 250
#: 0 ... 8 s at 0.1 s.
GRID_S = np.arange(81) * 0.1
TRAFFIC = TrafficConfig()


@pytest.fixture(scope="module")
def scenes():
    return list(generate_scenes(SEED, 0, NUM_SCENES, "train"))


def _boxes(states: np.ndarray) -> np.ndarray:
    """Agent boxes of ``states: [N, >= 8]`` (AgentIndex order) -> [N] shapely polygons."""
    x, y, h = states[:, AgentIndex.X], states[:, AgentIndex.Y], states[:, AgentIndex.HEADING]
    half_l, half_w = states[:, AgentIndex.LENGTH] / 2.0, states[:, AgentIndex.WIDTH] / 2.0
    c, s = np.cos(h), np.sin(h)
    corners = []
    for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1)):
        corners.append(np.stack([x + c * a * half_l - s * b * half_w, y + s * a * half_l + c * b * half_w], axis=-1))
    return shapely.polygons(np.stack(corners, axis=1))


def _ego_boxes(scene, rear_axle_poses: np.ndarray) -> np.ndarray:
    """Ego boxes at global rear-axle poses ``[N, 3]`` -> [N] shapely polygons."""
    vehicle = scene.inputs.vehicle
    h = rear_axle_poses[:, 2]
    states = np.zeros((h.shape[0], 8))
    states[:, AgentIndex.X] = rear_axle_poses[:, 0] + vehicle.rear_axle_to_center_m * np.cos(h)
    states[:, AgentIndex.Y] = rear_axle_poses[:, 1] + vehicle.rear_axle_to_center_m * np.sin(h)
    states[:, AgentIndex.HEADING] = h
    states[:, AgentIndex.LENGTH], states[:, AgentIndex.WIDTH] = vehicle.length_m, vehicle.width_m
    return _boxes(states)


# --- the IDM lane group (pure functions, analytic expectations) ----------------------------------------------


def test_a_lead_braking_to_a_standstill_brakes_at_its_own_deceleration_from_its_brake_start():
    group = LaneGroup()
    group.add(0.0, 10.0, 10.0, 4.5, slow_down=SlowDown(1.0, 0.0, 2.0))
    q, v = rollout(group, GRID_S, TRAFFIC)
    np.testing.assert_allclose(v[0, GRID_S <= 1.0], 10.0)
    accel = np.diff(v[0]) / 0.1
    assert accel.min() >= -2.0 - 1e-9
    # 10 m/s for 1 s, then a stop at 2 m/s^2 over 25 m
    assert abs(q[0, -1] - 35.0) < 0.05 and np.all(v[0, GRID_S >= 7.0] < 1e-9)  # ... and it stays there


def test_a_lead_slowing_to_a_lower_speed_settles_there_and_still_stops_for_its_leader():
    group = LaneGroup(obstacle_back_m=[200.0])
    group.add(0.0, 12.0, 12.0, 4.5, slow_down=SlowDown(0.5, 4.0, 3.0))
    q, v = rollout(group, GRID_S, TRAFFIC)
    assert abs(v[0, -1] - 4.0) < 0.2
    near = LaneGroup(obstacle_back_m=[45.0])
    near.add(0.0, 12.0, 12.0, 4.5, slow_down=SlowDown(0.5, 4.0, 3.0))
    q_near, v_near = rollout(near, GRID_S, TRAFFIC)
    assert np.all(q_near[0] + 4.5 / 2.0 <= 45.0 - TRAFFIC.hard_min_gap_m + 1e-9) and v_near[0, -1] < 1.0
    assert np.all(np.diff(v_near[0, GRID_S >= 5.0]) < 0.0)  # below its lowered speed, still braking for it


def test_a_vehicle_behind_a_leader_track_follows_it_and_never_closes_within_the_hard_gap():
    # the leader: 8 m/s, braking at 3 m/s^2 from 2 s to a stop
    lead_v = np.where(GRID_S < 2.0, 8.0, np.maximum(8.0 - 3.0 * (GRID_S - 2.0), 0.0))
    lead_back = 30.0 + np.concatenate([[0.0], np.cumsum(0.5 * (lead_v[1:] + lead_v[:-1]) * 0.1)])
    group = LaneGroup(lead_tracks=[(lead_back, lead_v)])
    group.add(0.0, 10.0, 12.0, 4.6)
    q, v = rollout(group, GRID_S, TRAFFIC)
    front = q[0] + 2.3
    assert np.all(front <= lead_back - TRAFFIC.hard_min_gap_m + 1e-9)
    assert v[0, -1] < 0.5 and front[-1] > lead_back[-1] - 8.0  # it stopped, closed up behind the leader


def test_waiting_cross_vehicles_stand_until_their_light_turns_green_then_drive_through():
    rng = np.random.default_rng(5)
    junction_config = dataclasses.replace(JunctionConfig(), cross_vehicle_count=(3, 3), turning_probability=0.0)
    layout, junction = sample_junction(rng, RoadConfig(), junction_config, "junction4")
    never_green = np.zeros(41, dtype=bool)
    opens_at_s = 3.0
    tracks = cross_vehicles(
        rng, layout, junction, never_green, GRID_S >= opens_at_s, AgentConfig(), junction_config, GRID_S, TRAFFIC
    )
    assert len(tracks) == 3
    start = opens_at_s + junction_config.cross_start_delay_s
    for track in tracks:
        assert track.role == "cross_waiting"
        speed = np.abs(track.dd_dt)
        assert np.all(speed[GRID_S <= start] == 0.0) and speed[-1] > 2.0
        up = track.dd_dt[-1] > 0
        front = track.d + (1.0 if up else -1.0) * track.size[0] / 2.0
        edge = junction.y0_m if up else junction.y1_m
        # behind the box until it may go, then on towards it
        behind = front[GRID_S <= start] < edge if up else front[GRID_S <= start] > edge
        assert np.all(behind) and abs(front[-1] - front[0]) > 3.0


def test_unsignalised_cross_vehicles_keep_waiting():
    rng = np.random.default_rng(6)
    junction_config = dataclasses.replace(JunctionConfig(), cross_vehicle_count=(2, 2), turning_probability=0.0)
    layout, junction = sample_junction(rng, RoadConfig(), junction_config, "junction4")
    tracks = cross_vehicles(
        rng, layout, junction, np.zeros(41, dtype=bool), None, AgentConfig(), junction_config, GRID_S, TRAFFIC
    )
    assert len(tracks) == 2 and all(not np.any(track.dd_dt) for track in tracks)


# --- turn paths on wide roads ------------------------------------------------------------------------------


@pytest.mark.parametrize("side, lane_offset_m", [(-1.0, -1.8), (-1.0, -8.2), (1.0, -1.8)])
def test_a_turn_with_transitions_keeps_its_designed_lane_curvature_whatever_the_lane_offset(side, lane_offset_m):
    road = reference_line([200.0], [0.0])
    radius = 7.0
    line = turn_path_line(road, 120.0, lane_offset_m, radius, side, 30.0, transition_share=0.4)
    s = np.linspace(120.0, line.start_s_m[-1], 400)
    k = curvature_at(line, s)
    lane_k = np.abs(k / (1.0 - k * lane_offset_m))
    # the core arc is ~1.7 / R on the lane itself (a reference-line design gave 1.24 1/m, a 0.8 m radius, at -8.2)
    assert 1.5 / radius < lane_k.max() < 1.9 / radius
    end = road_point_pairs(line, np.array([line.start_s_m[-1]]), np.array([lane_offset_m]))[0]
    np.testing.assert_allclose(end, [120.0 + radius, lane_offset_m + side * radius], atol=1e-9)


# --- generated scenes ----------------------------------------------------------------------------------------


def test_new_idm_roles_occur(scenes):
    tags = [t for s in scenes for t in s.provenance.tags]
    for tag, least in (("follower", 30), ("cut_in", 10), ("lead_braking", 15), ("cross_waiting", 15)):
        assert tags.count(tag) >= least, (tag, tags.count(tag))


def test_vehicles_never_overlap_each_other_within_the_horizon(scenes):
    checked = 0
    for scene in scenes:
        agents = scene.inputs.agents
        keep = np.flatnonzero((agents.types != "PEDESTRIAN") & agents.valid.all(axis=1))
        if keep.size < 2:
            continue
        pairs = np.array([(a, b) for i, a in enumerate(keep) for b in keep[i + 1 :]])
        for frame in range(0, agents.states.shape[1], 2):
            boxes = _boxes(agents.states[:, frame])
            hit = shapely.intersects(boxes[pairs[:, 0]], boxes[pairs[:, 1]])
            assert not hit.any(), (scene.token, frame, pairs[hit].tolist())
        checked += 1
    assert checked >= 100


@pytest.fixture(scope="module")
def follower_scenes(scenes):
    """The scenes whose provenance tags a follower behind the ego."""
    return [scene for scene in scenes if "follower" in scene.provenance.tags]


def test_followers_never_touch_the_human_or_its_tracked_future(follower_scenes):
    for scene in follower_scenes:
        inp = scene.inputs
        agents = inp.agents
        vehicles = np.flatnonzero(agents.types != "PEDESTRIAN")
        # the logged poses (0.5 s) and the scorer's LQR-tracked states (0.1 s)
        poses = ego_to_global(inp.initial_state[:3], inp.human_future)
        tracked = simulate(inp.initial_state, inp.time_us, inp.human_future[None], 0.5, inp.vehicle)[0]
        for frames, ego_poses in ((5 * np.arange(1, 9), poses), (np.arange(41), tracked[:, :3])):
            ego = _ego_boxes(scene, ego_poses)
            for k, frame in enumerate(frames):
                others = _boxes(agents.states[vehicles, frame])
                assert not shapely.intersects(ego[k], others).any(), (scene.token, int(frame))
    assert len(follower_scenes) >= 30


def test_a_follower_stays_behind_the_ego_start_in_its_lane(follower_scenes):
    found = 0
    for scene in follower_scenes:
        inp = scene.inputs
        line = shapely.LineString(inp.route.centerline[:, :2])
        ego_rear = line.project(shapely.Point(inp.initial_state[:2])) - inp.vehicle.rear_length_m
        states = inp.agents.states
        for a in np.flatnonzero(inp.agents.types == "VEHICLE"):
            centres = shapely.points(states[a, :, :2])
            along = line.project(centres)
            if np.all(line.distance(centres) < 0.05) and along[0] < ego_rear:
                found += 1  # a vehicle on the ego lane's centre behind the ego
                assert np.all(along + states[a, :, AgentIndex.LENGTH] / 2.0 < ego_rear), scene.token
    assert found >= 30
