"""NavSim logs -> scenes: the map-free parts of NavSim's metric caches, rebuilt from the logs NavSim cached.

The fixture ``../shared/fixtures/navsim_logs`` holds 3 logs and the 81 caches NavSim's own metric caching wrote
from them; every log-built part must equal the part the cache importer reads from the cache. Hand-built logs check
the behaviours the fixture does not exercise (headings across +-pi) and the errors for bad logs.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import NAVSIM_LOGS_FIXTURES
from pose_errors import max_pose_error

from dreamerad_data.importers import navsim as nv
from dreamerad_data.importers.navsim_logs import (
    CAMERA_NAMES,
    LogError,
    LogFrames,
    LogScene,
    cut_scenes,
    read_log,
    read_logs,
    red_connectors,
)
from dreamerad_data.scene import Provenance, Scene
from eval.pdm.inputs import AgentIndex, StateIndex, TrafficLightStatus

LOGS = NAVSIM_LOGS_FIXTURES / "navsim_logs" / "test"
CACHE = NAVSIM_LOGS_FIXTURES / "metric_cache"
#: Agreement required of log-built floats with the cached ones [m, m/s, rad].
TOLERANCE = 1e-9


# ---------------------------------------------------------------- the NavSim fixture


@pytest.fixture(scope="module")
def fixture_logs() -> list[LogFrames]:
    if not (CACHE / "metadata").is_dir() or not LOGS.is_dir():
        pytest.skip(f"NavSim log fixtures not found at ../shared/fixtures/navsim_logs ({LOGS.name})")
    return read_logs(LOGS)


@pytest.fixture(scope="module")
def log_scenes(fixture_logs: list[LogFrames]) -> dict[str, LogScene]:
    return {s.token: s for log in fixture_logs for s in cut_scenes(log)}


@pytest.fixture(scope="module")
def cache_scenes(fixture_logs: list[LogFrames]) -> dict[str, Scene]:
    index = nv.read_cache_index(CACHE)
    return {s.token: s for group in nv.log_groups(index.entries) for s in nv.import_log(group)}


def test_navtest_filter_cuts_27_scenes_per_40_frame_log_with_tokens_frames_3_to_29(fixture_logs):
    assert len(fixture_logs) == 3
    for log in fixture_logs:
        assert log.num_frames == 40
        scenes = cut_scenes(log)
        assert [s.token for s in scenes] == log.tokens[3:30].tolist()
        for start, scene in enumerate(scenes):
            assert scene.frame_tokens.tolist() == log.tokens[start : start + 14].tolist()
            assert scene.roadblock_ids.tolist() == log.roadblock_ids(start + 3).tolist()
            assert scene.map_location == log.map_location
        assert [s.previous_token for s in scenes] == [None] + [s.token for s in scenes[:-1]]


def test_log_scenes_are_the_cached_tokens_in_each_logs_caching_order(fixture_logs, log_scenes, cache_scenes):
    """NavSim caches logs in directory order, each log's scenes in frame order."""
    index = nv.read_cache_index(CACHE)
    for entries in nv.log_groups(index.entries):
        log_name = entries[0].log_name
        assert [s.token for s in log_scenes.values() if s.log_name == log_name] == [e.token for e in entries]
    assert set(log_scenes) == set(cache_scenes) and len(cache_scenes) == 81


def test_identity_and_vehicle_equal_the_cache_importers(log_scenes, cache_scenes):
    for token, scene in log_scenes.items():
        cached = cache_scenes[token]
        assert scene.identity() == cached.identity, token
        assert scene.vehicle == cached.inputs.vehicle, token


def test_ego_states_equal_the_caches(log_scenes, cache_scenes):
    """``ego_state``, ``past_human_trajectory`` (4 states, -1.5 ... 0 s) and ``human_trajectory`` (8 poses)."""
    worst = collections.defaultdict(float)
    for token, scene in log_scenes.items():
        cached = cache_scenes[token].inputs
        for name in ("initial", "past"):
            mine, theirs = getattr(scene, name), getattr(cached, name)
            assert np.array_equal(mine.time_us, theirs.time_us), (token, name)
            assert mine.states.shape == theirs.states.shape, (token, name)
            worst[name] = max(worst[name], max_pose_error(mine.states, theirs.states, StateIndex.HEADING))
        assert scene.past.states.shape[0] == 4 and scene.human_future.shape == (8, 3)
        worst["human_future"] = max(worst["human_future"], max_pose_error(scene.human_future, cached.human_future, 2))
    assert max(worst.values()) <= TOLERANCE, dict(worst)


