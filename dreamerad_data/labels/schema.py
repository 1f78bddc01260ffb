"""The label table: one versioned Arrow schema, one row per scene, candidates as lists of length K.

Per-scene rows keep a scene's labels in one row (resume and sharding never split a scene) and carry the scene
columns once; every candidate column is a list of K entries in the same order, per-horizon columns a list of K
lists of H values. NC and DDC (values 0, 0.5, 1) are float16, the binary metrics uint8, EP and the score float32.
Field-by-field documentation: ``datasets.md`` (label shards).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import BoolArray, FloatArray, IntArray

LABEL_SCHEMA_VERSION = 1
LABEL_SHARD_KIND = "labels"

#: Short column names of the eight sub-scores, in ``eval.pdm.human_filter.SUB_SCORES`` order.
METRIC_COLUMNS: tuple[str, ...] = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")
#: Values each metric can take (EP is continuous in [0, 1]).
ALLOWED_VALUES: dict[str, tuple[float, ...]] = {
    "nc": (0.0, 0.5, 1.0), "dac": (0.0, 1.0), "ddc": (0.0, 0.5, 1.0), "tlc": (0.0, 1.0),
    "ttc": (0.0, 1.0), "lk": (0.0, 1.0), "hc": (0.0, 1.0),
}
#: Storage type per metric column: exact for every value the metric takes.
METRIC_TYPES: dict[str, pa.DataType] = {
    "nc": pa.float16(), "dac": pa.uint8(), "ddc": pa.float16(), "tlc": pa.uint8(),
    "ep": pa.float32(), "ttc": pa.uint8(), "lk": pa.uint8(), "hc": pa.uint8(),
}
assert len(METRIC_COLUMNS) == len(SUB_SCORES)

_STR = pa.string()


def _per_candidate(value_type: pa.DataType) -> pa.DataType:
    return pa.list_(value_type)


def _per_candidate_horizon(value_type: pa.DataType) -> pa.DataType:
    return pa.list_(pa.list_(value_type))


#: The label table schema (version in its metadata). Order of fields = order of columns in every shard.
LABEL_SCHEMA: pa.Schema = pa.schema(
    [
        # scene
        pa.field("token", _STR, nullable=False),
        pa.field("log_name", _STR, nullable=False),
        pa.field("split", _STR, nullable=False),
        pa.field("kind", _STR, nullable=False),
        pa.field("reference_kind", _STR, nullable=False),
        # candidates
        pa.field("num_passing", pa.int32(), nullable=False),
        pa.field("num_candidates", pa.int32(), nullable=False),
        pa.field("candidate_index", _per_candidate(pa.int32()), nullable=False),
        pa.field("candidate_valid", _per_candidate(pa.bool_()), nullable=False),
        pa.field("end_dx_m", _per_candidate(pa.float32()), nullable=False),
        pa.field("end_dy_m", _per_candidate(pa.float32()), nullable=False),
        pa.field("end_dheading_rad", _per_candidate(pa.float32()), nullable=False),
        # per candidate x horizon
        *[pa.field(name, _per_candidate_horizon(METRIC_TYPES[name]), nullable=False) for name in METRIC_COLUMNS],
        pa.field("score", _per_candidate_horizon(pa.float32()), nullable=False),
        # the human future's own labels, per horizon
        *[pa.field(f"human_{name}", pa.list_(METRIC_TYPES[name]), nullable=False) for name in METRIC_COLUMNS],
        pa.field("human_score", pa.list_(pa.float32()), nullable=False),
    ],
    metadata={"schema_version": str(LABEL_SCHEMA_VERSION), "table": "labels"},
)


@dataclass(frozen=True)
class SceneLabels:
    """One scene's labels: ``candidate_index [K]`` (-1 padding), ``candidate_valid [K]``, ``end_delta [K, 3]``
    (dx [m], dy [m], |dheading| [rad]), ``sub_scores [K, H, 8]`` (SUB_SCORES order, 0 where padded),
    ``score [K, H]``, ``human_sub_scores [H, 8]``, ``human_score [H]``; ``num_passing`` filter survivors."""

    token: str
    log_name: str
    split: str
    kind: str
    reference_kind: str
    num_passing: int
    candidate_index: IntArray
    candidate_valid: BoolArray
    end_delta: FloatArray
    sub_scores: FloatArray
    score: FloatArray
    human_sub_scores: FloatArray
    human_score: FloatArray


def _lists(rows: Sequence[np.ndarray], value_type: pa.DataType) -> pa.Array:
    """Per-scene ``[K_i]`` arrays -> list<value_type>."""
    lengths = np.array([r.shape[0] for r in rows], dtype=np.int64)
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32), pa.int32())
    flat = np.concatenate([np.ravel(r) for r in rows]) if rows else np.zeros(0)
    return pa.ListArray.from_arrays(offsets, pa.array(flat.astype(value_type.to_pandas_dtype()), value_type))


def _list_lists(rows: Sequence[np.ndarray], value_type: pa.DataType) -> pa.Array:
    """Per-scene ``[K_i, H]`` arrays -> list<list<value_type>>."""
    inner_lengths = np.concatenate([np.full(r.shape[0], r.shape[1], dtype=np.int64) for r in rows] + [np.zeros(0, np.int64)])
    inner_offsets = pa.array(np.concatenate([[0], np.cumsum(inner_lengths)]).astype(np.int32), pa.int32())
    flat = np.concatenate([np.ravel(r) for r in rows]) if rows else np.zeros(0)
    inner = pa.ListArray.from_arrays(inner_offsets, pa.array(flat.astype(value_type.to_pandas_dtype()), value_type))
    outer_lengths = np.array([r.shape[0] for r in rows], dtype=np.int64)
    outer_offsets = pa.array(np.concatenate([[0], np.cumsum(outer_lengths)]).astype(np.int32), pa.int32())
    return pa.ListArray.from_arrays(outer_offsets, inner)


def labels_to_table(labels: Sequence[SceneLabels]) -> pa.Table:
    """SceneLabels -> one Arrow table in LABEL_SCHEMA (cast, never inferred)."""
    columns: dict[str, pa.Array] = {
        name: pa.array([getattr(x, name) for x in labels], _STR)
        for name in ("token", "log_name", "split", "kind", "reference_kind")
    }
    columns["num_passing"] = pa.array([x.num_passing for x in labels], pa.int32())
    columns["num_candidates"] = pa.array([int(x.candidate_valid.sum()) for x in labels], pa.int32())
    columns["candidate_index"] = _lists([x.candidate_index for x in labels], pa.int32())
    columns["candidate_valid"] = _lists([x.candidate_valid for x in labels], pa.bool_())
    for j, name in enumerate(("end_dx_m", "end_dy_m", "end_dheading_rad")):
        columns[name] = _lists([x.end_delta[:, j] for x in labels], pa.float32())
    for j, name in enumerate(METRIC_COLUMNS):
        columns[name] = _list_lists([x.sub_scores[:, :, j] for x in labels], METRIC_TYPES[name])
        columns[f"human_{name}"] = _lists([x.human_sub_scores[:, j] for x in labels], METRIC_TYPES[name])
    columns["score"] = _list_lists([x.score for x in labels], pa.float32())
    columns["human_score"] = _lists([x.human_score for x in labels], pa.float32())
    arrays = [columns[f.name].cast(f.type) for f in LABEL_SCHEMA]
    return pa.Table.from_arrays(arrays, schema=LABEL_SCHEMA)


def _flat(column: pa.ChunkedArray | pa.Array, depth: int, dtype: type) -> np.ndarray:
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    for _ in range(depth):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).astype(dtype, copy=False)


def table_to_labels(table: pa.Table) -> list[SceneLabels]:
    """Arrow table in LABEL_SCHEMA -> SceneLabels (float64 arrays; inverse of ``labels_to_table`` up to dtype)."""
    n = table.num_rows
    col = table.column
    k_of = np.asarray(col("candidate_index").combine_chunks().value_lengths().to_numpy(zero_copy_only=False))
    h_of = np.asarray(col("human_score").combine_chunks().value_lengths().to_numpy(zero_copy_only=False))
    k_start = np.concatenate([[0], np.cumsum(k_of)])
    kh_start = np.concatenate([[0], np.cumsum(k_of * h_of)])
    h_start = np.concatenate([[0], np.cumsum(h_of)])
    index = _flat(col("candidate_index"), 1, np.int32)
    valid = _flat(col("candidate_valid"), 1, bool)
    deltas = np.stack([_flat(col(c), 1, np.float64) for c in ("end_dx_m", "end_dy_m", "end_dheading_rad")], -1)
    metrics = np.stack([_flat(col(c), 2, np.float64) for c in METRIC_COLUMNS], -1)
    scores = _flat(col("score"), 2, np.float64)
    human = np.stack([_flat(col(f"human_{c}"), 1, np.float64) for c in METRIC_COLUMNS], -1)
    human_scores = _flat(col("human_score"), 1, np.float64)
    scalars = {c: col(c).to_pylist() for c in ("token", "log_name", "split", "kind", "reference_kind", "num_passing")}
    out = []
    for r in range(n):
        k, h = int(k_of[r]), int(h_of[r])
        ks, kh, hs = slice(k_start[r], k_start[r + 1]), slice(kh_start[r], kh_start[r + 1]), slice(h_start[r], h_start[r + 1])
        out.append(
            SceneLabels(
                token=scalars["token"][r], log_name=scalars["log_name"][r], split=scalars["split"][r],
                kind=scalars["kind"][r], reference_kind=scalars["reference_kind"][r],
                num_passing=int(scalars["num_passing"][r]),
                candidate_index=index[ks].copy(), candidate_valid=valid[ks].copy(), end_delta=deltas[ks].copy(),
                sub_scores=metrics[kh].reshape(k, h, len(METRIC_COLUMNS)), score=scores[kh].reshape(k, h),
                human_sub_scores=human[hs].copy(), human_score=human_scores[hs].copy(),
            )
        )
    return out
