"""``--two-stage``: stage-2 scenes scored with the second-stage trajectories and aggregated with eval.pdm.two_stage."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.submission import Submission, write_submission_table
from dreamerad_data.scene_shards import read_scenes
from eval.leaderboard.commands import run_evaluate
from eval.leaderboard.evaluate import EvaluateOptions
from eval.leaderboard.scoring import plan_endpoint
from eval.leaderboard.summary import TWO_STAGE_NOTE
from eval.pdm.inputs import StateIndex
from eval.pdm.two_stage import pseudo_closed_loop_weights, weighted_average


def test_two_stage_groups_use_the_gaussian_weights_and_the_stage_product(tmp_path):
    directory = tmp_path / "scenes"
    synth(4, 5, "test", directory, progress=False, two_stage=2)  # one group: previous, frame, 2 follow-ups
    scenes = list(read_scenes(directory))
    first = {s.token: s.inputs.human_future for s in scenes if s.identity.stage != 2}
    second = {s.token: s.inputs.human_future for s in scenes if s.identity.stage == 2}
    path = write_submission_table(Submission(first, second), tmp_path / "sub.parquet")
    result = run_evaluate(directory, path, tmp_path / "out",
                          options=EvaluateOptions(two_stage=True, human_filter=False, progress=False))
    scores = {s.token: s for s in result.evaluation.scores}
    frame = next(s for s in scenes if s.identity.stage == 1)
    children = [s for s in scenes if s.identity.parent_token == frame.token]
    assert len(children) == 2 and all(scores[c.token].stage == 2 for c in children)
    end = np.array(plan_endpoint(frame.inputs.initial_state, frame.inputs.human_future))
    starts = np.array([c.inputs.initial_state[[StateIndex.X, StateIndex.Y]] for c in children])
    weights = pseudo_closed_loop_weights(end, starts)
    stage_two = weighted_average(np.array([scores[c.token].value("score") for c in children]), weights)
    expected = scores[frame.token].value("score") * stage_two
    two = result.summary.two_stage
    assert two["groups"] == 1 and two["note"] == TWO_STAGE_NOTE
    assert two["extended_pdm_score_combined"] == expected
    table = pd.read_csv(result.files["scores"], index_col=0)
    assert list(table["token"].iloc[-3:]) == [
        "extended_pdm_score_stage_one", "extended_pdm_score_stage_two", "extended_pdm_score_combined"]
    assert table["score"].iloc[-1] == expected
    assert "log-replay" in result.files["summary_md"].read_text()


def test_the_human_filter_skips_stage_two_frames_as_navsim_skips_synthetic_frames(tmp_path):
    from eval.pdm import score

    directory = tmp_path / "scenes"
    synth(4, 2, "test", directory, progress=False, two_stage=2)  # seed 2: the filter would change a follow-up
    scenes = list(read_scenes(directory))
    # a plan that fails often (a hard swerve), so that the filter would have something to change
    swerve = np.stack([np.arange(1, 9) * 3.0, np.arange(1, 9) ** 2 * 0.25, np.zeros(8)], axis=1)
    first = {s.token: swerve for s in scenes if s.identity.stage != 2}
    second = {s.token: swerve for s in scenes if s.identity.stage == 2}
    path = write_submission_table(Submission(first, second), tmp_path / "sub.parquet")
    result = run_evaluate(directory, path, tmp_path / "out",
                          options=EvaluateOptions(two_stage=True, human_filter=True, progress=False))
    scores = {s.token: s for s in result.evaluation.scores}
    would_change = 0
    for scene in scenes:
        if scene.identity.stage != 2:
            continue
        unfiltered = score(scene.inputs, swerve[None], human_filter=False)
        filtered = score(scene.inputs, swerve[None], human_filter=True)
        would_change += int(filtered.score[0, 0] != unfiltered.score[0, 0])
        assert scores[scene.token].value("score") == float(unfiltered.score[0, 0])
    assert would_change > 0
