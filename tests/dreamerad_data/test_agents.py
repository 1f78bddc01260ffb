"""Baseline agents: NavSim's constant-velocity formula, the human future, PDM-Closed at 0.5 s, and the CLI."""

from __future__ import annotations

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dreamerad_data.agents import (
    AGENTS,
    agent_poses,
    constant_velocity_poses,
    human_poses,
    pdm_closed_poses,
    run_agent,
)
from dreamerad_data.commands.agents import agents
from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.submission import load_submission
from dreamerad_data.scene_shards import read_scenes
from eval.pdm.closed.golden import record_to_inputs
from eval.pdm.frames import global_to_ego
from eval.pdm.inputs import InputError, LaneGraph
from eval.pdm.testing import random_scene_inputs

GOLDEN = Path(__file__).resolve().parents[2].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("agents") / "scenes"
    synth(n=3, seed=11, split="val", out=out, progress=False)
    return out


def test_constant_velocity_drives_straight_at_the_current_speed():
    # ConstantVelocityAgent: ((i + 1) * 0.5 * |v|, 0, 0) with |v| = |(3, 4)| = 5 m/s, as float32.
    inputs = random_scene_inputs(np.random.default_rng(1))
    state = inputs.initial.states.copy()
    state[0, 3:5] = [3.0, 4.0]
    inputs = dataclasses.replace(inputs, initial=dataclasses.replace(inputs.initial, states=state))
    poses = constant_velocity_poses(inputs)
    expected = np.zeros((8, 3))
    expected[:, 0] = np.float32(np.arange(1, 9) * 0.5 * 5.0)
    np.testing.assert_array_equal(poses, expected)


def test_human_agent_returns_the_human_future():
    inputs = random_scene_inputs(np.random.default_rng(2))
    np.testing.assert_array_equal(human_poses(inputs), inputs.human_future[:8])


@pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")
def test_pdm_closed_agent_samples_navsim_trajectory_every_half_second():
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        record = json.loads(handle.readline())
    inputs = record_to_inputs(record)
    golden = np.asarray(record["outputs"]["trajectory"]["states"])[5:41:5, :3]
    expected = global_to_ego(inputs.initial_state[:3], golden)
    np.testing.assert_allclose(pdm_closed_poses(inputs), expected, atol=1e-4)


def test_pdm_closed_agent_without_lane_graph_is_an_input_error():
    inputs = dataclasses.replace(random_scene_inputs(np.random.default_rng(3)), lanes=LaneGraph.empty())
    with pytest.raises(InputError, match="lane graph"):
        pdm_closed_poses(inputs)


def test_unknown_agent_is_refused(scene_dir):
    scene = next(read_scenes(scene_dir))
    with pytest.raises(ValueError, match="unknown agent"):
        agent_poses("teleport", scene)


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_run_writes_one_trajectory_per_scene(scene_dir, tmp_path, name):
    out = tmp_path / f"{name}.parquet"
    result = run_agent(name, read_scenes(scene_dir), out)
    submission = load_submission(out)
    tokens = [s.token for s in read_scenes(scene_dir)]
    assert result.first_stage == len(tokens) and sorted(submission.first_stage) == sorted(tokens)
    for scene in read_scenes(scene_dir):
        np.testing.assert_array_equal(submission.first_stage[scene.token], agent_poses(name, scene))


def test_agents_run_command(scene_dir, tmp_path):
    out = tmp_path / "cv.csv"
    done = CliRunner().invoke(
        agents, ["run", "--agent", "constant-velocity", "--scenes", str(scene_dir), "--out", str(out), "--no-progress"]
    )
    assert done.exit_code == 0, done.output
    assert "3 first-stage" in done.output
    assert len(load_submission(out).first_stage) == 3


@pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")
def test_pdm_closed_submission_plans_in_batches_and_reuses_stored_references():
    from dreamerad_data.agents import build_submission
    from dreamerad_data.prepare import prepare_reference
    from dreamerad_data.scene import Provenance, Scene, SceneIdentity

    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        records = [json.loads(line) for _, line in zip(range(5), handle)]
    scenes = []
    for record in records:
        inputs = record_to_inputs(record)
        identity = SceneIdentity(inputs.token, "golden", inputs.time_us, "dev", "golden")
        scenes.append(Scene(identity, inputs, Provenance("golden", "navsim_pdm_closed_dev")))
    scenes[1] = prepare_reference(scenes[1])  # a stored reference in the middle of the batch
    submission = build_submission("pdm-closed", scenes)
    assert list(submission.first_stage) == [scene.token for scene in scenes]
    for scene in scenes:
        np.testing.assert_array_equal(submission.first_stage[scene.token], pdm_closed_poses(scene.inputs))
