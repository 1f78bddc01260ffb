"""``score_states(..., alone_rows=k)``: the last k rows scored as the human-penalty filter scores the human (alone,
without the past trajectory), the other rows as if those were absent — one call instead of two."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from scene_builders import NUM_FRAMES, TIMES_S, constant_speed, ego_states, make_scene, moving

from eval.pdm.config import ScorerConfig
from eval.pdm.inputs import InputError, StateIndex
from eval.pdm.metrics import ALL_HORIZONS_S, prepare_scene, score_states

CFG = ScorerConfig()


def _rows():
    # Reference at 8 m/s; a fast proposal that drifts right off the road (DAC 0) and a slow one; the "human" row
    # oscillates in heading (history comfort would fail with the past padding, yaw rate up to 1.9 rad/s).
    ref = constant_speed(8.0)
    drift = ego_states(TIMES_S * 12.0, -0.1 * np.arange(NUM_FRAMES), vx=np.full(NUM_FRAMES, 12.0))
    slow = constant_speed(3.0)
    human = constant_speed(10.0)
    human[:, StateIndex.HEADING] = 0.3 * np.sin(2 * np.pi * TIMES_S)
    return np.stack([ref, drift, slow, human])


@pytest.mark.parametrize("pairwise", [True, False])
def test_alone_rows_equal_separate_calls(pairwise):
    scene = make_scene((moving("lead", "VEHICLE", 45.0, 0.0, 2.0),), initial_speed=8.0)
    prepared = prepare_scene(scene, CFG)
    states = _rows()
    both = score_states(prepared, states, CFG, ALL_HORIZONS_S, pairwise=pairwise, alone_rows=1)
    main = score_states(prepared, states[:3], CFG, ALL_HORIZONS_S, pairwise=pairwise)
    alone = score_states(dataclasses.replace(prepared, history_states=None), states[3:], CFG, ALL_HORIZONS_S)
    np.testing.assert_array_equal(both.metrics_array()[:3], main.metrics_array())
    np.testing.assert_array_equal(both.metrics_array()[3:], alone.metrics_array())
    np.testing.assert_array_equal(both.weighted_metrics[3:], alone.weighted_metrics)
    np.testing.assert_array_equal(both.history_comfort_bounds[:3], main.history_comfort_bounds)
    # Alone and unpadded: EP 1 (its own batch) and HC 1, although the heading wobble fails v1 comfort.
    assert (both.ego_progress[3] == 1.0).all() and (both.history_comfort[3] == 1.0).all()
    assert both.comfort_v1[3, -1] == 0.0
    # The drifting proposal fails DAC in the combined call as in the separate one (rows are independent).
    assert both.drivable_area_compliance[1, -1] == 0.0


def test_alone_rows_out_of_range_is_an_input_error():
    prepared = prepare_scene(make_scene(), CFG)
    with pytest.raises(InputError, match="alone_rows"):
        score_states(prepared, _rows(), CFG, (4.0,), alone_rows=5)
    with pytest.raises(InputError, match="reference in row 0"):
        score_states(prepared, _rows()[:1], CFG, (4.0,), pairwise=True, alone_rows=1)
