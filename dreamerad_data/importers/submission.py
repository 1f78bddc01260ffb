"""Read NavSim submissions (v2 two-stage and v1 pickles, through the allow-list unpickler) and table submissions.

Table layout (Parquet or CSV), one row per token and stage::

    token, stage, x_1, y_1, heading_1, x_2, y_2, heading_2, ..., x_8, y_8, heading_8

``token`` is a string; ``stage`` (1 or 2) is optional and defaults to 1; poses are ego-frame [m, m, rad] at
t = 0.5 ... 4.0 s, stored as float64 (float32 columns are upcast exactly). A Parquet file may carry the team
fields as JSON under the schema metadata key ``navsim_submission_meta``. CSV values are written with Python's
shortest round-trip float repr and parsed with ``float``, so a CSV round trip keeps every bit.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dreamerad_data.importers import unpickle as up
from eval.pdm.inputs import NUM_TRAJECTORY_POSES, FloatArray

#: Pose columns of a table submission, in order.
POSE_COLUMNS: tuple[str, ...] = tuple(
    f"{name}_{i}" for i in range(1, NUM_TRAJECTORY_POSES + 1) for name in ("x", "y", "heading")
)
TABLE_COLUMNS: tuple[str, ...] = ("token", "stage", *POSE_COLUMNS)
META_KEY = b"navsim_submission_meta"
#: NavSim's team fields (keys of the submission dict).
TEAM_KEYS: tuple[str, ...] = ("team_name", "authors", "email", "institution", "country / region")
_STAGE_KEYS = ("first_stage_predictions", "second_stage_predictions", "predictions")


class SubmissionError(ValueError):
    """A submission that cannot be read; the message names the file and, where known, the token."""

    def __init__(self, problem: str, path: str | Path, token: str | None = None) -> None:
        where = f"{path}: token {token}" if token else str(path)
        super().__init__(f"{where}: {problem}")
        self.token = token


@dataclass(frozen=True)
class Submission:
    """A planner's trajectories per token: ``first_stage`` / ``second_stage``: token -> [8, 3] float64 ego-frame
    poses (x, y [m], heading [rad]) at 0.5 s; ``meta`` holds every non-prediction entry (team fields as given)."""

    first_stage: dict[str, FloatArray]
    second_stage: dict[str, FloatArray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    layout: str = "navsim_v2"

    @property
    def team_name(self) -> str | None:
        """NavSim's ``team_name`` entry."""
        return self.meta.get("team_name")

    @property
    def authors(self) -> str | None:
        """NavSim's ``authors`` entry."""
        return self.meta.get("authors")

    @property
    def email(self) -> str | None:
        """NavSim's ``email`` entry."""
        return self.meta.get("email")

    @property
    def institution(self) -> str | None:
        """NavSim's ``institution`` entry."""
        return self.meta.get("institution")

    @property
    def country(self) -> str | None:
        """NavSim's ``country / region`` entry."""
        return self.meta.get("country / region")

    @property
    def tokens(self) -> list[str]:
        """First-stage tokens, then second-stage ones, each in stored order."""
        return list(self.first_stage) + list(self.second_stage)


def check_poses(poses: Any, path: str | Path, token: str) -> FloatArray:
    """A float (8, 3) finite array -> float64 copy; SubmissionError naming the token otherwise."""
    if not isinstance(poses, np.ndarray) or poses.dtype.kind != "f":
        kind = poses.dtype if isinstance(poses, np.ndarray) else type(poses).__name__
        raise SubmissionError(f"poses must be a float array, got {kind}", path, token)
    if poses.shape != (NUM_TRAJECTORY_POSES, 3):
        raise SubmissionError(
            f"poses must have shape ({NUM_TRAJECTORY_POSES}, 3), got {poses.shape}", path, token
        )
    if not np.isfinite(poses).all():
        raise SubmissionError("poses contain a non-finite value", path, token)
    return np.array(poses, dtype=np.float64)


