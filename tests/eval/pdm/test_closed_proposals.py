"""IDM proposals and lateral offsets of PDM-Closed against values worked out from NavSim's formulas.

NavSim ``BatchIDMPolicy.propagate``: s* = g + v T + v (v - v_l) / (2 sqrt(a b)), s_a = max(x_l - x - l_r, g),
a = clip(a_max (1 - (v / v_t)^10 - (s* / s_a)^2), -b, a_max), x' = x + dt v, v' = v + dt a. ``PDMGenerator``: the
leader is searched at even steps only; step 1 copies the zero leader of step 0; with nothing ahead the leader is the
path end with rear length = ego length / 2.
"""

import math

import numpy as np
import pytest

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.observation import Observation
from eval.pdm.closed.path import interpolate_poses, make_path, offset_poses
from eval.pdm.closed.proposals import (
    extend_chosen_rows,
    proposal_batch,
    proposal_indices,
    scene_proposals,
    unroll_proposals,
)
from eval.pdm.inputs import VehicleParameters

CFG = ClosedConfig()
VEH = VehicleParameters()


def _straight_path(length_m=200.0):
    xs = np.arange(0.0, length_m + 1.0, 1.0)
    return make_path(np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]))


def _empty_observation():
    """An observation with no objects and no red lights (26 empty occupancy maps)."""
    e, o = np.zeros(0), np.zeros(0, dtype=object)
    return Observation(
        agent_rows=np.zeros(0, dtype=np.int64), tokens=np.zeros(0, dtype="<U1"), is_dynamic=e.astype(bool),
        is_agent_class=e.astype(bool), corners0=np.zeros((0, 4, 2)), dxy=np.zeros((0, 2)), speed_mps=e,
        headings=e, red_light_ids=np.zeros(0, dtype="<U1"), red_light_polygons=o,
        polygons=np.zeros((26, 0), dtype=object), centroids=np.zeros((26, 0, 2)), collided=e.astype(bool),
        map_times_s=np.arange(26) * 0.2,
        sample_res=2,
    )


def generate_proposals(paths, state, targets, observation, vehicle, config):
    """One scene's proposals through the batch API: (its Unrolled, the batch)."""
    batch = proposal_batch((scene_proposals(paths, state, targets, observation, vehicle, config),), vehicle, config)
    unroll_proposals(batch)
    return batch.unrolled(0), batch


def _accel(v, v_lead, gap, target):
    s_star = 1.0 + 1.5 * v + v * (v - v_lead) / (2 * math.sqrt(1.5 * 3.0))
    s_alpha = max(gap, 1.0)
    return min(max(1.5 * (1 - (v / target) ** 10 - (s_star / s_alpha) ** 2), -3.0), 1.5)


def test_proposal_order_is_lateral_major():
    lateral, longitudinal = proposal_indices(3, 5)
    assert lateral.tolist() == [0] * 5 + [1] * 5 + [2] * 5
    assert longitudinal.tolist() == list(range(5)) * 3


def test_first_step_brakes_for_the_phantom_leader_then_drives_free():
    path = _straight_path()
    state = np.zeros(11)
    state[0], state[3] = 10.0, 10.0  # rear axle at x = 10 m on the path, 10 m/s
    targets = np.array([0.2, 0.4, 0.6, 0.8, 1.0]) * 15.0
    u, _ = generate_proposals((path,), state, targets, _empty_observation(), VEH, CFG)
    # Step 1: leader row = zeros (x_l = 0, v_l = 0, l_r = 0) -> s_a clamps to 1 m -> a = -3 for every policy.
    assert u.lead[:, 1].tolist() == [[0.0, 0.0, 0.0]] * 5
    np.testing.assert_allclose(u.idm[:, 1, 0], 11.0)  # 10 + 0.1 * 10
    np.testing.assert_allclose(u.idm[:, 1, 1], 9.7)  # 10 - 0.1 * 3
    # Step 2: nothing ahead -> x_l = path length 200, l_r = 5.176 / 2 = 2.588, v_l = 0.
    np.testing.assert_allclose(u.lead[:, 2], [[200.0, 0.0, 2.588]] * 5)
    for k, target in enumerate(targets):
        a = _accel(9.7, 0.0, 200.0 - 11.0 - 2.588, target)
        assert u.idm[k, 2, 0] == pytest.approx(11.0 + 0.1 * 9.7, abs=1e-12)
        assert u.idm[k, 2, 1] == pytest.approx(9.7 + 0.1 * a, abs=1e-12)
    # Poses are the path at the IDM progress (pose 0 = the projection of the rear axle).
    np.testing.assert_allclose(u.poses[:, 2, 0], u.idm[:, 2, 0], atol=1e-9)
    np.testing.assert_allclose(u.poses[:, :41, 1:], 0.0, atol=1e-12)


def test_speed_is_not_clamped_at_zero():
    # v0 = 0.2 m/s, target 3 m/s: step 1 brakes at s* = 1 + 0.3 + 0.2 * 0.2 / 4.243 = 1.3094 vs s_a = 1 ->
    # a = 1.5 (1 - 0.2/3 ^ 10 - 1.3094^2) = -1.0718 -> v1 = 0.2 - 0.10718 = 0.0928 (still > 0), then free road.
    path = _straight_path()
    state = np.zeros(11)
    state[0], state[3] = 10.0, 0.2
    u, _ = generate_proposals((path,), state, np.array([3.0]), _empty_observation(), VEH, CFG)
    s_star = 1 + 1.5 * 0.2 + 0.2 * 0.2 / (2 * math.sqrt(4.5))
    a = 1.5 * (1 - (0.2 / 3.0) ** 10 - s_star**2)
    assert u.idm[0, 1, 1] == pytest.approx(0.2 + 0.1 * a, abs=1e-12)


def test_extension_fills_the_chosen_row_to_five_seconds():
    path = _straight_path()
    state = np.zeros(11)
    state[0], state[3] = 10.0, 5.0
    u, batch = generate_proposals((path,), state, np.array([3.0, 15.0]), _empty_observation(), VEH, CFG)
    assert np.all(u.idm[:, 41:] == 0.0)
    extend_chosen_rows(batch, np.array([1]))
    u = batch.unrolled(0)
    assert np.all(u.idm[1, 41:, 0] > u.idm[1, 40, 0]) and np.all(u.idm[0, 41:] == 0.0)


def test_lateral_offset_moves_vertices_to_the_left_of_the_heading():
    # parallel_discrete_path: x + cos(h + pi/2) d, y + sin(h + pi/2) d; +1 m is left.
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, np.pi / 2]])
    left = offset_poses(poses, 1.0)
    np.testing.assert_allclose(left, [[0.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, np.pi / 2]], atol=1e-12)
    right = offset_poses(poses, -1.0)
    np.testing.assert_allclose(right[:, :2], [[0.0, -1.0], [1.0, -1.0], [2.0, 1.0]], atol=1e-12)


def test_path_interpolation_clips_and_unwraps_headings():
    # Headings 3.1 -> -3.1 (across pi) unwrap to 3.1 -> 3.1832; halfway is pi (wrapped to +-pi).
    path = make_path(np.array([[0.0, 0.0, 3.1], [-1.0, 0.0, -3.1]]))
    out = interpolate_poses(path, np.array([-5.0, 0.5, 99.0]))
    np.testing.assert_allclose(out[0, :2], [-1e-5, 0.0], atol=1e-12)  # clipped to 1e-5
    assert abs(abs(out[1, 2]) - np.pi) < 1e-12
    np.testing.assert_allclose(out[2], [-1.0, 0.0, -3.1], atol=1e-12)
