"""Scene shard directories: write scenes to rolling Parquet shards, read them back, look one up by token."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pyarrow.compute as pc

from dreamerad_data.scene import Scene
from dreamerad_data.schema import SCENE_SCHEMA, check_table_schema, scenes_to_table, table_to_scenes
from dreamerad_data.shards import Manifest, ShardError, ShardWriter, iter_tables, open_shards, read_shard

SCENE_SHARD_KIND = "scenes"


def scene_writer(
    directory: str | Path,
    config: dict[str, Any],
    shard_size: int,
    resume: bool = False,
    overwrite: bool = False,
    inputs: Sequence[str | Path] = (),
) -> ShardWriter[Scene]:
    """A ShardWriter for scenes (validates nothing itself: callers validate each scene before writing)."""
    return ShardWriter(
        directory,
        kind=SCENE_SHARD_KIND,
        schema=SCENE_SCHEMA,
        to_table=scenes_to_table,
        config=config,
        shard_size=shard_size,
        resume=resume,
        overwrite=overwrite,
        inputs=inputs,
    )


def open_scene_shards(directory: str | Path, check_hash: bool = True) -> Manifest:
    """Verify a scene shard directory and return its manifest (ShardError naming the file otherwise)."""
    return open_shards(directory, kind=SCENE_SHARD_KIND, schema=SCENE_SCHEMA, check_hash=check_hash)


def iter_scene_tables(directory: str | Path, columns: list[str] | None = None) -> Iterator[Any]:
    """Yield the verified shard tables of a scene directory (optionally only some columns)."""
    manifest = open_scene_shards(directory)
    for path, table in iter_tables(directory, manifest, columns):
        if columns is None:
            check_table_schema(table, str(path))
        yield table


def read_scenes(directory: str | Path) -> Iterator[Scene]:
    """Yield every scene of a verified shard directory, shard by shard (memory stays at one shard)."""
    manifest = open_scene_shards(directory)
    for path, table in iter_tables(directory, manifest):
        yield from table_to_scenes(table, str(path))


def find_scene(directory: str | Path, token: str) -> Scene:
    """The scene with ``token``; ShardError naming the directory and token when absent."""
    manifest = open_scene_shards(directory)
    for path, tokens in iter_tables(directory, manifest, columns=["token"]):
        if pc.any(pc.equal(tokens.column("token"), token)).as_py():
            shard = read_shard(path)
            return table_to_scenes(shard.filter(pc.equal(shard.column("token"), token)), str(path))[0]
    raise ShardError(f"{directory}: no scene with token {token!r}")
