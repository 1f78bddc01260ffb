"""Unit tests of the CSV writer (failed rows, averages) and of single-trajectory checks."""

from __future__ import annotations

import math

import numpy as np

from eval.leaderboard.checks import RawPrediction, trajectory_problems
from eval.leaderboard.navsim_csv import (
    SCORE_COLUMNS,
    TokenRow,
    canonical_lines,
    one_stage_frame,
    to_navsim_csv,
)


def test_failed_rows_are_empty_fields_and_drop_out_of_the_average():
    values = (1.0, 1.0, 1.0, 1.0, 0.5, 1.0, 1.0, 0.0, math.nan, 1.0 / 3.0)
    text = to_navsim_csv(one_stage_frame([TokenRow("b", True, values), TokenRow.failed("a")]))
    lines = text.splitlines()
    assert lines[0] == ",token,valid," + ",".join(SCORE_COLUMNS)
    assert lines[1] == "0,b,True,1.0,1.0,1.0,1.0,0.5,1.0,1.0,0.0,,0.3333333333333333"
    assert lines[2] == "1,a,False" + "," * len(SCORE_COLUMNS)
    assert lines[3] == "2,average_all_frames,False,1.0,1.0,1.0,1.0,0.5,1.0,1.0,0.0,,0.3333333333333333"
    assert canonical_lines(text)[1:] == [lines[2][2:], lines[1][2:], lines[3][2:]]


def test_trajectory_checks_name_the_pose():
    good = np.cumsum(np.tile([[2.0, 0.0, 0.0]], (8, 1)), axis=0)
    assert trajectory_problems("t", 1, RawPrediction(good, 0.5, 8)) == []
    kinds = [p.kind for p in trajectory_problems("t", 1, RawPrediction(good, 0.1, 8))]
    assert kinds == ["sampling"]
    spun = good.copy()
    spun[5, 2] = 3.0
    problems = trajectory_problems("t", 1, RawPrediction(spun))
    assert [p.kind for p in problems] == ["jump", "jump"] and "pose 6" in problems[0].detail
    assert [p.kind for p in trajectory_problems("t", 1, RawPrediction(np.zeros((8, 2))))] == ["shape"]
