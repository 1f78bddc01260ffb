"""SF-WM and autoencoder shapes, presets, rollout step counts, paper-scale parameter count on the meta device."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamerad_models import autoencoder, world_model
from dreamerad_models.world_model import WorldModel


def _parameters(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def test_velocity_has_the_latent_shape():
    cfg = world_model.tiny()
    model = WorldModel(cfg)
    b, p, n, c = 3, cfg.history_frames, cfg.latent_tokens, cfg.latent_channels
    cond = model.condition(torch.randn(b, p, n, c), torch.randn(b, p, 3))
    assert cond.shape == (b, n + 3, cfg.width)
    v = model.velocity(torch.randn(b, n, c), torch.rand(b), torch.full((b,), 0.5), cond)
    assert v.shape == (b, n, c)


@pytest.mark.parametrize("steps", [1, 2, 4, 8])
def test_rollout_predicts_eight_frames_for_every_step_count(steps):
    cfg = world_model.tiny()
    model = WorldModel(cfg)
    history = torch.randn(2, cfg.history_frames, cfg.latent_tokens, cfg.latent_channels)
    actions = torch.randn(2, cfg.history_frames + cfg.rollout_frames - 1, 3)
    out = model.rollout(history, actions, steps=steps, generator=torch.Generator().manual_seed(0))
    assert out.shape == (2, 8, cfg.latent_tokens, cfg.latent_channels)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("steps", [3, 16])
def test_rollout_rejects_step_counts_off_the_grid(steps):
    cfg = world_model.tiny()
    model = WorldModel(cfg)
    with pytest.raises(ValueError, match="steps must be one of"):
        model.rollout(torch.zeros(1, 4, 64, 8), torch.zeros(1, 11, 3), steps=steps)


def test_condition_depends_on_the_latest_latent_and_action():
    torch.manual_seed(0)
    model = WorldModel(world_model.tiny())
    z, a = torch.randn(1, 4, 64, 8), torch.randn(1, 4, 3)
    z2, a2 = z.clone(), a.clone()
    z2[:, 3] += 1.0
    a2[:, 3] += 1.0
    base = model.condition(z, a)
    assert not torch.allclose(base, model.condition(z2, a))
    assert not torch.allclose(base, model.condition(z, a2))


@pytest.mark.parametrize("token_condition", [False, True])
def test_token_condition_feeds_the_condition_tokens_past_cross_attention(token_condition):
    """With every cross-attention silenced, phi still reads F only through the token-wise path."""
    torch.manual_seed(0)
    cfg = world_model.tiny()
    net = world_model.VelocityNet(world_model.WorldModelConfig(token_condition=token_condition))
    with torch.no_grad():
        for block in net.blocks:
            block.cross_attn.out.weight.zero_()
            block.cross_attn.out.bias.zero_()
        torch.nn.init.normal_(net.out.weight)  # the zero-initialised head would hide every input
    x_t, t, d = torch.randn(2, cfg.latent_tokens, cfg.latent_channels), torch.rand(2), torch.full((2,), 0.25)
    cond = torch.randn(2, cfg.latent_tokens + 3, cfg.width)
    other = cond.clone()
    other[:, 0] += 1.0  # latent token 0 of the condition
    changed = not torch.allclose(net(x_t, t, d, cond), net(x_t, t, d, other))
    assert changed == token_condition


def test_last_frame_only_block_equals_the_full_blocks_last_frame():
    # The condition encoder's last block computes only frame P-1: with causal time attention that frame attends to
    # every frame, and space attention and MLP are per frame, so it must equal the full computation's last frame.
    torch.manual_seed(0)
    cfg = world_model.tiny()
    block = world_model.SpaceTimeBlock(cfg)
    e = torch.randn(2, cfg.history_frames, cfg.latent_tokens + 3, cfg.width)
    full = block(e)
    last = block(e, last_only=True)
    assert last.shape == (2, 1, cfg.latent_tokens + 3, cfg.width)
    torch.testing.assert_close(last[:, 0], full[:, -1], rtol=1e-5, atol=1e-5)
    # Earlier frames do reach the last one (through time attention).
    e2 = e.clone()
    e2[:, 0] += 1.0
    assert not torch.allclose(block(e2, last_only=True), last)


def test_paper_preset_parameter_count_on_meta_device():
    cfg = world_model.paper()
    assert (cfg.latent_tokens, cfg.latent_channels, cfg.width) == (512, 32, 2048)
    with torch.device("meta"):
        model = WorldModel(cfg)
    assert _parameters(model) == 1_946_337_312
    assert next(model.parameters()).device.type == "meta"


def test_every_world_model_preset_builds_on_meta_device():
    for name, factory in world_model.PRESETS.items():
        with torch.device("meta"):
            assert _parameters(WorldModel(factory())) > 0, name


@pytest.mark.parametrize("name", sorted(autoencoder.PRESETS))
def test_autoencoder_tokens_match_the_world_model_preset(name):
    cfg = autoencoder.PRESETS[name]()
    wm = world_model.PRESETS[name]()
    model = autoencoder.Autoencoder(cfg)
    raster = (torch.rand(2, 6, 64, 64) > 0.8).to(torch.uint8) * 255
    tokens = model.encode(raster)
    assert tokens.shape == (2, wm.latent_tokens, wm.latent_channels)
    assert model.decode(tokens).shape == (2, 6, 64, 64)
    assert autoencoder.config_from_dict(autoencoder.config_to_dict(cfg)) == cfg


def test_rollout_step_input_replaces_the_step_size_the_network_is_told():
    torch.manual_seed(0)
    model = WorldModel(world_model.tiny())
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))  # leave the zero init so that d reaches the output
    history, actions = torch.randn(1, 4, 64, 8), torch.randn(1, 11, 3)

    def run(steps, step_input=None):
        return model.rollout(history, actions, steps, torch.Generator().manual_seed(1), step_input=step_input)

    torch.testing.assert_close(run(4, 0.25), run(4))
    assert not torch.allclose(run(1, 1 / 8), run(1))


def test_reconstruction_loss_weighs_occupied_pixels():
    raster = torch.zeros(1, 6, 2, 2, dtype=torch.uint8)
    raster[0, 4, 0, 0] = 255  # one occupied pixel of 24
    logits = torch.zeros(1, 6, 2, 2)  # every pixel costs log 2
    log2 = torch.log(torch.tensor(2.0))
    torch.testing.assert_close(autoencoder.reconstruction_loss(logits, raster), log2)
    torch.testing.assert_close(autoencoder.reconstruction_loss(logits, raster, 5.0), log2 * (23 + 5) / 24)


def test_preset_of_a_checkpoint_predating_token_condition_and_of_a_token_condition_model():
    from dreamerad_models.imagination import world_model_preset

    old = world_model.config_to_dict(world_model.tiny())
    del old["token_condition"]  # a checkpoint written before the field existed
    assert world_model_preset(old) == "tiny"
    with_tokens = world_model.config_to_dict(world_model.WorldModelConfig(token_condition=True))
    assert world_model_preset(with_tokens) == "tiny"
    wider = world_model.config_to_dict(world_model.WorldModelConfig(width=128))
    assert world_model_preset(wider) is None


def test_residual_target_generates_the_change_from_the_last_history_frame():
    # Same weights with and without residual_target: the residual model's loss on (history, target) is the plain
    # model's loss on (history, target - z_last), and its rollout is z_last + the plain model's output.
    from dreamerad_models.train_world_model import ShortcutObjective

    cfg = world_model.tiny()
    torch.manual_seed(0)
    plain = WorldModel(cfg)
    residual = WorldModel(dataclasses.replace(cfg, residual_target=True))
    residual.load_state_dict(plain.state_dict())
    b, p, n, c = 3, cfg.history_frames, cfg.latent_tokens, cfg.latent_channels
    history, actions, target = torch.randn(b, p, n, c), torch.randn(b, p, 3), torch.randn(b, n, c)
    loss_residual = ShortcutObjective(residual)(history, actions, target, 1.0, torch.Generator().manual_seed(4))
    loss_plain = ShortcutObjective(plain)(history, actions, target - history[:, -1], 1.0, torch.Generator().manual_seed(4))
    assert torch.equal(loss_residual, loss_plain)
    acts = torch.randn(b, p, 3)  # one future frame
    out_residual = residual.rollout(history, acts, steps=2, generator=torch.Generator().manual_seed(5))
    out_plain = plain.rollout(history, acts, steps=2, generator=torch.Generator().manual_seed(5))
    assert torch.allclose(out_residual[:, 0], history[:, -1] + out_plain[:, 0])
    assert not torch.allclose(out_residual, out_plain)
