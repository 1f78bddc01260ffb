"""Human-penalty filter (post- and pre-#151) and two-stage aggregation, against hand computation."""

from __future__ import annotations

import numpy as np
import pytest

from eval.pdm import aggregate
from eval.pdm.human_filter import human_penalty_filter
from eval.pdm.two_stage import group_score, pseudo_closed_loop_weights, weighted_average

# sub-score order: NC, DAC, DDC, TLC, EP, TTC, LK, HC
AGENT = np.array([[0.5, 0.0, 1.0, 0.0, 0.8, 0.0, 1.0, 1.0]])
PRODUCT = np.array([0.0])  # 0.5 * 0 * 1 * 0
WEIGHTED = np.array([[0.8, 0.0, 1.0, 1.0, 0.0]])
PDM_COLUMN = np.array([0.0])
HUMAN = np.array([1.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0])  # the human itself fails DAC and TLC


def test_post_151_filter_sets_human_zeros_to_one_and_recomputes_product_and_weighted():
    out = human_penalty_filter(AGENT, PRODUCT, WEIGHTED, PDM_COLUMN, HUMAN, np.array(0.0), "post_151")
    np.testing.assert_array_equal(out.sub_scores, [[0.5, 1.0, 1.0, 1.0, 0.8, 0.0, 1.0, 1.0]])
    np.testing.assert_array_equal(out.changed, [[False, True, False, True, False, False, False, False]])
    assert out.product[0] == 0.5  # NC 0.5 x DAC 1 x DDC 1 x TLC 1
    np.testing.assert_array_equal(out.weighted, [[0.8, 0.0, 1.0, 1.0, 0.0]])
    assert out.pdm_score_column[0] == 0.0  # NavSim leaves its pdm_score column stale
    # compute_final_scores without EC: 0.5 x (5 * 0.8 + 5 * 0 + 2 * 1 + 2 * 1) / 14 = 0.5 * 8 / 14
    assert aggregate.pdm_score_without_ec(out.product, out.weighted)[0] == pytest.approx(0.5 * 8 / 14, abs=1e-15)
    # with EC = 1: 0.5 x (4 + 0 + 2 + 2 + 2) / 16
    assert aggregate.epdms(out.product, out.weighted, 1.0)[0] == pytest.approx(0.5 * 10 / 16, abs=1e-15)


def test_pre_151_filter_leaves_product_and_weighted_stale_and_filters_the_score_column():
    out = human_penalty_filter(AGENT, PRODUCT, WEIGHTED, PDM_COLUMN, HUMAN, np.array(0.0), "pre_151")
    assert out.sub_scores[0, 1] == 1.0 and out.sub_scores[0, 3] == 1.0
    assert out.product[0] == 0.0  # NavSim issue #151: a 0 score although every multiplier reads 1
    assert out.pdm_score_column[0] == 1.0  # the human's pdm_score was 0, so the column itself was set to 1


def test_a_half_human_score_never_triggers_the_filter():
    human = np.array([0.5, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0])
    agent = np.array([[0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]])
    out = human_penalty_filter(agent, np.array([0.0]), np.ones((1, 5)), np.array([0.0]), human, np.array(0.25))
    assert not out.changed.any() and out.product[0] == 0.0


def test_unknown_filter_variant_is_refused():
    with pytest.raises(ValueError, match="variant"):
        human_penalty_filter(AGENT, PRODUCT, WEIGHTED, PDM_COLUMN, HUMAN, np.array(0.0), "v3")


def test_gaussian_weights_by_hand():
    w = pseudo_closed_loop_weights(np.array([0.0, 0.0]), np.array([[0.0, 0.0], [0.3, 0.4]]))
    # d^2 = 0 and 0.25: exp(0) = 1, exp(-0.25 / 0.2) = exp(-1.25); normalised by their sum
    e = np.exp(-1.25)
    np.testing.assert_allclose(w, [1 / (1 + e), e / (1 + e)], rtol=1e-15)


def test_vanishing_weights_become_uniform():
    w = pseudo_closed_loop_weights(np.array([0.0, 0.0]), np.array([[100.0, 0.0], [0.0, 100.0], [50.0, 50.0]]))
    np.testing.assert_array_equal(w, [1 / 3, 1 / 3, 1 / 3])


def test_group_score_multiplies_stages_and_averages_frames():
    # now: 0.8 x (0.75 * 1 + 0.25 * 0.5) = 0.8 * 0.875 = 0.7; previous: 0.6 x 0.5 = 0.3; mean 0.5
    value = group_score(
        np.array(0.8), np.array([1.0, 0.5]), np.array([0.75, 0.25]), np.array(0.6), np.array([0.5]), np.array([1.0])
    )
    assert value == pytest.approx(0.5, abs=1e-15)
    assert np.isnan(weighted_average(np.zeros((0,)), np.zeros(0)))
