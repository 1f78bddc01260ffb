"""The paper's two stages (flow matching, then shortcut forcing), the bootstrap fraction and the EMA teacher."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dreamerad_models.commands import train as train_command
from dreamerad_models.ema import ema_copy, ema_update
from dreamerad_models.shortcut import sample_step_and_time, shortcut_targets
from dreamerad_models.train_world_model import (
    WorldModelTrainConfig,
    bootstrap_fraction_at,
    load_world_model,
    stage_at,
    train_world_model,
)



@pytest.fixture(scope="module")
def latent_dir(drifting_latents):
    return drifting_latents


def test_stage_one_is_flow_matching_then_stage_two_shortcut_forcing():
    train = WorldModelTrainConfig(flow_steps=3, shortcut_steps=2, bootstrap_fraction=0.5)
    assert [stage_at(s, train) for s in range(5)] == ["flow"] * 3 + ["shortcut"] * 2
    assert [bootstrap_fraction_at(s, train) for s in range(5)] == [0.0, 0.0, 0.0, 0.5, 0.5]
    assert WorldModelTrainConfig().bootstrap_fraction == 1.0 and WorldModelTrainConfig().ema_decay is None


def test_fraction_zero_gives_d_min_everywhere_and_never_asks_the_network():
    def velocity(x, t, d):
        raise AssertionError("stage 1 must not query the teacher")

    targets = shortcut_targets(velocity, torch.randn(128, 4), 8, torch.Generator().manual_seed(0), bootstrap_fraction=0.0)
    assert bool(targets.is_flow.all()) and bool((targets.d == 1 / 8).all())
    assert set((targets.t * 8).round().int().tolist()) == set(range(8))


def test_bootstrap_fraction_limits_the_grid_samples_to_the_head_of_the_batch():
    d, _ = sample_step_and_time(400, 8, torch.Generator().manual_seed(1), bootstrap_fraction=0.25)
    assert bool((d[100:] == 1 / 8).all())
    assert set((1 / d[:100]).round().int().tolist()) == {1, 2, 4, 8}


def test_every_d_above_d_min_uses_the_teacher_target_by_default():
    teacher_value = 7.0
    targets = shortcut_targets(lambda x, t, d: torch.full_like(x, teacher_value), torch.randn(256, 3), 4,
                               torch.Generator().manual_seed(2))
    boot = ~targets.is_flow
    assert bool(boot.any()) and bool((targets.d[boot] > 1 / 4).all())
    assert bool((targets.v_target[boot] == teacher_value).all())


@pytest.mark.parametrize("fraction", [-0.1, 1.5])
def test_bootstrap_fraction_outside_zero_one_is_refused(fraction):
    with pytest.raises(ValueError, match="bootstrap fraction must lie in"):
        sample_step_and_time(4, 8, bootstrap_fraction=fraction)


def test_ema_update_is_the_weighted_average():
    model, teacher_init = torch.nn.Linear(2, 1), torch.nn.Linear(2, 1)
    with torch.no_grad():
        model.weight.fill_(1.0)
        model.bias.fill_(2.0)
        teacher_init.weight.fill_(0.0)
        teacher_init.bias.fill_(0.0)
    teacher = ema_copy(teacher_init)
    assert not any(p.requires_grad for p in teacher.parameters())
    ema_update(teacher, model, 0.75)
    torch.testing.assert_close(teacher.weight, torch.full((1, 2), 0.25))
    torch.testing.assert_close(teacher.bias, torch.full((1,), 0.5))
    with pytest.raises(ValueError, match="EMA decay"):
        ema_update(teacher, model, 1.0)


def test_ema_teacher_changes_stage_two_only(latent_dir, tmp_path):
    base = dict(flow_steps=4, shortcut_steps=4, batch_size=8, learning_rate=1e-3, seed=1, threads=1, device="cpu")
    same = train_world_model(latent_dir, tmp_path / "a.pt", "tiny", WorldModelTrainConfig(**base))
    ema = train_world_model(latent_dir, tmp_path / "b.pt", "tiny", WorldModelTrainConfig(**base, ema_decay=0.5))
    assert same.losses[:4] == ema.losses[:4], "stage 1 has no teacher, so the EMA option cannot change it"
    assert same.losses[4:] != ema.losses[4:]


def test_flow_only_training_lowers_the_loss(latent_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=20, shortcut_steps=0, batch_size=8, learning_rate=3e-3, seed=0,
                                   threads=1, device="cpu")
    run = train_world_model(latent_dir, tmp_path / "fm.pt", "tiny", config)
    assert set(run.stages) == {"flow"}
    assert np.mean(run.losses[-5:]) < 0.7 * np.mean(run.losses[:5])


def test_cli_names_the_bad_flag(latent_dir, tmp_path):
    runner = CliRunner()
    args = ["world-model", "--latents", str(latent_dir), "--out", str(tmp_path / "w.pt"), "--flow-steps", "1",
            "--shortcut-steps", "1", "--device", "cpu"]
    done = runner.invoke(train_command, args + ["--ema-decay", "1.0"])
    assert isinstance(done.exception, ValueError) and "--ema-decay" in str(done.exception)
    done = runner.invoke(train_command, args + ["--k-max", "6"])
    assert isinstance(done.exception, ValueError) and "--k-max" in str(done.exception)
    done = runner.invoke(train_command, args + ["--k-max", "16", "--bootstrap-fraction", "0.125", "--ema-decay", "0.9"])
    assert done.exit_code == 0 and "1 flow matching + 1 shortcut forcing" in done.output, done.output
    assert torch.load(tmp_path / "w.pt", weights_only=True)["model_config"]["max_steps"] == 16


def test_ema_weights_are_saved_beside_the_trained_ones_and_load_on_request(latent_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=2, shortcut_steps=2, ema_decay=0.5)
    run = train_world_model(latent_dir, tmp_path / "ema.pt", "tiny", config)
    trained, _ = load_world_model(run.checkpoint)
    averaged, _ = load_world_model(run.checkpoint, ema=True)
    # The EMA lags the trained weights after four updates at decay 0.5, so some parameter must differ.
    assert any(not torch.equal(a, b) for a, b in zip(trained.parameters(), averaged.parameters()))
    plain = train_world_model(latent_dir, tmp_path / "plain.pt", "tiny", WorldModelTrainConfig(flow_steps=1, shortcut_steps=1))
    with pytest.raises(ValueError, match="no EMA weights"):
        load_world_model(plain.checkpoint, ema=True)
