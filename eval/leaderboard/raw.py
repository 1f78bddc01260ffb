"""Lenient reading of a submission for the checks: poses as stored (any shape, NaN kept) with the declared sampling.

Pickles still go through the allow-list unpickler (``dreamerad_data.importers.unpickle``), so nothing in them runs;
the layouts are those of ``dreamerad_data.importers.submission`` (NavSim v2 / v1 pickles, Parquet, CSV).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.importers import unpickle as up
from dreamerad_data.importers.submission import POSE_COLUMNS, SubmissionError, load_submission_dict
from eval.pdm.inputs import NUM_TRAJECTORY_POSES


@dataclass(frozen=True)
class RawPrediction:
    """A trajectory as stored: ``poses`` (any shape, float64 where numeric), the declared ``interval_s`` and
    ``num_poses`` where the file says (pickles' TrajectorySampling), else None."""

    poses: np.ndarray
    interval_s: float | None = None
    num_poses: int | None = None


@dataclass(frozen=True)
class RawSubmission:
    """Per stage (1, 2) the token -> RawPrediction entries in file order (duplicates kept as separate entries)."""

    entries: Mapping[int, tuple[tuple[str, RawPrediction], ...]]
    meta: Mapping[str, Any] = field(default_factory=dict)


def _as_array(value: Any) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return np.asarray([], dtype=np.float64).reshape(0, 0)


def _pickle_prediction(value: Any) -> RawPrediction:
    interval = num = None
    if isinstance(value, up.Trajectory):
        sampling = value.__dict__.get("trajectory_sampling")
        if sampling is not None:
            state = sampling.__dict__
            interval = state.get("interval_length")
            num = state.get("num_poses")
        value = value.__dict__.get("poses")
    return RawPrediction(_as_array(value), None if interval is None else float(interval),
                         None if num is None else int(num))


def _pickle_stage(entries: Any, path: Path, key: str) -> tuple[tuple[str, RawPrediction], ...]:
    dicts = [entries] if isinstance(entries, dict) else entries
    if not isinstance(dicts, (list, tuple)) or not all(isinstance(d, dict) for d in dicts):
        raise SubmissionError(f"{key!r} must be a list of {{token: Trajectory}} dicts", path)
    return tuple((str(t), _pickle_prediction(v)) for d in dicts for t, v in d.items())


def _read_pickle(path: Path) -> RawSubmission:
    data = load_submission_dict(path)
    meta = {k: v for k, v in data.items() if not k.endswith("predictions")}
    if "first_stage_predictions" in data:
        return RawSubmission({
            1: _pickle_stage(data["first_stage_predictions"], path, "first_stage_predictions"),
            2: _pickle_stage(data.get("second_stage_predictions", []), path, "second_stage_predictions"),
        }, meta)
    if "predictions" in data:
        return RawSubmission({1: _pickle_stage(data["predictions"], path, "predictions"), 2: ()}, meta)
    raise SubmissionError("no 'first_stage_predictions' (v2) or 'predictions' (v1) entry", path)


def _rows_to_raw(tokens: list[Any], stages: list[Any], poses: np.ndarray, path: Path) -> RawSubmission:
    out: dict[int, list[tuple[str, RawPrediction]]] = {1: [], 2: []}
    for row, (token, stage) in enumerate(zip(tokens, stages)):
        if stage not in (1, 2):
            raise SubmissionError(f"row {row}: stage must be 1 or 2, got {stage!r}", path, str(token))
        out[stage].append((str(token), RawPrediction(poses[row].reshape(NUM_TRAJECTORY_POSES, 3))))
    return RawSubmission({k: tuple(v) for k, v in out.items()})


def _missing_columns(names: list[str], path: Path) -> None:
    missing = [c for c in ("token", *POSE_COLUMNS) if c not in names]
    if missing:
        raise SubmissionError(f"missing columns {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}", path)


def _read_parquet(path: Path) -> RawSubmission:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise SubmissionError(f"cannot read Parquet: {exc}", path) from None
    _missing_columns(table.column_names, path)
    tokens = table.column("token").to_pylist()
    stages = table.column("stage").to_pylist() if "stage" in table.column_names else [1] * table.num_rows
    try:
        poses = np.stack([table.column(c).to_numpy(zero_copy_only=False).astype(np.float64) for c in POSE_COLUMNS], 1)
    except (TypeError, ValueError) as exc:
        raise SubmissionError(f"pose columns are not numeric: {exc}", path) from None
    return _rows_to_raw(tokens, stages, poses.reshape(-1, len(POSE_COLUMNS)), path)


def _read_csv(path: Path) -> RawSubmission:
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        _missing_columns(list(reader.fieldnames or []), path)
        tokens, stages, rows = [], [], []
        for number, record in enumerate(reader, start=2):
            tokens.append(record["token"])
            try:
                stages.append(int(record["stage"]) if record.get("stage") not in (None, "") else 1)
                rows.append([float(record[c]) for c in POSE_COLUMNS])
            except (TypeError, ValueError) as exc:
                raise SubmissionError(f"line {number}: {exc}", path, record["token"]) from None
    return _rows_to_raw(tokens, stages, np.array(rows, dtype=np.float64).reshape(-1, len(POSE_COLUMNS)), path)


def read_raw(path: str | Path) -> RawSubmission:
    """Read a submission (pickle, Parquet, CSV by suffix) without judging its trajectories."""
    path = Path(path)
    suffix = path.suffix.lower()
    if not path.is_file():
        raise SubmissionError("no such file", path)
    if suffix in (".pkl", ".pickle"):
        return _read_pickle(path)
    if suffix in (".parquet", ".pq"):
        return _read_parquet(path)
    if suffix == ".csv":
        return _read_csv(path)
    raise SubmissionError(f"unknown submission format {suffix!r} (expected .pkl, .parquet or .csv)", path)
