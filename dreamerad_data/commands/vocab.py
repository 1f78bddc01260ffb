"""``dreamerad vocab``: build a k-means trajectory vocabulary from training scenes; print its coverage.

Each subcommand is a plain typed function (``build``, ``info``) returning its result; the click commands below
are thin wrappers that print.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click

from dreamerad_data.vocab import (
    Coverage,
    KMeansConfig,
    build_vocabulary,
    coverage,
    load_vocabulary,
    save_vocabulary,
    training_futures,
    vocabulary_hash,
)


@dataclass(frozen=True)
class BuildResult:
    """Outcome of ``build``: where, vocabulary size, training trajectories used, vocabulary hash."""

    out: Path
    k: int
    trajectories: int
    hash: str


def build(scenes: str | Path, k: int, out: str | Path, seed: int = 0, minibatch: bool = False) -> BuildResult:
    """k-means vocabulary ``[k, 8, 3]`` over the human futures of the training split of ``scenes`` -> ``out`` (.npy)."""
    futures = training_futures(scenes, "train")
    vocabulary = build_vocabulary(futures, KMeansConfig(k=k, seed=seed, minibatch=minibatch))
    path = save_vocabulary(out, vocabulary)
    return BuildResult(path, k, int(futures.shape[0]), vocabulary_hash(vocabulary))


def info(vocab: str | Path, scenes: str | Path | None = None, k: int = 256, split: str = "train") -> Coverage:
    """Coverage of the ``split`` human futures of ``scenes`` by the vocabulary (vocabulary-only figures without)."""
    import numpy as np

    vocabulary = load_vocabulary(vocab)
    futures = training_futures(scenes, split) if scenes is not None else np.zeros((0, 8, 3))
    return coverage(vocabulary, futures, k)


@click.group("vocab")
def vocab() -> None:
    """Build and inspect trajectory vocabularies."""


@vocab.command("build")
@click.option("--scenes", type=click.Path(path_type=Path), required=True, help="Scene shard directory (train split used).")
@click.option("--k", "k", type=int, required=True, help="Vocabulary size (<= training trajectories / 4).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output .npy file [k, 8, 3].")
@click.option("--seed", type=int, default=0, show_default=True, help="k-means++ seed.")
@click.option("--minibatch", is_flag=True, help="MiniBatchKMeans (large training sets) instead of KMeans.")
def build_cli(scenes: Path, k: int, out: Path, seed: int, minibatch: bool) -> None:
    """k-means (k-means++ init) over the training human futures (8 poses, 0.5 s, ego frame)."""
    result = build(scenes, k, out, seed, minibatch)
    click.echo(f"vocab build: {result.k} trajectories from {result.trajectories} training futures, hash "
               f"{result.hash}, to {result.out}")


@vocab.command("info")
@click.option("--vocab", "vocab_path", type=click.Path(path_type=Path), required=True, help="Vocabulary .npy (ours or GTRS).")
@click.option("--scenes", type=click.Path(path_type=Path), default=None, help="Scenes whose human futures to cover.")
@click.option("--k", "k", type=int, default=256, show_default=True, help="Filtered vocabulary size K.")
@click.option("--split", default="train", show_default=True, help="Split of --scenes to cover.")
def info_cli(vocab_path: Path, scenes: Path | None, k: int, split: str) -> None:
    """Coverage statistics: nearest-entry ADE/FDE and filter survivors per scene."""
    c = info(vocab_path, scenes, k, split)
    click.echo(f"vocabulary: {c.vocabulary_size} trajectories, end x {c.end_x_m[0]:.1f}..{c.end_x_m[1]:.1f} m, "
               f"end y {c.end_y_m[0]:.1f}..{c.end_y_m[1]:.1f} m")
    if c.scenes:
        click.echo(f"nearest ADE m p50/p90/max: {c.ade_m[0]:.2f} / {c.ade_m[1]:.2f} / {c.ade_m[2]:.2f}")
        click.echo(f"nearest FDE m p50/p90/max: {c.fde_m[0]:.2f} / {c.fde_m[1]:.2f} / {c.fde_m[2]:.2f}")
        click.echo(f"filter survivors min/p10/p50/max: {'/'.join(str(v) for v in c.passing)}; "
                   f"scenes with >= K={c.k}: {c.share_full:.3f}")
    click.echo(f"scenes covered: {c.scenes}")
