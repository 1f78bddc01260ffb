"""``dreamerad import``: bring other tools' data in as scene shards.

``import_navsim_cache`` is the plain typed function; the click command below is a thin wrapper that prints.
"""

from __future__ import annotations

from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import click
from tqdm import tqdm

from dreamerad_data.importers.navsim import (
    CHANGED_SINCE_INTERRUPTED,
    IMPORTER,
    BadEntry,
    CacheEntry,
    CacheError,
    ImportUnit,
    ResumePoint,
    import_unit,
    log_groups,
    read_cache_index,
    resume_point,
)
from dreamerad_data.parallel import BACKENDS, check_backend, ordered_map
from dreamerad_data.scene import SPLITS, Scene
from dreamerad_data.scene_shards import SCENE_SHARD_KIND, scene_writer
from dreamerad_data.shards import ShardError, ShardWriter, prepare_output_directory, read_shard

#: Rows per shard unless told otherwise.
DEFAULT_SHARD_SIZE = 500


@dataclass(frozen=True)
class ImportResult:
    """Outcome of an import: where, scenes written by this run, shard count, every entry that was not imported, and
    (after ``--resume``) the scenes the interrupted run had written."""

    out: Path
    scenes_written: int
    shards: int
    bad: tuple[BadEntry, ...]
    resumed_rows: int = 0


def import_navsim_cache(
    cache: str | Path,
    out: str | Path,
    split: str = "test",
    shard_size: int = DEFAULT_SHARD_SIZE,
    skip_bad: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    resume: bool = False,
    workers: int = 0,
    backend: str = "local",
) -> ImportResult:
    """Import every scene of a NavSim metric cache folder into scene shards under ``out``.

    Without ``skip_bad`` the first bad entry (missing file, unlisted file, corrupt xz, refused global, invalid
    scene) raises CacheError before the output is completed; with it bad entries are listed in the result.

    Each log is one unit of work (``import_unit``: read, unpickle through the allow-list, convert, link EC frames),
    run in this process (``workers`` 0) or on ``workers`` processes / Ray (``dreamerad_data.parallel``); the
    scenes come back in index order, so the shards are the same bytes whatever ``workers`` and ``backend``.
    ``resume`` continues an interrupted import: the log holding the last written scene is imported again and the
    scenes already written are dropped (``resume_point``).
    """
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    check_backend(backend, workers)
    directory = prepare_output_directory(
        out, kind=SCENE_SHARD_KIND, resume=resume, overwrite=overwrite, inputs=[cache]
    )
    index = read_cache_index(cache)
    bad: list[BadEntry] = []
    for path in index.unlisted:
        error = CacheError("cache file on disk is not listed in the cache index", path, path.parent.name)
        if not skip_bad:
            raise error
        bad.append(BadEntry.from_error(error))
    config = {
        "importer": IMPORTER,
        "cache": Path(cache).name,
        "index_files": [p.name for p in index.index_files],
        "split": split,
        "shard_size": shard_size,
        "skip_bad": skip_bad,
    }
    groups = log_groups(index.entries)
    written = 0
    with scene_writer(
        directory, config, shard_size, resume=resume, overwrite=overwrite, inputs=[cache]
    ) as writer:
        point, kept = _resume_point(writer, groups, skip_bad)
        resumed = writer.rows_done
        units = [ImportUnit(point.skipped, split, skip_bad, recheck=True)] if point.skipped else []
        units += [ImportUnit(tuple(entries), split, skip_bad) for entries in groups[point.first_log :]]
        done_before = point.entries_done  # entries of the first log the interrupted run wrote or skipped
        results = ordered_map(import_unit, units, workers=workers, backend=backend)
        with closing(results), tqdm(
            total=len(index.entries), initial=sum(len(g) for g in groups[: point.first_log]),
            desc="import navsim-cache", unit="scene", disable=not progress, mininterval=0.5,
        ) as bar:  # fmt: skip
            for items, unit in zip(results, units, strict=True):
                if unit.recheck:
                    bad.extend(item for item in items if isinstance(item, BadEntry))
                    continue
                for position, (item, entry) in enumerate(zip(items, unit.entries, strict=True)):
                    if position < done_before and _written_before(item, entry, kept):
                        continue
                    if isinstance(item, Scene):
                        writer.write(item)
                        written += 1
                    else:
                        bad.append(item)
                done_before = 0
                bar.set_postfix_str(unit.entries[0].log_name, refresh=False)
                bar.update(len(unit.entries))
    return ImportResult(directory, written, len(writer.manifest.shards), tuple(bad), resumed)


def _resume_point(
    writer: ShardWriter[Scene], groups: list[list[CacheEntry]], skip_bad: bool
) -> tuple[ResumePoint, frozenset[str]]:
    """Where to continue, from the tokens of the shards the writer kept (none unless resuming), and those tokens."""
    tokens = [
        token
        for entry in writer.manifest.shards
        for token in read_shard(writer.directory / entry.file, ["token"]).column("token").to_pylist()
    ]
    point = resume_point(groups, tokens)
    if point is None or (point.skipped and not skip_bad):
        raise ShardError(
            f"{writer.directory}: --resume: the written scenes do not follow this cache's index; use --overwrite"
        )
    return point, frozenset(tokens)


