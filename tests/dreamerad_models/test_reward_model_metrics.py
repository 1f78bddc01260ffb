"""Reward-model metrics against hand-computed values: AUC, accuracy, ECE, binarisation, table orientation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dreamerad_models.reward_metrics import (
    accuracy,
    binarise,
    expected_calibration_error,
    reward_metrics,
    roc_auc,
    within_group_spearman,
)


def test_auc_counts_correctly_ordered_positive_negative_pairs():
    # Pairs (positive, negative): 0.35 > 0.1, 0.35 < 0.4, 0.8 > 0.1, 0.8 > 0.4 -> 3 of 4.
    assert roc_auc([0.1, 0.4, 0.35, 0.8], [False, False, True, True]) == pytest.approx(0.75)
    # A tie counts one half: (0.5, 0.5) -> 0.5, (0.9, 0.5) -> 1 -> 0.75.
    assert roc_auc([0.5, 0.5, 0.9], [False, True, True]) == pytest.approx(0.75)


def test_auc_of_one_class_is_nan():
    assert math.isnan(roc_auc([0.2, 0.7], [True, True]))
    assert math.isnan(roc_auc([0.2, 0.7], [False, False]))


def test_accuracy_thresholds_probabilities_at_one_half_inclusive():
    # decisions [F, T, T, T] vs [F, F, T, T] -> 3 of 4.
    assert accuracy([0.2, 0.6, 0.5, 0.9], [False, False, True, True]) == pytest.approx(0.75)


def test_binarise_counts_one_half_as_positive():
    np.testing.assert_array_equal(binarise([0.0, 0.5, 0.49, 1.0, 0.74]), [False, True, False, True, True])


def test_ece_weights_each_bin_by_its_share():
    # One sample per bin: |0.05 - 0|, |0.15 - 0|, |0.95 - 1|, |0.85 - 0| each weighted 1/4.
    assert expected_calibration_error([0.05, 0.15, 0.95, 0.85], [0, 0, 1, 0]) == pytest.approx(0.275)
    # Two samples in bin [0.3, 0.4): mean p 0.35, mean y 0.5 -> 0.15; soft targets: mean y 0.75 -> 0.4.
    assert expected_calibration_error([0.31, 0.39], [1, 0]) == pytest.approx(0.15)
    assert expected_calibration_error([0.31, 0.39], [1.0, 0.5]) == pytest.approx(0.4)


def test_ece_puts_probability_one_in_the_last_bin():
    # 1.0 and 0.92 share bin [0.9, 1.0]: mean p 0.96, mean y 0.5.
    assert expected_calibration_error([1.0, 0.92], [1, 0]) == pytest.approx(0.46)
    assert expected_calibration_error([1.0, 0.92], [1, 0], bins=1) == pytest.approx(0.46)


def test_ece_refuses_mismatched_shapes():
    with pytest.raises(ValueError, match="equal non-empty shapes"):
        expected_calibration_error([0.1, 0.2], [1])


def test_reward_metrics_are_dimension_major():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 2, size=(40, 8, 8)).astype(float)
    labels[0], labels[1] = 0.0, 1.0  # both classes in every cell
    probabilities = 1.0 - labels  # perfectly wrong ...
    probabilities[:, 5, 2] = labels[:, 5, 2]  # ... except horizon index 5 of dimension 2 (ddc at 3.0 s)
    metrics = reward_metrics(probabilities, labels)
    assert metrics.auc.shape == (8, 8) and metrics.count == 40
    assert metrics.auc[2, 5] == 1.0 and metrics.accuracy[2, 5] == 1.0 and metrics.ece[2, 5] == 0.0
    others = np.ones((8, 8), dtype=bool)
    others[2, 5] = False
    assert (metrics.auc[others] == 0.0).all() and (metrics.accuracy[others] == 0.0).all()
    np.testing.assert_allclose(metrics.positives, labels.mean(axis=0).T)


def test_within_group_ranking_ignores_differences_between_groups():
    # Group a ranks its three members exactly (rho 1), group b exactly backwards (rho -1): the mean is 0, although
    # pooled over both groups the scores order the targets well (b's scores are all higher, and so are its targets).
    scores = [0.1, 0.2, 0.3, 0.9, 0.8, 0.7]
    targets = [1.0, 2.0, 3.0, 10.0, 11.0, 12.0]
    groups = ["a", "a", "a", "b", "b", "b"]
    assert within_group_spearman(scores, targets, groups) == (0.0, 2)
    assert within_group_spearman(scores[:3], targets[:3], groups[:3]) == (1.0, 1)


def test_within_group_ranking_skips_small_or_constant_groups_and_counts_flat_scores_as_zero():
    scores = [0.5, 0.5, 0.5, 0.1, 0.2, 0.4, 0.3]
    targets = [1.0, 2.0, 3.0, 5.0, 5.0, 1.0, 2.0]
    groups = [0, 0, 0, 1, 1, 2, 2]  # group 0: flat scores -> 0; group 1: constant targets; group 2: two members
    assert within_group_spearman(scores, targets, groups) == (0.0, 1)
    rho, used = within_group_spearman([1.0, 2.0], [2.0, 1.0], [0, 0])
    assert math.isnan(rho) and used == 0
    with pytest.raises(ValueError, match="equal \\[N\\] arrays"):
        within_group_spearman([1.0, 2.0], [1.0], [0, 0])
