"""Property tests of eval.pdm.score over random scenes and wild trajectories (a longer run:
``benchmarks/fuzz_pdm_score.py``)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eval.pdm import score
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.metrics.scorer import ALL_HORIZONS_S
from eval.pdm.testing import MAP_KINDS, TRAJECTORY_KINDS, check_allowed, random_scene_inputs, random_trajectories


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    map_kind=st.sampled_from(MAP_KINDS),
    kind=st.sampled_from(TRAJECTORY_KINDS),
    mode=st.sampled_from(("pairwise", "batch")),
    human_filter=st.booleans(),
)
def test_scores_stay_in_their_allowed_sets(seed, map_kind, kind, mode, human_filter):
    rng = np.random.default_rng(seed)
    inputs = random_scene_inputs(rng, map_kind)
    poses = random_trajectories(rng, inputs, kind, count=3)
    result = score(inputs, poses, mode=mode, human_filter=human_filter, horizons_s=ALL_HORIZONS_S)
    assert check_allowed(result.sub_scores, SUB_SCORES) == []
    assert np.isfinite(result.score).all() and ((result.score >= 0) & (result.score <= 1)).all()
    assert np.isfinite(result.simulated_states).all()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), map_kind=st.sampled_from(MAP_KINDS))
def test_a_proposal_equal_to_the_reference_gets_full_progress(seed, map_kind):
    rng = np.random.default_rng(seed)
    inputs = random_scene_inputs(rng, map_kind)
    result = score(inputs, random_trajectories(rng, inputs, "reference", count=1), human_filter=False)
    assert result.metric("ego_progress")[0, 0] == 1.0
