"""Scene preparation: the PDM-Closed reference and metric-cache map parts, as a function and as a command."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dreamerad_data.commands.prepare import prepare
from dreamerad_data.commands.scenes import synth
from dreamerad_data.prepare import prepare_all, prepare_reference
from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from dreamerad_data.scene_shards import read_scenes
from eval.pdm.closed import plan
from eval.pdm.closed.golden import record_to_inputs
from eval.pdm.inputs import InputError, LaneGraph

GOLDEN = Path(__file__).resolve().parents[2].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"


def _golden_scene(record):
    inputs = record_to_inputs(record)
    identity = SceneIdentity(inputs.token, "golden", inputs.time_us, "dev", "golden")
    return Scene(identity, inputs, Provenance("golden", "navsim_pdm_closed_dev"))


@pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")
def test_prepared_scene_holds_what_navsim_metric_caching_stores():
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        record = json.loads(handle.readline())
    out = record["outputs"]
    scene = prepare_reference(_golden_scene(record))
    inputs = scene.inputs
    assert inputs.reference_kind == "pdm_closed" and inputs.reference.states.shape == (51, 11)
    np.testing.assert_allclose(inputs.reference.states, out["trajectory"]["states"], atol=1e-4)
    drivable = inputs.map.drivable_subset()
    assert drivable.tokens.tolist() == [d["token"] for d in out["drivable_map"]]
    assert drivable.layers.tolist() == [d["layer"] for d in out["drivable_map"]]
    assert inputs.route.lane_ids.tolist() == out["route_lane_ids"]
    # Red lights come from the uncorrected route, as metric caching takes them: the lanes of the given roadblocks.
    given = set(record["route_roadblock_ids"])
    uncorrected = {lane for lane, block in zip(inputs.lanes.lane_ids, inputs.lanes.roadblock_ids) if block in given}
    assert uncorrected and set(inputs.route.red_light_lane_ids.tolist()) == uncorrected
    np.testing.assert_allclose(inputs.route.centerline[:, :2], np.asarray(out["centerline"])[:, :2], atol=1e-4)
    # Re-planning a prepared scene gives the same trajectory.
    np.testing.assert_array_equal(plan(inputs).trajectory.states, inputs.reference.states)


def test_prepare_without_lane_graph_is_an_input_error(tmp_path):
    synth(n=1, seed=5, split="val", out=tmp_path / "s", progress=False)
    scene = next(read_scenes(tmp_path / "s"))
    bare = dataclasses.replace(scene, inputs=dataclasses.replace(scene.inputs, lanes=LaneGraph.empty()))
    with pytest.raises(InputError, match="lane graph"):
        prepare_reference(bare)


def test_prepare_command_writes_pdm_closed_references(tmp_path):
    synth(n=2, seed=9, split="val", out=tmp_path / "scenes", progress=False)
    done = CliRunner().invoke(
        prepare, ["--scenes", str(tmp_path / "scenes"), "--out", str(tmp_path / "prep"), "--no-progress"]
    )
    assert done.exit_code == 0, done.output
    before = {s.token: s for s in read_scenes(tmp_path / "scenes")}
    after = list(read_scenes(tmp_path / "prep"))
    assert sorted(s.token for s in after) == sorted(before)
    for scene in after:
        assert scene.inputs.reference_kind == "pdm_closed"
        np.testing.assert_array_equal(scene.inputs.reference.states, plan(before[scene.token].inputs).trajectory.states)


@pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")
def test_prepare_all_in_batches_equals_prepare_reference_scene_by_scene():
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        scenes = [_golden_scene(json.loads(line)) for _, line in zip(range(5), handle)]
    batched = list(prepare_all(iter(scenes), batch_size=2))  # batches of 2, 2 and 1
    assert [s.token for s in batched] == [s.token for s in scenes]
    for scene, prepared in zip(scenes, batched):
        alone = prepare_reference(scene).inputs
        assert np.array_equal(prepared.inputs.reference.states, alone.reference.states)
        assert prepared.inputs.route.lane_ids.tolist() == alone.route.lane_ids.tolist()
        assert prepared.inputs.map.tokens.tolist() == alone.map.tokens.tolist()
