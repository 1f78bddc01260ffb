"""Gate of the NavSim interop: imported fixture caches + fixture submissions scored by eval.pdm equal, cell by
cell, NavSim's own one-stage score CSVs (matched by token, incl. the ``average_all_frames`` row)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from conftest import NAVSIM_FIXTURES
from dreamerad_data.importers.navsim import import_cache
from dreamerad_data.importers.submission import load_submission
from eval.pdm import score
from eval.pdm.human_filter import SUB_SCORES

AGENTS = ("constant_velocity_agent", "human_agent")


@pytest.fixture(scope="module")
def scenes():
    if not (NAVSIM_FIXTURES / "metric_cache").is_dir():
        pytest.skip("NavSim fixtures not found at ../shared/fixtures/navsim")
    return {s.token: s for s in import_cache(NAVSIM_FIXTURES / "metric_cache")}


def _our_rows(scenes, agent: str, human_filter: bool) -> pd.DataFrame:
    submission = load_submission(NAVSIM_FIXTURES / "submission" / agent / "submission.pkl")
    rows = []
    for token, poses in submission.first_stage.items():
        result = score(scenes[token].inputs, poses[None], human_filter=human_filter)
        row = {"token": token, "valid": True}
        row.update({name: float(result.sub_scores[0, 0, j]) for j, name in enumerate(SUB_SCORES)})
        row["two_frame_extended_comfort"] = float(result.two_frame_extended_comfort[0])
        row["score"] = float(result.score[0, 0])
        rows.append(row)
    frame = pd.DataFrame(rows)
    average = {"token": "average_all_frames", "valid": bool(frame["valid"].all())}
    for column in frame.columns[2:]:
        average[column] = frame[column].mean(skipna=True)
    return pd.concat([frame, pd.DataFrame([average])], ignore_index=True).set_index("token")


@pytest.mark.parametrize("agent", AGENTS)
@pytest.mark.parametrize("human_filter", [False, True])
def test_every_cell_of_navsims_one_stage_csv_matches(scenes, agent, human_filter):
    expected = pd.read_csv(
        NAVSIM_FIXTURES / "pdm_score_one_stage" / f"{agent}__human_penalty_filter_{str(human_filter).lower()}.csv",
        index_col=0,
    ).set_index("token")
    stacked = pd.read_csv(NAVSIM_FIXTURES / "expected_scores.csv")
    stacked = stacked[(stacked["agent"] == agent) & (stacked["human_penalty_filter"] == human_filter)].set_index("token")
    ours = _our_rows(scenes, agent, human_filter)
    assert sorted(ours.index) == sorted(expected.index) == sorted(stacked.index)
    for table in (expected, stacked):
        for token in table.index:
            assert bool(ours.at[token, "valid"]) == bool(table.at[token, "valid"])
            for column in SUB_SCORES[:4] + SUB_SCORES[5:]:
                tol = 0.0 if token != "average_all_frames" else 1e-12
                assert abs(ours.at[token, column] - table.at[token, column]) <= tol, (token, column)
            for column in ("ego_progress", "score"):
                assert ours.at[token, column] == pytest.approx(table.at[token, column], abs=1e-6), (token, column)
            assert np.isnan(table.at[token, "two_frame_extended_comfort"])
            assert np.isnan(ours.at[token, "two_frame_extended_comfort"])
