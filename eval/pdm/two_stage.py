"""Two-stage (pseudo-closed-loop) aggregation as NavSim's ``SceneAggregator`` and ``run_pdm_score`` compute it.

Second-stage scenes start near where the first-stage plan ends; each is weighted by a Gaussian kernel of the
distance between the first-stage plan's end point and its start point, and a group's score is the first-stage
score times the weighted mean of its second-stage scores. NavSim's leaderboard runs the second stage with
reactive IDM agents; this toolkit scores with log-replay agents, so its two-stage numbers are NOT comparable
with NavSim's reactive two-stage leaderboard.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.inputs import FloatArray

#: sigma^2 of the Gaussian kernel [m^2] (``SceneAggregator.sigma_squared``).
SIGMA_SQUARED_M2: float = 0.1


def pseudo_closed_loop_weights(
    end_point_xy: FloatArray, start_points_xy: FloatArray, sigma_squared_m2: float = SIGMA_SQUARED_M2
) -> FloatArray:
    """Normalised weights ``[K]`` of follow-ups starting at ``start_points_xy: [K, 2]`` for a first-stage plan ending
    at ``end_point_xy: [2]`` (global, m): exp(-d^2 / (2 sigma^2)) / sum; uniform 1/K if the sum is ~0 or NaN."""
    d2 = ((start_points_xy - end_point_xy[None, :]) ** 2).sum(axis=1)
    weights = np.exp(-d2 / (2.0 * sigma_squared_m2))
    total = weights.sum()
    if np.isclose(total, 0.0) or np.isnan(total):
        return np.full(start_points_xy.shape[0], 1.0 / start_points_xy.shape[0])
    return weights / total


def weighted_average(scores: FloatArray, weights: FloatArray) -> FloatArray:
    """``calculate_weighted_average_score``: sum(w s) / sum(w) over rows of ``scores: [K, ...]``; NaN if empty."""
    if scores.shape[0] == 0 or weights.sum() == 0:
        return np.full(scores.shape[1:], np.nan)
    return np.tensordot(weights, scores, axes=(0, 0)) / weights.sum()


def group_score(
    stage1_now: FloatArray,
    stage2_now: FloatArray,
    weights_now: FloatArray,
    stage1_previous: FloatArray,
    stage2_previous: FloatArray,
    weights_previous: FloatArray,
) -> FloatArray:
    """One (now, previous) group: mean over both frames of stage-1 score x weighted stage-2 score.

    ``stage1_*: [...]`` first-stage scores, ``stage2_*: [K, ...]`` follow-up scores with ``weights_*: [K]``
    (``calculate_individual_mapping_scores``)."""
    now = stage1_now * weighted_average(stage2_now, weights_now)
    previous = stage1_previous * weighted_average(stage2_previous, weights_previous)
    return (now + previous) / 2.0
