"""A label run: scenes + vocabulary -> label shards (one row per scene) with a manifest, resumable.

One task per output shard, in the scene directory's order: workers read their scene rows and write their shards
(``shard_tasks``), this process commits them in order, so a run is a pure function of its inputs (identical shards
for identical inputs, whatever the backend or worker count). Resume restarts after the last complete shard: rows
are scenes, so no scene is lost or written twice. Scenes and outputs may be local directories or fsspec URLs every
worker reaches (``s3://``, ``gs://``, ``local://``; ``memory://`` with ``--workers 0`` only): at a URL a worker
uploads its shard under the temporary name and this process moves it once the manifest lists it as pending.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from dreamerad_data.extras import require_filesystem
from dreamerad_data.labels.backends import check_backend, run_shard_tasks
from dreamerad_data.labels.pipeline import DEFAULT_LABEL_CONFIG, LabelConfig, StageSeconds
from dreamerad_data.labels.schema import LABEL_SCHEMA_VERSION, LABEL_SHARD_KIND, label_schema, labels_to_table
from dreamerad_data.labels.shard_tasks import LabelContext, plan_shard_tasks
from dreamerad_data.scene_shards import open_scene_shards
from dreamerad_data.shards import (
    LEGACY_MANIFEST_NAME,
    MANIFEST_NAME,
    TMP_SUFFIX,
    Manifest,
    ShardEntry,
    ShardError,
    ShardWriter,
    config_difference,
    is_temporary,
    manifest_bytes,
    manifest_json_from_parquet,
    prepare_output_directory,
    shard_name,
)
from dreamerad_data.storage import is_url, local_path, url_fs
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


class _RemoteOutput:
    """A label directory at an fsspec URL, written by the workers (each uploads its own ``part-NNNNN.parquet.tmp``)
    and committed by the driver: the manifest lists a shard as pending before it is moved to its final name, and
    as a shard after; the complete manifest comes last.

    The same ownership rule as local outputs (``dreamerad_data.shards``): a remote directory holding anything its
    label manifest does not account for is refused before anything is touched, and ``--overwrite`` deletes only
    the listed shards, the verified pending shard and temporary objects. There is no lock on an object store: one
    writer per URL is the user's to keep (``docs/shards.md``)."""

    def __init__(self, url: str, manifest: Manifest, schema: pa.Schema) -> None:
        require_filesystem(url, f"--out {url}")  # s3:// without s3fs: one line naming the package, nothing written
        self.fs, self.root = url_fs(url)
        self.url = url
        self.manifest = manifest
        self.schema = schema

    def _names(self) -> list[str]:
        if not self.fs.exists(self.root):
            return []
        return sorted(str(p).rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self.root, detail=False))

    def _existing(self, names: list[str]) -> Manifest:
        if MANIFEST_NAME in names:
            source = f"{self.url}/{MANIFEST_NAME}"
            data = manifest_json_from_parquet(pa.BufferReader(self.fs.cat_file(f"{self.root}/{MANIFEST_NAME}")), source)
        elif LEGACY_MANIFEST_NAME in names:
            source = f"{self.url}/{LEGACY_MANIFEST_NAME}"
            data = json.loads(self.fs.cat_file(f"{self.root}/{LEGACY_MANIFEST_NAME}"))
        else:
            raise ShardError(f"{self.url}/{names[0]}: --out holds files no dreamerad manifest lists; choose another URL")
        existing = Manifest.from_json(data, source)
        if existing.kind != LABEL_SHARD_KIND:
            raise ShardError(f"{source}: --out holds {existing.kind!r} shards, not {LABEL_SHARD_KIND!r}; choose another URL")
        return existing

    def _sha256(self, name: str) -> str:
        return hashlib.sha256(self.fs.cat_file(f"{self.root}/{name}")).hexdigest()

    def claim(self, resume: bool, overwrite: bool) -> None:
        """Check what the URL holds, delete only this writer kind's own objects, and put the starting manifest."""
        names = self._names()
        if names:
            existing = self._existing(names)
            listed = {s.file for s in existing.shards}
            pending = {s.file: s.sha256 for s in existing.pending}
            doomed = [n for n in names if n in (MANIFEST_NAME, LEGACY_MANIFEST_NAME)]
            for name in names:
                if name in listed or name in doomed:
                    continue
                if (name in pending and self._sha256(name) == pending[name]) or is_temporary(name):
                    doomed.append(name)
                else:
                    raise ShardError(f"{self.url}/{name}: not listed by the label manifest there; refusing to touch "
                                     f"{self.url}")
            if not (resume or overwrite):
                raise ShardError(f"{self.url}: output directory exists and is not empty (use --resume or --overwrite)")
            if resume:
                difference = config_difference(existing.config, self.manifest.config)
                if difference is not None or existing.schema_version != self.manifest.schema_version:
                    raise ShardError(f"{self.url}: --resume with a different configuration than the one that made it "
                                     f"({difference or 'schema version'})")
                for entry in existing.shards:
                    if entry.file not in names or self._sha256(entry.file) != entry.sha256:
                        raise ShardError(f"{self.url}/{entry.file}: listed in the manifest but missing or changed")
                self.manifest = dataclasses.replace(self.manifest, shards=existing.shards)
            else:
                doomed += sorted(listed)
            for name in doomed:
                if name != MANIFEST_NAME:
                    self.fs.rm(f"{self.root}/{name}")
        self.fs.makedirs(self.root, exist_ok=True)
        self._put()

    def _put(self) -> None:
        self.fs.pipe_file(f"{self.root}/{MANIFEST_NAME}", manifest_bytes(self.manifest, self.schema))

    @property
    def next_shard(self) -> str:
        return shard_name(len(self.manifest.shards))

    def commit_file(self, rows: int, sha256: str) -> None:
        """List the uploaded ``next_shard + '.tmp'`` as pending, move it to its name, list it as a shard."""
        entry = ShardEntry(self.next_shard, rows, sha256)
        self.manifest = dataclasses.replace(self.manifest, pending=(entry,))
        self._put()
        self.fs.mv(f"{self.root}/{entry.file}{TMP_SUFFIX}", f"{self.root}/{entry.file}")
        self.manifest = dataclasses.replace(self.manifest, shards=self.manifest.shards + (entry,), pending=())
        self._put()

    def finish(self) -> None:
        """Mark the manifest complete."""
        self.manifest = dataclasses.replace(self.manifest, complete=True)
        self._put()


