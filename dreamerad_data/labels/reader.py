"""Streaming, row-group-shuffling reader of label shards for the reward-model trainer.

Yields one dict of numpy arrays per scene (no torch here: wrap the iterator in a ``torch.utils.data.IterableDataset``
and pass ``worker_index`` / ``num_workers`` from ``get_worker_info()``). Memory is one row group at a time; the
order of row groups, and of scenes within each, is a pure function of ``seed`` and ``epoch``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.labels.schema import LABEL_SHARD_KIND, expected_label_schema, table_to_labels
from dreamerad_data.shards import Manifest, ShardError, open_shards


def open_label_shards(directory: str | Path, check_hash: bool = True) -> Manifest:
    """Verify a label shard directory (schema version 2, or 1) and return its manifest (ShardError naming the file
    otherwise)."""
    return open_shards(directory, kind=LABEL_SHARD_KIND, schema=label_shard_schema, check_hash=check_hash)


def label_shard_schema(manifest: Manifest, source: str) -> pa.Schema:
    """The schema the shards of a label directory with ``manifest`` must have."""
    return expected_label_schema(manifest.schema_version, manifest.config, source)


@dataclass(frozen=True)
class RowGroupRef:
    """One row group: shard path, row-group index within it, scene rows."""

    path: Path
    index: int
    rows: int


def row_groups(directory: str | Path, manifest: Manifest) -> list[RowGroupRef]:
    """Every row group of the listed shards, in manifest order."""
    refs = []
    for entry in manifest.shards:
        path = Path(directory) / entry.file
        meta = pq.ParquetFile(path).metadata
        refs.extend(RowGroupRef(path, g, meta.row_group(g).num_rows) for g in range(meta.num_row_groups))
    return refs


class LabelReader:
    """Iterate the scenes of a label directory as dicts: ``token``, ``kind``, ``candidate_index [K]`` int32,
    ``valid [K]`` bool, ``end_delta [K, 3]``, ``sub_scores [K, H, 8]`` float32 (SUB_SCORES order), ``score [K, H]``
    float32, ``human_sub_scores [H, 8]``, ``human_score [H]``, and ``poses [K, 8, 3]`` float32 when a vocabulary
    ``[V, 8, 3]`` is given (zeros where padded).

    ``shuffle`` permutes row groups and the scenes within each (seeded by ``seed`` and ``epoch``); worker
    ``worker_index`` of ``num_workers`` reads every ``num_workers``-th row group of that permutation.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        seed: int = 0,
        shuffle: bool = True,
        vocabulary: np.ndarray | None = None,
        worker_index: int = 0,
        num_workers: int = 1,
    ) -> None:
        if not 0 <= worker_index < num_workers:
            raise ValueError(f"worker_index {worker_index} must lie in [0, {num_workers})")
        self.directory = Path(directory)
        self.manifest = open_label_shards(directory)
        self.groups = row_groups(directory, self.manifest)
        self.seed = seed
        self.shuffle = shuffle
        self.vocabulary = None if vocabulary is None else np.asarray(vocabulary, dtype=np.float32)
        self.worker_index = worker_index
        self.num_workers = num_workers
        size = self.manifest.config.get("vocabulary", {}).get("size")
        if self.vocabulary is not None and size is not None and self.vocabulary.shape[0] != size:
            raise ShardError(f"{directory}: labels index a {size}-entry vocabulary, got {self.vocabulary.shape[0]}")

    def __len__(self) -> int:
        """Scenes this worker yields per epoch."""
        return sum(g.rows for g in self._my_groups(0))

    def _my_groups(self, epoch: int) -> list[RowGroupRef]:
        order = np.arange(len(self.groups))
        if self.shuffle:
            order = np.random.default_rng([self.seed, epoch]).permutation(len(self.groups))
        return [self.groups[i] for i in order[self.worker_index :: self.num_workers]]

    def iter_epoch(self, epoch: int = 0) -> Iterator[dict[str, Any]]:
        """Scenes of one epoch in this reader's order."""
        rng = np.random.default_rng([self.seed, epoch, 1 + self.worker_index])
        for group in self._my_groups(epoch):
            table = pq.ParquetFile(group.path).read_row_group(group.index)
            scenes = table_to_labels(table)
            order = rng.permutation(len(scenes)) if self.shuffle else range(len(scenes))
            for i in order:
                yield self._sample(scenes[i])

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return self.iter_epoch(0)

    def _sample(self, labels: Any) -> dict[str, Any]:
        sample: dict[str, Any] = {
            "token": labels.token,
            "kind": labels.kind,
            "candidate_index": labels.candidate_index,
            "valid": labels.candidate_valid,
            "end_delta": labels.end_delta.astype(np.float32),
            "sub_scores": labels.sub_scores.astype(np.float32),
            "score": labels.score.astype(np.float32),
            "human_sub_scores": labels.human_sub_scores.astype(np.float32),
            "human_score": labels.human_score.astype(np.float32),
        }
        if self.vocabulary is not None:
            poses = np.zeros((labels.candidate_index.shape[0],) + self.vocabulary.shape[1:], dtype=np.float32)
            poses[labels.candidate_valid] = self.vocabulary[labels.candidate_index[labels.candidate_valid]]
            sample["poses"] = poses
        return sample
