"""Lane keeping tested at sentinel frames first: same first failure as testing every frame."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, make_scene

from eval.pdm.config import ScorerConfig
from eval.pdm.metrics import exceeds_limit, first_lane_keeping_failure, prepare_scene
from eval.pdm.metrics.lane_keeping import exceeds_where_needed

CFG = ScorerConfig()


@pytest.mark.parametrize("required", [1, 5, 12, 20, 41])
def test_sentinel_frames_give_the_same_failures_as_every_frame(required):
    # Centres along y = 0 at x = i; random lateral offsets around the 0.5 m limit, with random runs of large
    # offsets and random intersection frames (which neither count nor reset). A run of >= R frames holds a frame
    # k R - 1, so proposals rejected at those frames never fail.
    prepared = prepare_scene(make_scene(), CFG)
    rng = np.random.default_rng(required)
    num_p = 200
    y = rng.normal(0.0, 0.35, size=(num_p, NUM_FRAMES))
    for i in range(num_p):
        start, length = rng.integers(0, NUM_FRAMES), rng.integers(0, 30)
        y[i, start : start + length] = rng.choice([-1.0, 1.0]) * rng.uniform(0.55, 2.0)
    centers = np.stack([np.tile(np.arange(NUM_FRAMES, dtype=float), (num_p, 1)), y], axis=-1)
    in_inter = rng.random((num_p, NUM_FRAMES)) < 0.1
    full = exceeds_limit(prepared.lane_keeping_band, centers, 0.5)
    np.testing.assert_array_equal(full, np.abs(y) > 0.5)  # distance to y = 0 is |y| here
    needed = exceeds_where_needed(prepared.lane_keeping_band, centers, 0.5, in_inter, required)
    expected = first_lane_keeping_failure(full, in_inter, required)
    got = first_lane_keeping_failure(needed, in_inter, required)
    np.testing.assert_array_equal(got, expected)
    if 1 < required < NUM_FRAMES:  # both outcomes occur (R = 1: every run fails; R = 41: none can)
        assert (expected >= 0).sum() > 5 and (expected < 0).sum() > 5
