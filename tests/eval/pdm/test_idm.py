"""IDM (NavSim BatchIDMPolicy formulas): analytic cases, clipping, batching and the rollout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eval.pdm.idm import IDMConfig, desired_gap_m, idm_acceleration, idm_rollout, idm_step, target_velocities

CFG = IDMConfig()


def _scalar_accel(x, v, xl, vl, lr, vt, c=CFG):
    s_star = c.min_gap_m + v * c.headway_s + v * (v - vl) / (2 * math.sqrt(c.accel_max_mps2 * c.decel_max_mps2))
    s_alpha = max(xl - x - lr, c.min_gap_m)
    a = c.accel_max_mps2 * (1 - (v / vt) ** c.acceleration_exponent - (s_star / s_alpha) ** 2)
    return min(max(a, -c.decel_max_mps2), c.accel_max_mps2)


def test_defaults_are_navsims():
    assert (CFG.min_gap_m, CFG.headway_s, CFG.accel_max_mps2, CFG.decel_max_mps2) == (1.0, 1.5, 1.5, 3.0)
    assert CFG.acceleration_exponent == 10 and CFG.speed_limit_fractions == (0.2, 0.4, 0.6, 0.8, 1.0)


def test_target_velocities_use_the_limit_or_the_fallback():
    np.testing.assert_allclose(target_velocities(10.0, np.array([0.5, 1.0]), 15.0), [5.0, 10.0])
    np.testing.assert_allclose(target_velocities(None, np.array([0.5, 1.0]), 15.0), [7.5, 15.0])


def test_standing_start_on_a_free_road_accelerates_at_the_maximum():
    a = idm_acceleration(np.zeros(1), np.zeros(1), np.array([1e9]), np.zeros(1), np.zeros(1), np.array([10.0]))
    assert a[0] == pytest.approx(1.5, rel=1e-12)


def test_at_target_speed_on_a_free_road_acceleration_is_about_zero():
    a = idm_acceleration(0.0, 10.0, 1e9, 10.0, 0.0, 10.0)
    assert abs(float(a)) < 1e-3


def test_close_leader_saturates_at_the_maximum_deceleration_and_gap_is_clamped():
    a = idm_acceleration(0.0, 10.0, 0.5, 0.0, 0.0, 10.0)
    assert float(a) == -3.0
    # s_alpha is clamped to the min gap: a leader behind the agent gives the same value as one at the min gap
    assert float(idm_acceleration(0.0, 1.0, -5.0, 1.0, 0.0, 10.0)) == float(idm_acceleration(0.0, 1.0, 1.0, 1.0, 0.0, 10.0))


@pytest.mark.parametrize("seed", range(5))
def test_batch_matches_the_scalar_formula(seed):
    rng = np.random.default_rng(seed)
    k = 50
    x, v = rng.uniform(0, 20, k), rng.uniform(0, 20, k)
    xl, vl, lr = x + rng.uniform(-2, 60, k), rng.uniform(0, 20, k), rng.uniform(0, 3, k)
    vt = rng.uniform(2, 20, k)
    got = idm_acceleration(x, v, xl, vl, lr, vt)
    want = [_scalar_accel(*args) for args in zip(x, v, xl, vl, lr, vt)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_desired_gap_grows_with_closing_speed():
    assert desired_gap_m(10.0, 0.0, 1.0, 1.5, 1.5, 3.0) > desired_gap_m(10.0, 10.0, 1.0, 1.5, 1.5, 3.0) == 16.0


def test_step_is_explicit_euler_with_the_old_speed():
    x, v = idm_step(np.array([2.0]), np.array([4.0]), np.array([1e9]), np.zeros(1), np.zeros(1), np.array([8.0]), 0.1)
    a = _scalar_accel(2.0, 4.0, 1e9, 0.0, 0.0, 8.0)
    assert x[0] == pytest.approx(2.4) and v[0] == pytest.approx(4.0 + 0.1 * a)


def test_rollout_stops_behind_a_static_leader_and_matches_repeated_steps():
    steps, k = 200, 3
    lead = np.full((steps, k), 40.0)
    x, v = idm_rollout(np.zeros(k), np.array([0.0, 5.0, 10.0]), lead, np.zeros((steps, k)), np.zeros((steps, k)),
                       np.array([10.0, 10.0, 10.0]), 0.1)
    assert x.shape == (steps + 1, k)
    assert np.all(x[-1] < 40.0 - CFG.min_gap_m + 1e-6) and np.all(np.abs(v[-1]) < 0.2)
    xs, vs = np.zeros(k), np.array([0.0, 5.0, 10.0])
    for i in range(steps):
        xs, vs = idm_step(xs, vs, lead[i], np.zeros(k), np.zeros(k), np.full(k, 10.0), 0.1)
    np.testing.assert_array_equal(xs, x[-1])
