"""A label run: scenes + vocabulary -> label shards (one row per scene) with a manifest, resumable.

Scenes are labelled in the scene directory's order and written in that order, so a run is a pure function of its
inputs (identical shards for identical inputs, whatever the backend or worker count). Resume restarts after the
last complete shard: rows are scenes, so no scene is lost or written twice. Outputs go to a local directory or any
fsspec URL (``memory://``, ``s3://`` ...): remote shards are staged in a local temporary directory and uploaded
shard by shard, each before the manifest that lists it.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dreamerad_data.labels.backends import Task, run_backend
from dreamerad_data.labels.pipeline import DEFAULT_LABEL_CONFIG, LabelConfig, StageSeconds
from dreamerad_data.labels.schema import LABEL_SCHEMA, LABEL_SHARD_KIND, labels_to_table
from dreamerad_data.scene import Scene
from dreamerad_data.scene_shards import open_scene_shards
from dreamerad_data.schema import table_to_scenes
from dreamerad_data.shards import (
    MANIFEST_NAME,
    Manifest,
    ShardError,
    ShardWriter,
    prepare_output_directory,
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


def _check_manifest_kind(text: str, source: str) -> None:
    """Refuse a manifest (JSON ``text`` read from ``source``) that is not a label manifest."""
    try:
        kind = json.loads(text).get("kind")
    except (json.JSONDecodeError, AttributeError):
        raise ShardError(f"{source}: unreadable manifest in --out; choose another output directory") from None
    if kind != LABEL_SHARD_KIND:
        raise ShardError(f"{source}: --out holds {kind!r} shards, not {LABEL_SHARD_KIND!r}; choose another directory")


def _check_foreign(directory: Path) -> None:
    """Refuse an output directory whose manifest is not a label manifest (whatever the flags)."""
    path = directory / MANIFEST_NAME
    if path.is_file():
        _check_manifest_kind(path.read_text(encoding="utf-8"), str(path))


class _Remote:
    """An fsspec directory mirrored from a local staging directory: download for resume, upload new shards."""

    def __init__(self, url: str) -> None:
        import fsspec

        self.fs, self.root = fsspec.core.url_to_fs(url)
        self.url = url
        self.uploaded: set[str] = set()

    def download(self, staging: Path) -> None:
        """Copy the remote manifest and the shards it lists into ``staging`` (nothing when absent)."""
        manifest_path = f"{self.root}/{MANIFEST_NAME}"
        if not self.fs.exists(manifest_path):
            return
        (staging / MANIFEST_NAME).write_bytes(self.fs.cat_file(manifest_path))
        for entry in json.loads((staging / MANIFEST_NAME).read_text(encoding="utf-8"))["shards"]:
            (staging / entry["file"]).write_bytes(self.fs.cat_file(f"{self.root}/{entry['file']}"))
            self.uploaded.add(entry["file"])

    def sync(self, staging: Path, manifest: Manifest) -> None:
        """Upload listed shards not yet uploaded, then the manifest."""
        self.fs.makedirs(self.root, exist_ok=True)
        for entry in manifest.shards:
            if entry.file not in self.uploaded:
                self.fs.pipe_file(f"{self.root}/{entry.file}", (staging / entry.file).read_bytes())
                self.uploaded.add(entry.file)
        self.fs.pipe_file(f"{self.root}/{MANIFEST_NAME}", (staging / MANIFEST_NAME).read_bytes())

    def check_foreign(self) -> None:
        """Refuse a remote directory whose manifest is not a label manifest."""
        manifest_path = f"{self.root}/{MANIFEST_NAME}"
        if self.fs.exists(manifest_path):
            _check_manifest_kind(self.fs.cat_file(manifest_path).decode("utf-8"), f"{self.url}/{MANIFEST_NAME}")

    def is_nonempty(self) -> bool:
        """True when the remote directory exists and holds anything."""
        return bool(self.fs.exists(self.root) and self.fs.ls(self.root))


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
) -> LabelsResult:
    """Label every scene of the scene directory ``scenes`` against ``vocabulary [V, 8, 3]`` into shards at ``out``.

    ``candidates`` maps a scene token to its own vocabulary rows (bypassing the filter; every scene needs one).
    ``workers`` 0 labels in this process.
    """
    from tqdm import tqdm

    config.filter.validate()
    vocabulary = check_vocabulary(vocabulary, "vocabulary")
    started = time.perf_counter()
    scene_manifest = open_scene_shards(scenes)
    manifest_config: dict[str, Any] = {
        "producer": "dreamerad_data.labels",
        "scenes": scenes_fingerprint(scene_manifest),
        "vocabulary": {"hash": vocabulary_hash(vocabulary), "size": int(vocabulary.shape[0])},
        "candidates": "filter" if candidates is None else f"given:{candidate_sets_hash(candidates)}",
        "labels": config.to_json(),
        "shard_size": shard_size,
        "row_group_scenes": row_group_scenes,
    }
    total = scene_manifest.total_rows
    with ExitStack() as stack:
        remote = _Remote(str(out)) if _is_remote(out) else None
        if remote is not None:
            directory = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="labels-")))
            remote.check_foreign()
            if remote.is_nonempty():
                if overwrite:
                    remote.fs.rm(remote.root, recursive=True)
                elif resume:
                    remote.download(directory)
                else:
                    raise ShardError(f"{out}: output directory exists and is not empty (use --resume or --overwrite)")
        else:
            _check_foreign(Path(out))
            directory = prepare_output_directory(out, resume=resume, overwrite=overwrite)
        writer = ShardWriter(
            directory, kind=LABEL_SHARD_KIND, schema=LABEL_SCHEMA, to_table=labels_to_table, config=manifest_config,
            shard_size=shard_size, resume=resume, row_group_size=row_group_scenes,
        )
        start = writer.rows_done
        stages = StageSeconds()
        bar = tqdm(total=total, initial=min(start, total), desc="labels", unit="scene", disable=not progress,
                   mininterval=0.5)

        def tasks() -> Iterator[Task]:
            for scene in iter_scenes_from(scenes, scene_manifest, start):
                if candidates is None:
                    yield scene, None
                elif scene.token not in candidates:
                    raise ValueError(f"scene {scene.token}: no candidate set given for it")
                else:
                    yield scene, np.asarray(candidates[scene.token])

        with writer:
            for labels, seconds in run_backend(backend, tasks(), vocabulary, config, workers):
                writer.write(labels)
                stages = stages + seconds
                bar.update(1)
                if remote is not None and len(writer.manifest.shards) > len(remote.uploaded):
                    remote.sync(directory, writer.manifest)
        bar.close()
        if remote is not None:
            remote.sync(directory, writer.manifest)
    return LabelsResult(
        out=str(out), scenes_total=writer.rows_done, scenes_written=writer.rows_done - start,
        shards=len(writer.manifest.shards), stages=stages, wall_s=time.perf_counter() - started,
    )
