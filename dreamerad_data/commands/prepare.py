"""``prepare --scenes DIR --out DIR``: give every scene NavSim's metric-cache reference (PDM-Closed)."""

from __future__ import annotations

from pathlib import Path

import click

from dreamerad_data.prepare import DEFAULT_SHARD_SIZE, prepare_directory


@click.command("prepare")
@click.option("--scenes", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Scene shard directory to read.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Shard directory to write (must be new or empty unless --overwrite).")
@click.option("--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Rows per shard.")
@click.option("--overwrite", is_flag=True, help="Empty OUT first.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def prepare(scenes: Path, out: Path, shard_size: int, overwrite: bool, progress: bool) -> None:
    """Replace each scene's reference by PDM-Closed's 51-state trajectory, with its drivable map and route."""
    if shard_size < 1:
        raise click.BadParameter(f"must be >= 1, got {shard_size}", param_hint="--shard-size")
    result = prepare_directory(scenes, out, shard_size=shard_size, overwrite=overwrite, progress=progress)
    click.echo(f"{result.out}: {result.scenes} scenes in {result.shards} shards (reference_kind pdm_closed)")