def _trajectory_poses(value: Any, path: Path, token: str) -> FloatArray:
    if isinstance(value, up.Trajectory):
        value = value.__dict__.get("poses")
    return check_poses(value, path, token)


def _stage(entries: Any, path: Path, key: str) -> dict[str, FloatArray]:
    """A list of {token: Trajectory} dicts (or one dict) -> token -> poses; duplicates refused."""
    dicts = [entries] if isinstance(entries, dict) else entries
    if not isinstance(dicts, (list, tuple)) or not all(isinstance(d, dict) for d in dicts):
        raise SubmissionError(f"{key!r} must be a list of {{token: Trajectory}} dicts", path)
    stage: dict[str, FloatArray] = {}
    for predictions in dicts:
        for token, trajectory in predictions.items():
            if not isinstance(token, str) or not token:
                raise SubmissionError(f"{key!r}: token {token!r} is not a non-empty string", path)
            if token in stage:
                raise SubmissionError(f"{key!r}: token listed twice", path, token)
            stage[token] = _trajectory_poses(trajectory, path, token)
    return stage


def load_submission_dict(path: str | Path) -> dict[str, Any]:
    """The top-level dict of a submission pickle, read through the allow-list unpickler."""
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            data = up.safe_load(handle)
    except up.UnsafePickleError as exc:
        raise SubmissionError(str(exc), path) from None
    except OSError as exc:
        raise SubmissionError(f"cannot read: {exc}", path) from None
    # any failure of a malformed stream (pickle, numpy) is this file's problem
    except Exception as exc:  # noqa: BLE001
        raise SubmissionError(f"corrupt pickle: {type(exc).__name__}: {exc}", path) from None
    if not isinstance(data, dict):
        raise SubmissionError(f"top-level object is {type(data).__name__}, not a submission dict", path)
    return data


def read_submission_pickle(path: str | Path) -> Submission:
    """A NavSim submission pickle (v2 ``first/second_stage_predictions`` or v1 ``predictions``)."""
    path = Path(path)
    data = load_submission_dict(path)
    meta = {k: v for k, v in data.items() if k not in _STAGE_KEYS}
    if "first_stage_predictions" in data:
        first = _stage(data["first_stage_predictions"], path, "first_stage_predictions")
        second = _stage(data.get("second_stage_predictions", []), path, "second_stage_predictions")
        return Submission(first, second, meta, "navsim_v2")
    if "predictions" in data:
        return Submission(_stage(data["predictions"], path, "predictions"), {}, meta, "navsim_v1")
    raise SubmissionError("no 'first_stage_predictions' (v2) or 'predictions' (v1) entry", path)


def _from_rows(
    tokens: list[Any], stages: list[Any], poses: FloatArray, path: Path, meta: dict[str, Any], layout: str
) -> Submission:
    first: dict[str, FloatArray] = {}
    second: dict[str, FloatArray] = {}
    for row, (token, stage) in enumerate(zip(tokens, stages)):
        if not isinstance(token, str) or not token:
            raise SubmissionError(f"row {row}: token {token!r} is not a non-empty string", path)
        if stage not in (1, 2):
            raise SubmissionError(f"row {row}: stage must be 1 or 2, got {stage!r}", path, token)
        target = first if stage == 1 else second
        if token in target:
            raise SubmissionError(f"listed twice in stage {stage}", path, token)
        target[token] = check_poses(poses[row].reshape(NUM_TRAJECTORY_POSES, 3), path, token)
    return Submission(first, second, meta, layout)


def _missing_columns(names: list[str], path: Path) -> None:
    missing = [c for c in ("token", *POSE_COLUMNS) if c not in names]
    if missing:
        raise SubmissionError(
            f"missing columns {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}", path
        )


