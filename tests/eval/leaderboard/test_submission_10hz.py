"""0.1 s submissions: ``Trajectory(poses [40, 3], TrajectorySampling(num_poses=40, interval_length=0.1))`` is scored
on its 40 poses, as NavSim scores it.

Expectations come from NavSim's own outputs: its one-stage CSVs of the fixture human agent (an 8-pose trajectory,
which NavSim interpolates linearly to the simulator's 0.1 s, so the same path handed over as 40 poses scores the
same), and the 10 Hz golden file (40-pose proposals scored by NavSim, with what their every-fifth-pose subsampling
scores beside them).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SHARED_DIR
from navsim_repickle import dumps

from dreamerad_data.importers import unpickle as up
from dreamerad_data.importers.submission import load_submission_dict
from dreamerad_data.scene_shards import read_scenes
from eval.leaderboard.checks import RawPrediction, trajectory_problems
from eval.leaderboard.evaluate import EvaluateOptions, evaluate
from eval.leaderboard.navsim_csv import SCORE_COLUMNS
from eval.pdm import PreviousPlans, score
from eval.pdm.golden import iter_records

FIXTURES = SHARED_DIR / "fixtures" / "navsim"
GOLDEN_10HZ = SHARED_DIR / "golden" / "navsim_pdm_dev_10hz.jsonl.gz"
METRICS = SCORE_COLUMNS[:8]
#: EP of the same path as 40 poses vs NavSim's interpolation of 8: the golden README's 1-us truncation note (3e-7).
EP_TOLERANCE = 1e-5


def _make(cls: type, **state: object) -> up.PickledObject:
    obj = cls.__new__(cls)
    obj.__setstate__(state)
    return obj


def _trajectory(poses: np.ndarray) -> up.PickledObject:
    """A NavSim ``Trajectory`` with the sampling its pose count means (40 at 0.1 s, 8 at 0.5 s), as NavSim pickles."""
    interval = 0.1 if len(poses) == 40 else 0.5
    sampling = _make(up.TrajectorySampling, num_poses=len(poses), time_horizon=4.0, interval_length=interval)
    return _make(up.Trajectory, poses=np.asarray(poses, dtype=np.float64), trajectory_sampling=sampling)


def _submission(path: Path, first: dict[str, np.ndarray]) -> Path:
    path.write_bytes(dumps({"team_name": "t", "first_stage_predictions": [{t: _trajectory(p) for t, p in first.items()}],
                            "second_stage_predictions": [{}]}))
    return path


def linear_at_10hz(poses_8: np.ndarray) -> np.ndarray:
    """NavSim's interpolation of an 8-pose trajectory (0.5 ... 4.0 s, origin prepended at t = 0) at 0.1 ... 4.0 s:
    linear in x, y and the unwrapped heading."""
    knots = np.vstack([np.zeros((1, 3)), poses_8])
    knots[:, 2] = np.unwrap(knots[:, 2])
    t_knots, t = np.arange(9) * 0.5, np.arange(1, 41) * 0.1
    dense = np.stack([np.interp(t, t_knots, knots[:, i]) for i in range(3)], axis=1)
    dense[:, 2] = (dense[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return dense


@pytest.fixture(scope="module")
def fixture_scenes(navsim_fixture_scenes) -> Path:
    if not GOLDEN_10HZ.is_file():
        pytest.skip("the 10 Hz golden file not found under ../shared")
    return navsim_fixture_scenes


def _human_agent() -> dict[str, np.ndarray]:
    data = load_submission_dict(FIXTURES / "submission" / "human_agent" / "submission.pkl")
    return {t: np.asarray(v.__dict__["poses"], dtype=np.float64) for t, v in data["first_stage_predictions"][0].items()}


def _rows(evaluation) -> dict[str, np.ndarray]:
    return {s.token: np.array(s.row.values, dtype=np.float64) for s in evaluation.stage(1)}


@pytest.mark.parametrize("human_filter", [False, True])
def test_the_human_interpolated_at_10hz_scores_as_navsims_8_pose_human_agent(fixture_scenes, tmp_path, human_filter):
    dense = {t: linear_at_10hz(p) for t, p in _human_agent().items()}
    assert all(p.shape == (40, 3) for p in dense.values())
    evaluation = evaluate(fixture_scenes, _submission(tmp_path / "dense.pkl", dense),
                          EvaluateOptions(human_filter=human_filter, progress=False))
    name = f"human_agent__human_penalty_filter_{str(human_filter).lower()}.csv"
    expected = pd.read_csv(FIXTURES / "pdm_score_one_stage" / name, index_col=0).set_index("token")
    ours = _rows(evaluation)
    assert set(ours) == set(dense) and len(ours) == 12
    for token, values in ours.items():
        row = expected.loc[token, list(SCORE_COLUMNS)].to_numpy(dtype=np.float64)
        discrete = [i for i, c in enumerate(SCORE_COLUMNS) if c not in ("ego_progress", "score")]
        np.testing.assert_array_equal(values[discrete], row[discrete], err_msg=token)
        np.testing.assert_allclose(values[[4, 9]], row[[4, 9]], atol=EP_TOLERANCE, rtol=0, err_msg=token)


def _golden_10hz(scenes_dir: Path) -> list[tuple[str, dict]]:
    """(token, record) of the 10 Hz golden scenes that are also fixture scenes."""
    with open(FIXTURES / "scenes.csv", newline="", encoding="utf-8") as handle:
        tokens = {row["scene_id"]: row["token"] for row in csv.DictReader(handle)}
    have = {s.token for s in read_scenes(scenes_dir)}
    found = [(tokens[r["scene_id"]], r) for r in iter_records(GOLDEN_10HZ) if tokens.get(r["scene_id"]) in have]
    assert len(found) == 4
    return found


def _expected_score(metrics: dict) -> float:
    """NavSim's score without EC from its (filtered) metrics: NC x DAC x DDC x TLC x (5 EP + 5 TTC + 2 LK + 2 HC) / 14."""
    product = math.prod(metrics[c] for c in METRICS[:4])
    weighted = (5 * metrics["ego_progress"] + 5 * metrics["time_to_collision_within_bound"]
                + 2 * metrics["lane_keeping"] + 2 * metrics["history_comfort"]) / 14
    return product * weighted


