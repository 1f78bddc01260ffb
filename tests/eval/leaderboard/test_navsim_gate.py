"""Gate: ``dreamerad evaluate`` on the imported NavSim fixture caches with the fixture submissions writes NavSim's own
one-stage CSVs: the same header and, row by row matched by token, the same text (index field removed), including
the ``average_all_frames`` row; with our rows put in NavSim's row order the whole file is byte-identical."""

from __future__ import annotations

import pickle
from pathlib import Path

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
