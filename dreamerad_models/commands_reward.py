"""``dreamerad train reward-model``: a thin click wrapper over ``train_reward_model`` and ``evaluate_reward_model``."""

from __future__ import annotations

from pathlib import Path

import click

from dreamerad_models import reward_model
from dreamerad_models.train_reward_model import (
    RewardTrainConfig,
    evaluate_reward_model,
    format_table,
    train_reward_model,
)

_PATH = click.Path(path_type=Path)


@click.command("reward-model")
@click.option("--labels", type=_PATH, required=True, help="Label shard directory (the candidates' sub-scores).")
@click.option("--latents", type=_PATH, required=True, help="Latent shards with candidate clips, or a rollout cache.")
@click.option("--world-model", "world_model", type=_PATH, required=True, help="World-model checkpoint (.pt), frozen.")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(reward_model.PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=int, default=None, help="Optimiser steps (default: --epochs passes over the clips).")
@click.option("--epochs", type=float, default=RewardTrainConfig.epochs, show_default=True,
              help="Passes over the clips when --steps is not given (the paper: 12).")
@click.option("--batch-size", type=int, default=32, show_default=True, help="Clips per step (paper: 320).")
@click.option("--lr", "learning_rate", type=float, default=3e-4, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--threads", type=int, default=2, show_default=True, help="torch CPU threads.")
@click.option("--eval-labels", type=_PATH, default=None, help="Held-out label shards (with --eval-latents).")
@click.option("--eval-latents", type=_PATH, default=None, help="Held-out latent shards (with --eval-labels).")
def reward_model_command(
    labels: Path, latents: Path, world_model: Path, out: Path, preset: str, steps: int | None, epochs: float,
    batch_size: int, learning_rate: float, seed: int, threads: int, eval_labels: Path | None,
    eval_latents: Path | None,
) -> None:
    """Train AD-RM on LATENTS' candidate clips, imagined by the frozen world model, against LABELS."""
    if (eval_labels is None) != (eval_latents is None):
        raise click.UsageError("--eval-labels and --eval-latents go together: give both or neither")
    for flag, value in (("--steps", steps), ("--batch-size", batch_size), ("--threads", threads)):
        if value is not None and value < 1:
            raise click.BadParameter(f"must be >= 1, got {value}", param_hint=flag)
    if not epochs > 0:
        raise click.BadParameter(f"must be > 0, got {epochs}", param_hint="--epochs")
    if not learning_rate > 0:
        raise click.BadParameter(f"must be > 0, got {learning_rate}", param_hint="--lr")
    config = RewardTrainConfig(steps=steps, epochs=epochs, batch_size=batch_size, learning_rate=learning_rate,
                               seed=seed, threads=threads)
    run = train_reward_model(labels, latents, world_model, out, preset, config, progress=True)
    click.echo(f"{run.checkpoint}: loss {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps "
               f"on {run.clips} clips (vocabulary {run.vocabulary_hash})")
    if eval_labels is not None and eval_latents is not None:
        evaluation = evaluate_reward_model(run.checkpoint, eval_labels, eval_latents, world_model)
        click.echo(format_table(evaluation.metrics))
        click.echo(f"within-scene ranking of the fused reward r_final (Spearman, mean over {evaluation.ranked_scenes} "
                   f"scenes): {evaluation.ranking:.3f}")
