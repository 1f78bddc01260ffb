"""A label run: scenes + vocabulary -> label shards (one row per scene) with a manifest, resumable.

Scenes are labelled in the scene directory's order and written in that order, so a run is a pure function of its
inputs (identical shards for identical inputs, whatever the backend or worker count). Resume restarts after the
last complete shard: rows are scenes, so no scene is lost or written twice. Outputs go to a local directory or any
fsspec URL (``memory://``, ``s3://`` ...): remote shards are staged in a local temporary directory and uploaded
shard by shard, each before the manifest that lists it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from dreamerad_data.labels.backends import Task, run_backend
from dreamerad_data.labels.pipeline import DEFAULT_LABEL_CONFIG, LabelConfig, StageSeconds
from dreamerad_data.labels.schema import LABEL_SHARD_KIND, label_schema, labels_to_table
from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import open_scene_shards
from dreamerad_data.schema import table_to_scenes
from dreamerad_data.shards import (
    LEGACY_MANIFEST_NAME,
    MANIFEST_NAME,
    Manifest,
    ShardError,
    ShardWriter,
    manifest_bytes,
    prepare_output_directory,
    read_manifest,
    read_shard,
)
from dreamerad_data.vocab import check_vocabulary, vocabulary_hash
from eval.pdm.inputs import FloatArray, IntArray

#: Scenes per label shard unless told otherwise.
DEFAULT_LABEL_SHARD_SIZE = 256
#: Scenes per row group (the reader shuffles row groups).
DEFAULT_ROW_GROUP_SCENES = 16


@dataclass(frozen=True)
class LabelsResult:
    """Outcome of a run: where, scenes in the output now, scenes this run labelled, shards, summed stage times [s]
    and this run's wall time [s] (including reading and writing)."""

    out: str
    scenes_total: int
    scenes_written: int
    shards: int
    stages: StageSeconds
    wall_s: float


def candidate_sets_hash(candidates: Mapping[str, IntArray]) -> str:
    """sha256 (16 hex digits) of per-scene candidate index sets (token order independent)."""
    digest = hashlib.sha256()
    for token in sorted(candidates):
        digest.update(token.encode() + b"\0" + np.asarray(candidates[token], dtype=np.int64).tobytes())
    return digest.hexdigest()[:16]


def scenes_fingerprint(manifest: Manifest) -> dict[str, Any]:
    """Rows and a hash of the scene shards' hashes: ties a label run to its exact scene inputs."""
    digest = hashlib.sha256("".join(s.sha256 for s in manifest.shards).encode()).hexdigest()[:16]
    return {"rows": manifest.total_rows, "shards_sha256": digest}


def iter_scenes_from(directory: str | Path, manifest: Manifest, start: int) -> Iterator[Scene]:
    """Scenes of a verified scene directory from row ``start`` on (shards before it are not read)."""
    offset = 0
    for entry in manifest.shards:
        if offset + entry.rows <= start:
            offset += entry.rows
            continue
        path = Path(directory) / entry.file
        table = read_shard(path)
        skip = max(start - offset, 0)
        yield from table_to_scenes(table.slice(skip), str(path))
        offset += entry.rows


def _is_remote(out: str | Path) -> bool:
    text = str(out)
    return "://" in text and not text.startswith("file://")


class _Remote:
    """An fsspec directory mirrored from a local staging directory: download for resume, upload new shards.

    The same ownership rule as local outputs (``dreamerad_data.shards``): a remote directory holding anything its
    label manifest does not list is refused, and ``--overwrite`` deletes only the listed files. There is no lock
    on an object store: one writer per URL is the user's to keep (``docs/shards.md``)."""

    def __init__(self, url: str) -> None:
        import fsspec

        self.fs, self.root = fsspec.core.url_to_fs(url)
        self.url = url
        self.uploaded: set[str] = set()
        self.pending: list[str] = []

    def _names(self) -> list[str]:
        if not self.fs.exists(self.root):
            return []
        return sorted(str(p).rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self.root, detail=False))

    def _manifest(self, staging: Path) -> Manifest | None:
        """Copy the remote manifest into ``staging`` and read it (None when the remote directory is empty)."""
        names = self._names()
        if not names:
            return None
        for name in (MANIFEST_NAME, LEGACY_MANIFEST_NAME):
            if name in names:
                (staging / name).write_bytes(self.fs.cat_file(f"{self.root}/{name}"))
                break
        else:
            raise ShardError(f"{self.url}/{names[0]}: --out holds files no dreamerad manifest lists; choose another URL")
        manifest = read_manifest(staging)
        if manifest.kind != LABEL_SHARD_KIND:
            raise ShardError(f"{self.url}: --out holds {manifest.kind!r} shards, not {LABEL_SHARD_KIND!r}; choose another URL")
        own = {s.file for s in manifest.shards} | {MANIFEST_NAME, LEGACY_MANIFEST_NAME}
        pending = {s.file: s.sha256 for s in manifest.pending}
        self.pending = []
        for name in names:
            if name in pending and hashlib.sha256(self.fs.cat_file(f"{self.root}/{name}")).hexdigest() == pending[name]:
                self.pending.append(name)  # uploaded, not yet listed: this writer's own
            elif name not in own:
                raise ShardError(f"{self.url}/{name}: not listed by the label manifest there; refusing to touch {self.url}")
        return manifest

    def prepare(self, staging: Path, resume: bool, overwrite: bool) -> None:
        """Check the remote directory; ``resume``: download its manifest and shards into ``staging``;
        ``overwrite``: delete exactly the files its manifest lists."""
        check = staging / "check"
        check.mkdir()
        manifest = self._manifest(check)
        if manifest is None:
            return
        if overwrite:
            for name in [s.file for s in manifest.shards] + self.pending + [MANIFEST_NAME, LEGACY_MANIFEST_NAME]:
                if self.fs.exists(f"{self.root}/{name}"):
                    self.fs.rm(f"{self.root}/{name}")
        elif resume:
            for path in check.iterdir():
                path.rename(staging / "out" / path.name)
            for entry in manifest.shards:
                (staging / "out" / entry.file).write_bytes(self.fs.cat_file(f"{self.root}/{entry.file}"))
                self.uploaded.add(entry.file)
        else:
            raise ShardError(f"{self.url}: output directory exists and is not empty (use --resume or --overwrite)")

    def sync(self, staging: Path, manifest: Manifest, schema: pa.Schema) -> None:
        """Upload listed shards not yet uploaded, each after a manifest that lists it as pending, then the
        manifest."""
        self.fs.makedirs(self.root, exist_ok=True)
        listed = tuple(s for s in manifest.shards if s.file in self.uploaded)
        for entry in manifest.shards:
            if entry.file not in self.uploaded:
                before = dataclasses.replace(manifest, shards=listed, pending=(entry,), complete=False)
                self.fs.pipe_file(f"{self.root}/{MANIFEST_NAME}", manifest_bytes(before, schema))
                self.fs.pipe_file(f"{self.root}/{entry.file}", (staging / entry.file).read_bytes())
                self.uploaded.add(entry.file)
                listed += (entry,)
        self.fs.pipe_file(f"{self.root}/{MANIFEST_NAME}", (staging / MANIFEST_NAME).read_bytes())
        if self.fs.exists(f"{self.root}/{LEGACY_MANIFEST_NAME}"):
            self.fs.rm(f"{self.root}/{LEGACY_MANIFEST_NAME}")


