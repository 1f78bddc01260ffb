"""Red-light obstacles from their own lane list (NavSim's metric cache: the uncorrected route's lanes), separate
from the corrected route lanes that decide the oncoming flag."""

from __future__ import annotations

import dataclasses
import gzip
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, constant_speed, make_scene

from eval.pdm.closed import plan
from eval.pdm.closed.golden import record_to_inputs
from eval.pdm.config import ScorerConfig
from eval.pdm.inputs import InputError, Route, TrafficLights, str_array
from eval.pdm.metrics import prepare_scene, score_states

CFG = ScorerConfig()
GOLDEN_CLOSED = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"


def _with_route(scene, lane_ids, red_light_lane_ids):
    route = Route(scene.route.roadblock_ids, str_array(lane_ids), scene.route.centerline,
                  None if red_light_lane_ids is None else str_array(red_light_lane_ids))
    return dataclasses.replace(scene, route=route)


def _tlc(scene):
    prepared = prepare_scene(scene, CFG)
    res = score_states(prepared, constant_speed(10.0)[None], CFG, horizons_s=(4.0,))
    return prepared.obstacles.tokens.tolist(), res


def test_red_lights_follow_the_separate_list_not_the_route_lanes():
    # conn_1 (x in [30, 40]) is red in every frame; the front bumper i + 4.049 reaches x = 30 at i = 26.
    scene = make_scene(red_light_frames=np.ones(NUM_FRAMES, dtype=bool))
    # Default (no separate list): the route lanes lane_fwd + conn_1 hold the red connector -> TLC 0 at 26.
    tokens, res = _tlc(scene)
    assert tokens == ["red_light_conn_1"] and res.traffic_light_compliance[0, 0] == 0.0
    assert res.explanations["traffic_light_compliance"].time_idx[0, 0] == 26
    # conn_1 on the route but not among the red-light lanes: no obstacle, TLC 1; the centre in conn_1 is still
    # on route (x + 1.461 in [30, 40] for i in 29 ... 38), so the oncoming flag stays off.
    tokens, res = _tlc(_with_route(scene, ["lane_fwd", "conn_1"], ["lane_fwd"]))
    assert tokens == [] and res.traffic_light_compliance[0, 0] == 1.0
    assert not res.ego_areas.oncoming[0].any()
    # Off the route lanes but among the red-light lanes (the uncorrected route had it): TLC 0 at 26 again.
    tokens, res = _tlc(_with_route(scene, ["lane_fwd"], ["lane_fwd", "conn_1"]))
    assert tokens == ["red_light_conn_1"] and res.traffic_light_compliance[0, 0] == 0.0
    assert res.explanations["traffic_light_compliance"].time_idx[0, 0] == 26


def test_red_light_lane_ids_are_validated():
    scene = make_scene()
    bad = _with_route(scene, ["lane_fwd"], None)
    bad = dataclasses.replace(bad, route=dataclasses.replace(bad.route, red_light_lane_ids=np.array([1, 2])))
    with pytest.raises(InputError, match="route.red_light_lane_ids"):
        bad.validate()


@pytest.mark.skipif(not GOLDEN_CLOSED.exists(), reason="PDM-Closed golden file not present")
def test_closed_plan_keeps_the_uncorrected_route_lanes_for_red_lights():
    # pdm_dev_0020: route correction inserts two roadblock connectors; one of the inserted connectors (35017) is
    # red. The metric cache's observation reads the uncorrected route, so 35017 is no obstacle there.
    with gzip.open(GOLDEN_CLOSED, "rt", encoding="utf-8") as handle:
        record = next(r for r in map(json.loads, handle) if r["scene_id"] == "pdm_dev_0020")
    lanes_of = {b["id"]: b["lane_ids"] for b in record["map"]["roadblocks"]}
    lanes_of.update({b["id"]: b["lane_connector_ids"] for b in record["map"]["roadblock_connectors"]})
    raw_lanes = list(dict.fromkeys(lane for b in dict.fromkeys(record["route_roadblock_ids"]) for lane in lanes_of[b]))
    inputs = record_to_inputs(record)
    closed = plan(inputs)
    assert closed.red_light_lane_ids.tolist() == raw_lanes
    assert closed.route_lane_ids.tolist() == record["outputs"]["route_lane_ids"]
    assert "35017" in closed.route_lane_ids.tolist() and "35017" not in raw_lanes
    route = closed.metric_cache_route()
    assert route.lane_ids.tolist() == record["outputs"]["route_lane_ids"]
    # NavSim's 10 Hz expansion of the 2 Hz light keyframes: frame i uses keyframe i // 5.
    lights = inputs.traffic_lights
    expanded = TrafficLights(lights.lane_connector_ids, inputs.agents.time_us, lights.status[:, np.arange(NUM_FRAMES) // 5])
    scene = dataclasses.replace(inputs, route=route, traffic_lights=expanded)
    scene.validate()
    assert "red_light_35017" not in prepare_scene(scene, CFG).obstacles.tokens.tolist()
    corrected_only = dataclasses.replace(scene, route=dataclasses.replace(route, red_light_lane_ids=None))
    assert "red_light_35017" in prepare_scene(corrected_only, CFG).obstacles.tokens.tolist()
