"""Worker-side label I/O: a task is one output shard; the worker reads its own scene rows straight from the scene
shard files (by file and row group), labels them and writes the label shard under its temporary name.

The driver plans the tasks (``plan_shard_tasks``: Parquet footers only), hands each worker the run's
``LabelContext`` once (a pool initializer, or one ``ray.put``), and commits the returned ``ShardResult`` records in
shard order (``dreamerad_data.shards.ShardWriter.commit_file``). Every backend runs ``label_shard`` on the same
rows with the same writer settings, so the shards are byte-identical whatever the backend or worker count. Memory
in a worker is one scene row group plus one label row group, whatever the shard size or vocabulary size.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.labels.pipeline import LabelConfig, StageSeconds, label_scene_timed
from dreamerad_data.labels.schema import SceneLabels, label_schema, labels_to_table
from dreamerad_data.scene import Scene
from dreamerad_data.schema import table_to_scenes
from dreamerad_data.storage import is_url, local_path, open_member, url_fs
from dreamerad_data.shards import SHARD_COMPRESSION, TMP_SUFFIX, Manifest, ShardError, sha256_file, shard_name
from eval.pdm.inputs import FloatArray, IntArray


@dataclass(frozen=True)
class SceneSlice:
    """Rows of one scene shard file: its row groups ``row_groups``, of whose rows ``skip`` are skipped and ``take``
    kept."""

    file: str
    row_groups: tuple[int, ...]
    skip: int
    take: int


@dataclass(frozen=True)
class ShardTask:
    """One label shard to make: ``index`` (its ``part-NNNNN`` number), the global scene rows
    ``[first_row, first_row + rows)`` and where they lie in the scene shard files."""

    index: int
    first_row: int
    rows: int
    slices: tuple[SceneSlice, ...]


@dataclass(frozen=True)
class ShardResult:
    """What a worker made: the shard's ``index``, ``rows``, the sha256 of its bytes and the summed stage times."""

    index: int
    rows: int
    sha256: str
    stages: StageSeconds


@dataclass(frozen=True)
class LabelContext:
    """Everything a worker needs, sent to each worker once: the scene directory, the output directory (a path, or
    an fsspec URL every worker can reach), the vocabulary ``[V, 8, 3]``, the label config, the given candidate
    sets (token -> vocabulary rows) or None, the table's K and scenes per row group."""

    scenes: str
    out: str
    vocabulary: FloatArray
    config: LabelConfig
    candidates: Mapping[str, IntArray] | None
    k: int
    row_group_scenes: int

    @property
    def schema(self) -> pa.Schema:
        """The label table schema of this run."""
        return label_schema(self.k, self.config.horizons_s)


def plan_shard_tasks(scenes: str | Path, manifest: Manifest, start_row: int, first_index: int,
                     shard_size: int) -> list[ShardTask]:
    """Tasks for scene rows ``start_row`` on, ``shard_size`` rows each (the last may be shorter), numbered from
    ``first_index``; reads only the scene shards' Parquet footers."""
    groups: list[tuple[str, int, int, int]] = []  # (file, row group, first global row, rows)
    row = 0
    for entry in manifest.shards:
        with open_member(scenes, entry.file) as handle:
            meta = pq.read_metadata(handle)
        for g in range(meta.num_row_groups):
            n = meta.row_group(g).num_rows
            groups.append((entry.file, g, row, n))
            row += n
    if row != manifest.total_rows:
        raise ShardError(f"{scenes}: row groups hold {row} rows, the manifest says {manifest.total_rows}")
    tasks = []
    for index, first in enumerate(range(start_row, manifest.total_rows, shard_size), start=first_index):
        last = min(first + shard_size, manifest.total_rows)
        by_file: dict[str, list[tuple[int, int, int]]] = {}
        for file, g, g_first, n in groups:
            if g_first < last and g_first + n > first:
                by_file.setdefault(file, []).append((g, g_first, n))
        slices = []
        for file, parts in by_file.items():
            skip = max(first - parts[0][1], 0)
            take = min(last, parts[-1][1] + parts[-1][2]) - max(first, parts[0][1])
            slices.append(SceneSlice(file, tuple(g for g, _, _ in parts), skip, take))
        tasks.append(ShardTask(index, first, last - first, tuple(slices)))
    return tasks


def iter_task_scenes(scenes: str, task: ShardTask) -> Iterator[Scene]:
    """The task's scenes in row order, one scene row group in memory at a time."""
    for piece in task.slices:
        where = f"{str(scenes).rstrip('/')}/{piece.file}"
        with open_member(scenes, piece.file) as handle:
            parquet = pq.ParquetFile(handle)
            skip, left = piece.skip, piece.take
            for g in piece.row_groups:
                if left <= 0:
                    break
                table = parquet.read_row_group(g)
                if skip >= table.num_rows:
                    skip -= table.num_rows
                    continue
                part = table.slice(skip, left)
                skip = 0
                left -= part.num_rows
                yield from table_to_scenes(part, where)


def _task_labels(task: ShardTask, context: LabelContext) -> Iterator[tuple[SceneLabels, StageSeconds]]:
    for scene in iter_task_scenes(context.scenes, task):
        if context.candidates is None:
            chosen = None
        elif scene.token not in context.candidates:
            raise ValueError(f"scene {scene.token}: no candidate set given for it")
        else:
            chosen = np.asarray(context.candidates[scene.token])
        yield label_scene_timed(scene, context.vocabulary, context.config, chosen)


def write_label_shard(task: ShardTask, context: LabelContext) -> ShardResult:
    """Label the task's scenes and write ``part-NNNNN.parquet.tmp`` into the output, row group by row group of
    ``row_group_scenes`` scenes, fsynced (for a URL: written locally, then uploaded under that name). The driver
    renames it once the manifest lists it as pending."""
    from threadpoolctl import threadpool_limits

    schema = context.schema
    name = shard_name(task.index) + TMP_SUFFIX
    with tempfile.TemporaryDirectory(prefix="labels-") as staging:
        path = Path(staging) / name if is_url(context.out) else local_path(context.out) / name
        stages, rows, buffer = StageSeconds(), 0, []
        with threadpool_limits(limits=1), pq.ParquetWriter(path, schema, compression=SHARD_COMPRESSION) as writer:
            for labels, seconds in _task_labels(task, context):
                buffer.append(labels)
                stages = stages + seconds
                if len(buffer) == context.row_group_scenes:
                    writer.write_table(labels_to_table(buffer, schema))
                    rows, buffer = rows + len(buffer), []
            if buffer:
                writer.write_table(labels_to_table(buffer, schema))
                rows += len(buffer)
        if rows != task.rows:
            raise ShardError(f"{context.scenes}: shard {task.index} read {rows} scenes, planned {task.rows}")
        with open(path, "rb+") as handle:
            os.fsync(handle.fileno())
        digest = sha256_file(path)
        if is_url(context.out):
            fs, root = url_fs(context.out)
            fs.put_file(str(path), f"{root}/{name}")
    return ShardResult(task.index, rows, digest, stages)
