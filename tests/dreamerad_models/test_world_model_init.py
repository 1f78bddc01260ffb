"""Fine-tuning from a checkpoint (``init``): the paper's shortcut stage started from a trained flow-matching model."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from click.testing import CliRunner

from dreamerad_models.commands import train as train_command
from dreamerad_models.train_world_model import WorldModelTrainConfig, load_world_model, train_world_model
from dreamerad_models.world_model import tiny

COMMON = dict(batch_size=8, seed=2, threads=1, device="cpu")


@pytest.fixture(scope="module")
def base(drifting_latents, tmp_path_factory):
    """A flow-matching run of 6 steps: the starting point of the fine-tuning runs."""
    path = tmp_path_factory.mktemp("init") / "fm.pt"
    train_world_model(drifting_latents, path, "tiny", WorldModelTrainConfig(flow_steps=6, shortcut_steps=0,
                                                                            learning_rate=1e-3, **COMMON))
    return path


def _weights(model: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in model.parameters()]


def test_init_starts_from_the_checkpoint_weights(drifting_latents, base, tmp_path):
    # At learning rate 0 AdamW changes nothing (its weight decay is scaled by the learning rate), so the trained
    # model is the model the run started from.
    frozen = WorldModelTrainConfig(flow_steps=0, shortcut_steps=1, learning_rate=0.0, **COMMON)
    tuned = train_world_model(drifting_latents, tmp_path / "ft.pt", "tiny", dataclasses.replace(frozen, init=str(base)))
    fresh = train_world_model(drifting_latents, tmp_path / "fresh.pt", "tiny", frozen)
    start, _ = load_world_model(base)
    assert all(torch.equal(a, b) for a, b in zip(_weights(tuned.model), _weights(start)))
    assert any(not torch.equal(a, b) for a, b in zip(_weights(fresh.model), _weights(start)))


def test_shortcut_stage_from_a_trained_model_starts_at_its_loss(drifting_latents, base, tmp_path):
    # The same first batch and noise: a fine-tuned run's first loss is that of the trained weights, which fit the
    # drifting clips better than a fresh initialisation does.
    config = WorldModelTrainConfig(flow_steps=1, shortcut_steps=3, learning_rate=1e-3, **COMMON)
    tuned = train_world_model(drifting_latents, tmp_path / "ft.pt", "tiny", dataclasses.replace(config, init=str(base)))
    fresh = train_world_model(drifting_latents, tmp_path / "fresh.pt", "tiny", config)
    assert tuned.losses[0] < fresh.losses[0]
    _, recorded = load_world_model(tuned.checkpoint)
    assert recorded["init"] == str(base)


def test_init_of_another_model_names_the_checkpoint_and_the_fields(drifting_latents, base, tmp_path):
    other = dataclasses.replace(tiny(), token_condition=True)
    config = WorldModelTrainConfig(flow_steps=1, shortcut_steps=0, init=str(base), **COMMON)
    with pytest.raises(ValueError, match=rf"--init {base}: .*token_condition \(False there, True here\)"):
        train_world_model(drifting_latents, tmp_path / "x.pt", "tiny", config, other)


def test_cli_init_takes_the_model_from_the_checkpoint(drifting_latents, tmp_path):
    runner = CliRunner()
    args = ["world-model", "--latents", str(drifting_latents), "--device", "cpu"]
    done = runner.invoke(train_command, args + ["--out", str(tmp_path / "fm.pt"), "--flow-steps", "2",
                                                "--shortcut-steps", "0", "--residual-target", "--k-max", "8"])
    assert done.exit_code == 0, done.output
    done = runner.invoke(train_command, args + ["--out", str(tmp_path / "sf.pt"), "--init", str(tmp_path / "fm.pt"),
                                                "--flow-steps", "0", "--shortcut-steps", "2"])
    assert done.exit_code == 0 and "0 flow matching + 2 shortcut forcing" in done.output, done.output
    model, recorded = load_world_model(tmp_path / "sf.pt")
    assert model.config.residual_target and model.config.max_steps == 8 and recorded["init"] == str(tmp_path / "fm.pt")
    done = runner.invoke(train_command, args + ["--out", str(tmp_path / "x.pt"), "--init", str(tmp_path / "fm.pt"),
                                                "--preset", "tiny", "--token-condition"])
    assert done.exit_code == 2 and "drop --preset, --token-condition" in done.output, done.output