def read_submission_parquet(path: str | Path) -> Submission:
    """A table submission in Parquet (layout in the module docstring)."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise SubmissionError(f"cannot read Parquet: {exc}", path) from None
    _missing_columns(table.column_names, path)
    for name in POSE_COLUMNS:
        if not pa.types.is_floating(table.schema.field(name).type):
            raise SubmissionError(
                f"column {name} must be floating point, got {table.schema.field(name).type}", path
            )
    tokens = table.column("token").to_pylist()
    stages = table.column("stage").to_pylist() if "stage" in table.column_names else [1] * table.num_rows
    poses = np.stack(
        [table.column(c).to_numpy(zero_copy_only=False).astype(np.float64) for c in POSE_COLUMNS], axis=1
    )
    raw_meta = (table.schema.metadata or {}).get(META_KEY)
    meta = json.loads(raw_meta) if raw_meta else {}
    return _from_rows(tokens, stages, poses.reshape(-1, len(POSE_COLUMNS)), path, meta, "parquet")


def read_submission_csv(path: str | Path) -> Submission:
    """A table submission in CSV (header line with the column names of the module docstring)."""
    path = Path(path)
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        _missing_columns(list(reader.fieldnames or []), path)
        tokens, stages, rows = [], [], []
        for number, record in enumerate(reader, start=2):
            token = record["token"]
            tokens.append(token)
            try:
                stages.append(int(record["stage"]) if record.get("stage") not in (None, "") else 1)
                rows.append([float(record[c]) for c in POSE_COLUMNS])
            except (TypeError, ValueError) as exc:
                raise SubmissionError(f"line {number}: {exc}", path, token) from None
    poses = np.array(rows, dtype=np.float64).reshape(-1, len(POSE_COLUMNS))
    return _from_rows(tokens, stages, poses, path, {}, "csv")


def load_submission(path: str | Path) -> Submission:
    """Any supported submission by file suffix: ``.pkl``/``.pickle``, ``.parquet``/``.pq``, ``.csv``."""
    suffix = Path(path).suffix.lower()
    if suffix in (".pkl", ".pickle"):
        return read_submission_pickle(path)
    if suffix in (".parquet", ".pq"):
        return read_submission_parquet(path)
    if suffix == ".csv":
        return read_submission_csv(path)
    raise SubmissionError(f"unknown submission format {suffix!r} (expected .pkl, .parquet or .csv)", path)


def _table_rows(submission: Submission) -> tuple[list[str], list[int], FloatArray]:
    items = [(t, 1, p) for t, p in submission.first_stage.items()] + [
        (t, 2, p) for t, p in submission.second_stage.items()
    ]
    poses = np.array([p.reshape(-1) for _, _, p in items], dtype=np.float64).reshape(-1, len(POSE_COLUMNS))
    return [t for t, _, _ in items], [s for _, s, _ in items], poses


def write_submission_table(submission: Submission, path: str | Path) -> Path:
    """Write a submission as Parquet (``.parquet``, team fields in the schema metadata) or CSV (``.csv``)."""
    path = Path(path)
    tokens, stages, poses = _table_rows(submission)
    if path.suffix.lower() in (".parquet", ".pq"):
        columns: dict[str, Any] = {
            "token": pa.array(tokens, pa.string()),
            "stage": pa.array(stages, pa.int8()),
        }
        columns.update({c: pa.array(poses[:, k], pa.float64()) for k, c in enumerate(POSE_COLUMNS)})
        meta = {
            k: v for k, v in submission.meta.items() if isinstance(v, (str, int, float, bool)) or v is None
        }
        table = pa.table(columns).replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
        pq.write_table(table, path)
    elif path.suffix.lower() == ".csv":
        with open(path, "w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(TABLE_COLUMNS)
            for token, stage, row in zip(tokens, stages, poses):
                writer.writerow([token, stage, *(repr(float(v)) for v in row)])
    else:
        raise SubmissionError(f"unknown table format {path.suffix!r} (expected .parquet or .csv)", path)
    return path
