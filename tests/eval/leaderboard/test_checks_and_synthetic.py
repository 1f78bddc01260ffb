"""Checks, EC pairing, allow-missing, hostile pickles and the CLI on a small synthetic test split."""

from __future__ import annotations

import importlib.util
import os
import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.submission import Submission, write_submission_table
from dreamerad_data.scene_shards import read_scenes
from eval.leaderboard.checks import check_submission, read_raw
from eval.leaderboard.commands import run_evaluate
from eval.leaderboard.evaluate import (
    EvaluateOptions,
    SubmissionRefused,
    evaluate,
    expected_tokens,
    read_scene_index,
)
from eval.leaderboard.navsim_csv import SCORE_COLUMNS
from eval.pdm import PreviousPlans, score


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory) -> tuple[Path, list]:
    out = tmp_path_factory.mktemp("synthetic") / "scenes"
    synth(6, 11, "test", out, progress=False)
    return out, list(read_scenes(out))


def _human(scenes) -> dict[str, np.ndarray]:
    return {s.token: np.array(s.inputs.human_future, dtype=np.float64) for s in scenes}


def _pickle(path: Path, first: dict, second: dict | None = None) -> Path:
    path.write_bytes(pickle.dumps({"team_name": "t", "first_stage_predictions": [first],
                                   "second_stage_predictions": [second or {}]}, protocol=4))
    return path


def test_human_agent_without_filter_equals_eval_pdm_score_with_ec_where_a_previous_frame_exists(synthetic, tmp_path):
    directory, scenes = synthetic
    path = write_submission_table(Submission(_human(scenes)), tmp_path / "human.parquet")
    evaluation = evaluate(directory, path, EvaluateOptions(human_filter=False, progress=False))
    by_token = {s.token: s for s in scenes}
    rows = {s.token: s for s in evaluation.stage(1)}
    assert set(rows) == set(by_token)
    for scene in scenes:
        prev = scene.identity.previous_token
        previous = None
        if prev:
            p = by_token[prev].inputs
            previous = PreviousPlans(p.initial, p.human_future[None])
        direct = score(scene.inputs, scene.inputs.human_future[None], human_filter=False, previous=previous)
        expected = (*direct.sub_scores[0, 0], direct.two_frame_extended_comfort[0], direct.score[0, 0])
        np.testing.assert_array_equal(np.array(rows[scene.token].row.values), np.array(expected, dtype=float))
        assert np.isnan(rows[scene.token].value("two_frame_extended_comfort")) == (prev is None)
    assert evaluation.ec_tokens == {s.token for s in scenes if s.identity.previous_token}


def test_agents_run_human_then_evaluate_equals_eval_pdm_score(synthetic, tmp_path, capsys):
    if importlib.util.find_spec("dreamerad_data.commands.agents") is None:
        pytest.skip("dreamerad agents run is not available")
    directory, scenes = synthetic
    sub, out = tmp_path / "human.parquet", tmp_path / "out"
    main(["agents", "run", "--agent", "human", "--scenes", str(directory), "--out", str(sub), "--no-progress"])
    main(["evaluate", "--scenes", str(directory), "--submission", str(sub), "--out", str(out), "--no-human-filter",
          "--no-progress"])
    table = pd.read_csv(out / "scores.csv", index_col=0).set_index("token")
    by_token = {s.token: s for s in scenes}
    for scene in scenes:
        prev = scene.identity.previous_token
        previous = PreviousPlans(by_token[prev].inputs.initial, by_token[prev].inputs.human_future[None]) if prev else None
        direct = score(scene.inputs, scene.inputs.human_future[None], human_filter=False, previous=previous)
        expected = [*direct.sub_scores[0, 0], direct.two_frame_extended_comfort[0], direct.score[0, 0]]
        np.testing.assert_array_equal(table.loc[scene.token, list(SCORE_COLUMNS)].to_numpy(dtype=float), expected)


