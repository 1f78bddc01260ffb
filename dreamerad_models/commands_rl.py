"""``dreamerad train policy`` (SFT) and ``dreamerad train grpo``: thin click wrappers over ``train_policy``,
``train_grpo`` and ``policy_submission``. ``grpo`` ends by scoring the SFT and the GRPO policy on a test scene set
with ``eval.leaderboard`` and printing both EPDMS tables."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from dreamerad_models import policy
from dreamerad_models.grpo import LossConfig, RewardConfig, SamplingConfig
from dreamerad_models.policy_submission import epdms_table, evaluate_policy
from dreamerad_models.train_grpo import EXPLORATIONS, GrpoConfig, train_grpo
from dreamerad_models.train_policy import SftConfig, train_policy

_PATH = click.Path(path_type=Path)
_EXISTING = click.Path(exists=True, path_type=Path)


@click.command("policy")
@click.option("--latents", type=_EXISTING, required=True, help="Latent shard directory (human clips are the targets).")
@click.option("--vocab", type=_EXISTING, required=True, help="Vocabulary .npy GRPO will explore (its hash is recorded).")
@click.option("--out", type=_PATH, required=True, help="Checkpoint file (.pt).")
@click.option("--preset", type=click.Choice(sorted(policy.PRESETS)), default="tiny", show_default=True)
@click.option("--steps", type=int, default=SftConfig.steps, show_default=True)
@click.option("--batch-size", type=int, default=SftConfig.batch_size, show_default=True)
@click.option("--lr", "learning_rate", type=float, default=SftConfig.learning_rate, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
def sft_command(
    latents: Path, vocab: Path, out: Path, preset: str, steps: int, batch_size: int, learning_rate: float, seed: int
) -> None:
    """Behaviour-clone the trajectory policy on the human futures of LATENTS (the SFT baseline)."""
    if steps < 1 or batch_size < 1:
        raise ValueError(f"--steps and --batch-size must be >= 1, got {steps}, {batch_size}")
    config = SftConfig(steps=steps, batch_size=batch_size, learning_rate=learning_rate, seed=seed)
    run = train_policy(latents, vocab, out, preset, config)
    click.echo(f"{run.checkpoint}: L1 {run.losses[0]:.4f} -> {run.losses[-1]:.4f} over {len(run.losses)} steps")


@click.command("grpo")
@click.option("--labels", type=_EXISTING, required=True, help="Label shards of the training scenes.")
@click.option("--latents", type=_EXISTING, required=True, help="Latent shards of the training scenes.")
@click.option("--vocab", type=_EXISTING, required=True, help="Vocabulary .npy the labels index.")
@click.option("--sft", type=_EXISTING, required=True, help="SFT policy checkpoint (the starting point).")
@click.option("--world-model", type=_EXISTING, default=None, help="Frozen world model (needed with --reward-model).")
@click.option("--reward-model", type=_EXISTING, default=None, help="AD-RM checkpoint; leave out with --oracle.")
@click.option("--oracle", is_flag=True, help="Rewards from the true labels instead of AD-RM (ablation).")
@click.option("--out", type=_PATH, required=True, help="GRPO policy checkpoint (.pt).")
@click.option("--test-scenes", type=_EXISTING, required=True, help="Scene shards the two policies are scored on.")
@click.option("--test-latents", type=_EXISTING, required=True, help="Latent shards of --test-scenes (policy inputs).")
@click.option("--eval-out", type=_PATH, default=None, help="Submissions and leaderboard files (default: beside --out).")
@click.option("--preset", type=click.Choice(sorted(policy.PRESETS)), default="tiny", show_default=True,
              help="World-model preset the checkpoint must be.")
@click.option("--iterations", type=int, default=GrpoConfig.iterations, show_default=True)
@click.option("--scenes-per-iteration", type=int, default=GrpoConfig.scenes_per_iteration, show_default=True)
@click.option("--updates", type=int, default=GrpoConfig.updates_per_iteration, show_default=True,
              help="AdamW steps per sampled group.")
@click.option("--lr", "learning_rate", type=float, default=GrpoConfig.learning_rate, show_default=True)
@click.option("--exploration", type=click.Choice(EXPLORATIONS), default="vocabulary", show_default=True)
@click.option("--g1", type=int, default=SamplingConfig.g1, show_default=True, help="Candidates drawn by softmax(-d).")
@click.option("--g2", type=int, default=SamplingConfig.g2, show_default=True, help="Nearest candidates added.")
@click.option("--temperature", type=float, default=SamplingConfig.temperature, show_default=True)
@click.option("--final-only", is_flag=True, help="Reward the 4 s step only (ablation of the dense reward).")
@click.option("--kl-weight", type=float, default=LossConfig.kl_weight, show_default=True,
              help="Weight of L_kl to the SFT policy (the paper sums the terms: 1; Flow-GRPO: 0.04).")
@click.option("--bc-weight", type=float, default=LossConfig.bc_weight, show_default=True,
              help="Weight of L_bc, the L1 to the human future.")
@click.option("--workers", type=int, default=1, show_default=True, help="Scoring processes of the evaluation.")
@click.option("--seed", type=int, default=0, show_default=True)
def grpo_command(
    labels: Path, latents: Path, vocab: Path, sft: Path, world_model: Path | None, reward_model: Path | None,
    oracle: bool, out: Path, test_scenes: Path, test_latents: Path, eval_out: Path | None, preset: str,
    iterations: int, scenes_per_iteration: int, updates: int, learning_rate: float, exploration: str, g1: int,
    g2: int, temperature: float, final_only: bool, kl_weight: float, bc_weight: float, workers: int, seed: int,
) -> None:
    """GRPO with vocabulary sampling in the frozen world model, from the SFT policy; then score both policies on
    --test-scenes and print their EPDMS tables."""
    if kl_weight < 0 or bc_weight < 0:
        raise click.UsageError(f"--kl-weight and --bc-weight must be >= 0, got {kl_weight}, {bc_weight}")
    if oracle == (reward_model is not None):
        raise click.UsageError("give exactly one of --reward-model and --oracle")
    if reward_model is not None and world_model is None:
        raise click.UsageError("--reward-model needs --world-model")
    config = GrpoConfig(
        iterations=iterations, scenes_per_iteration=scenes_per_iteration, updates_per_iteration=updates,
        learning_rate=learning_rate, exploration=exploration, seed=seed,
        sampling=dataclasses.replace(SamplingConfig(), g1=g1, g2=g2, temperature=temperature),
        reward=RewardConfig(final_only=final_only),
        loss=dataclasses.replace(LossConfig(), kl_weight=kl_weight, bc_weight=bc_weight),
    )
    run = train_grpo(labels, latents, vocab, sft, out, world_model, reward_model, preset, config)
    click.echo(f"{run.checkpoint}: mean r_final {run.rewards[0]:.4f} -> {run.rewards[-1]:.4f} over {len(run.rewards)} "
               f"iterations on {run.scenes} scenes ({len(run.skipped)} skipped: fewer than G candidates)")
    eval_dir = eval_out if eval_out is not None else out.with_suffix("").parent / f"{out.stem}_eval"
    summaries = {name: evaluate_policy(ckpt, test_scenes, test_latents, eval_dir, name, workers).result.summary
                 for name, ckpt in (("sft", sft), ("grpo", run.checkpoint))}
    for name, summary in summaries.items():
        click.echo(f"\n{name.upper()} policy on {test_scenes} ({summary.counts['scored']}/{summary.counts['tokens']} "
                   f"scored)")
        click.echo(epdms_table({name: summary}), nl=False)
    click.echo(f"\nEPDMS sft {100 * summaries['sft'].headline:.1f} -> grpo {100 * summaries['grpo'].headline:.1f} "
               f"({eval_dir})")
