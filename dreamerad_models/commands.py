"""``dreamerad train`` (autoencoder, world-model) and ``dreamerad latents``: thin click wrappers over the typed
functions in ``train_autoencoder`` and ``train_world_model``."""

from __future__ import annotations

from pathlib import Path

import click

from dreamerad_models import autoencoder, world_model
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model

_PATH = click.Path(path_type=Path)


@click.group("train")
def train() -> None:
    """Train the BEV autoencoder and the shortcut-forcing world model."""


@train.command("autoencoder")
@click.option("--scenes", type=_PATH, required=True, help="Scene shard directory.")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(autoencoder.PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=int, default=200, show_default=True)
@click.option("--batch-size", type=int, default=32, show_default=True)
@click.option("--lr", "learning_rate", type=float, default=1e-3, show_default=True)
@click.option("--m-per-px", type=float, default=1.0, show_default=True, help="Raster ground resolution.")
@click.option("--seed", type=int, default=0, show_default=True)
def train_autoencoder_command(
    scenes: Path, out: Path, preset: str, steps: int, batch_size: int, learning_rate: float, m_per_px: float, seed: int
) -> None:
    """Fit the raster autoencoder to every frame of SCENES."""
    config = AutoencoderTrainConfig(steps=steps, batch_size=batch_size, learning_rate=learning_rate, m_per_px=m_per_px, seed=seed)
    run = train_autoencoder(scenes, out, preset, config)
    click.echo(f"{run.checkpoint}: loss {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps")


@train.command("world-model")
@click.option("--latents", type=_PATH, required=True, help="Latent shard directory (datasets.md, latent shards).")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(world_model.PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=int, default=200, show_default=True)
@click.option("--batch-size", type=int, default=16, show_default=True)
@click.option("--lr", "learning_rate", type=float, default=3e-4, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def train_world_model_command(
    latents: Path, out: Path, preset: str, steps: int, batch_size: int, learning_rate: float, seed: int
) -> None:
    """Train the shortcut-forcing world model on LATENTS."""
    run = train_world_model(latents, out, preset, WorldModelTrainConfig(steps=steps, batch_size=batch_size, learning_rate=learning_rate, seed=seed))
    click.echo(f"{run.checkpoint}: loss {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps")


@click.command("latents")
@click.option("--scenes", type=_PATH, required=True, help="Scene shard directory.")
@click.option("--autoencoder", "checkpoint", type=_PATH, required=True, help="Autoencoder checkpoint (.pt).")
@click.option("--out", type=_PATH, required=True, help="Latent shard directory to write.")
@click.option("--shard-size", type=int, default=4096, show_default=True, help="Rows (frames) per shard.")
def latents(scenes: Path, checkpoint: Path, out: Path, shard_size: int) -> None:
    """Encode every frame (-1.5 s .. 4 s) of SCENES into latent shards."""
    rows = encode_latents(scenes, checkpoint, out, shard_size)
    click.echo(f"{out}: {rows} latent rows")
