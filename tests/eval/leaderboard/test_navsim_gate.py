"""Gate: ``dreamerad evaluate`` on the imported NavSim fixture caches with the fixture submissions writes NavSim's own
one-stage CSVs: the same header and, row by row matched by token, the same text (index field removed), including
the ``average_all_frames`` row; with our rows put in NavSim's row order the whole file is byte-identical."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dreamerad_data.commands.importers import import_navsim_cache
from dreamerad_data.importers.submission import load_submission, write_submission_table
from eval.leaderboard.commands import run_evaluate
from eval.leaderboard.evaluate import EvaluateOptions
from eval.leaderboard.navsim_csv import canonical_lines, one_stage_frame, to_navsim_csv

FIXTURES = Path(__file__).resolve().parents[3].parent / "shared" / "fixtures" / "navsim"
AGENTS = ("constant_velocity_agent", "human_agent")


@pytest.fixture(scope="module")
def scenes(tmp_path_factory) -> Path:
    if not (FIXTURES / "metric_cache").is_dir():
        pytest.skip("NavSim fixtures not found at ../shared/fixtures/navsim")
    out = tmp_path_factory.mktemp("fixture") / "scenes"
    import_navsim_cache(FIXTURES / "metric_cache", out, progress=False)
    return out


def _expected(agent: str, human_filter: bool) -> str:
    name = f"{agent}__human_penalty_filter_{str(human_filter).lower()}.csv"
    return (FIXTURES / "pdm_score_one_stage" / name).read_text(encoding="utf-8")


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("human_filter", [False, True])
def test_scores_csv_equals_navsims_one_stage_csv_line_by_line(scenes, tmp_path, agent, human_filter):
    options = EvaluateOptions(human_filter=human_filter, progress=False)
    result = run_evaluate(scenes, FIXTURES / "submission" / agent / "submission.pkl", tmp_path, options=options)
    ours = result.files["scores"].read_text(encoding="utf-8")
    expected = _expected(agent, human_filter)
    assert canonical_lines(ours) == canonical_lines(expected)
    # the same rows in NavSim's order: the whole file, index column included, byte for byte
    order = [line.split(",")[1] for line in expected.splitlines()[1:-1]]
    rows = {s.token: s.row for s in result.evaluation.stage(1)}
    assert to_navsim_csv(one_stage_frame([rows[t] for t in order])) == expected
    assert result.summary.counts == {**result.summary.counts, "tokens": 12, "scored": 12, "failed": 0}
    assert result.summary.record["human_filter"] is human_filter
    average = expected.splitlines()[-1].split(",")
    assert result.summary.columns["EPDMS"] == float(average[-1])  # the table is NavSim's average_all_frames row
    assert result.summary.columns["NC"] == float(average[3]) and result.summary.columns["EP"] == float(average[7])


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".v1.pkl"])
def test_parquet_csv_and_v1_pickle_submissions_give_the_same_csv(scenes, tmp_path, suffix):
    source = load_submission(FIXTURES / "submission" / "constant_velocity_agent" / "submission.pkl")
    path = tmp_path / f"sub{suffix}"
    if suffix == ".v1.pkl":
        path.write_bytes(pickle.dumps({"team_name": "t", "predictions": [dict(source.first_stage)]}, protocol=4))
    else:
        write_submission_table(source, path)
    result = run_evaluate(scenes, path, tmp_path / "out", options=EvaluateOptions(human_filter=False, progress=False))
    expected = _expected("constant_velocity_agent", False)
    assert canonical_lines(result.files["scores"].read_text(encoding="utf-8")) == canonical_lines(expected)


# ---------------------------------------------------------------- caches and submissions NavSim itself wrote

LOGS_FIXTURES = FIXTURES.parent / "navsim_logs"


def _navsim_csv(agent: str, human_filter: bool) -> pd.DataFrame:
    name = f"{agent}__human_penalty_filter_{str(human_filter).lower()}.csv"
    return pd.read_csv(LOGS_FIXTURES / "pdm_score_one_stage" / name, index_col=0).set_index("token")


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("human_filter", [False, True])
def test_navsims_own_caches_and_submission_pickles_reproduce_every_one_stage_csv_cell(
    navsim_logs_scenes, tmp_path, agent, human_filter
):
    """EC included: frames are paired as NavSim's one-stage script pairs them (78 of 81 tokens get EC)."""
    options = EvaluateOptions(human_filter=human_filter, progress=False)
    result = run_evaluate(navsim_logs_scenes, LOGS_FIXTURES / "submission" / f"{agent}.pkl", tmp_path, options=options)
    expected = _navsim_csv(agent, human_filter)
    ours = pd.read_csv(result.files["scores"], index_col=0).set_index("token")
    assert list(ours.columns) == list(expected.columns) and sorted(ours.index) == sorted(expected.index)
    ours = ours.loc[expected.index]
    assert ours["valid"].tolist() == expected["valid"].tolist()
    numbers = [c for c in expected.columns if c != "valid"]
    assert np.array_equal(ours[numbers].isna().to_numpy(), expected[numbers].isna().to_numpy())
    np.testing.assert_allclose(ours[numbers].to_numpy(float), expected[numbers].to_numpy(float), rtol=0, atol=1e-6)
    assert expected["two_frame_extended_comfort"].iloc[:-1].notna().sum() == 78
    assert len(result.evaluation.ec_tokens) == result.summary.counts["with_extended_comfort"] == 78
    assert result.summary.columns["EPDMS"] == pytest.approx(expected.loc["average_all_frames", "score"], abs=1e-12)
    assert result.summary.columns["EC"] == pytest.approx(
        expected.loc["average_all_frames", "two_frame_extended_comfort"], abs=1e-12
    )


def test_a_frame_left_out_of_the_submission_costs_its_successor_ec_as_in_navsim(navsim_logs_scenes, tmp_path):
    """NavSim pairs only frames it scored: without frame k of a log, frame k+1 is 1 s after frame k-1 and unpaired."""
    source = load_submission(LOGS_FIXTURES / "submission" / "constant_velocity_agent.pkl")
    tokens = list(source.first_stage)  # log by log, frames 3 ... 29
    left_out, successor = tokens[10], tokens[11]
    path = tmp_path / "sub.parquet"
    write_submission_table(
        dataclasses.replace(source, first_stage={t: p for t, p in source.first_stage.items() if t != left_out}), path
    )
    options = EvaluateOptions(human_filter=False, allow_missing=True, progress=False)
    result = run_evaluate(navsim_logs_scenes, path, tmp_path / "out", options=options)
    full = _navsim_csv("constant_velocity_agent", False)
    with_ec = set(full.index[full["two_frame_extended_comfort"].notna()]) - {"average_all_frames"}
    assert result.evaluation.ec_tokens == with_ec - {left_out, successor}
    rows = {s.token: s for s in result.evaluation.stage(1)}
    assert not rows[left_out].valid and np.isnan(rows[successor].value("two_frame_extended_comfort"))