@pytest.mark.parametrize("name", ["agents", "past_agents"])
def test_tracks_equal_the_caches(log_scenes, cache_scenes, name):
    """Observation frames (41 at 0.1 s, interpolated from 2 Hz) and past detections (3 frames): the same tokens in
    the same order, types, times and valid flags exactly; states within the tolerance, zeros where invalid."""
    worst = 0.0
    for token, scene in log_scenes.items():
        mine, theirs = getattr(scene, name), getattr(cache_scenes[token].inputs, name)
        assert mine.tokens.tolist() == theirs.tokens.tolist(), token
        assert mine.types.tolist() == theirs.types.tolist(), token
        assert np.array_equal(mine.time_us, theirs.time_us), token
        assert np.array_equal(mine.valid, theirs.valid), token
        assert not mine.states[~mine.valid].any(), token
        worst = max(worst, max_pose_error(mine.states[mine.valid], theirs.states[theirs.valid], AgentIndex.HEADING))
        mine.validate(name, token)
    assert worst <= TOLERANCE, worst
    if name == "agents":
        assert all(s.agents.time_us.shape == (41,) for s in log_scenes.values())


def _connector_roadblocks(location: str) -> dict[str, str]:
    """Lane connector fid -> its lane-group connector fid, from the fixture's design index (``W_EB.0>E_EB.0`` lies in
    ``W_EB>E_EB``)."""
    index = json.loads((NAVSIM_LOGS_FIXTURES / "maps_index.json").read_text())[location]
    result = {}
    for name, fid in index["conn"].items():
        source, target = (part.split(".")[0] for part in name.split(">"))
        result[str(fid)] = str(index["gconn"][f"{source}>{target}"])
    return result


def test_cached_red_lights_are_the_logs_red_connectors_on_the_route(log_scenes, cache_scenes):
    """The cache holds, per frame, the RED connectors of the current frame's route; the log table holds every
    connector. Cached ones are a subset, and with the fixture's connector -> roadblock-connector design index the
    route filter gives exactly the cached sets."""
    cached_red = total_red = 0
    for token, scene in log_scenes.items():
        cached = cache_scenes[token].inputs.traffic_lights
        lights = scene.traffic_lights
        lights.validate(token)
        assert np.array_equal(lights.time_us, cached.time_us), token
        assert set(cached.lane_connector_ids.tolist()) <= set(lights.lane_connector_ids.tolist()), token
        assert set(np.unique(lights.status).tolist()) <= {int(TrafficLightStatus.RED), int(TrafficLightStatus.GREEN)}
        roadblock_of = _connector_roadblocks(scene.map_location)
        route = set(scene.roadblock_ids.tolist())
        for t, (red, red_on_route) in enumerate(zip(red_connectors(lights), red_connectors(cached))):
            assert red_on_route <= red, (token, t)
            assert {c for c in red if roadblock_of[c] in route} == red_on_route, (token, t)
            total_red, cached_red = total_red + len(red), cached_red + len(red_on_route)
    assert 0 < cached_red < total_red


def test_a_log_scene_with_the_caches_map_parts_is_a_valid_scene(log_scenes, cache_scenes):
    token = next(iter(log_scenes))
    scene, cached = log_scenes[token], cache_scenes[token]
    c = cached.inputs
    inputs = scene.scene_inputs(c.map, c.lanes, c.route, c.reference, c.reference_kind)
    built = Scene(scene.identity(), inputs, Provenance("navsim_log", "test"))
    built.validate()
    assert built.inputs.agents.tokens.tolist() == c.agents.tokens.tolist()


# ---------------------------------------------------------------- hand-built logs

LOG_NAME = "2021.01.01.00.00.00_veh-01_00001_00002"
T0_US = 1_600_000_000_000_000