def test_check_lists_every_problem_with_its_token(synthetic, tmp_path):
    directory, scenes = synthetic
    poses = _human(scenes)
    tokens = list(poses)
    del poses[tokens[0]]
    poses[tokens[1]] = np.full((8, 3), np.nan)
    poses[tokens[2]] = np.zeros((40, 3))
    jumped = poses[tokens[3]].copy()
    jumped[4, 0] += 100.0
    poses[tokens[3]] = jumped
    poses["not_a_scene"] = np.zeros((8, 3))
    path = _pickle(tmp_path / "bad.pkl", poses)
    report = check_submission(read_raw(path), expected_tokens(read_scene_index(directory), False))
    found = {(p.kind, p.token) for p in report.problems}
    assert {("missing", tokens[0]), ("non_finite", tokens[1]), ("shape", tokens[2]), ("jump", tokens[3]),
            ("extra_token", "not_a_scene")} <= found
    assert report.unscorable(1) == {tokens[0], tokens[1], tokens[2], tokens[3]}
    with pytest.raises(SubmissionRefused, match=tokens[1]):
        evaluate(directory, path, EvaluateOptions(progress=False))
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--check", "--scenes", str(directory), "--submission", str(path)])
    assert exit_info.value.code == 1


def test_allow_missing_scores_the_rest_and_counts_the_failed_tokens(synthetic, tmp_path):
    directory, scenes = synthetic
    poses = _human(scenes)
    missing = scenes[1].token  # a frame with a previous frame
    del poses[missing]
    path = _pickle(tmp_path / "partial.pkl", poses)
    result = run_evaluate(directory, path, tmp_path / "out", options=EvaluateOptions(allow_missing=True, progress=False))
    failed = [s for s in result.evaluation.stage(1) if not s.valid]
    assert [s.token for s in failed] == [missing]
    assert np.isnan(failed[0].row.values).all()
    assert result.summary.counts["failed"] == 1 and result.summary.counts["missing"] == 1
    line = next(x for x in result.files["scores"].read_text().splitlines() if missing in x)
    assert line.split(",", 2)[2] == "False" + "," * len(SCORE_COLUMNS)
    assert result.summary.score_failed_as_zero < result.summary.headline or result.summary.headline == 0.0
    assert "1 of 6 tokens failed" in result.files["summary_md"].read_text()


class _Hostile:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_hostile_pickle_is_refused_through_evaluate_and_runs_nothing(synthetic, tmp_path, capsys):
    directory, _ = synthetic
    marker = tmp_path / "marker"
    path = tmp_path / "hostile.pkl"
    path.write_bytes(pickle.dumps({"first_stage_predictions": [{"a": _Hostile(marker)}]}))
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "--scenes", str(directory), "--submission", str(path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "system" in capsys.readouterr().err
    assert not marker.exists() and not (tmp_path / "out").exists()


def test_cli_prints_the_table_and_writes_every_file(synthetic, tmp_path, capsys):
    directory, scenes = synthetic
    path = write_submission_table(Submission(_human(scenes)), tmp_path / "human.csv")
    main(["evaluate", "--scenes", str(directory), "--submission", str(path), "--out", str(tmp_path / "out"),
          "--metric", "pdms", "--no-progress"])
    printed = capsys.readouterr().out
    assert "| NC | DAC | TTC | Comf | EP | PDMS |" in printed and printed.strip().splitlines()[-1].startswith("evaluate:")
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"scores.csv", "explanations.csv", "problems.csv", "summary.md", "summary.json"} <= names


def test_a_two_worker_process_pool_gives_the_same_rows_as_one_process(synthetic, tmp_path):
    directory, scenes = synthetic
    path = write_submission_table(Submission(_human(scenes)), tmp_path / "human.parquet")
    one = evaluate(directory, path, EvaluateOptions(progress=False))
    two = evaluate(directory, path, EvaluateOptions(workers=2, progress=False))
    assert [s.token for s in one.scores] == [s.token for s in two.scores]
    for a, b in zip(one.scores, two.scores):
        np.testing.assert_array_equal(np.array(a.row.values), np.array(b.row.values))
    assert one.ec_tokens == two.ec_tokens
