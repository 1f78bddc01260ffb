"""``dreamerad export``: write scenes to other tools' formats (``mcap``: Foxglove schemas, docs/mcap.md) and
whole-vocabulary labels to GTRS's score pickle (``gtrs``, docs/gtrs.md).

``export_mcap`` and ``dreamerad_data.gtrs.export_gtrs`` are the plain typed functions; the click commands below are
thin wrappers that print.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click
from tqdm import tqdm

from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import find_scene, open_scene_shards, read_scenes

if TYPE_CHECKING:
    from dreamerad_data.mcap_io.writer import McapSummary
    from dreamerad_data.render.candidates import CandidateScores


def _selected(scenes: str | Path, tokens: Sequence[str]) -> Iterator[Scene]:
    """The scenes of ``tokens`` in that order, or every scene of the directory when none are given."""
    if tokens:
        for token in tokens:
            yield find_scene(scenes, token)
    else:
        yield from read_scenes(scenes)


def export_mcap(
    scenes: str | Path,
    out: str | Path,
    tokens: Sequence[str] = (),
    labels: str | Path | None = None,
    candidates: str = "human",
    progress: bool = True,
) -> McapSummary:
    """Export scenes of ``scenes`` (all, or ``tokens``) with candidates coloured by score to MCAP at ``out``."""
    from dreamerad_data.mcap_io.messages import require_foxglove
    from dreamerad_data.mcap_io.writer import write_mcap
    from dreamerad_data.render.candidates import candidate_source, candidates_for_scene

    require_foxglove()
    source = candidate_source(candidates, labels)
    manifest = open_scene_shards(scenes)
    total = len(tokens) if tokens else manifest.total_rows
    if total == 0:
        raise ValueError(f"--scenes {scenes}: the scene set is empty")
    if Path(out).suffix.lower() != ".mcap":
        raise ValueError(f"--out must end in .mcap, got {Path(out).name!r}")
    bar = tqdm(total=total, desc="export mcap", unit="scene", disable=not progress, mininterval=0.5)

    def items() -> Iterator[tuple[Scene, CandidateScores]]:
        for scene in _selected(scenes, tokens):
            yield scene, candidates_for_scene(scene, source)
            bar.update(1)

    summary = write_mcap(items(), out)
    bar.close()
    return summary


# ---------------------------------------------------------------- click wrappers


@click.group("export")
def export() -> None:
    """Export scene shards and label shards to other formats."""


@export.command("mcap")
@click.option("--scenes", type=click.Path(path_type=Path), required=True, help="Scene shard directory.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output .mcap file.")
@click.option("--tokens", multiple=True, help="Scene tokens to export (repeat or comma-separate; default all).")
@click.option("--labels", type=click.Path(path_type=Path), default=None,
              help="Label shard directory colouring the candidates (needs --candidates VOCAB.npy).")
@click.option("--candidates", default="human", show_default=True,
              help="'human' or a vocabulary .npy; scored with eval.pdm unless --labels is given.")
def export_mcap_cli(scenes: Path, out: Path, tokens: tuple[str, ...], labels: Path | None, candidates: str) -> None:
    """Write scenes to MCAP with Foxglove schemas (needs the 'viz' extra); see docs/mcap.md."""
    wanted = tuple(t for group in tokens for t in group.split(",") if t)
    summary = export_mcap(scenes, out, wanted, labels, candidates)
    messages = sum(summary.messages.values())
    click.echo(f"exported {summary.scenes} scenes ({messages} messages on {len(summary.messages)} topics) "
               f"to {summary.out}")


@export.command("gtrs")
@click.option("--labels", type=click.Path(path_type=Path), required=True,
              help="Label shard directory made with dreamerad labels --all-candidates.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output .pkl.")
@click.option("--horizon", type=float, default=4.0, show_default=True, help="Label horizon to export [s].")
@click.option("--overwrite", is_flag=True, help="Replace an existing --out.")
def export_gtrs_cli(labels: Path, out: Path, horizon: float, overwrite: bool) -> None:
    """Write GTRS's per-token vocabulary score pickle {token: {metric: float16 [V]}}; see docs/gtrs.md."""
    from dreamerad_data.gtrs import export_gtrs

    result = export_gtrs(labels, out, horizon, overwrite=overwrite)
    human_filter = f"on ({result.filter_variant})" if result.human_filter else "off"
    click.echo(f"exported {result.tokens} scenes x {result.vocabulary_size} candidates at {result.horizon_s:g} s "
               f"(human filter {human_filter}) to {result.out}")
