"""Write and read latent shards; the reader groups frames into clips and checks shapes and missing frames."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from dreamerad_data.latents.schema import (
    ACTION_DIM,
    FRAMES,
    LATENT_SCHEMA,
    LATENT_SHARD_KIND,
    LatentFrame,
    latent_schema,
    latents_to_table,
)
from dreamerad_data.shards import MANIFEST_NAME, Manifest, ShardError, ShardWriter, iter_tables, open_shards


class LatentShardError(ShardError):
    """A latent shard directory is inconsistent: wrong latent size, missing or repeated frames (message says which)."""


@dataclass(frozen=True)
class LatentClip:
    """All frames of one (token, trajectory): ``latents [F, L, C] float16`` and ``actions [F, 3] float32`` in
    FRAMES order (F = 12: history -3..0, future 1..8)."""

    token: str
    trajectory_id: int
    latents: npt.NDArray[np.float16]
    actions: npt.NDArray[np.float32]


def _latent_shape(config: dict[str, Any], source: str) -> tuple[int, int]:
    """(L, C) from a manifest config; LatentShardError naming the manifest when absent or not positive."""
    try:
        tokens, channels = int(config["latent_tokens"]), int(config["latent_channels"])
    except (KeyError, TypeError, ValueError):
        raise LatentShardError(f"{source}: config needs integer 'latent_tokens' and 'latent_channels'") from None
    if tokens < 1 or channels < 1:
        raise LatentShardError(f"{source}: latent shape must be positive, got L={tokens}, C={channels}")
    return tokens, channels


def expected_latent_schema(manifest: Manifest, source: str) -> pa.Schema:
    """The schema a latent directory's shards must have: ``latent_schema(L * C)`` of its manifest's config."""
    want = int((LATENT_SCHEMA.metadata or {})[b"schema_version"])
    if manifest.schema_version != want:
        raise LatentShardError(f"{source}: schema version {manifest.schema_version}, this toolkit reads version {want}")
    tokens, channels = _latent_shape(manifest.config, source)
    return latent_schema(tokens * channels)


def open_latent_shards(directory: str | Path, check_hash: bool = True) -> Manifest:
    """Verify a latent shard directory (kind, version, shard hashes, rows and schema) and return its manifest."""
    return open_shards(directory, kind=LATENT_SHARD_KIND, schema=expected_latent_schema, check_hash=check_hash)


def latent_writer(
    directory: str | Path,
    config: dict[str, Any],
    shard_size: int,
    resume: bool = False,
    overwrite: bool = False,
    inputs: Sequence[str | Path] = (),
) -> ShardWriter[LatentFrame]:
    """ShardWriter of LatentFrame rows; ``config`` must name ``latent_tokens`` L and ``latent_channels`` C."""
    tokens, channels = _latent_shape(config, f"{directory}")
    size = tokens * channels
    return ShardWriter(
        directory,
        kind=LATENT_SHARD_KIND,
        schema=latent_schema(size),
        to_table=lambda rows: latents_to_table(rows, size),
        config=config,
        shard_size=shard_size,
        resume=resume,
        overwrite=overwrite,
        inputs=inputs,
    )


def iter_latent_clips(
    directory: str | Path, check_hash: bool = True, shard_order: Sequence[int] | None = None
) -> Iterator[LatentClip]:
    """Verified latent shards -> LatentClips as soon as their 12 frames are read, shard by shard (manifest order, or
    the manifest indices ``shard_order``). Memory holds one shard and the clips still missing frames: one or two
    when a writer writes each clip's frames together, as ``dreamerad latents`` does. LatentShardError on a latent
    whose size is not L * C, on a missing or repeated frame, or on a frame outside FRAMES."""
    manifest = open_latent_shards(directory, check_hash=check_hash)
    tokens, channels = _latent_shape(manifest.config, str(Path(directory) / MANIFEST_NAME))
    size = tokens * channels
    if shard_order is not None:
        manifest = dataclasses.replace(manifest, shards=tuple(manifest.shards[k] for k in shard_order))
    pending: dict[tuple[str, int], dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    done: set[tuple[str, int]] = set()
    for path, table in iter_tables(directory, manifest):
        latent_type = table.schema.field("latent").type
        if not pa.types.is_fixed_size_list(latent_type) or latent_type.list_size != size:
            raise LatentShardError(
                f"{path}: latent column is {latent_type}, expected fixed_size_list<halffloat, {size}> "
                f"(L={tokens} x C={channels} from the manifest)"
            )
        latents = table.column("latent").combine_chunks().flatten().to_numpy(zero_copy_only=False)
        actions = table.column("action").combine_chunks().flatten().to_numpy(zero_copy_only=False)
        latents = latents.astype(np.float16).reshape(table.num_rows, tokens, channels)
        actions = actions.astype(np.float32).reshape(table.num_rows, ACTION_DIM)
        for r, (token, trajectory, frame) in enumerate(
            zip(table.column("token").to_pylist(), table.column("trajectory_id").to_pylist(), table.column("frame").to_pylist())
        ):
            key = (token, trajectory)
            frames = pending.setdefault(key, {})
            if frame not in FRAMES:
                raise LatentShardError(f"{path}: {token!r} trajectory {trajectory}: frame {frame} outside {FRAMES[0]}..{FRAMES[-1]}")
            if frame in frames or key in done:
                raise LatentShardError(f"{path}: {token!r} trajectory {trajectory}: frame {frame} appears twice")
            frames[frame] = (latents[r], actions[r])
            if len(frames) == len(FRAMES):
                del pending[key]
                done.add(key)
                yield LatentClip(
                    token=token,
                    trajectory_id=trajectory,
                    latents=np.stack([frames[f][0] for f in FRAMES]),
                    actions=np.stack([frames[f][1] for f in FRAMES]),
                )
    if pending:  # clips the shards never completed; the first one (by token, trajectory) is named
        (token, trajectory), frames = min(pending.items())
        missing = [f for f in FRAMES if f not in frames]
        raise LatentShardError(f"{directory}: {token!r} trajectory {trajectory}: missing frames {missing}")


def read_latent_clips(directory: str | Path, check_hash: bool = True) -> Iterator[LatentClip]:
    """Every clip of the latent shards in (token, trajectory_id) order (all held in memory to sort them; stream
    with ``iter_latent_clips``). Errors as ``iter_latent_clips``."""
    clips = sorted(iter_latent_clips(directory, check_hash), key=lambda clip: (clip.token, clip.trajectory_id))
    yield from clips
