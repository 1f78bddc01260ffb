"""The trajectory policy: shapes, the constant-velocity prior at initialisation, input errors, presets, and the
composition of frame actions into ego-frame poses (the vocabulary's frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dreamerad_data.latents.frames import frame_actions, frame_poses
from dreamerad_data.synthetic import SynthConfig, generate_group
from dreamerad_models.policy import PRESETS, Policy, config_from_dict, config_to_dict
from dreamerad_models.train_policy import compose_actions


def _inputs(batch: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    cfg = PRESETS["tiny"]()
    history = torch.randn(batch, 4, cfg.latent_tokens, cfg.latent_channels, generator=torch.Generator().manual_seed(0))
    ego = torch.zeros(batch, 3, 3)
    ego[:, :, 0] = torch.tensor([2.0, 3.0])[:batch, None]  # 2 m and 3 m per 0.5 s, straight
    return history, ego


def test_fresh_policy_is_the_constant_velocity_prior():
    torch.manual_seed(0)
    history, ego = _inputs()
    tau = Policy(PRESETS["tiny"]())(history, ego)
    assert tau.shape == (2, 8, 3)
    # Zero-initialised head: x_t = t * |(dx, dy)| of frame -1, y = heading = 0.
    expected = torch.zeros(2, 8, 3)
    expected[0, :, 0] = 2.0 * torch.arange(1, 9)
    expected[1, :, 0] = 3.0 * torch.arange(1, 9)
    torch.testing.assert_close(tau, expected)


def test_policy_output_depends_on_the_latents_once_trained_a_step():
    torch.manual_seed(0)
    history, ego = _inputs()
    policy = Policy(PRESETS["tiny"]())
    optimiser = torch.optim.SGD(policy.parameters(), lr=0.1)
    target = torch.ones(2, 8, 3)
    for _ in range(2):
        optimiser.zero_grad()
        (policy(history, ego) - target).abs().mean().backward()
        optimiser.step()
    other = history.clone()
    other[0] += 1.0
    assert not torch.allclose(policy(history, ego)[0], policy(other, ego)[0])


def test_wrong_input_shapes_name_the_argument():
    policy = Policy(PRESETS["tiny"]())
    history, ego = _inputs()
    with pytest.raises(ValueError, match=r"history: expected \[B, 4, 64, 8\], got \[2, 4, 64, 9\]"):
        policy(torch.zeros(2, 4, 64, 9), ego)
    with pytest.raises(ValueError, match=r"ego: expected \[2, 3, 3\]"):
        policy(history, torch.zeros(2, 4, 3))


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_validate_and_round_trip(name):
    config = PRESETS[name]()
    config.validate()
    assert config_from_dict(config_to_dict(config)) == config


def test_composing_a_left_turn_by_hand():
    # 1 m forward then a quarter turn left, four times: a 1 m square back to the start.
    actions = np.tile([1.0, 0.0, math.pi / 2], (4, 1))
    poses = compose_actions(actions)
    np.testing.assert_allclose(poses[:, :2], [[1, 0], [1, 1], [0, 1], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(poses[:, 2], [math.pi / 2, math.pi, 1.5 * math.pi, 2 * math.pi])


def test_composed_human_clip_actions_are_the_human_future_in_the_vocabulary_frame():
    # Actions of frames 0..7 (as the latent shards store them) composed from the planning frame give back the
    # scene's 8 ego-frame human poses, i.e. the frame of the vocabulary and of submissions.
    for scene in generate_group(0, 3, "train", SynthConfig(), 0):
        actions = frame_actions(frame_poses(scene.inputs))
        poses = compose_actions(actions[3:11].astype(np.float32))
        human = np.asarray(scene.inputs.human_future, dtype=np.float64)
        np.testing.assert_allclose(poses[:, :2], human[:, :2], atol=1e-3)
        np.testing.assert_allclose(np.angle(np.exp(1j * (poses[:, 2] - human[:, 2]))), 0.0, atol=1e-5)