def _box(x: float, y: float, heading: float, length: float = 4.0) -> list[float]:
    return [x, y, 0.8, length, 2.0, 1.6, heading]


def _frame(index: int, ego: tuple[float, float, float] = (0.0, 0.0, 0.0), boxes: Any = ()) -> dict[str, Any]:
    """A frame dict as NavSim's logs hold it; ``boxes`` are (track token, name, gt_box, velocity) tuples."""
    x, y, heading = ego
    boxes = list(boxes)
    return {
        "token": f"{index + 1:016x}",
        "timestamp": T0_US + 500_000 * index,
        "log_name": LOG_NAME,
        "scene_token": "5" * 16,
        "map_location": "us-nv-las-vegas-strip",
        "roadblock_ids": ["100", "101"],
        "traffic_lights": [(7, index < 7), (8, False)] + ([(9, True)] if index % 2 else []),
        "ego2global_translation": np.array([x, y, 0.0]),
        "ego2global_rotation": np.array([math.cos(heading / 2), 0.0, 0.0, math.sin(heading / 2)]),
        "ego_dynamic_state": [1.0, 0.0, 0.5, 0.0],
        "driving_command": np.array([0, 1, 0, 0]),
        "anns": {
            "gt_boxes": np.array([b[2] for b in boxes], dtype=np.float64).reshape(-1, 7),
            "gt_names": [b[1] for b in boxes],
            "gt_velocity_3d": np.array([b[3] for b in boxes], dtype=np.float64).reshape(-1, 3),
            "instance_tokens": [f"{index:08x}{k:08x}" for k in range(len(boxes))],
            "track_tokens": [b[0] for b in boxes],
        },
        "cams": {name: {"data_path": ""} for name in CAMERA_NAMES},
        "lidar_path": f"{LOG_NAME}/MergedPointCloud/{index}.pcd",
    }


def _write(tmp_path: Path, frames: Any, name: str = LOG_NAME) -> Path:
    path = tmp_path / f"{name}.pkl"
    path.write_bytes(pickle.dumps(frames, protocol=4))
    return path


def _boxes_at(k: int) -> list[tuple[str, str, list[float], list[float]]]:
    """Window frame ``k`` (current frame = 3): a pedestrian listed first, a vehicle whose heading crosses +-pi, a
    car seen once, a car with a gap, a car that comes and goes, a cone with a (logged) velocity."""
    it = k - 3
    boxes = [("ped", "pedestrian", _box(5.0, 5.0 + 0.5 * k, math.pi / 2, 0.7), [0.0, 1.0, 0.0])]
    boxes.append(("turn", "vehicle", _box(10.0 + 5.0 * k, 0.0, 3.1 if it <= 0 else -3.1), [10.0, 0.0, 0.0]))
    if it == 4:
        boxes.append(("once", "vehicle", _box(-20.0, 3.0, 0.2), [1.0, 0.0, 0.0]))
    if it in (0, 1, 4, 5, 6, 7, 8):
        boxes.append(("gap", "vehicle", _box(30.0 + 2.0 * it, -3.0, 0.0), [4.0, 0.0, 0.0]))
    if 2 <= it <= 5:
        boxes.append(("brief", "bicycle", _box(0.0, -10.0 + it, 0.0, 1.8), [2.0, 0.0, 0.0]))
    boxes.append(("cone", "traffic_cone", _box(2.0, -2.0, 0.3, 0.5), [3.0, 3.0, 0.0]))
    return boxes


@pytest.fixture()
def hand_built(tmp_path: Path) -> LogScene:
    frames = [_frame(k, boxes=_boxes_at(k)) for k in range(14)]
    return cut_scenes(read_log(_write(tmp_path, frames)))[0]


