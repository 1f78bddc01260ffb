"""``dreamerad scenes``: synthesize scene shards, summarise a directory, show one scene.

Each subcommand is a plain typed function (``synth``, ``info``, ``show``) returning its result; the click
commands below are thin wrappers that print.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click
import numpy as np
from tqdm import tqdm

from dreamerad_data.scene import SPLITS, Scene
from dreamerad_data.scene_shards import (
    SCENE_SHARD_KIND,
    find_scene,
    iter_scene_tables,
    open_scene_shards,
    read_scenes,
    scene_writer,
)
from dreamerad_data.shards import prepare_output_directory
from eval.pdm.inputs import AgentIndex, StateIndex

if TYPE_CHECKING:
    from dreamerad_data.synthetic import SynthConfig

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
    two_stage: int = 0,
    prepare: bool = True,
) -> SynthResult:
    """Generate ``n`` synthetic scene rows into Parquet shards under ``out``.

    Rows come in fixed groups per world index i (drawn from SeedSequence([seed, i])): for the test split
    [previous frame, frame], else [frame]; with ``two_stage`` = k, k stage-2 rows follow each frame
    (``synthetic.generate_group``). Row r is row ``r % g`` of group ``r // g`` (g = group size), so any prefix of
    rows is deterministic and ``resume`` restarts inside a group by regenerating it and skipping the rows already
    written; the last group is cut short when ``n`` is not a multiple of g. With ``prepare`` (the default) every
    row then gets what NavSim's metric caching computes (``dreamerad_data.prepare.prepare_all``, PDM-Closed batched: the
    PDM-Closed reference, the drivable map within the radius, the corrected route), so EP is normalised as on
    NavSim's leaderboard; without it the reference is the human future (``reference_kind = "human"``).
    """
    from dreamerad_data.synthetic import SynthConfig

    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    if two_stage < 0:
        raise ValueError(f"--two-stage must be >= 0, got {two_stage}")
    config = SynthConfig()
    directory = prepare_output_directory(out, kind=SCENE_SHARD_KIND, resume=resume, overwrite=overwrite)
    manifest_config = {
        "generator": "dreamerad_data.synthetic",
        "n": n,
        "seed": seed,
        "split": split,
        "shard_size": shard_size,
        "synth_config": dataclasses.asdict(config),
    }
    if two_stage:
        manifest_config["two_stage"] = two_stage
    manifest_config["prepare"] = prepare
    with scene_writer(directory, manifest_config, shard_size, resume=resume, overwrite=overwrite) as writer:
        start = writer.rows_done
        bar = tqdm(total=n, initial=start, desc="scenes synth", unit="scene", disable=not progress, mininterval=0.5)
        rows = _synth_rows(seed, split, config, two_stage, start, n)
        if prepare:
            from dreamerad_data.prepare import prepare_all

            rows = prepare_all(rows)
        for scene in rows:
            writer.write(scene)
            bar.update(1)
        bar.close()
    return SynthResult(directory, writer.rows_done, n - start, len(writer.manifest.shards))


def _synth_rows(seed: int, split: str, config: SynthConfig, two_stage: int, start: int, n: int) -> Iterator[Scene]:
    """Rows ``start ... n - 1`` of the synthetic split, validated (groups regenerated from their seeds)."""
    from dreamerad_data.synthetic import generate_group, group_size

    size = group_size(split, two_stage)
    row = start
    while row < n:
        group = generate_group(seed, row // size, split, config, two_stage)
        for scene in group[row % size : row % size + n - row]:
            scene.validate()
            yield scene
            row += 1


#: Human sub-scores ``info`` reports (NavSim PDMResults names).
HUMAN_METRICS: tuple[str, ...] = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "time_to_collision_within_bound",
    "lane_keeping",
    "history_comfort",
)


@dataclass(frozen=True)
class SceneInfo:
    """Counts of a scene directory: per split, per scene kind, per agent type (agents present at t = 0), per
    traffic-light status (connector x frame), per stage, and rows with a previous frame; ``human_pass_rate`` the
    share of scored scenes whose human future scores 1 on each sub-score (empty unless asked for) over
    ``human_scored`` scenes."""

    scenes: int
    shards: int
    per_split: dict[str, int]
    per_kind: dict[str, int]
    per_agent_type: dict[str, int]
    per_light_status: dict[str, int] = dataclasses.field(default_factory=dict)
    per_stage: dict[str, int] = dataclasses.field(default_factory=dict)
    with_previous: int = 0
    human_scored: int = 0
    human_pass_rate: dict[str, float] = dataclasses.field(default_factory=dict)
    human_any_zero_rate: float = 0.0


def info(scenes: str | Path, score_human: int = 0) -> SceneInfo:
    """Summarise a verified scene shard directory (reads only the columns it counts); with ``score_human`` = N,
    also score the human future of the first N scenes with ``eval.pdm`` (about 30 ms a scene)."""
    from eval.pdm.inputs import TrafficLightStatus

    manifest = open_scene_shards(scenes)
    split_counts: collections.Counter[str] = collections.Counter()
    kind_counts: collections.Counter[str] = collections.Counter()
    type_counts: collections.Counter[str] = collections.Counter()
    light_counts: collections.Counter[str] = collections.Counter()
    stage_counts: collections.Counter[str] = collections.Counter()
    with_previous = 0
    columns = ["split", "kind", "agent_types", "traffic_light_status", "stage", "previous_token"]
    for table in iter_scene_tables(scenes, columns=columns):
        split_counts.update(table.column("split").to_pylist())
        kind_counts.update(table.column("kind").to_pylist())
        for types in table.column("agent_types").to_pylist():
            type_counts.update(types)
        for status in table.column("traffic_light_status").to_pylist():
            codes = np.asarray(status, dtype=object).ravel().tolist() if status is not None else []
            flat = np.concatenate([np.ravel(np.asarray(c)) for c in codes]) if codes else np.zeros(0)
            light_counts.update(TrafficLightStatus(int(c)).name for c in flat)
        stage_counts.update("-" if v is None else str(v) for v in table.column("stage").to_pylist())
        with_previous += sum(v is not None for v in table.column("previous_token").to_pylist())
    scored, rates, any_zero = 0, {}, 0.0
    if score_human > 0:
        scored, rates, any_zero = _human_rates(scenes, score_human)
    return SceneInfo(
        scenes=manifest.total_rows,
        shards=len(manifest.shards),
        per_split=dict(sorted(split_counts.items())),
        per_kind=dict(sorted(kind_counts.items())),
        per_agent_type=dict(sorted(type_counts.items())),
        per_light_status=dict(sorted(light_counts.items())),
        per_stage=dict(sorted(stage_counts.items())),
        with_previous=with_previous,
        human_scored=scored,
        human_pass_rate=rates,
        human_any_zero_rate=any_zero,
    )


def _human_rates(scenes: str | Path, limit: int) -> tuple[int, dict[str, float], float]:
    """Score the human future of the first ``limit`` scenes alone (as NavSim's human filter does: no history)."""
    from eval.pdm.metrics import ScorerConfig, prepare_scene, score_states
    from eval.pdm.simulate import simulate

    config = ScorerConfig()
    passed: collections.Counter[str] = collections.Counter()
    count, any_zero = 0, 0
    for scene in read_scenes(scenes):
        if count >= limit:
            break
        inp = scene.inputs
        prepared = prepare_scene(inp, config, with_history=False)
        states = simulate(inp.initial_state, inp.time_us, inp.human_future[None], 0.5, inp.vehicle)
        result = score_states(prepared, states, config)
        values = {name: float(getattr(result, name)[0, -1]) for name in HUMAN_METRICS}
        passed.update(name for name, v in values.items() if v == 1.0)
        any_zero += any(v == 0.0 for v in values.values())
        count += 1
    rates = {name: passed[name] / count for name in HUMAN_METRICS} if count else {}
    return count, rates, (any_zero / count if count else 0.0)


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
@click.option(
    "--two-stage",
    "two_stage",
    type=int,
    default=0,
    show_default=True,
    help="Stage-2 follow-up scenes per scene (0 = single stage); rows come in groups, see `synth`.",
)
@click.option(
    "--prepare/--no-prepare",
    default=True,
    show_default=True,
    help="Add what NavSim's metric caching computes (PDM-Closed reference, drivable map, corrected route).",
)
def synth_cli(
    n: int, seed: int, split: str, out: Path, shard_size: int, resume: bool, overwrite: bool, two_stage: int,
    prepare: bool,
) -> None:
    """Generate synthetic scenes into Parquet shards (test split: each frame preceded by its previous frame)."""
    result = synth(n, seed, split, out, shard_size, resume, overwrite, two_stage=two_stage, prepare=prepare)
    click.echo(
        f"scenes synth: wrote {result.scenes_written} scenes ({result.scenes_total} in total, "
        f"{result.shards} shards) to {result.out}"
    )


@scenes.command("info")
@click.option("--scenes", "scenes_dir", type=click.Path(path_type=Path), required=True)
@click.option(
    "--score-human",
    "score_human",
    type=int,
    default=0,
    show_default=True,
    help="Score the human future of the first N scenes and report its sub-score pass rates (0 = off).",
)
def info_cli(scenes_dir: Path, score_human: int) -> None:
    """Counts per split, kind, agent type, light status and stage (optionally the human's sub-score rates)."""
    result = info(scenes_dir, score_human)
    click.echo(f"shards: {result.shards}")
    for title, counts in (
        ("split", result.per_split),
        ("kind", result.per_kind),
        ("agent type", result.per_agent_type),
        ("light status", result.per_light_status),
        ("stage", result.per_stage),
    ):
        click.echo(f"{title}: " + (", ".join(f"{k}={v}" for k, v in counts.items()) or "none"))
    click.echo(f"with previous frame: {result.with_previous}")
    if result.human_scored:
        rates = ", ".join(f"{k}={v:.3f}" for k, v in result.human_pass_rate.items())
        click.echo(f"human pass rate ({result.human_scored} scored): {rates}")
        click.echo(f"human scores 0 somewhere: {result.human_any_zero_rate:.3f}")
    click.echo(f"scenes: {result.scenes}")


@scenes.command("show")
@click.option("--scenes", "scenes_dir", type=click.Path(path_type=Path), required=True)
@click.option("--token", required=True)
def show_cli(scenes_dir: Path, token: str) -> None:
    """A readable summary of one scene."""
    click.echo(show(scenes_dir, token))


# ``dreamerad scenes prepare``: what NavSim's metric caching computes (PDM-Closed reference, drivable map, route).
from dreamerad_data.commands.prepare import prepare as prepare_cli  # noqa: E402

scenes.add_command(prepare_cli, "prepare")