def _written_before(item: Scene | BadEntry, entry: CacheEntry, kept: frozenset[str]) -> bool:
    """Whether an entry the interrupted run handled was written (True) or skipped as bad (False, to report again);
    CacheError when it is not what it was then (the cache changed since)."""
    if isinstance(item, Scene) and entry.token not in kept:
        raise CacheError(CHANGED_SINCE_INTERRUPTED, entry.path, entry.token)
    if isinstance(item, BadEntry) and entry.token in kept:
        raise CacheError(f"{item.reason} (written by the interrupted import: the cache changed since; use --overwrite "
                         "instead of --resume)", entry.path, entry.token)  # fmt: skip
    return isinstance(item, Scene)


# ---------------------------------------------------------------- click wrappers


@click.group("import")
def import_group() -> None:
    """Import NavSim metric caches as scene shards."""


@import_group.command("navsim-cache")
@click.option(
    "--cache", type=click.Path(path_type=Path), required=True, help="Metric cache folder (holds metadata/)."
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output scene shard directory.")
@click.option("--split", type=click.Choice(SPLITS), default="test", show_default=True)
@click.option(
    "--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Scenes per shard."
)
@click.option("--skip-bad", is_flag=True, help="Report bad entries and import the rest instead of stopping.")
@click.option("--overwrite", is_flag=True, help="Replace an existing --out.")
@click.option("--resume", is_flag=True, help="Continue an interrupted import into --out.")
@click.option(
    "--workers", type=click.IntRange(min=0), default=0, show_default=True,
    help="Processes reading the caches, one log each at a time (0: this process; with ray, 0: all its CPUs).",
)  # fmt: skip
@click.option("--backend", type=click.Choice(BACKENDS), default="local", show_default=True,
              help="local: a process pool of --workers; ray: the running Ray session, RAY_ADDRESS or a local one.")
def navsim_cache_cli(
    cache: Path, out: Path, split: str, shard_size: int, skip_bad: bool, overwrite: bool, resume: bool,
    workers: int, backend: str,
) -> None:
    """Import a NavSim metric cache (no nuplan / navsim needed; pickles never run code)."""
    result = import_navsim_cache(
        cache, out, split, shard_size, skip_bad, overwrite, resume=resume, workers=workers, backend=backend
    )
    for entry in result.bad:
        click.echo(f"bad: {entry.token or '-'} {entry.path}: {entry.reason}", err=True)
    total = result.scenes_written + result.resumed_rows
    resumed = f" ({result.resumed_rows} written before the resume)" if result.resumed_rows else ""
    click.echo(f"imported {total} scenes ({len(result.bad)} bad) to {result.out}{resumed}")


def import_mcap(
    file: str | Path, out: str | Path, shard_size: int = DEFAULT_SHARD_SIZE, overwrite: bool = False,
    progress: bool = True,
) -> ImportResult:
    """Import the scenes of an MCAP file in the documented layout (docs/mcap.md) into scene shards at ``out``."""
    import itertools

    from dreamerad_data.mcap_io.reader import McapLayoutError, iter_mcap_scenes

    scenes = iter_mcap_scenes(file)
    first = next(scenes, None)
    if first is None:  # pragma: no cover - iter_mcap_scenes raises instead
        raise McapLayoutError(f"{file}: no scenes")
    directory = prepare_output_directory(out, kind=SCENE_SHARD_KIND, resume=False, overwrite=overwrite, inputs=[file])
    config = {"importer": "dreamerad_data.mcap_io", "file": Path(file).name, "shard_size": shard_size}
    written = 0
    with scene_writer(directory, config, shard_size, overwrite=overwrite, inputs=[file]) as writer:
        bar = tqdm(desc="import mcap", unit="scene", disable=not progress, mininterval=0.5)
        for scene in itertools.chain([first], scenes):
            scene.validate()
            writer.write(scene)
            written += 1
            bar.update(1)
        bar.close()
    return ImportResult(directory, written, len(writer.manifest.shards), ())


@import_group.command("mcap")
@click.option("--file", "file", type=click.Path(path_type=Path), required=True, help="MCAP file (docs/mcap.md).")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output scene shard directory.")
@click.option(
    "--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Scenes per shard."
)
@click.option("--overwrite", is_flag=True, help="Replace an existing --out.")
def mcap_cli(file: Path, out: Path, shard_size: int, overwrite: bool) -> None:
    """Import the scenes of an MCAP file written in dreamerad's channel layout."""
    result = import_mcap(file, out, shard_size, overwrite)
    click.echo(f"imported {result.scenes_written} scenes to {result.out}")
