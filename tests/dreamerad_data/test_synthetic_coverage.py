"""The synthetic set exercises every metric: 200 scenes scored with eval.pdm (human + perturbed trajectories)."""

from __future__ import annotations

import collections

import numpy as np
import pytest

from dreamerad_data.synthetic import generate_scenes
from eval.pdm.metrics import ScorerConfig, prepare_scene, score_states
from eval.pdm.simulate import simulate

NUM_SCENES = 200
MIN_COUNT = 20
#: Allowed values of each sub-score (EP: 'mid' = strictly between 0 and 1).
ALLOWED = {
    "no_at_fault_collisions": (0.0, 0.5, 1.0),
    "driving_direction_compliance": (0.0, 0.5, 1.0),
    "drivable_area_compliance": (0.0, 1.0),
    "traffic_light_compliance": (0.0, 1.0),
    "time_to_collision_within_bound": (0.0, 1.0),
    "lane_keeping": (0.0, 1.0),
    "history_comfort": (0.0, 1.0),
    "ego_progress": ("mid", 1.0),
}
HUMAN_FILTERED = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "time_to_collision_within_bound",
    "lane_keeping",
)


def perturbations(human: np.ndarray, speed_mps: float, lane_width_m: float = 3.5) -> np.ndarray:
    """[8, 8, 3] ego-frame trajectories: the human, lateral moves left by 1 and 2 lanes and right off the road,
    faster and slower copies, a zigzag and a constant-acceleration run straight ahead (ignores lights and leads)."""
    t = np.arange(1, 9) * 0.5
    ramp = np.clip(t / 2.0, 0.0, 1.0)
    out = [human.copy()]
    for dy in (lane_width_m, 2.0 * lane_width_m, -2.5 * lane_width_m):
        p = human.copy()
        p[:, 1] += dy * ramp
        out.append(p)
    fast = human.copy()
    fast[:, 0] *= 1.6
    zigzag = human.copy()
    zigzag[:, 1] += 1.2 * np.sin(3.0 * t)
    run = np.zeros_like(human)
    run[:, 0] = speed_mps * t + t * t
    slow = human.copy()
    slow[:, 0] *= 0.5
    return np.stack(out + [fast, zigzag, run, slow])


@pytest.fixture(scope="module")
def scored():
    config = ScorerConfig()
    counts = {name: collections.Counter() for name in ALLOWED}
    human_zero, human_pass = 0, 0
    for scene in generate_scenes(1, 0, NUM_SCENES, "train"):
        inp = scene.inputs
        poses = perturbations(inp.human_future, float(inp.initial_state[3]))
        states = simulate(inp.initial_state, inp.time_us, poses, 0.5, inp.vehicle)
        result = score_states(prepare_scene(inp, config), states, config, pairwise=True)
        for name in ALLOWED:
            for value in getattr(result, name)[1:, -1].tolist():
                counts[name]["mid" if name == "ego_progress" and 0.0 < value < 1.0 else value] += 1
        # the human filter: the human scored alone, without history (NavSim)
        alone = score_states(prepare_scene(inp, config, with_history=False), states[:1], config)
        human = {name: float(getattr(alone, name)[0, -1]) for name in HUMAN_FILTERED}
        human_zero += any(v == 0.0 for v in human.values())
        human_pass += all(human[name] == 1.0 for name in HUMAN_FILTERED[:4])
    return counts, human_zero / NUM_SCENES, human_pass / NUM_SCENES


def test_every_metric_takes_each_allowed_value_often(scored):
    counts, _, _ = scored
    for name, values in ALLOWED.items():
        for value in values:
            assert counts[name][value] >= MIN_COUNT, (name, value, dict(counts[name]))


def test_the_human_filter_matters_in_at_least_five_percent_of_scenes(scored):
    _, zero_rate, _ = scored
    assert zero_rate >= 0.05, zero_rate


def test_the_human_mostly_passes_the_multiplicative_metrics(scored):
    _, _, pass_rate = scored
    assert pass_rate >= 0.90, pass_rate
