"""End to end from scene shards: autoencoder -> latent shards -> a few SF-WM steps that lower the loss."""

from __future__ import annotations

import pytest
import torch
from click.testing import CliRunner

from dreamerad_data.commands.scenes import synth
from dreamerad_data.latents import read_latent_clips
from dreamerad_models.commands import latents, train
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_world_model import WorldModelTrainConfig, load_world_model, train_world_model


@pytest.fixture(scope="module")
def latent_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("wm")
    synth(4, 0, "train", root / "scenes", shard_size=2, progress=False)
    run = train_autoencoder(root / "scenes", root / "ae.pt", "tiny", AutoencoderTrainConfig(steps=10, batch_size=8))
    assert run.losses[-1] < run.losses[0]
    rows = encode_latents(root / "scenes", root / "ae.pt", root / "latents", shard_size=20)
    assert rows == 4 * 12
    return root / "latents"


def _mean(values) -> float:
    return sum(values) / len(values)


def test_latents_from_scenes_have_the_tiny_shape(latent_dir):
    clips = list(read_latent_clips(latent_dir))
    assert len(clips) == 4 and clips[0].latents.shape == (12, 64, 8)


def test_a_few_steps_lower_the_loss_and_the_checkpoint_carries_configs(latent_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=10, shortcut_steps=20, batch_size=16, learning_rate=1e-3, seed=3)
    run = train_world_model(latent_dir, tmp_path / "wm.pt", "tiny", config)
    assert _mean(run.losses[-5:]) < 0.8 * _mean(run.losses[:5])
    state = torch.load(run.checkpoint, weights_only=True)
    assert state["model_config"]["latent_tokens"] == 64 and state["train_config"]["seed"] == 3
    model, train_config = load_world_model(run.checkpoint)
    assert (train_config["flow_steps"], train_config["shortcut_steps"]) == (10, 20)
    assert run.stages == ("flow",) * 10 + ("shortcut",) * 20
    clip = next(read_latent_clips(latent_dir))
    history = torch.from_numpy(clip.latents[None, :4].astype("float32"))
    actions = torch.from_numpy(clip.actions[None, :11])
    assert model.rollout(history, actions, steps=1).shape == (1, 8, 64, 8)


def test_training_is_seeded(latent_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=1, shortcut_steps=2, batch_size=4, seed=7)
    first = train_world_model(latent_dir, tmp_path / "a.pt", "tiny", config)
    second = train_world_model(latent_dir, tmp_path / "b.pt", "tiny", config)
    assert first.losses == second.losses


def test_preset_of_another_latent_shape_names_the_flag(latent_dir, tmp_path):
    with pytest.raises(ValueError, match=r"--preset expects latents \[L, C\] = \[64, 16\]"):
        train_world_model(latent_dir, tmp_path / "wm.pt", "base", WorldModelTrainConfig(flow_steps=1, shortcut_steps=0))


def test_cli_trains_and_encodes(latent_dir, tmp_path):
    scenes = latent_dir.parent / "scenes"
    runner = CliRunner()
    done = runner.invoke(train, ["autoencoder", "--scenes", str(scenes), "--out", str(tmp_path / "ae.pt"), "--steps", "2", "--batch-size", "4"])
    assert done.exit_code == 0, done.output
    done = runner.invoke(latents, ["--scenes", str(scenes), "--autoencoder", str(tmp_path / "ae.pt"), "--out", str(tmp_path / "l")])
    assert done.exit_code == 0 and "48 latent rows" in done.output, done.output
    done = runner.invoke(train, ["world-model", "--latents", str(tmp_path / "l"), "--out", str(tmp_path / "wm.pt"), "--flow-steps", "1",
                                   "--shortcut-steps", "1"])
    assert done.exit_code == 0 and "over 2 steps" in done.output, done.output


def test_cli_token_condition_reaches_the_checkpoint(latent_dir, tmp_path):
    from dreamerad_models.imagination import load_frozen_world_model

    done = CliRunner().invoke(train, ["world-model", "--latents", str(latent_dir), "--out", str(tmp_path / "wm.pt"),
                                      "--flow-steps", "1", "--shortcut-steps", "0", "--token-condition"])
    assert done.exit_code == 0, done.output
    frozen = load_frozen_world_model(tmp_path / "wm.pt", preset="tiny")
    assert frozen.model.config.token_condition and frozen.model.velocity_net.cond_in is not None


def test_cli_residual_target_reaches_the_checkpoint_and_keeps_the_preset(latent_dir, tmp_path):
    from dreamerad_models.imagination import load_frozen_world_model

    done = CliRunner().invoke(train, ["world-model", "--latents", str(latent_dir), "--out", str(tmp_path / "wm.pt"),
                                      "--flow-steps", "1", "--shortcut-steps", "0", "--residual-target"])
    assert done.exit_code == 0, done.output
    frozen = load_frozen_world_model(tmp_path / "wm.pt", preset="tiny")
    assert frozen.model.config.residual_target and frozen.preset == "tiny"
