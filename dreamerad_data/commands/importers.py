"""``dreamerad import``: bring other tools' data in as scene shards.

``import_navsim_cache`` is the plain typed function; the click command below is a thin wrapper that prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click
from tqdm import tqdm

from dreamerad_data.importers.navsim import (
    IMPORTER,
    BadEntry,
    CacheError,
    import_log,
    log_groups,
    read_cache_index,
)
from dreamerad_data.scene import SPLITS, Scene
from dreamerad_data.scene_shards import SCENE_SHARD_KIND, scene_writer
from dreamerad_data.shards import prepare_output_directory

#: Rows per shard unless told otherwise.
DEFAULT_SHARD_SIZE = 500


@dataclass(frozen=True)
class ImportResult:
    """Outcome of an import: where, scenes written, shard count, and every entry that was not imported."""

    out: Path
    scenes_written: int
    shards: int
    bad: tuple[BadEntry, ...]


def import_navsim_cache(
    cache: str | Path,
    out: str | Path,
    split: str = "test",
    shard_size: int = DEFAULT_SHARD_SIZE,
    skip_bad: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> ImportResult:
    """Import every scene of a NavSim metric cache folder into scene shards under ``out``.

    Without ``skip_bad`` the first bad entry (missing file, unlisted file, corrupt xz, refused global, invalid
    scene) raises CacheError before the output is completed; with it bad entries are listed in the result.
    """
    if split not in SPLITS:
        raise ValueError(f"--split must be one of {', '.join(SPLITS)}, got {split!r}")
    directory = prepare_output_directory(out, kind=SCENE_SHARD_KIND, resume=False, overwrite=overwrite, inputs=[cache])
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
    written = 0
    with scene_writer(directory, config, shard_size, overwrite=overwrite, inputs=[cache]) as writer:
        bar = tqdm(
            total=len(index.entries), desc="import navsim-cache", unit="scene", disable=not progress, mininterval=0.5
        )
        for entries in log_groups(index.entries):
            bar.set_postfix_str(entries[0].log_name, refresh=False)
            for item in import_log(entries, split, skip_bad):
                if isinstance(item, Scene):
                    writer.write(item)
                    written += 1
                else:
                    bad.append(item)
            bar.update(len(entries))
        bar.close()
    return ImportResult(directory, written, len(writer.manifest.shards), tuple(bad))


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
def navsim_cache_cli(
    cache: Path, out: Path, split: str, shard_size: int, skip_bad: bool, overwrite: bool
) -> None:
    """Import a NavSim metric cache (no nuplan / navsim needed; pickles never run code)."""
    result = import_navsim_cache(cache, out, split, shard_size, skip_bad, overwrite)
    for entry in result.bad:
        click.echo(f"bad: {entry.token or '-'} {entry.path}: {entry.reason}", err=True)
    click.echo(f"imported {result.scenes_written} scenes ({len(result.bad)} bad) to {result.out}")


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
