"""The label table: one versioned Arrow schema, one row per scene, K candidates as fixed-size lists.

Per-scene rows keep a scene's labels in one row (resume and sharding never split a scene) and carry the scene
columns once. K (candidates) and H (horizons) are fixed per label directory, so every candidate column is a
``fixed_size_list<K>`` and every per-horizon column a ``fixed_size_list<fixed_size_list<H>, K>`` in the same
candidate order (padding: ``candidate_index`` -1, ``candidate_valid`` false, zeros). NC, DDC, EP and the score are
float32 (NC and DDC take 0, 0.5, 1, exact in float32), the binary metrics uint8 (0 / 1). The horizons, K and the
metric order are in the schema's key-value metadata. Version 1 (variable-length lists, NC / DDC in float16) is
still read. Field-by-field documentation: ``datasets.md`` (label shards).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pyarrow as pa

from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import BoolArray, FloatArray, IntArray

LABEL_SCHEMA_VERSION = 2
#: Label schema versions this toolkit reads.
READABLE_LABEL_SCHEMA_VERSIONS: tuple[int, ...] = (1, 2)
LABEL_SHARD_KIND = "labels"
#: ``candidate_index`` of a padding slot.
PAD_CANDIDATE = -1

#: Short column names of the eight sub-scores, in ``eval.pdm.human_filter.SUB_SCORES`` order.
METRIC_COLUMNS: tuple[str, ...] = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")
#: Values each metric can take (EP is continuous in [0, 1]).
ALLOWED_VALUES: dict[str, tuple[float, ...]] = {
    "nc": (0.0, 0.5, 1.0), "dac": (0.0, 1.0), "ddc": (0.0, 0.5, 1.0), "tlc": (0.0, 1.0),
    "ttc": (0.0, 1.0), "lk": (0.0, 1.0), "hc": (0.0, 1.0),
}
#: Storage type per metric column: exact for every value the metric takes, and summed / averaged exactly by every
#: reader (no float16).
METRIC_TYPES: dict[str, pa.DataType] = {
    "nc": pa.float32(), "dac": pa.uint8(), "ddc": pa.float32(), "tlc": pa.uint8(),
    "ep": pa.float32(), "ttc": pa.uint8(), "lk": pa.uint8(), "hc": pa.uint8(),
}
#: Version-1 storage types (NC and DDC in float16).
METRIC_TYPES_V1: dict[str, pa.DataType] = {**METRIC_TYPES, "nc": pa.float16(), "ddc": pa.float16()}
assert len(METRIC_COLUMNS) == len(SUB_SCORES)

_STR = pa.string()
_SCENE_FIELDS: tuple[pa.Field, ...] = (
    pa.field("token", _STR, nullable=False),
    pa.field("log_name", _STR, nullable=False),
    pa.field("split", _STR, nullable=False),
    pa.field("kind", _STR, nullable=False),
    pa.field("reference_kind", _STR, nullable=False),
    pa.field("num_passing", pa.int32(), nullable=False),
    pa.field("num_candidates", pa.int32(), nullable=False),
)
_CANDIDATE_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("candidate_index", pa.int32()), ("candidate_valid", pa.bool_()),
    ("end_dx_m", pa.float32()), ("end_dy_m", pa.float32()), ("end_dheading_rad", pa.float32()),
)


def _fields(per_candidate, per_candidate_horizon, per_horizon, metric_types) -> list[pa.Field]:
    return [
        *_SCENE_FIELDS,
        *[pa.field(name, per_candidate(t), nullable=False) for name, t in _CANDIDATE_COLUMNS],
        *[pa.field(name, per_candidate_horizon(metric_types[name]), nullable=False) for name in METRIC_COLUMNS],
        pa.field("score", per_candidate_horizon(pa.float32()), nullable=False),
        *[pa.field(f"human_{name}", per_horizon(metric_types[name]), nullable=False) for name in METRIC_COLUMNS],
        pa.field("human_score", per_horizon(pa.float32()), nullable=False),
    ]


def label_schema(k: int, horizons_s: Sequence[float]) -> pa.Schema:
    """Schema of a label directory with ``k`` candidates per scene at ``horizons_s`` [s] (version 2)."""
    h = len(horizons_s)
    if k < 1 or h < 1:
        raise ValueError(f"label schema needs K >= 1 candidates and H >= 1 horizons, got K={k}, H={h}")
    metadata = {
        "schema_version": str(LABEL_SCHEMA_VERSION),
        "table": "labels",
        "k": str(k),
        "horizons_s": json.dumps([float(x) for x in horizons_s]),
        "metrics": json.dumps(list(METRIC_COLUMNS)),
        "sub_scores": json.dumps(list(SUB_SCORES)),
    }
    fields = _fields(
        lambda t: pa.list_(t, k), lambda t: pa.list_(pa.list_(t, h), k), lambda t: pa.list_(t, h), METRIC_TYPES
    )
    return pa.schema(fields, metadata=metadata)


#: Version-1 schema (variable-length lists; written by toolkit 0.1.0 before label schema 2), read only.
LABEL_SCHEMA_V1: pa.Schema = pa.schema(
    _fields(lambda t: pa.list_(t), lambda t: pa.list_(pa.list_(t)), lambda t: pa.list_(t), METRIC_TYPES_V1),
    metadata={"schema_version": "1", "table": "labels"},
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


def pad_labels(labels: SceneLabels, k: int) -> SceneLabels:
    """``labels`` with its candidate axis padded to ``k`` (index -1, invalid, zeros); ValueError naming the scene
    when it holds more than ``k`` candidates."""
    have = labels.candidate_index.shape[0]
    if have > k:
        raise ValueError(f"scene {labels.token}: candidate_index: {have} candidates, the label table holds K={k}")
    if have == k:
        return labels
    extra = k - have

    def pad(a: np.ndarray, value: float | int | bool = 0) -> np.ndarray:
        return np.concatenate([a, np.full((extra,) + a.shape[1:], value, dtype=a.dtype)])

    return replace(
        labels, candidate_index=pad(labels.candidate_index, PAD_CANDIDATE), candidate_valid=pad(labels.candidate_valid, False),
        end_delta=pad(labels.end_delta), sub_scores=pad(labels.sub_scores), score=pad(labels.score),
    )


def _fixed(values: np.ndarray, sizes: Sequence[int], value_type: pa.DataType) -> pa.Array:
    """``values [N, *sizes]`` -> nested fixed_size_list<value_type> arrays, innermost size last."""
    array: pa.Array = pa.array(np.ravel(values).astype(value_type.to_pandas_dtype()), value_type)
    for size in reversed(sizes):
        array = pa.FixedSizeListArray.from_arrays(array, size)
    return array


def labels_to_table(labels: Sequence[SceneLabels], schema: pa.Schema) -> pa.Table:
    """SceneLabels -> one Arrow table in the version-2 ``schema`` (``label_schema(K, horizons)``); every scene is
    padded to K, and one with another number of horizons is refused naming the scene."""
    k = int(schema.metadata[b"k"])
    h = len(json.loads(schema.metadata[b"horizons_s"]))
    rows = [pad_labels(x, k) for x in labels]
    for x in rows:
        if x.score.shape != (k, h) or x.human_score.shape != (h,):
            raise ValueError(f"scene {x.token}: score: shape {x.score.shape}, the label table holds [K={k}, H={h}]")
    columns: dict[str, pa.Array] = {
        name: pa.array([getattr(x, name) for x in rows], _STR)
        for name in ("token", "log_name", "split", "kind", "reference_kind")
    }
    n = len(rows)
    columns["num_passing"] = pa.array([x.num_passing for x in rows], pa.int32())
    columns["num_candidates"] = pa.array([int(x.candidate_valid.sum()) for x in rows], pa.int32())

    def stack(name: str, shape: tuple[int, ...], dtype: type = np.float64) -> np.ndarray:
        return np.stack([getattr(x, name) for x in rows]) if rows else np.zeros((0,) + shape, dtype)

    columns["candidate_index"] = _fixed(stack("candidate_index", (k,), np.int32), [k], pa.int32())
    columns["candidate_valid"] = _fixed(stack("candidate_valid", (k,), np.bool_), [k], pa.bool_())
    deltas = stack("end_delta", (k, 3))
    for j, name in enumerate(("end_dx_m", "end_dy_m", "end_dheading_rad")):
        columns[name] = _fixed(deltas[:, :, j], [k], pa.float32())
    sub, human = stack("sub_scores", (k, h, len(METRIC_COLUMNS))), stack("human_sub_scores", (h, len(METRIC_COLUMNS)))
    for j, name in enumerate(METRIC_COLUMNS):
        columns[name] = _fixed(sub[:, :, :, j], [k, h], METRIC_TYPES[name])
        columns[f"human_{name}"] = _fixed(human[:, :, j], [h], METRIC_TYPES[name])
    columns["score"] = _fixed(stack("score", (k, h)), [k, h], pa.float32())
    columns["human_score"] = _fixed(stack("human_score", (h,)), [h], pa.float32())
    assert all(len(a) == n for a in columns.values())
    return pa.Table.from_arrays([columns[f.name] for f in schema], schema=schema)


def _flat(column: pa.ChunkedArray | pa.Array, depth: int, dtype: type) -> np.ndarray:
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    for _ in range(depth):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).astype(dtype, copy=False)


def _lengths(column: pa.ChunkedArray) -> np.ndarray:
    """Per-row list lengths of a list or fixed-size-list column ``[N]``."""
    arr = column.combine_chunks()
    if pa.types.is_fixed_size_list(arr.type):
        return np.full(len(arr), arr.type.list_size, dtype=np.int64)
    return np.asarray(arr.value_lengths().to_numpy(zero_copy_only=False), dtype=np.int64)


def table_to_labels(table: pa.Table) -> list[SceneLabels]:
    """Arrow table in a label schema (version 2, or version 1) -> SceneLabels (float64 arrays; inverse of
    ``labels_to_table`` up to dtype)."""
    n = table.num_rows
    col = table.column
    k_of = _lengths(col("candidate_index"))
    h_of = _lengths(col("human_score"))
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


def expected_label_schema(schema_version: int, config: dict, source: str) -> pa.Schema:
    """The schema a label directory's shards must have, from its manifest's version and config (``k``, horizons);
    ValueError naming ``source`` for an unknown version or a config without them."""
    if schema_version == 1:
        return LABEL_SCHEMA_V1
    if schema_version != LABEL_SCHEMA_VERSION:
        raise ValueError(f"{source}: label schema version {schema_version}, this toolkit reads versions "
                         f"{', '.join(map(str, READABLE_LABEL_SCHEMA_VERSIONS))}")
    try:
        return label_schema(int(config["k"]), [float(x) for x in config["labels"]["horizons_s"]])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{source}: label manifest config lacks K or the horizons ({type(exc).__name__}: {exc})") from None
