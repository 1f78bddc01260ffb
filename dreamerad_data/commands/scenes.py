"""``dreamerad scenes``: synthesize scene shards, summarise a directory, show one scene.

Each subcommand is a plain typed function (``synth``, ``info``, ``show``) returning its result; the click
commands below are thin wrappers that print.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import click
import numpy as np
from tqdm import tqdm

from dreamerad_data.scene import SPLITS, Scene
from dreamerad_data.scene_shards import find_scene, iter_scene_tables, open_scene_shards, scene_writer
from dreamerad_data.shards import prepare_output_directory
from eval.pdm.inputs import AgentIndex, StateIndex

#: Rows per shard unless told otherwise.
DEFAULT_SHARD_SIZE = 500


@dataclass(frozen=True)
class SynthResult:
    """Outcome of ``synth``: where, how many scenes exist now, how many this run wrote, shard count."""

    out: Path
    scenes_total: int
    scenes_written: int
    shards: int


def synth(
    n: int,
    seed: int,
    split: str,
    out: str | Path,
    shard_size: int = DEFAULT_SHARD_SIZE,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> SynthResult:
    """Generate ``n`` synthetic scenes (scene i from SeedSequence([seed, i])) into Parquet shards under ``out``."""
    from dreamerad_data.synthetic import SynthConfig, generate_scene

    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    config = SynthConfig()
    directory = prepare_output_directory(out, resume=resume, overwrite=overwrite)
    manifest_config = {
        "generator": "dreamerad_data.synthetic",
        "n": n,
        "seed": seed,
        "split": split,
        "shard_size": shard_size,
        "synth_config": dataclasses.asdict(config),
    }
    with scene_writer(directory, manifest_config, shard_size, resume=resume) as writer:
        start = writer.rows_done
        bar = tqdm(total=n, initial=start, desc="scenes synth", unit="scene", disable=not progress, mininterval=0.5)
        for index in range(start, n):
            scene = generate_scene(seed, index, split, config)
            scene.validate()
            writer.write(scene)
            bar.update(1)
        bar.close()
    return SynthResult(directory, writer.rows_done, n - start, len(writer.manifest.shards))


@dataclass(frozen=True)
class SceneInfo:
    """Counts of a scene directory: per split, per scene kind, per agent type (agents present at t = 0)."""

    scenes: int
    shards: int
    per_split: dict[str, int]
    per_kind: dict[str, int]
    per_agent_type: dict[str, int]


def info(scenes: str | Path) -> SceneInfo:
    """Summarise a verified scene shard directory (reads only the columns it counts)."""
    manifest = open_scene_shards(scenes)
    split_counts: collections.Counter[str] = collections.Counter()
    kind_counts: collections.Counter[str] = collections.Counter()
    type_counts: collections.Counter[str] = collections.Counter()
    for table in iter_scene_tables(scenes, columns=["split", "kind", "agent_types"]):
        split_counts.update(table.column("split").to_pylist())
        kind_counts.update(table.column("kind").to_pylist())
        for types in table.column("agent_types").to_pylist():
            type_counts.update(types)
    return SceneInfo(
        scenes=manifest.total_rows,
        shards=len(manifest.shards),
        per_split=dict(sorted(split_counts.items())),
        per_kind=dict(sorted(kind_counts.items())),
        per_agent_type=dict(sorted(type_counts.items())),
    )


def describe(scene: Scene) -> str:
    """A readable multi-line summary of one scene."""
    ident, inp, prov = scene.identity, scene.inputs, scene.provenance
    s = inp.initial_state
    speed = float(np.hypot(s[StateIndex.VELOCITY_X], s[StateIndex.VELOCITY_Y]))
    layer_counts = collections.Counter(inp.map.layers.tolist())
    type_counts = collections.Counter(inp.agents.types.tolist())
    end = inp.human_future[-1]
    lines = [
        f"token        {ident.token}",
        f"log          {ident.log_name}  t={ident.timestamp_us} us  split={ident.split}  kind={ident.kind}",
        f"previous     {ident.previous_token or '-'}  stage={ident.stage or '-'}  parent={ident.parent_token or '-'}",
        f"source       {prov.source} ({prov.generator}, seed {prov.seed})",
        f"description  {prov.description or '-'}",
        f"tags         {', '.join(prov.tags) or '-'}",
        f"ego          x={s[StateIndex.X]:.3f} y={s[StateIndex.Y]:.3f} heading={s[StateIndex.HEADING]:.4f} rad "
        f"speed={speed:.2f} m/s ax={s[StateIndex.ACCELERATION_X]:.2f} m/s^2",
        f"human future end (ego frame) x={end[0]:.2f} m y={end[1]:.2f} m heading={end[2]:.3f} rad",
        f"reference    {inp.reference_kind}, {inp.reference.states.shape[0]} states",
        f"map          {inp.map.tokens.shape[0]} polygons: "
        + ", ".join(f"{k} {v}" for k, v in sorted(layer_counts.items())),
        f"lanes        {inp.lanes.lane_ids.shape[0]} lanes/connectors, {inp.lanes.successors.shape[0]} successor edges",
        f"route        {inp.route.roadblock_ids.shape[0]} roadblocks, {inp.route.lane_ids.shape[0]} lanes, "
        f"centerline {inp.route.centerline.shape[0]} points",
        f"agents       {inp.agents.num_agents}: " + (", ".join(f"{k} {v}" for k, v in sorted(type_counts.items())) or "none"),
    ]
    for a in range(inp.agents.num_agents):
        valid = inp.agents.valid[a]
        first = int(np.argmax(valid)) if valid.any() else -1
        st = inp.agents.states[a, first] if first >= 0 else np.zeros(8)
        lines.append(
            f"  {inp.agents.tokens[a]} {inp.agents.types[a]:<14} frames {int(valid.sum()):>2}/{valid.shape[0]} "
            f"first at ({st[AgentIndex.X]:.2f}, {st[AgentIndex.Y]:.2f}) "
            f"speed {float(np.hypot(st[AgentIndex.VELOCITY_X], st[AgentIndex.VELOCITY_Y])):.2f} m/s "
            f"size {st[AgentIndex.LENGTH]:.2f} x {st[AgentIndex.WIDTH]:.2f} m"
        )
    lights = inp.traffic_lights
    lines.append(f"lights       {lights.lane_connector_ids.shape[0]} lit connectors")
    return "\n".join(lines)


def show(scenes: str | Path, token: str) -> str:
    """The readable summary of the scene with ``token``."""
    return describe(find_scene(scenes, token))


# ---------------------------------------------------------------- click wrappers


@click.group("scenes")
def scenes() -> None:
    """Synthesize, inspect and show scene shards."""


@scenes.command("synth")
@click.option("--n", "n", type=int, required=True, help="Number of scenes.")
@click.option("--seed", type=int, required=True, help="Generator seed (scene i uses SeedSequence([seed, i])).")
@click.option("--split", type=click.Choice(SPLITS), default="train", show_default=True)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output shard directory.")
@click.option("--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Scenes per shard.")
@click.option("--resume", is_flag=True, help="Continue an interrupted run in --out.")
@click.option("--overwrite", is_flag=True, help="Replace an existing --out.")
def synth_cli(n: int, seed: int, split: str, out: Path, shard_size: int, resume: bool, overwrite: bool) -> None:
    """Generate synthetic scenes into Parquet shards."""
    result = synth(n, seed, split, out, shard_size, resume, overwrite)
    click.echo(
        f"scenes synth: wrote {result.scenes_written} scenes ({result.scenes_total} in total, "
        f"{result.shards} shards) to {result.out}"
    )


@scenes.command("info")
@click.option("--scenes", "scenes_dir", type=click.Path(path_type=Path), required=True)
def info_cli(scenes_dir: Path) -> None:
    """Counts per split, kind and agent type."""
    result = info(scenes_dir)
    click.echo(f"shards: {result.shards}")
    for title, counts in (("split", result.per_split), ("kind", result.per_kind), ("agent type", result.per_agent_type)):
        click.echo(f"{title}: " + (", ".join(f"{k}={v}" for k, v in counts.items()) or "none"))
    click.echo(f"scenes: {result.scenes}")


@scenes.command("show")
@click.option("--scenes", "scenes_dir", type=click.Path(path_type=Path), required=True)
@click.option("--token", required=True)
def show_cli(scenes_dir: Path, token: str) -> None:
    """A readable summary of one scene."""
    click.echo(show(scenes_dir, token))