def _check_workers_reach(out: str, backend: str, workers: int) -> None:
    """``memory://`` lives in one process: workers in other processes cannot write there."""
    if str(out).startswith("memory://") and (workers > 0 or backend == "ray"):
        raise ShardError(f"{out}: memory:// is private to this process and the workers write their own shards; use "
                         "--workers 0, or a URL every worker reaches (file://, s3://, ...)")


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
    ray_address: str | None = None,
) -> LabelsResult:
    """Label every scene of the scene directory ``scenes`` against ``vocabulary [V, 8, 3]`` into shards at ``out``.

    One task per output shard: a worker reads the task's scene rows from the scene shard files, labels them and
    writes the shard under its temporary name; this process only plans the tasks and commits the shards in order.
    ``candidates`` maps a scene token to its own vocabulary rows (bypassing the filter; every scene needs one).
    ``workers`` 0 labels in this process. ``extra_inputs`` (the vocabulary file, ...) join ``scenes`` among the
    inputs the output must not equal, contain or lie inside. ``ray_address`` joins a Ray cluster (else
    ``RAY_ADDRESS``, else a local Ray session) with ``backend="ray"``.
    """
    from tqdm import tqdm

    check_backend(backend, workers)
    vocabulary = check_vocabulary(vocabulary, "vocabulary")
    config.filter.validate(int(vocabulary.shape[0]))
    if shard_size < 1 or row_group_scenes < 1:
        raise ShardError(f"{out}: --shard-size and --row-group-scenes must be >= 1, got {shard_size}, {row_group_scenes}")
    started = time.perf_counter()
    scene_manifest = open_scene_shards(scenes)
    # K of the label table: the filter's K, or the largest given candidate set (smaller ones are padded)
    table_k = config.filter.k if candidates is None else max((len(c) for c in candidates.values()), default=1)
    schema = label_schema(table_k, config.horizons_s)
    manifest_config: dict[str, Any] = {
        "producer": "dreamerad_data.labels",
        "scenes": scenes_fingerprint(scene_manifest),
        # the hash of the 8-pose (0.5 s) form identifies the vocabulary downstream (latents, GRPO, render) whatever
        # the sampling scored here; "poses" says which (8 at 0.5 s, or 40 at 0.1 s)
        "vocabulary": {"hash": vocabulary_hash(check_vocabulary(vocabulary, "vocabulary", subsample=True)),
                       "size": int(vocabulary.shape[0]), "poses": int(vocabulary.shape[1])},
        "candidates": "filter" if candidates is None else f"given:{candidate_sets_hash(candidates)}",
        "k": table_k,
        "labels": config.to_json(),
        "shard_size": shard_size,
        "row_group_scenes": row_group_scenes,
    }
    total = scene_manifest.total_rows
    remote = is_url(out)
    if remote:
        _check_workers_reach(str(out), backend, workers)
        output: ShardWriter[Any] | _RemoteOutput = _RemoteOutput(
            str(out), Manifest(LABEL_SHARD_KIND, LABEL_SCHEMA_VERSION, json.loads(json.dumps(manifest_config))), schema)
        directory = str(out)
    else:
        path = prepare_output_directory(
            local_path(out), kind=LABEL_SHARD_KIND, resume=resume, overwrite=overwrite,
            inputs=[scenes, *extra_inputs],
        )
        output = ShardWriter(
            path, kind=LABEL_SHARD_KIND, schema=schema, to_table=functools.partial(labels_to_table, schema=schema),
            config=manifest_config, shard_size=shard_size, resume=resume, overwrite=overwrite,
            inputs=[scenes, *extra_inputs], row_group_size=row_group_scenes,
        )
        directory = str(path)
    context = LabelContext(str(scenes), directory, vocabulary, config, candidates, table_k, row_group_scenes)
    stages = StageSeconds()
    with ExitStack() as stack:
        if isinstance(output, _RemoteOutput):
            output.claim(resume, overwrite)
        else:
            stack.enter_context(output)
        start, first_index = output.manifest.total_rows, len(output.manifest.shards)
        tasks = plan_shard_tasks(scenes, scene_manifest, start, first_index, shard_size)
        bar = tqdm(total=total, initial=min(start, total), desc="labels", unit="scene", disable=not progress,
                   mininterval=0.5)
        results = run_shard_tasks(backend, tasks, context, workers, ray_address)
        try:
            for result in results:
                if output.next_shard != shard_name(result.index):
                    raise ShardError(f"{out}: shard {result.index} arrived while {output.next_shard} was due")
                output.commit_file(result.rows, result.sha256)
                stages = stages + result.stages
                bar.update(result.rows)
        except BaseException:
            results.close()  # no task runs after this: queued ones are cancelled, running ones finish first
            if not remote:  # this run's uncommitted shards
                for task in tasks:
                    (Path(directory) / (shard_name(task.index) + TMP_SUFFIX)).unlink(missing_ok=True)
            raise
        finally:
            bar.close()
        if isinstance(output, _RemoteOutput):
            output.finish()
    return LabelsResult(
        out=str(out), scenes_total=output.manifest.total_rows, scenes_written=output.manifest.total_rows - start,
        shards=len(output.manifest.shards), stages=stages, wall_s=time.perf_counter() - started,
    )
