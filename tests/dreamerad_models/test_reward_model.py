"""AD-RM model: shapes, autoregressive causality, parameter count of the paper preset, the weighted soft BCE loss."""

from __future__ import annotations

import math

import pytest
import torch

from dreamerad_models import world_model
from dreamerad_models.reward_model import PRESETS, RewardModel, RewardModelConfig
from dreamerad_models.train_reward_model import RewardTrainConfig, reward_loss

torch.set_num_threads(1)


def _inputs(config: RewardModelConfig, batch: int = 3, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    shape = (config.latent_tokens, config.latent_channels)
    return (torch.randn(batch, 4, *shape, generator=g), torch.randn(batch, 8, *shape, generator=g),
            10 * torch.randn(batch, 8, 3, generator=g))


def test_forward_gives_one_logit_per_step_and_dimension():
    torch.manual_seed(0)
    model = RewardModel(PRESETS["tiny"]())
    logits = model(*_inputs(model.config, batch=5))
    assert logits.shape == (5, 8, 8) and torch.isfinite(logits).all()


@pytest.mark.parametrize("argument,index", [("history", 0), ("imagined", 1), ("poses", 2)])
def test_wrong_input_shape_names_the_argument(argument, index):
    model = RewardModel(PRESETS["tiny"]())
    inputs = list(_inputs(model.config))
    inputs[index] = inputs[index][:, :-1]
    with pytest.raises(ValueError, match=f"RewardModel {argument}: shape"):
        model(*inputs)


@pytest.mark.parametrize("t", range(1, 8))
def test_step_t_ignores_imagined_frames_and_poses_after_t(t):
    torch.manual_seed(1)
    model = RewardModel(PRESETS["tiny"]())
    history, imagined, poses = _inputs(model.config, seed=t)
    before = model(history, imagined, poses)
    # Frames t + 1 .. 8 are imagined[:, t:] and poses[:, t:] (index k holds frame k + 1).
    imagined2, poses2 = imagined.clone(), poses.clone()
    imagined2[:, t:] += torch.randn_like(imagined2[:, t:])
    poses2[:, t:] += 5.0
    after = model(history, imagined2, poses2)
    torch.testing.assert_close(after[:, :t], before[:, :t], rtol=0, atol=1e-6)
    assert (after[:, t:] - before[:, t:]).abs().max() > 1e-4  # later steps do see the change


def test_history_frames_reach_every_step():
    torch.manual_seed(2)
    model = RewardModel(PRESETS["tiny"]())
    history, imagined, poses = _inputs(model.config)
    before = model(history, imagined, poses)
    after = model(history + 1.0, imagined, poses)
    assert ((after - before).abs().amax(dim=(0, 2)) > 1e-4).all()


def test_presets_fit_the_world_model_presets_of_the_same_name():
    assert PRESETS.keys() == world_model.PRESETS.keys()
    for name in PRESETS:
        rm, wm = PRESETS[name](), world_model.PRESETS[name]()
        assert (rm.latent_tokens, rm.latent_channels) == (wm.latent_tokens, wm.latent_channels)
    assert PRESETS["paper"]().latent_tokens == 512 and PRESETS["paper"]().compressed_tokens == 32


def _expected_parameters(L: int, C: int, D: int, compressed: int, layers: int, hidden: int) -> int:
    """Hand count of the architecture of ``reward_model.py`` (docstring steps 1-4)."""
    linear = lambda i, o: i * o + o
    norm = 2 * D
    attention = linear(D, D) + linear(D, 2 * D) + linear(D, D)
    mlp = linear(D, hidden) + linear(hidden, D)
    block = norm + attention + norm + mlp
    history = linear(C, D) + linear(D, D) + L * D + 12 * D + compressed * D + norm + block
    queries = 8 * D + linear(8 * 3, D) + linear(D, D) + 8 * D
    head = norm + linear(D, D) + linear(D, 1)
    return history + norm + queries + layers * block + head


def test_paper_preset_parameter_count_on_the_meta_device():
    config = PRESETS["paper"]()
    with torch.device("meta"):
        model = RewardModel(config)
    count = sum(p.numel() for p in model.parameters())
    assert count == _expected_parameters(512, 32, 1024, 32, 4, 4096)
    assert 60e6 < count < 70e6


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="width 30 is not divisible by heads 4"):
        RewardModel(RewardModelConfig(width=30))
    with pytest.raises(ValueError, match="compressed_tokens must be >= 1"):
        RewardModel(RewardModelConfig(compressed_tokens=0))
    with pytest.raises(ValueError, match="step_weights needs 8 finite values"):
        RewardTrainConfig(step_weights=(1.0,) * 7).validate()


def test_loss_matches_hand_computed_binary_cross_entropy():
    ones_k, ones_t = torch.ones(8), torch.ones(8)
    # logit 0 -> BCE log 2 whatever the target; summed over 8 dimensions, averaged over steps and batch.
    labels = torch.rand(2, 8, 8, generator=torch.Generator().manual_seed(0))
    assert reward_loss(torch.zeros(2, 8, 8), labels, ones_k, ones_t).item() == pytest.approx(8 * math.log(2))
    # Soft target 0.5 at p = 0.75: -(0.5 log 0.75 + 0.5 log 0.25).
    logits = torch.full((1, 8, 8), math.log(3.0))
    expected = -(0.5 * math.log(0.75) + 0.5 * math.log(0.25))
    assert reward_loss(logits, torch.full((1, 8, 8), 0.5), ones_k, ones_t).item() == pytest.approx(8 * expected, rel=1e-6)
    # w_k picks dimensions, gamma(t) weights steps: only dim 0 (w = 2) at step 8 (gamma = 4) -> 2 * 4 / 8 log 2.
    w, gamma = torch.zeros(8), torch.zeros(8)
    w[0], gamma[7] = 2.0, 4.0
    assert reward_loss(torch.zeros(1, 8, 8), labels[:1], w, gamma).item() == pytest.approx(math.log(2))
