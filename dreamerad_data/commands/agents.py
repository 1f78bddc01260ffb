"""``dreamerad agents run --agent NAME --scenes DIR --out sub.parquet``: baseline agents into a submission table."""

from __future__ import annotations

from pathlib import Path

import click
from tqdm import tqdm

from dreamerad_data.agents import AGENTS, run_agent
from dreamerad_data.scene_shards import open_scene_shards, read_scenes


@click.group("agents")
def agents() -> None:
    """Run baseline agents (constant-velocity, human, pdm-closed) into submissions."""


@agents.command("run")
@click.option("--agent", "name", type=click.Choice(sorted(AGENTS)), required=True, help="Baseline agent.")
@click.option("--scenes", type=click.Path(exists=True, file_okay=False, path_type=Path), required=True,
              help="Scene shard directory.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Submission table (.parquet or .csv).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Show a progress bar.")
def run(name: str, scenes: Path, out: Path, progress: bool) -> None:
    """Write the trajectories of agent NAME for every scene under SCENES to OUT."""
    total = open_scene_shards(scenes).total_rows
    iterator = tqdm(read_scenes(scenes), total=total, desc=f"agent {name}", unit="scene", disable=not progress,
                    mininterval=0.5)
    result = run_agent(name, iterator, out)
    click.echo(f"{result.out}: {result.first_stage} first-stage and {result.second_stage} second-stage trajectories")
