"""``dreamerad labels``: score each scene's filtered vocabulary (or all of it) into reward-label shards.

``make_labels`` is the plain typed function; the click command ``labels`` is a thin wrapper that prints.
"""

from __future__ import annotations

import os
from pathlib import Path

import click
import numpy as np

from dreamerad_data.labels.backends import BACKENDS
from dreamerad_data.labels.filter import FilterConfig, all_candidates_config
from dreamerad_data.labels.job import (
    DEFAULT_LABEL_SHARD_SIZE,
    DEFAULT_ROW_GROUP_SCENES,
    LabelsResult,
    run_labels,
)
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.vocab import load_vocabulary


def make_labels(
    scenes: str | Path,
    vocab: str | Path,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "local",
    resume: bool = False,
    overwrite: bool = False,
    filter_config: FilterConfig | None = None,
    human_filter: bool = False,
    shard_size: int = DEFAULT_LABEL_SHARD_SIZE,
    row_group_scenes: int = DEFAULT_ROW_GROUP_SCENES,
    candidates: str | Path | None = None,
    progress: bool = True,
    ray_address: str | None = None,
    all_candidates: bool = False,
) -> LabelsResult:
    """Label the scenes in ``scenes`` against the vocabulary file ``vocab`` (``[V, 8, 3]``, or ``[V, 40, 3]`` scored
    at 0.1 s) into shards at ``out``; ``candidates`` an ``.npz`` of per-scene vocabulary rows (key = scene token)
    that replaces the filter; ``all_candidates`` labels every vocabulary row (K = V, vocabulary order)."""
    vocabulary = load_vocabulary(vocab, subsample=False)
    given = load_candidates(candidates) if candidates is not None else None
    if all_candidates:
        if given is not None:
            raise ValueError("--all-candidates labels every vocabulary row; it cannot be combined with --candidates")
        v = int(vocabulary.shape[0])
        if filter_config is not None and filter_config.k != v:
            raise ValueError(f"--k {filter_config.k} conflicts with --all-candidates: K is the vocabulary size {v}")
        filter_config = all_candidates_config(v)
    config = LabelConfig(filter=filter_config or FilterConfig(), human_filter=human_filter)
    return run_labels(
        scenes, vocabulary, out, config=config, backend=backend, workers=workers, resume=resume,
        overwrite=overwrite, shard_size=shard_size, row_group_scenes=row_group_scenes, candidates=given,
        progress=progress, extra_inputs=[p for p in (vocab, candidates) if p is not None], ray_address=ray_address,
    )


def load_candidates(path: str | Path) -> dict[str, np.ndarray]:
    """``.npz`` of per-scene candidate sets (key = scene token, value = [K] vocabulary rows) -> dict."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {str(token): np.asarray(data[token], dtype=np.int64) for token in data.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"--candidates {path}: cannot read per-scene candidate sets ({exc})") from None


@click.command("labels")
@click.option("--scenes", required=True, help="Scene shard directory (a path or an fsspec URL every worker reaches).")
@click.option("--vocab", type=click.Path(path_type=Path), required=True,
              help="Vocabulary .npy [V, 8, 3] at 0.5 s, or GTRS [V, 40, 3] (scored at 0.1 s).")
@click.option("--out", required=True, help="Output label directory (a path or an fsspec URL).")
@click.option("--workers", type=int, default=os.cpu_count() or 1, show_default=True,
              help="Worker processes (0 = in this process).")
@click.option("--backend", type=click.Choice(BACKENDS), default="local", show_default=True)
@click.option("--ray-address", default=None,
              help="With --backend ray: join the cluster at this address (else RAY_ADDRESS, else a local session).")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in --out.")
@click.option("--overwrite", is_flag=True, help="Replace an existing --out.")
@click.option("--k", "k", type=int, default=None, help=f"Candidates per scene K  [default: {FilterConfig.k}]")
@click.option("--max-dx-m", type=float, default=None, help=f"Filter |dx| bound  [default: {FilterConfig.max_dx_m}]")
@click.option("--max-dy-m", type=float, default=None, help=f"Filter |dy| bound  [default: {FilterConfig.max_dy_m}]")
@click.option("--max-dheading-deg", type=float, default=None,
              help=f"Filter heading bound  [default: {FilterConfig.max_dheading_deg}]")
@click.option("--all-candidates", is_flag=True,
              help="Label every vocabulary row (K = V, vocabulary order, no filter), e.g. for GTRS-style training.")
@click.option("--candidates", type=click.Path(path_type=Path), default=None,
              help="An .npz of per-scene vocabulary rows (key = scene token): label those, bypassing the filter.")
@click.option("--human-filter", is_flag=True, help="Apply NavSim's human-penalty filter (off by default).")
@click.option("--shard-size", type=int, default=DEFAULT_LABEL_SHARD_SIZE, show_default=True, help="Scenes per shard.")
@click.option("--row-group-scenes", type=int, default=DEFAULT_ROW_GROUP_SCENES, show_default=True,
              help="Scenes per Parquet row group (the reader's shuffling unit).")
def labels(
    scenes: str, vocab: Path, out: str, workers: int, backend: str, resume: bool, overwrite: bool, k: int | None,
    max_dx_m: float | None, max_dy_m: float | None, max_dheading_deg: float | None, all_candidates: bool,
    candidates: Path | None, human_filter: bool, shard_size: int, row_group_scenes: int, ray_address: str | None,
) -> None:
    """Filter the vocabulary per scene (or take all of it) and score every candidate pairwise at 8 horizons into
    label shards."""
    thresholds = {"max_dx_m": max_dx_m, "max_dy_m": max_dy_m, "max_dheading_deg": max_dheading_deg}
    given = {name: value for name, value in thresholds.items() if value is not None}
    if all_candidates and given:
        flag = "--" + next(iter(given)).replace("_", "-")
        raise ValueError(f"{flag} is a filter threshold; --all-candidates labels every vocabulary row unfiltered")
    filter_config = None
    if k is not None or given:
        filter_config = FilterConfig(**given, **({} if k is None else {"k": k}))
    result = make_labels(
        scenes, vocab, out, workers=workers, backend=backend, resume=resume, overwrite=overwrite,
        filter_config=filter_config, human_filter=human_filter, shard_size=shard_size,
        row_group_scenes=row_group_scenes, candidates=candidates, ray_address=ray_address,
        all_candidates=all_candidates,
    )
    rate = result.scenes_written / result.wall_s if result.wall_s > 0 else 0.0
    click.echo(f"labels: wrote {result.scenes_written} scenes ({result.scenes_total} in total, {result.shards} "
               f"shards, {rate:.2f} scenes/s) to {result.out}")
