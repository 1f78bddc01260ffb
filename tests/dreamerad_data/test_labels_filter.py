"""The paper's per-scene vocabulary filter: thresholds, heading wrap, |dy| order, equal spacing, padding."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dreamerad_data.labels.filter import (
    PAD_INDEX,
    FilterConfig,
    filter_vocabulary,
    spread_indices,
    wrapped_angle_difference,
)


def _vocab_with_ends(ends: np.ndarray) -> np.ndarray:
    """[V, 3] end states -> [V, 8, 3] trajectories whose last pose is that end state."""
    frac = np.linspace(1 / 8, 1, 8)[None, :, None]
    return ends[:, None, :] * frac


HUMAN = np.stack([np.linspace(2, 20, 8), np.zeros(8), np.zeros(8)], axis=-1)


@pytest.mark.parametrize(
    ("end", "kept"),
    [
        ((30.0, 5.0, np.deg2rad(20.0)), True),  # on every threshold
        ((10.0, 0.0, 0.0), True),  # dx = -10
        ((9.99, 0.0, 0.0), False),
        ((20.0, 5.01, 0.0), False),
        ((20.0, -5.0, 0.0), True),
        ((20.0, 0.0, np.deg2rad(20.5)), False),
        ((30.01, 0.0, 0.0), False),
    ],
)
def test_thresholds_are_inclusive_and_exact(end, kept):
    result = filter_vocabulary(_vocab_with_ends(np.array([end])), HUMAN, FilterConfig(k=4))
    assert result.num_passing == int(kept)
    assert result.valid.sum() == int(kept)


def test_heading_difference_wraps_around_pi():
    assert wrapped_angle_difference(np.array([np.pi - 0.1]), -np.pi + 0.1)[0] == pytest.approx(0.2)
    human = HUMAN.copy()
    human[-1, 2] = np.pi - 0.05
    vocab = _vocab_with_ends(np.array([[20.0, 0.0, -np.pi + 0.05], [20.0, 0.0, 0.0]]))
    result = filter_vocabulary(vocab, human, FilterConfig(k=4))
    assert result.num_passing == 1 and result.indices[0] == 0


def test_kept_candidates_are_sorted_by_abs_dy_and_equally_spaced():
    dy = np.array([4.5, -0.5, 3.0, -2.0, 1.0, 0.0, -4.0, 2.5, -1.5, 3.5])
    ends = np.stack([np.full(10, 20.0), dy, np.zeros(10)], axis=-1)
    ends = np.concatenate([ends, [[20.0, 7.0, 0.0]]])  # one outside the lateral threshold
    result = filter_vocabulary(_vocab_with_ends(ends), HUMAN, FilterConfig(k=4))
    order = np.argsort(np.abs(dy), kind="stable")  # 5, 1, 4, 8, 3, 7, 2, 9, 6, 0
    assert result.num_passing == 10
    np.testing.assert_array_equal(result.indices, order[[0, 3, 6, 9]])
    np.testing.assert_allclose(result.end_delta[:, 1], dy[order[[0, 3, 6, 9]]])


def test_fewer_than_k_keeps_all_and_pads_with_a_mask():
    ends = np.array([[20.0, 1.0, 0.0], [20.0, -0.5, 0.0], [50.0, 0.0, 0.0]])
    result = filter_vocabulary(_vocab_with_ends(ends), HUMAN, FilterConfig(k=6))
    assert result.indices.shape == (6,) and result.num_passing == 2 and result.num_valid == 2
    np.testing.assert_array_equal(result.indices, [1, 0, PAD_INDEX, PAD_INDEX, PAD_INDEX, PAD_INDEX])
    np.testing.assert_array_equal(result.valid, [True, True, False, False, False, False])
    assert (result.end_delta[2:] == 0).all()


def test_no_candidate_passing_gives_all_padding():
    result = filter_vocabulary(_vocab_with_ends(np.array([[90.0, 0.0, 0.0]])), HUMAN, FilterConfig(k=3))
    assert result.num_passing == 0 and not result.valid.any() and (result.indices == PAD_INDEX).all()


def test_thresholds_are_options():
    ends = np.array([[20.0, 6.0, 0.0]])
    assert filter_vocabulary(_vocab_with_ends(ends), HUMAN, FilterConfig(max_dy_m=6.0, k=2)).num_passing == 1
    with pytest.raises(ValueError, match="k must be >= 1"):
        FilterConfig(k=0).validate()


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 3000), st.integers(1, 300))
def test_spread_indices_are_distinct_in_range_and_hit_both_ends(n, k):
    idx = spread_indices(n, k)
    assert idx.shape == (min(n, k),)
    assert (np.diff(idx) > 0).all()
    if n:
        assert idx[0] == 0 and (idx[-1] == n - 1 or k == 1) and idx[-1] < n
