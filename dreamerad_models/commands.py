"""``dreamerad train`` (autoencoder, world-model) and ``dreamerad latents``: thin click wrappers over the typed
functions in ``train_autoencoder`` and ``train_world_model``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from dreamerad_models import autoencoder, world_model
from dreamerad_models.commands_reward import reward_model_command
from dreamerad_models.commands_rl import grpo_command, sft_command
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model

_PATH = click.Path(path_type=Path)


@click.group("train")
def train() -> None:
    """Train the BEV autoencoder, the shortcut-forcing world model, the AD-RM reward model, the SFT policy and GRPO."""


@train.command("autoencoder")
@click.option("--scenes", type=_PATH, required=True, help="Scene shard directory.")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(autoencoder.PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=int, default=AutoencoderTrainConfig.steps, show_default=True)
@click.option("--batch-size", type=int, default=AutoencoderTrainConfig.batch_size, show_default=True)
@click.option("--lr", "learning_rate", type=float, default=AutoencoderTrainConfig.learning_rate, show_default=True)
@click.option("--m-per-px", type=float, default=AutoencoderTrainConfig.m_per_px, show_default=True, help="Raster ground resolution.")
@click.option("--positive-weight", type=float, nargs=6, default=AutoencoderTrainConfig.positive_weight, show_default=True,
              help="Loss weight of an occupied pixel per channel: drivable, lanes, route, red lights, agents, ego.")
@click.option("--seed", type=int, default=AutoencoderTrainConfig.seed, show_default=True)
def train_autoencoder_command(
    scenes: Path, out: Path, preset: str, steps: int, batch_size: int, learning_rate: float, m_per_px: float,
    positive_weight: tuple[float, ...], seed: int,
) -> None:
    """Fit the raster autoencoder to every frame of SCENES."""
    config = AutoencoderTrainConfig(steps=steps, batch_size=batch_size, learning_rate=learning_rate, m_per_px=m_per_px,
                                    positive_weight=tuple(positive_weight), seed=seed)
    run = train_autoencoder(scenes, out, preset, config)
    click.echo(f"{run.checkpoint}: loss {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps")


@train.command("world-model")
@click.option("--latents", type=_PATH, required=True, help="Latent shard directory (datasets.md, latent shards).")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(world_model.PRESETS)), default=None,
              help="Model size (default tiny); with --init, the checkpoint's model.")
@click.option("--init", "init", type=_PATH, default=None,
              help="Start from this world-model checkpoint's weights and model config, e.g. a flow-matching run "
                   "fine-tuned with --flow-steps 0 (the paper's shortcut stage alone).")
@click.option("--flow-steps", type=int, default=50, show_default=True, help="Stage 1: flow-matching steps (d = d_min).")
@click.option("--shortcut-steps", type=int, default=150, show_default=True, help="Stage 2: shortcut-forcing steps.")
@click.option("--k-max", type=int, default=None, help="K_max (largest step count); default: the preset's.")
@click.option("--batch-size", type=int, default=16, show_default=True, help="Clips per step and process.")
@click.option("--buffer-clips", type=int, default=0, show_default=True,
              help="0: every clip in host memory; N: stream the shards through a shuffle buffer of N clips.")
@click.option("--lr", "learning_rate", type=float, default=3e-4, show_default=True)
@click.option("--bootstrap-fraction", type=float, default=1.0, show_default=True,
              help="Share of each stage-2 batch drawing d from the whole grid (paper 1.0; shortcut-models 0.125).")
@click.option("--ema-decay", type=float, default=None, help="EMA teacher with this decay (default: the network itself).")
@click.option("--token-condition", is_flag=True,
              help="Also add the condition's latent tokens to the velocity network's input (docs/world_model.md).")
@click.option("--residual-target", is_flag=True,
              help="The flow generates the change from the last history frame (docs/world_model.md).")
@click.option("--bf16", is_flag=True, help="Autocast to bfloat16 on the training device.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def train_world_model_command(
    latents: Path, out: Path, preset: str | None, init: Path | None, flow_steps: int, shortcut_steps: int, k_max: int | None, batch_size: int,
    buffer_clips: int, learning_rate: float, bootstrap_fraction: float, ema_decay: float | None, token_condition: bool,
    residual_target: bool, bf16: bool,
    device: str, seed: int,
) -> None:
    """Train the shortcut-forcing world model on LATENTS (under torchrun: DDP, rank 0 saves)."""
    config = WorldModelTrainConfig(
        flow_steps=flow_steps, shortcut_steps=shortcut_steps, batch_size=batch_size, buffer_clips=buffer_clips,
        learning_rate=learning_rate, bootstrap_fraction=bootstrap_fraction, ema_decay=ema_decay, bf16=bf16, device=device, seed=seed,
        init=None if init is None else str(init),
    )
    if init is not None:
        given = [flag for flag, value in (("--preset", preset is not None), ("--k-max", k_max is not None),
                                          ("--token-condition", token_condition), ("--residual-target", residual_target))
                 if value]
        if given:
            raise click.UsageError(f"--init {init} takes the model from the checkpoint; drop {', '.join(given)}")
        model_config = None  # the trainer takes the checkpoint's
    else:
        model_config = dataclasses.replace(world_model.PRESETS[preset or "tiny"](), token_condition=token_condition,
                                           residual_target=residual_target)
        if k_max is not None:
            try:
                model_config = dataclasses.replace(model_config, max_steps=k_max)
                model_config.validate()
            except ValueError as exc:
                raise ValueError(f"--k-max: {exc}") from None
    # The preset name matters only when neither --init nor a model config is given.
    run = train_world_model(latents, out, preset or "tiny", config, model_config)
    if run.checkpoint is not None:
        click.echo(f"{run.checkpoint}: loss {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps "
                   f"({flow_steps} flow matching + {shortcut_steps} shortcut forcing)")


@click.command("latents")
@click.option("--scenes", type=_PATH, required=True, help="Scene shard directory.")
@click.option("--autoencoder", "checkpoint", type=_PATH, required=True, help="Autoencoder checkpoint (.pt).")
@click.option("--out", type=_PATH, required=True, help="Latent shard directory to write.")
@click.option("--vocab", "vocabulary", type=_PATH, default=None, help="Vocabulary .npy the labels index (with --labels).")
@click.option("--labels", "labels_dir", type=_PATH, default=None, help="Label shards: add a clip per valid candidate.")
@click.option("--max-candidates", type=int, default=None, help="Keep the first N valid candidates of each scene.")
@click.option("--shard-size", type=int, default=4096, show_default=True, help="Rows (frames) per shard.")
@click.option("--overwrite", is_flag=True, help="Replace a latent directory written earlier (only its own files).")
def latents(
    scenes: Path, checkpoint: Path, out: Path, vocabulary: Path | None, labels_dir: Path | None,
    max_candidates: int | None, shard_size: int, overwrite: bool,
) -> None:
    """Encode every frame (-1.5 s .. 4 s) of SCENES, and of each label candidate, into latent shards."""
    rows = encode_latents(scenes, checkpoint, out, shard_size, vocabulary, labels_dir, max_candidates, overwrite)
    click.echo(f"{out}: {rows} latent rows")


train.add_command(reward_model_command)
train.add_command(sft_command)
train.add_command(grpo_command)
