"""``dreamerad import``: bring other tools' data in as scene shards.

``import_navsim_cache`` and ``import_navsim_logs`` are the plain typed functions; the click commands below are thin
wrappers that print.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
from tqdm import tqdm

from dreamerad_data.extras import require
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
from dreamerad_data.importers.navsim_builder import IMPORTER as LOGS_IMPORTER
from dreamerad_data.importers.navsim_builder import (
    BadScene,
    LogUnit,
    LogUnitSettings,
    build_unit,
    map_identity,
    window_tokens,
)
from dreamerad_data.maps import DEFAULT_MAP_VERSION
from dreamerad_data.parallel import BACKENDS, check_backend, ordered_map
from dreamerad_data.scene import SPLITS, Scene
from dreamerad_data.scene_shards import SCENE_SHARD_KIND, scene_writer
from dreamerad_data.shards import ShardError, ShardWriter, prepare_output_directory, read_shard
from eval.pdm.closed import DEFAULT_CLOSED_CONFIG

#: Rows per shard unless told otherwise.
DEFAULT_SHARD_SIZE = 500


@dataclass(frozen=True)
class ImportResult:
    """Outcome of an import: where, scenes written by this run, shard count, every entry that was not imported, and
    (after ``--resume``) the scenes the interrupted run had written."""

    out: Path
    scenes_written: int
    shards: int
    bad: tuple[BadEntry | BadScene, ...]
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


@dataclass(frozen=True)
class LogsImportResult(ImportResult):
    """An ``import navsim-logs`` result; with a scene filter, how many of its log names are no log of ``--logs``
    and how many of its tokens are no scene written or reported bad (absent, without route, past ``max_scenes``).
    """

    log_names_not_found: int = 0
    tokens_not_found: int = 0


#: Suffixes of a NavSim scene-filter YAML (``train_test_split/scene_filter/*.yaml``); any other file is text.
FILTER_YAML_SUFFIXES = (".yaml", ".yml")


def read_name_list(path: str | Path, key: str, flag: str) -> list[str]:
    """The names of ``path``: a NavSim scene-filter YAML's ``key`` list (``log_names`` / ``tokens``) or a text
    file, one name a line (blank lines and ``#`` comments skipped). ``ValueError`` naming ``flag``."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"{flag} {path}: {exc.strerror or exc}") from None
    if path.suffix.lower() not in FILTER_YAML_SUFFIXES:
        names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
        return [name for name in names if name]
    try:
        import yaml
    except ImportError:
        raise ValueError(f"{flag} {path}: reading a scene-filter YAML needs PyYAML (pip install pyyaml); "
                         "or give a text file, one name a line") from None  # fmt: skip
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{flag} {path}: not YAML ({str(exc).splitlines()[0]})") from None
    names = data.get(key) if isinstance(data, dict) else None
    if not isinstance(names, list) or not all(isinstance(n, (str, int)) for n in names):
        raise ValueError(f"{flag} {path}: no {key}: list of names in it")
    return [str(n) for n in names]


def _name_list_identity(names: Sequence[str]) -> dict[str, object]:
    """A filter list in a manifest: its distinct names' count and the sha256 of them sorted, one a line."""
    distinct = sorted(set(names))
    return {"count": len(distinct), "sha256": hashlib.sha256("\n".join(distinct).encode()).hexdigest()}


def _max_scenes_files(
    files: list[Path], tokens: frozenset[str] | None, max_scenes: int
) -> tuple[list[Path], int | None]:
    """The logs ``filter_scenes`` reads before it has ``max_scenes`` scenes (it counts the windows the token filter
    keeps, log after log) and how many of the last one's it takes (None: all). An unreadable log counts none."""
    taken = 0
    for k, path in enumerate(files):
        count = len(window_tokens(path, tokens) or [])
        if taken + count >= max_scenes:
            return files[: k + 1], max_scenes - taken
        taken += count
    return files, None


def import_navsim_logs(
    logs: str | Path,
    maps: str | Path,
    out: str | Path,
    split: str,
    shard_size: int = DEFAULT_SHARD_SIZE,
    skip_bad: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    resume: bool = False,
    workers: int = 0,
    backend: str = "local",
    map_version: str = DEFAULT_MAP_VERSION,
    log_names: Sequence[str] | None = None,
    tokens: Sequence[str] | None = None,
    max_scenes: int | None = None,
) -> LogsImportResult:
    """Build every scene of the NavSim logs ``logs/*.pkl`` (file-name order) from the logs and the nuPlan maps
    under ``maps``, as NavSim's metric caching does (``dreamerad_data.importers.navsim_builder``), into scene
    shards under ``out``.

    ``log_names``, ``tokens``, ``max_scenes`` are NavSim's ``SceneFilter`` fields, applied as ``filter_scenes``
    does: only the logs named, of their windows (after ``has_route``) those whose current frame is a token, and
    the first ``max_scenes`` of those in log order (counted before building: a bad scene counts). They are recorded
    in the manifest config, so ``resume`` with another filter is refused.

    A log is the unit of work (``build_unit``: read, cut, map neighbourhood, PDM-Closed on its scenes in
    batches), run in this process (``workers`` 0) or on ``workers`` processes / Ray; each process reads and indexes
    a map once. Logs come back in order, so the shards are the same bytes whatever ``workers`` and ``backend``.
    Without ``skip_bad`` the first bad log or scene raises ``LogError``; with it each is listed in the result.
    ``resume`` continues an interrupted import: the log holding the last written scene is built again and its
    scenes already written are dropped; with ``skip_bad`` the logs before it are read again for their report lines.
    """
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    check_backend(backend, workers)
    require("pyproj", "import navsim-logs")  # the maps are re-projected with it (extra 'maps')
    logs, maps = Path(logs), Path(maps)
    if not logs.is_dir():
        raise ValueError(f"--logs {logs}: not a folder")
    files = sorted(p for p in logs.glob("*.pkl") if p.is_file())
    if not files:
        raise ValueError(f"--logs {logs}: no NavSim logs (*.pkl) in it")
    if max_scenes is not None and max_scenes < 1:
        raise ValueError(f"--max-scenes must be at least 1, got {max_scenes}")
    scene_filter: dict[str, object] = {}
    log_names_not_found = 0
    if log_names is not None:
        wanted = set(log_names)
        log_names_not_found = len(wanted - {p.stem for p in files})
        files = [p for p in files if p.stem in wanted]
        if not files:
            raise ValueError(f"--log-names: none of its {len(wanted)} log names is a log in --logs {logs}")
        scene_filter["log_names"] = _name_list_identity(log_names)
    token_set = frozenset(tokens) if tokens is not None else None
    if tokens is not None:
        scene_filter["tokens"] = _name_list_identity(tokens)
    limits: dict[Path, int] = {}
    if max_scenes is not None:
        scene_filter["max_scenes"] = max_scenes
        files, limit = _max_scenes_files(files, token_set, max_scenes)
        if limit is not None:
            limits[files[-1]] = limit
    maps_identity = map_identity(maps, map_version)
    directory = prepare_output_directory(
        out, kind=SCENE_SHARD_KIND, resume=resume, overwrite=overwrite, inputs=[logs, maps]
    )
    settings = LogUnitSettings(maps, map_version, split, skip_bad, token_set)
    config: dict[str, Any] = {
        "importer": LOGS_IMPORTER,
        "logs": logs.name,
        "log_files": [p.name for p in files],
        "maps": maps.name,
        **maps_identity,
        "split": split,
        "shard_size": shard_size,
        "skip_bad": skip_bad,
        "closed_config": dataclasses.asdict(DEFAULT_CLOSED_CONFIG),
    }
    if scene_filter:  # absent without a filter, so manifests from before the filter resume as they did
        config["scene_filter"] = scene_filter
    written = 0
    bad: list[BadEntry | BadScene] = []
    found: set[str] = set()
    with scene_writer(
        directory, config, shard_size, resume=resume, overwrite=overwrite, inputs=[logs, maps]
    ) as writer:
        resumed = writer.rows_done
        units = _log_units(writer, files, skip_bad, limits)
        found.update(token for unit in units for token in unit.written)
        results = ordered_map(build_unit, units, workers=workers, backend=backend, shared=settings)
        with closing(results), tqdm(
            total=len(files), initial=len(files) - sum(not u.check for u in units), desc="import navsim-logs",
            unit="log", disable=not progress, mininterval=0.5,
        ) as bar:  # fmt: skip
            for items, unit in zip(results, units, strict=True):
                bad.extend(item for item in items if isinstance(item, BadScene))
                if unit.check:
                    continue
                scenes = [item for item in items if isinstance(item, Scene)]
                if [s.token for s in scenes[: len(unit.written)]] != list(unit.written):
                    raise ShardError(f"{directory}: --resume: log {unit.path.name} changed since the interrupted "
                                     "import (its scenes differ from the written ones); use --overwrite")  # fmt: skip
                for scene in scenes[len(unit.written) :]:
                    writer.write(scene)
                    written += 1
                found.update(s.token for s in scenes)
                bar.set_postfix_str(unit.path.stem, refresh=False)
                bar.update(1)
    found.update(item.token for item in bad if isinstance(item, BadScene) and item.token is not None)
    tokens_not_found = len(token_set - found) if token_set is not None else 0
    return LogsImportResult(directory, written, len(writer.manifest.shards), tuple(bad), resumed,
                            log_names_not_found, tokens_not_found)  # fmt: skip


def _log_units(
    writer: ShardWriter[Scene], files: list[Path], skip_bad: bool, limits: dict[Path, int] | None = None
) -> list[LogUnit]:
    """The units of work: every log, or after an interrupted run the log of the last written scene (with the tokens
    written of it) and the logs after it, preceded with ``skip_bad`` by the logs before it to check again.
    ``limits``: the logs of which only the first so many filtered windows are taken (``max_scenes``)."""
    limits = limits or {}
    rows: list[tuple[str, str]] = []
    for entry in writer.manifest.shards:
        table = read_shard(writer.directory / entry.file, ["log_name", "token"])
        rows += zip(table.column("log_name").to_pylist(), table.column("token").to_pylist())
    if not rows:
        return [LogUnit(path, limit=limits.get(path)) for path in files]
    position = {path.stem: k for k, path in enumerate(files)}
    order = [position.get(log_name, -1) for log_name, _ in rows]
    if min(order) < 0 or order != sorted(order):
        raise ShardError(
            f"{writer.directory}: --resume: the written scenes do not follow these logs; use --overwrite"
        )
    by_log: dict[int, list[str]] = {}
    for k, (_, token) in zip(order, rows):
        by_log.setdefault(k, []).append(token)
    last = order[-1]
    checks = [LogUnit(files[k], tuple(by_log.get(k, ())), check=True, limit=limits.get(files[k])) for k in range(last)
              ] if skip_bad else []  # fmt: skip
    return checks + [LogUnit(files[last], tuple(by_log[last]), limit=limits.get(files[last]))] + [
        LogUnit(p, limit=limits.get(p)) for p in files[last + 1 :]
    ]


# ---------------------------------------------------------------- click wrappers


@click.group("import")
def import_group() -> None:
    """Import NavSim metric caches, NavSim logs with nuPlan maps, or MCAP files as scene shards."""


def _import_options(bad: str, work: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """The options every NavSim importer takes: shard size, --skip-bad (``bad``: what is reported), --overwrite,
    --resume, --workers (``work``: what a worker does) and --backend."""
    options = [
        click.option("--shard-size", type=int, default=DEFAULT_SHARD_SIZE, show_default=True, help="Scenes per shard."),
        click.option("--skip-bad", is_flag=True, help=f"Report bad {bad} and import the rest instead of stopping."),
        click.option("--overwrite", is_flag=True, help="Replace an existing --out."),
        click.option("--resume", is_flag=True, help="Continue an interrupted import into --out."),
        click.option("--workers", type=click.IntRange(min=0), default=0, show_default=True,
                     help=f"Processes {work}, one log each at a time (0: this process; with ray, 0: all its CPUs)."),
        click.option("--backend", type=click.Choice(BACKENDS), default="local", show_default=True,
                     help="local: a process pool of --workers; ray: the running Ray session, RAY_ADDRESS or a local "
                          "one."),
    ]

    def apply(command: Callable[..., Any]) -> Callable[..., Any]:
        for option in reversed(options):
            command = option(command)
        return command

    return apply


@import_group.command("navsim-cache")
@click.option(
    "--cache", type=click.Path(path_type=Path), required=True, help="Metric cache folder (holds metadata/)."
)
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output scene shard directory.")
@click.option("--split", type=click.Choice(SPLITS), default="test", show_default=True)
@_import_options("entries", "reading the caches")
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


@import_group.command("navsim-logs")
@click.option("--logs", type=click.Path(path_type=Path), required=True,
              help="Folder of NavSim logs (navsim_logs/<split>, the *.pkl files NavSim's SceneLoader reads).")
@click.option("--maps", type=click.Path(path_type=Path), required=True,
              help="nuPlan map root (NUPLAN_MAPS_ROOT: nuplan-maps-v1.0.json and <location>/<version>/map.gpkg).")
@click.option("--split", type=click.Choice(SPLITS), required=True, help="Split the scenes belong to.")
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Output scene shard directory.")
@_import_options("logs and scenes", "building scenes")
@click.option("--log-names", "log_names_file", type=click.Path(path_type=Path), default=None,
              help="Only these logs: a text file, one log name a line, or a NavSim scene-filter YAML (log_names:).")
@click.option("--tokens", "tokens_file", type=click.Path(path_type=Path), default=None,
              help="Only the scenes whose current frame is one of these tokens: a text file, one token a line, or "
                   "a NavSim scene-filter YAML (tokens:).")
@click.option("--max-scenes", type=click.IntRange(min=1), default=None,
              help="Stop after this many scenes (NavSim's max_scenes: the first filtered windows, in log order).")
def navsim_logs_cli(
    logs: Path, maps: Path, split: str, out: Path, shard_size: int, skip_bad: bool, overwrite: bool, resume: bool,
    workers: int, backend: str, log_names_file: Path | None, tokens_file: Path | None, max_scenes: int | None,
) -> None:
    """Build scenes from NavSim logs and nuPlan maps as NavSim's metric caching does (no nuplan / navsim needed)."""
    log_names = read_name_list(log_names_file, "log_names", "--log-names") if log_names_file else None
    tokens = read_name_list(tokens_file, "tokens", "--tokens") if tokens_file else None
    result = import_navsim_logs(
        logs, maps, out, split, shard_size, skip_bad, overwrite, resume=resume, workers=workers, backend=backend,
        log_names=log_names, tokens=tokens, max_scenes=max_scenes,
    )  # fmt: skip
    for entry in result.bad:
        click.echo(f"bad: {entry.reason}", err=True)
    total = result.scenes_written + result.resumed_rows
    resumed = f" ({result.resumed_rows} written before the resume)" if result.resumed_rows else ""
    missing = ""
    if log_names is not None:
        missing += f"; {result.log_names_not_found} of {len(set(log_names))} requested logs not found"
    if tokens is not None:
        missing += f"; {result.tokens_not_found} of {len(set(tokens))} requested tokens not found"
    click.echo(f"imported {total} scenes ({len(result.bad)} bad) to {result.out}{resumed}{missing}")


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