def test_boxes_are_rotated_by_the_ego_heading_and_moved_to_the_rear_axle(tmp_path):
    ego = (100.0, 200.0, math.pi / 2)
    box = ("car", "vehicle", _box(10.0, 1.0, 0.1), [2.0, 0.5, 0.0])
    cone = ("cone", "traffic_cone", _box(-3.0, 0.0, -0.2, 0.5), [1.0, 1.0, 0.0])
    frames = [_frame(k, ego, [box, cone]) for k in range(14)]
    scene = cut_scenes(read_log(_write(tmp_path, frames)))[0]
    for tracks in (scene.agents, scene.past_agents):
        assert tracks.tokens.tolist() == ["car", "cone"] and tracks.types.tolist() == ["VEHICLE", "TRAFFIC_CONE"]
        car, cone_row = tracks.states[0, 0], tracks.states[1, 0]
        np.testing.assert_allclose(car[: AgentIndex.VELOCITY_Y + 1], [99.0, 210.0, math.pi / 2 + 0.1, -0.5, 2.0])
        np.testing.assert_allclose(car[AgentIndex.LENGTH :], [4.0, 2.0, 1.6])
        np.testing.assert_allclose(cone_row[: AgentIndex.VELOCITY_Y + 1], [100.0, 197.0, math.pi / 2 - 0.2, 0, 0])
    np.testing.assert_allclose(scene.initial.states[0, :7], [100.0, 200.0, math.pi / 2, 1.0, 0.0, 0.5, 0.0])
    assert scene.initial.states.dtype == np.float64 and not scene.initial.states[0, 7:].any()


def test_headings_interpolate_the_short_way_across_pi(hand_built):
    turn = hand_built.agents.tokens.tolist().index("turn")
    headings = hand_built.agents.states[turn, :6, AgentIndex.HEADING]
    wrapped = 2 * math.pi - 3.1
    unwrapped = 3.1 + (wrapped - 3.1) * np.arange(6) / 5
    expected = np.arctan2(np.sin(unwrapped), np.cos(unwrapped))
    np.testing.assert_allclose(headings, expected, atol=1e-12)
    assert np.abs(headings).min() > 3.09  # never swings through 0
    np.testing.assert_allclose(hand_built.agents.states[turn, :6, AgentIndex.X], 25.0 + np.arange(6), atol=1e-12)


def test_a_track_seen_once_is_in_every_frame_unchanged(hand_built):
    once = hand_built.agents.tokens.tolist().index("once")
    assert hand_built.agents.valid[once].all()
    assert (hand_built.agents.states[once] == hand_built.agents.states[once, 0]).all()
    np.testing.assert_allclose(hand_built.agents.states[once, 0, :3], [-20.0, 3.0, 0.2])


def test_tracks_are_interpolated_across_gaps_and_exist_only_between_first_and_last_annotation(hand_built):
    tokens = hand_built.agents.tokens.tolist()
    gap, brief = tokens.index("gap"), tokens.index("brief")
    assert hand_built.agents.valid[gap].all()
    np.testing.assert_allclose(hand_built.agents.states[gap, :, AgentIndex.X], 30.0 + 0.4 * np.arange(41), atol=1e-9)
    assert np.flatnonzero(hand_built.agents.valid[brief]).tolist() == list(range(10, 26))
    assert not hand_built.agents.states[brief, ~hand_built.agents.valid[brief]].any()


def test_each_frame_lists_tracks_by_type_then_first_appearance_and_static_objects_do_not_move(hand_built):
    agents = hand_built.agents
    assert agents.tokens.tolist() == ["turn", "gap", "once", "ped", "cone", "brief"]
    cone = agents.tokens.tolist().index("cone")
    assert not agents.states[cone, :, AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1].any()
    assert hand_built.past_agents.tokens.tolist() == ["turn", "ped", "cone"]