def run_labels(
    scenes: str | Path,
    vocabulary: FloatArray,
    out: str | Path,
    *,
    config: LabelConfig = DEFAULT_LABEL_CONFIG,
    candidates: Mapping[str, IntArray] | None = None,
    backend: str = "local",
    workers: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    shard_size: int = DEFAULT_LABEL_SHARD_SIZE,
    row_group_scenes: int = DEFAULT_ROW_GROUP_SCENES,
    progress: bool = False,
    extra_inputs: Sequence[str | Path] = (),
) -> LabelsResult:
    """Label every scene of the scene directory ``scenes`` against ``vocabulary [V, 8, 3]`` into shards at ``out``.

    ``candidates`` maps a scene token to its own vocabulary rows (bypassing the filter; every scene needs one).
    ``workers`` 0 labels in this process. ``extra_inputs`` (the vocabulary file, ...) join ``scenes`` among the
    inputs the output must not equal, contain or lie inside.
    """
    from tqdm import tqdm

    config.filter.validate()
    vocabulary = check_vocabulary(vocabulary, "vocabulary")
    started = time.perf_counter()
    scene_manifest = open_scene_shards(scenes)
    # K of the label table: the filter's K, or the largest given candidate set (smaller ones are padded)
    table_k = config.filter.k if candidates is None else max((len(c) for c in candidates.values()), default=1)
    schema = label_schema(table_k, config.horizons_s)
    manifest_config: dict[str, Any] = {
        "producer": "dreamerad_data.labels",
        "scenes": scenes_fingerprint(scene_manifest),
        "vocabulary": {"hash": vocabulary_hash(vocabulary), "size": int(vocabulary.shape[0])},
        "candidates": "filter" if candidates is None else f"given:{candidate_sets_hash(candidates)}",
        "k": table_k,
        "labels": config.to_json(),
        "shard_size": shard_size,
        "row_group_scenes": row_group_scenes,
    }
    total = scene_manifest.total_rows
    with ExitStack() as stack:
        remote = _Remote(str(out)) if _is_remote(out) else None
        inputs = [scenes, *extra_inputs]
        if remote is not None:
            staging = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="labels-")))
            (staging / "out").mkdir()
            remote.prepare(staging, resume, overwrite)
            directory, inputs = staging / "out", []
        else:
            directory = prepare_output_directory(
                out, kind=LABEL_SHARD_KIND, resume=resume, overwrite=overwrite, inputs=inputs
            )
        writer = ShardWriter(
            directory, kind=LABEL_SHARD_KIND, schema=schema, to_table=functools.partial(labels_to_table, schema=schema),
            config=manifest_config,
            shard_size=shard_size, resume=resume, overwrite=overwrite and remote is None, inputs=inputs,
            row_group_size=row_group_scenes,
        )
        stages = StageSeconds()

        def tasks() -> Iterator[Task]:
            for scene in iter_scenes_from(scenes, scene_manifest, start):
                if candidates is None:
                    yield scene, None
                elif scene.token not in candidates:
                    raise ValueError(f"scene {scene.token}: no candidate set given for it")
                else:
                    yield scene, np.asarray(candidates[scene.token])

        with writer:
            start = writer.rows_done
            bar = tqdm(total=total, initial=min(start, total), desc="labels", unit="scene", disable=not progress,
                       mininterval=0.5)
            for labels, seconds in run_backend(backend, tasks(), vocabulary, config, workers):
                writer.write(labels)
                stages = stages + seconds
                bar.update(1)
                if remote is not None and len(writer.manifest.shards) > len(remote.uploaded):
                    remote.sync(directory, writer.manifest, writer.schema)
        bar.close()
        if remote is not None:
            remote.sync(directory, writer.manifest, writer.schema)
    return LabelsResult(
        out=str(out), scenes_total=writer.rows_done, scenes_written=writer.rows_done - start,
        shards=len(writer.manifest.shards), stages=stages, wall_s=time.perf_counter() - started,
    )
