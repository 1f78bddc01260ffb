"""``plan_many``: many scenes' IDM unrolling, simulation and extension in one batch give ``plan``'s plans.

The IDM arrays, the trajectory, the choice and every metric are equal bit for bit. The simulator's profile fits go
through BLAS / LAPACK, whose kernels may round the last bit differently for another number of columns, so the
simulated states are compared to 1e-9 (on the dev file they are equal too).
"""

import dataclasses
import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from eval.pdm.closed import plan, plan_many
from eval.pdm.closed.golden import record_to_inputs
from eval.pdm.closed.golden_check import check_closed_records
from eval.pdm.inputs import InputError, LaneGraph, VehicleParameters
from eval.pdm.simulate import simulate_states

GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"
needs_golden = pytest.mark.skipif(not GOLDEN.exists(), reason="PDM-Closed golden file not present")
#: Scenes of the dev file in the batch tests: some with objects ahead, route corrections and ties, all cheap.
NUM_SCENES = 12


@pytest.fixture(scope="module")
def scenes():
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        records = [json.loads(line) for line in handle if line.strip()]
    return [record_to_inputs(r) for r in records[:NUM_SCENES]]


def _assert_same_plan(a, b):
    """Every array of two ``ClosedPlan``s equal bit for bit."""
    assert a.token == b.token
    assert a.chosen == b.chosen
    for name in ("poses", "idm", "lead", "lateral_idx", "longitudinal_idx", "targets_mps"):
        assert np.array_equal(getattr(a.unrolled, name), getattr(b.unrolled, name)), name
    np.testing.assert_allclose(a.simulated_states, b.simulated_states, rtol=0.0, atol=1e-9)
    assert np.array_equal(a.scores.metrics_array(), b.scores.metrics_array())
    assert np.array_equal(a.scores.pdm_score, b.scores.pdm_score)
    assert np.array_equal(a.trajectory.states, b.trajectory.states)
    assert np.array_equal(a.trajectory.time_us, b.trajectory.time_us)
    assert np.array_equal(a.centerline, b.centerline)
    assert a.route_lane_ids.tolist() == b.route_lane_ids.tolist()


@needs_golden
@pytest.mark.parametrize("batch_size", [1, 5, NUM_SCENES])
def test_plan_many_equals_plan_scene_by_scene(scenes, batch_size):
    alone = [plan(s) for s in scenes]
    batched = list(plan_many(scenes, batch_size=batch_size))
    assert len(batched) == len(scenes)
    # Rows of one batch must not leak into each other: objects ahead in one scene, leader buffers per path.
    assert any(np.any(p.unrolled.lead[:, :, 1] != 0.0) for p in alone), "no scene follows a moving leader"
    for a, b in zip(alone, batched):
        _assert_same_plan(a, b)


@needs_golden
def test_scenes_with_another_vehicle_are_planned_with_their_own(scenes):
    # A longer, wider ego in every other scene: the batch splits by vehicle and keeps the input order.
    truck = VehicleParameters(width_m=2.6, front_length_m=5.5, rear_length_m=1.5, wheel_base_m=4.2,
                              vehicle_name="truck")
    mixed = [dataclasses.replace(s, vehicle=truck) if k % 2 else s for k, s in enumerate(scenes[:6])]
    batched = list(plan_many(mixed, batch_size=6))
    assert [p.token for p in batched] == [s.token for s in mixed]
    for scene, closed in zip(mixed, batched):
        _assert_same_plan(plan(scene), closed)
    # The vehicle matters (else this test could not fail): the truck's leader rear length is its half length.
    assert not np.array_equal(plan(mixed[1]).unrolled.lead, plan(scenes[1]).unrolled.lead)


@needs_golden
def test_a_bad_scene_in_a_batch_is_named(scenes):
    bad = dataclasses.replace(scenes[2], lanes=LaneGraph.empty())
    with pytest.raises(InputError, match=bad.token):
        list(plan_many([scenes[0], scenes[1], bad, scenes[3]], batch_size=4))


def test_batch_size_must_be_positive():
    with pytest.raises(ValueError, match="batch_size"):
        list(plan_many([], batch_size=0))


@needs_golden
def test_golden_check_batch_reports_each_scene(scenes):
    with gzip.open(GOLDEN, "rt", encoding="utf-8") as handle:
        records = [json.loads(line) for _, line in zip(range(4), handle)]
    tampered = json.loads(json.dumps(records[1]))
    tampered["outputs"]["chosen_proposal_index"] = (tampered["outputs"]["chosen_proposal_index"] + 1) % 15
    reports = check_closed_records([records[0], tampered, records[2]])
    assert [r.scene for r in reports] == [records[0]["scene_id"], records[1]["scene_id"], records[2]["scene_id"]]
    assert [bool(r.mismatches) for r in reports] == [False, True, False]


def test_simulator_takes_one_initial_state_per_proposal():
    rng = np.random.default_rng(3)
    num_p = 4
    initial = np.zeros((num_p, 11))
    initial[:, :2] = rng.normal(0.0, 5.0, (num_p, 2))
    initial[:, 2] = rng.uniform(-np.pi, np.pi, num_p)
    initial[:, 3] = rng.uniform(0.0, 10.0, num_p)
    steps = np.arange(41)[None, :] * 0.1
    proposals = np.zeros((num_p, 41, 11))
    proposals[:, :, 0] = initial[:, :1] + np.cos(initial[:, 2:3]) * initial[:, 3:4] * steps
    proposals[:, :, 1] = initial[:, 1:2] + np.sin(initial[:, 2:3]) * initial[:, 3:4] * steps
    proposals[:, :, 2] = initial[:, 2:3] + 0.05 * steps
    together = simulate_states(initial, proposals)
    for k in range(num_p):
        alone = simulate_states(initial[k], proposals[k : k + 1])
        np.testing.assert_allclose(together[k], alone[0], rtol=0.0, atol=1e-12)  # BLAS rounding only
    with pytest.raises(InputError, match="initial_state"):
        simulate_states(initial[:2], proposals)