def test_traffic_lights_hold_each_log_frame_for_five_scoring_frames(hand_built):
    lights = hand_built.traffic_lights
    assert lights.lane_connector_ids.tolist() == ["7", "8", "9"]
    red, green = int(TrafficLightStatus.RED), int(TrafficLightStatus.GREEN)
    unknown = int(TrafficLightStatus.UNKNOWN)
    j = np.arange(41)
    assert lights.status[0].tolist() == np.where(j < 20, red, green).tolist()  # log frames 3 ... 6 red
    assert (lights.status[1] == green).all()
    assert lights.status[2].tolist() == np.where((j // 5) % 2 == 0, red, unknown).tolist()  # odd log frames only


def test_a_window_whose_current_frame_has_no_route_is_dropped(tmp_path):
    frames = [_frame(k) for k in range(16)]
    frames[4]["roadblock_ids"] = []
    log = read_log(_write(tmp_path, frames))
    assert [s.token for s in cut_scenes(log)] == [log.tokens[3], log.tokens[5]]
    assert len(cut_scenes(log, has_route=False)) == 3


def test_human_future_is_the_logged_future_in_the_current_ego_frame(tmp_path):
    frames = [_frame(k, (10.0 + 2.0 * k, 5.0, math.pi)) for k in range(14)]
    scene = cut_scenes(read_log(_write(tmp_path, frames)))[0]
    expected = np.stack([-2.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)], axis=-1)
    np.testing.assert_allclose(scene.human_future, expected, atol=1e-9)
    assert scene.past.time_us.tolist() == [T0_US + 500_000 * k for k in range(4)]


def test_scenes_need_three_past_and_eight_future_frames(tmp_path):
    log = read_log(_write(tmp_path, [_frame(k) for k in range(14)]))
    with pytest.raises(ValueError, match="history >= 4"):
        cut_scenes(log, history=3)
    with pytest.raises(ValueError, match="future >= 8"):
        cut_scenes(log, future=7)


def _drop(frames: list, index: int, key: str) -> list:
    del frames[index][key]
    return frames


BAD_LOGS = {
    "missing frame": (lambda f: f[:10] + f[11:], "token 000000000000000c: timestamp: .*missing frame"),
    "duplicated frame": (lambda f: f[:10] + [f[9]] + f[10:], "token 000000000000000a: token: duplicated frame"),
    "missing key": (
        lambda f: _drop(f, 5, "ego2global_rotation"), "token 0000000000000006: ego2global_rotation: missing"
    ),
    "missing annotation": (
        lambda f: [f[0], {**f[1], "anns": {k: v for k, v in f[1]["anns"].items() if k != "track_tokens"}}] + f[2:],
        "token 0000000000000002: anns.track_tokens: missing",
    ),
    "short map name": (
        lambda f: [{**f[0], "map_location": "las_vegas"}] + f[1:],
        "token 0000000000000001: map_location: 'las_vegas' is not a nuPlan map location",
    ),
    "three dynamic values": (
        lambda f: f[:2] + [{**f[2], "ego_dynamic_state": [1.0, 0.0, 0.0]}] + f[3:],
        "token 0000000000000003: ego_dynamic_state: expected exactly 4",
    ),
    "unknown object": (
        lambda f: [_frame(0, boxes=[("x", "truck", _box(1, 1, 0), [0, 0, 0])])] + f[1:],
        "token 0000000000000001: anns.gt_names: unknown object name 'truck'",
    ),
    "no token": (lambda f: f[:3] + [_drop(f, 3, "token")[3]] + f[4:], "frame 3: token: missing"),
    "foreign class": (
        lambda f: [{**f[0], "anns": collections.OrderedDict(f[0]["anns"])}] + f[1:],
        "pickle: refusing to unpickle global collections.OrderedDict",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_a_bad_log_is_one_line_naming_the_log_the_frame_and_the_field(tmp_path, case):
    mutate, message = BAD_LOGS[case]
    path = _write(tmp_path, mutate([_frame(k) for k in range(14)]))
    with pytest.raises(LogError, match=f"^log {re.escape(LOG_NAME)}(, |: ){message}") as info:
        read_log(path)
    assert "\n" not in str(info.value) and isinstance(info.value, ValueError)


def test_a_truncated_log_names_the_log_and_the_pickle(tmp_path):
    path = _write(tmp_path, [_frame(k) for k in range(14)])
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(LogError, match=f"^log {re.escape(LOG_NAME)}: pickle: truncated or corrupt pickle") as info:
        read_log(path)
    assert "\n" not in str(info.value)


def test_log_frames_are_frozen_arrays(tmp_path):
    log = read_log(_write(tmp_path, [_frame(k) for k in range(14)]))
    assert log.ego_velocity.dtype == np.float32 and log.ego_poses.dtype == np.float64
    assert log.traffic_lights.status.shape == (3, 14)
    with pytest.raises(dataclasses.FrozenInstanceError):
        log.log_name = "other"  # type: ignore[misc]
