"""``prepare --scenes DIR --out DIR``: give every scene NavSim's metric-cache reference (PDM-Closed)."""

from __future__ import annotations

from pathlib import Path

import click

from dreamerad_data.parallel import BACKENDS
from dreamerad_data.prepare import DEFAULT_SHARD_SIZE, prepare_directory


@click.command("prepare")
@click.option("--scenes", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Scene shard directory to read.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Shard directory to write (must be new or empty unless --overwrite or --resume).")
@click.option("--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Rows per shard.")
@click.option("--overwrite", is_flag=True, help="Empty OUT first.")
@click.option("--resume", is_flag=True, help="Continue an interrupted run into OUT.")
@click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
              help="Processes running PDM-Closed, one row group each at a time (0: this process; with ray, 0: all "
                   "its CPUs).")
@click.option("--backend", type=click.Choice(BACKENDS), default="local", show_default=True,
              help="local: a process pool of --workers; ray: the running Ray session, RAY_ADDRESS or a local one.")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def prepare(
    scenes: Path, out: Path, shard_size: int, overwrite: bool, resume: bool, workers: int, backend: str,
    progress: bool,
) -> None:
    """Replace each scene's reference by PDM-Closed's 51-state trajectory, with its drivable map and route."""
    if shard_size < 1:
        raise click.BadParameter(f"must be >= 1, got {shard_size}", param_hint="--shard-size")
    result = prepare_directory(
        scenes, out, shard_size=shard_size, overwrite=overwrite, progress=progress, resume=resume,
        workers=workers, backend=backend,
    )
    resumed = f", {result.resumed_rows} written before the resume" if result.resumed_rows else ""
    click.echo(f"{result.out}: {result.scenes + result.resumed_rows} scenes in {result.shards} shards "
               f"(reference_kind pdm_closed{resumed})")
