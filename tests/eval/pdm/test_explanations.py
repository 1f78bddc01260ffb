"""Explanations of DAC and LK failures on hand-built scenes (see scene_builders.py for the road layout).

Road: ``rb_fwd`` / ``lane_fwd`` x in [-30, 120], y in [-1.75, 1.75]; ``rb_onc`` / ``lane_onc`` y in [1.75, 5.25];
centerline y = 0. Ego (heading +x, rear axle at (x, y)): corners FL (x + 4.049, y + 1.1485), RL (x - 1.127,
y + 1.1485), RR (x - 1.127, y - 1.1485), FR (x + 4.049, y - 1.1485); centre x + 1.461.
Horizon columns: ALL_HORIZONS_S = 0.5, 1.0, ..., 4.0 s (last frames N = 5, 10, ..., 40).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, TIMES_S, constant_speed, ego_states, make_scene

from eval.pdm.config import ScorerConfig
from eval.pdm.golden import iter_records, proposal_poses, record_to_inputs
from eval.pdm.metrics import ALL_HORIZONS_S, prepare_scene, score_states
from eval.pdm.metrics.lane_keeping import deviated_lane_cause
from eval.pdm.prepared import build_drivable_map

CFG = ScorerConfig()
GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"


def _score(scene, trajectory):
    return score_states(prepare_scene(scene, CFG), trajectory[None], CFG, horizons_s=ALL_HORIZONS_S)


def test_dac_names_the_outside_corner_and_the_road_it_left():
    # Rear axle y = -0.1 i: the right corners reach y = -0.1 i - 1.1485 < -1.75 first at i = 7 (-1.8485); RR
    # comes before FR in corner order. Nearest drivable area: rb_fwd (0.0985 m away; rb_onc is 3.6 m away).
    traj = ego_states(TIMES_S * 10.0, -0.1 * np.arange(NUM_FRAMES), vx=np.full(NUM_FRAMES, 10.0))
    dac = _score(make_scene(), traj).explanations["drivable_area_compliance"]
    assert dac.time_idx[0].tolist() == [-1] + [7] * 7
    assert dac.cause[0].tolist() == [""] + ["rear_right:rb_fwd"] * 7


def test_dac_names_the_front_left_corner_past_the_road_end():
    # Rear axle x = 100 + i (10 m/s): the front corners reach x = 104.049 + i > 120 first at i = 16. FL is the
    # first corner in order; at (120.049, 1.1485) rb_fwd is 0.049 m away, rb_onc sqrt(0.049^2 + 0.6015^2) m.
    traj = ego_states(100.0 + TIMES_S * 10.0, vx=np.full(NUM_FRAMES, 10.0))
    dac = _score(make_scene(), traj).explanations["drivable_area_compliance"]
    assert dac.time_idx[0].tolist() == [-1, -1, -1, 16, 16, 16, 16, 16]
    assert dac.cause[0, -1] == "front_left:rb_fwd"


def test_dac_names_the_oncoming_roadblock_when_leaving_on_the_left():
    # Rear axle y = 0.2 i: the left corners pass y = 5.25 when 0.2 i + 1.1485 > 5.25, first at i = 21 (5.3485).
    # FL comes first; at y = 5.3485 rb_onc is 0.0985 m away, rb_fwd 3.6 m.
    traj = ego_states(TIMES_S * 10.0, 0.2 * np.arange(NUM_FRAMES), vx=np.full(NUM_FRAMES, 10.0))
    dac = _score(make_scene(), traj).explanations["drivable_area_compliance"]
    assert dac.time_idx[0, -1] == 21
    assert dac.cause[0, -1] == "front_left:rb_onc"


def test_dac_says_none_when_no_drivable_polygon_is_within_the_radius():
    # From frame 5 on the rear axle sits at y = -30: every corner is 30 - 1.1485 - 1.75 = 27.1 m > 10 m from the
    # road, so no polygon is named; FL is the first outside corner.
    y = np.where(np.arange(NUM_FRAMES) >= 5, -30.0, 0.0)
    traj = ego_states(TIMES_S * 10.0, y, vx=np.full(NUM_FRAMES, 10.0))
    dac = _score(make_scene(), traj).explanations["drivable_area_compliance"]
    assert dac.time_idx[0, -1] == 5 and dac.cause[0, -1] == "front_left:none"
    # A radius of 30 m reaches rb_fwd (27.1 m) but not rb_onc (30.6 m).
    wide = ScorerConfig(explanation_radius_m=30.0)
    res = score_states(prepare_scene(make_scene(), wide), traj[None], wide, horizons_s=(4.0,))
    assert res.explanations["drivable_area_compliance"].cause[0, 0] == "front_left:rb_fwd"


def test_dac_and_lk_causes_are_empty_when_compliant():
    res = _score(make_scene(), constant_speed(10.0))
    for name in ("drivable_area_compliance", "lane_keeping"):
        assert (res.explanations[name].time_idx == -1).all()
        assert (res.explanations[name].cause == "").all()


def test_lk_names_the_route_lane_the_ego_drifted_from():
    # 0.6 m left of the centerline in every frame: the run of 20 frames is complete at i = 19 (N >= 20 fail).
    # The nearest centerline point (x + 1.461, 0) lies in lane_fwd.
    lk = _score(make_scene(initial_y=0.6), constant_speed(10.0, y=0.6)).explanations["lane_keeping"]
    assert lk.time_idx[0].tolist() == [-1, -1, -1, 19, 19, 19, 19, 19]
    assert lk.cause[0].tolist() == [""] * 3 + ["lane_fwd"] * 5


def test_lk_in_the_oncoming_lane_names_the_route_lane_not_the_one_driven_in():
    # Centre at y = 3.5 inside lane_onc (off route), 3.5 m from the centerline: fails at i = 19; the deviation is
    # from the route lane whose centerline point (x + 1.461, 0) lies in lane_fwd.
    lk = _score(make_scene(initial_y=3.5), constant_speed(10.0, y=3.5)).explanations["lane_keeping"]
    assert lk.time_idx[0, -1] == 19 and lk.cause[0, -1] == "lane_fwd"


def test_lk_cause_falls_back_to_the_centerline_off_every_route_lane():
    # A centerline at y = 10 lies in no lane polygon (lanes end at y = 5.25): the cause is "centerline". A frame
    # index of -1 (no failure) gives ''.
    dmap = build_drivable_map(make_scene())
    line = shapely.linestrings([[0.0, 10.0], [50.0, 10.0]])
    centers = np.zeros((2, NUM_FRAMES, 2))
    time_idx = np.array([[-1, 25], [-1, -1]])
    assert deviated_lane_cause(dmap, line, centers, time_idx).tolist() == [["", "centerline"], ["", ""]]
    # The same centres against the scene's own centerline (y = 0) name lane_fwd.
    line = shapely.linestrings([[-30.0, 0.0], [120.0, 0.0]])
    assert deviated_lane_cause(dmap, line, centers, time_idx)[0, 1] == "lane_fwd"


def test_dac_causes_on_golden_scenes_name_an_outside_corner_and_the_nearest_area():
    import pytest

    from eval.pdm import score
    from eval.pdm.geometry import ego_coords
    from eval.pdm.metrics.drivable import CORNER_NAMES

    if not GOLDEN.exists():
        pytest.skip(f"golden file missing: {GOLDEN.name}")
    named = 0
    for k, rec in enumerate(iter_records(GOLDEN)):
        if k == 6:
            break
        inputs = record_to_inputs(rec)
        result = score(inputs, proposal_poses(rec), human_filter=False, horizons_s=(4.0,))
        dac = result.unfiltered.explanations["drivable_area_compliance"]
        lk = result.unfiltered.explanations["lane_keeping"]
        area_layers = {"ROADBLOCK", "INTERSECTION", "DRIVABLE_AREA", "CARPARK_AREA"}
        areas = {
            t: p
            for t, p, layer in zip(inputs.map.tokens.tolist(), inputs.map.polygons.to_shapely(), inputs.map.layers.tolist())
            if layer in area_layers
        }
        coords = ego_coords(result.simulated_states, inputs.vehicle)
        for i in np.flatnonzero(dac.time_idx[:, 0] >= 0):
            corner, token = dac.cause[i, 0].split(":")
            x, y = coords[i, dac.time_idx[i, 0], CORNER_NAMES.index(corner)]
            assert not any(shapely.contains_xy(p, x, y) for p in areas.values())
            dist = {t: shapely.distance(p, shapely.Point(x, y)) for t, p in areas.items()}
            if token == "none":
                assert min(dist.values()) > CFG.explanation_radius_m
            else:
                assert dist[token] == min(dist.values()) <= CFG.explanation_radius_m
            named += 1
        route = set(inputs.route.lane_ids.tolist())
        for i in np.flatnonzero(lk.time_idx[:, 0] >= 0):
            assert lk.cause[i, 0] in route or lk.cause[i, 0] == "centerline"
    assert named > 0
