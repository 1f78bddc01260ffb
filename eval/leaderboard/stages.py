"""Two-stage aggregation over token scores, with eval.pdm.two_stage's weights and group product.

A group is a stage-1 frame with stage-2 follow-ups (``identity.parent_token`` = the frame): its score is the
frame's score times the weighted mean of its follow-ups' scores, the weights a Gaussian kernel of the distance
between the frame's plan end point and each follow-up's start. When the frame's previous frame also has
follow-ups, the two frames form one group and their products are averaged (NavSim's ``(now, previous)`` groups).
Stage two here runs with log-replay agents: not comparable to NavSim's reactive two-stage leaderboard.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from eval.leaderboard.navsim_csv import SCORE_COLUMNS
from eval.leaderboard.scoring import TokenScore
from eval.pdm.two_stage import pseudo_closed_loop_weights, weighted_average


@dataclass(frozen=True)
class TwoStageResult:
    """``groups`` aggregated; per SCORE_COLUMNS the mean over groups of the stage-1 values (``stage_one``) and of the
    weighted stage-2 means (``stage_two``); ``combined`` the mean group score; ``weights`` token -> weight."""

    groups: int
    stage_one: Mapping[str, float]
    stage_two: Mapping[str, float]
    combined: float
    weights: Mapping[str, float]


def _values(score: TokenScore) -> np.ndarray:
    return np.asarray(score.row.values, dtype=np.float64)


def _frame_part(frame: TokenScore, children: Sequence[TokenScore]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage-1 values, children's values ``[K, C]`` and their weights ``[K]``."""
    starts = np.array([c.start_xy for c in children], dtype=np.float64).reshape(-1, 2)
    weights = pseudo_closed_loop_weights(np.asarray(frame.endpoint_xy, dtype=np.float64), starts)
    stacked = np.array([_values(c) for c in children], dtype=np.float64).reshape(-1, len(SCORE_COLUMNS))
    return _values(frame), stacked, weights


def two_stage(
    stage_one: Sequence[TokenScore], stage_two: Sequence[TokenScore], parents: Mapping[str, str],
    previous: Mapping[str, str | None],
) -> TwoStageResult:
    """Aggregate; ``parents`` maps stage-2 token -> stage-1 parent, ``previous`` stage-1 token -> previous token."""
    by_token = {s.token: s for s in stage_one}
    children: dict[str, list[TokenScore]] = {}
    for score in stage_two:
        parent = parents.get(score.token)
        if parent in by_token:
            children.setdefault(parent, []).append(score)
    used: set[str] = set()
    firsts, seconds, combined = [], [], []
    weights: dict[str, float] = {}
    score_col = SCORE_COLUMNS.index("score")
    for token in (s.token for s in stage_one):
        if token not in children or token in used:
            continue
        frames = [token]
        prev = previous.get(token)
        if prev and prev in children and prev not in used:
            frames.append(prev)
        group = []
        for frame in frames:
            used.add(frame)
            first, second, w = _frame_part(by_token[frame], children[frame])
            weights.update({c.token: float(x) for c, x in zip(children[frame], w)})
            mean_second = weighted_average(second, w)
            firsts.append(first)
            seconds.append(mean_second)
            group.append(first[score_col] * mean_second[score_col])
        combined.append(float(np.mean(group)))
    if not combined:
        nan = {c: float("nan") for c in SCORE_COLUMNS}
        return TwoStageResult(0, nan, nan, float("nan"), {})
    return TwoStageResult(len(combined), _column_means(firsts), _column_means(seconds),
                          float(_nanmean(np.array(combined))), weights)


def _nanmean(values: np.ndarray) -> np.ndarray:
    """Mean over axis 0 with NaN skipped (NaN, silently, where a column has no value)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(values, axis=0)


def _column_means(rows: list[np.ndarray]) -> dict[str, float]:
    return {c: float(v) for c, v in zip(SCORE_COLUMNS, _nanmean(np.array(rows)))}