@pytest.mark.parametrize("human_filter", [False, True])
def test_golden_40_pose_proposals_score_as_navsim_not_as_every_fifth_pose(fixture_scenes, tmp_path, human_filter):
    chosen, subsampled = {}, {}
    poses = _human_agent()
    for token, record in _golden_10hz(fixture_scenes):
        # the proposal whose 40 poses NavSim scores furthest from its every-fifth-pose subsampling
        proposal = max(record["proposals"], key=lambda p: abs(p["results"]["pipeline"]["pdm_score"]
                                                             - p["results"]["subsampled_8"]["pdm_score"]))
        poses[token] = np.asarray(proposal["poses"], dtype=np.float64)
        chosen[token] = proposal["results"]["pipeline_human_filter" if human_filter else "pipeline"]
        subsampled[token] = proposal["results"]["subsampled_8"]
    evaluation = evaluate(fixture_scenes, _submission(tmp_path / "golden.pkl", poses),
                          EvaluateOptions(human_filter=human_filter, progress=False))
    ours = _rows(evaluation)
    differs = 0
    for token, navsim in chosen.items():
        expected = np.array([navsim[c] for c in METRICS], dtype=np.float64)
        np.testing.assert_allclose(ours[token][:8], expected, atol=1e-9, rtol=0, err_msg=token)
        assert math.isnan(ours[token][8])  # no EC pair: every fixture scene has its own log
        assert ours[token][9] == pytest.approx(_expected_score(navsim), abs=1e-9)
        if human_filter:  # NavSim's final score with EC = 0 is the same product over 16
            assert ours[token][9] == pytest.approx(navsim["final_score_ec0"] * 16 / 14, abs=1e-9)
        differs += abs(_expected_score(navsim) - _expected_score(subsampled[token])) > 0.01
    assert differs >= 2  # taking every fifth pose would have failed these tokens


def test_check_accepts_the_two_navsim_samplings_and_scales_the_jump_limits():
    step = np.cumsum(np.tile([[2.0, 0.0, 0.0]], (40, 1)), axis=0)  # 20 m/s at 0.1 s
    assert trajectory_problems("t", 1, RawPrediction(step, 0.1, 40)) == []
    assert [p.kind for p in trajectory_problems("t", 1, RawPrediction(step, 0.5, 40))] == ["sampling"]
    assert [p.kind for p in trajectory_problems("t", 1, RawPrediction(step[:8], 0.1, 8))] == ["sampling"]
    undeclared = trajectory_problems("t", 1, RawPrediction(step))  # a bare array has NavSim's default 8 @ 0.5 s
    assert [p.kind for p in undeclared] == ["shape"] and "num_poses=40, interval_length=0.1" in undeclared[0].detail
    # judged on the 0.5 s knots (poses 5, 10, ..., 40) with the 0.5 s limits, as its 8-pose subsampling would be
    jumped = step.copy()
    jumped[12:, 0] += 20.0  # pose 15 is 30 m from pose 10: over 25 m per 0.5 s
    problems = trajectory_problems("t", 1, RawPrediction(jumped, 0.1, 40))
    assert [p.kind for p in problems] == ["jump"]
    assert problems[0].detail == "pose 15 is 30.0 m from pose 10 (limit 25.0 m per 0.5 s)"
    assert trajectory_problems("t", 1, RawPrediction(jumped[4::5], 0.5, 8))[0].detail.startswith("pose 3 is 30.0 m")


def test_ec_takes_each_frames_plan_at_its_own_sampling(tmp_path):
    from dreamerad_data.commands.scenes import synth

    directory = tmp_path / "scenes"
    synth(3, 11, "test", directory, progress=False)
    scenes = list(read_scenes(directory))
    by_token = {s.token: s for s in scenes}
    paired = [s for s in scenes if s.identity.previous_token in by_token]
    assert paired
    plans = {s.token: np.array(s.inputs.human_future, dtype=np.float64) for s in scenes}
    previous_tokens = {s.identity.previous_token for s in paired}
    plans.update({t: linear_at_10hz(plans[t]) for t in previous_tokens})  # previous frames plan at 0.1 s
    evaluation = evaluate(directory, _submission(tmp_path / "mixed.pkl", plans),
                          EvaluateOptions(human_filter=False, progress=False))
    rows = _rows(evaluation)
    for scene in paired:
        prev = by_token[scene.identity.previous_token]
        interval = 0.1 if len(plans[scene.token]) == 40 else 0.5
        direct = score(scene.inputs, plans[scene.token][None], interval_s=interval, human_filter=False,
                       previous=PreviousPlans(prev.inputs.initial, plans[prev.token][None], interval_s=0.1))
        assert not math.isnan(rows[scene.token][8])
        assert rows[scene.token][8] == direct.two_frame_extended_comfort[0]
        assert rows[scene.token][9] == direct.score[0, 0]
