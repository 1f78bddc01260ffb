"""PDM-Closed end to end: selection rule, clear input errors, and agreement with NavSim's golden records."""

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from eval.pdm.closed import plan
from eval.pdm.closed.golden import record_to_inputs
from eval.pdm.closed.golden_check import check_closed_record, format_closed_report
from eval.pdm.closed.planner import select_proposal
from eval.pdm.inputs import InputError, LaneGraph, str_array

GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"
needs_golden = pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")


@pytest.fixture(scope="module")
def records():
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        return [json.loads(line) for line in handle if line.strip()]


def test_selection_takes_the_first_maximum():
    # NavSim: np.argmax over the 15 pdm_scores -> ties go to the lowest index (centreline, slower first).
    assert select_proposal(np.array([0.2, 0.9, 0.9, 0.1])) == 1
    assert select_proposal(np.zeros(15)) == 0
    assert select_proposal(np.array([0.0, 0.0, 0.0, 0.0, 0.5])) == 4


@needs_golden
def test_scene_without_lane_graph_is_an_input_error(records):
    inputs = dataclasses.replace(record_to_inputs(records[0]), lanes=LaneGraph.empty())
    with pytest.raises(InputError, match="lane graph"):
        plan(inputs)


@needs_golden
def test_route_with_unknown_roadblock_is_an_input_error(records):
    inputs = record_to_inputs(records[0])
    route = dataclasses.replace(inputs.route, roadblock_ids=str_array(["no-such-block"]))
    with pytest.raises(InputError, match="no-such-block"):
        plan(dataclasses.replace(inputs, route=route))


def _interesting(records):
    """Scenes exercising route correction, Dijkstra failure, the starting-lane fallback, collided tokens, ties."""
    picked = []
    for k, r in enumerate(records):
        o = r["outputs"]
        special = (
            o["route_roadblock_ids_corrected"] != r["route_roadblock_ids"]
            or not o["centerline_path_found"]
            or not o["starting_lane_candidates"]
            or o["collided_track_ids"]
            or o["starting_lane_speed_limit_mps"] is None
        )
        if special or k % 8 == 0:
            picked.append(r)
    return picked


@needs_golden
def test_golden_scenes_agree_with_navsim(records):
    reports = [check_closed_record(r) for r in _interesting(records)]
    text = format_closed_report(reports)
    assert text.splitlines()[-1] == f"agreement: {len(reports)}/{len(reports)} scenes", text


@needs_golden
def test_lane_map_edges_follow_nuplan_record_order(records):
    # nuPlan: a block's incoming / outgoing connectors, a block's interior lanes and a lane's outgoing connectors
    # in record order; the adapter derives them from the lane graph and must give the record's lists.
    from eval.pdm.closed.lane_map import build_lane_map

    for record in records[:20]:
        lane_map = build_lane_map(record_to_inputs(record))
        blocks = lane_map.block_ids.tolist()
        lanes = lane_map.lane_ids.tolist()
        for b in record["map"]["roadblocks"] + record["map"]["roadblock_connectors"]:
            k = blocks.index(str(b["id"]))
            assert [blocks[i] for i in lane_map.block_outgoing[k]] == [str(x) for x in b["outgoing_ids"]]
            assert [blocks[i] for i in lane_map.block_incoming[k]] == [str(x) for x in b["incoming_ids"]]
            interior = b.get("lane_ids") or b.get("lane_connector_ids")
            assert [lanes[i] for i in lane_map.block_lanes[k]] == [str(x) for x in interior]
        for e in record["map"]["lanes"] + record["map"]["lane_connectors"]:
            k = lanes.index(str(e["id"]))
            assert [lanes[i] for i in lane_map.lane_outgoing[k]] == [str(x) for x in e["outgoing_ids"]]


@needs_golden
def test_golden_command_dispatches_pdm_closed_files_and_fails_on_a_tampered_value(records, tmp_path):
    from click.testing import CliRunner

    from eval.pdm.golden_check import golden_command

    good = tmp_path / "closed.jsonl.gz"
    with gzip.open(good, "wt", encoding="utf-8") as handle:
        for record in records[:2]:
            handle.write(json.dumps(record) + "\n")
    done = CliRunner().invoke(golden_command, [str(good)])
    assert done.exit_code == 0, done.output
    assert done.output.strip().splitlines()[-1] == "agreement: 2/2 scenes"
    tampered = json.loads(json.dumps(records[0]))
    tampered["outputs"]["trajectory"]["states"][30][0] += 0.01
    bad = tmp_path / "tampered.jsonl.gz"
    with gzip.open(bad, "wt", encoding="utf-8") as handle:
        handle.write(json.dumps(tampered) + "\n")
    done = CliRunner().invoke(golden_command, [str(bad)])
    assert done.exit_code == 1
    assert "trajectory.xy" in done.output and done.output.strip().splitlines()[-1] == "agreement: 0/1 scenes"


@needs_golden
def test_drivable_map_order_and_a_lane_without_polygon(records):
    # PDMDrivableMap order: roadblocks in the box, their lanes, connector lanes, intersections, car parks. A lane
    # of a roadblock in the box without a polygon is an input error naming the lane.
    from eval.pdm.closed.config import DEFAULT_CLOSED_CONFIG
    from eval.pdm.closed.drivable import drivable_map
    from eval.pdm.closed.lane_map import build_lane_map
    from eval.pdm.geometry import ego_coords

    inputs = record_to_inputs(records[0])
    lane_map = build_lane_map(inputs)
    center = ego_coords(inputs.initial_state[None], inputs.vehicle)[0, 4]
    dmap = drivable_map(lane_map, center, DEFAULT_CLOSED_CONFIG)
    order = ["ROADBLOCK", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA"]
    ranks = [order.index(layer) for layer in dmap.layers.tolist()]
    assert ranks == sorted(ranks) and {"ROADBLOCK", "LANE", "LANE_CONNECTOR"} <= set(dmap.layers.tolist())
    assert dmap.tokens.tolist() == [r["token"] for r in records[0]["outputs"]["drivable_map"]]
    is_lane = dmap.lane_rows >= 0
    assert (dmap.layers[is_lane] != "ROADBLOCK").all() and lane_map.lane_ids[dmap.lane_rows[is_lane]].tolist() == \
        dmap.tokens[is_lane].tolist()
    lane = int(dmap.lane_rows[is_lane][3])
    polygons = lane_map.lane_polygons.copy()
    polygons[lane] = None
    broken = dataclasses.replace(lane_map, lane_polygons=polygons)
    with pytest.raises(InputError, match=f"{lane_map.lane_ids[lane]}.*drivable map"):
        drivable_map(broken, center, DEFAULT_CLOSED_CONFIG)
