"""NavSim's per-token score CSV (``run_pdm_score_one_stage``) built from token rows, and its canonical comparison form.

NavSim writes ``to_csv`` with the default integer index: one row per token (columns ``token, valid``, the eight
PDMResults sub-scores, ``two_frame_extended_comfort``, ``score``), then ``average_all_frames`` = the column means
with NaN skipped and ``valid`` = all rows valid. A failed token is ``PDMResults.get_empty_results()``: every
metric NaN (an empty field) and ``valid`` False.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from eval.leaderboard.rows import AVERAGE_TOKEN, SCORE_COLUMNS, TokenRow


def one_stage_frame(rows: Sequence[TokenRow]) -> pd.DataFrame:
    """The DataFrame NavSim's one-stage script writes: token rows in the given order, then ``average_all_frames``."""
    frame = pd.DataFrame(
        {
            "token": [r.token for r in rows],
            "valid": [bool(r.valid) for r in rows],
            **{c: [float(r.values[j]) for r in rows] for j, c in enumerate(SCORE_COLUMNS)},
        },
        columns=["token", "valid", *SCORE_COLUMNS],
    )
    average = frame[list(SCORE_COLUMNS)].mean(skipna=True).astype(object)
    average["token"] = AVERAGE_TOKEN
    average["valid"] = bool(frame["valid"].all())
    frame.loc[len(frame)] = average
    return frame


def to_navsim_csv(frame: pd.DataFrame) -> str:
    """The CSV text exactly as NavSim's ``pdm_score_df.to_csv(path)`` writes it (index included)."""
    buffer = io.StringIO()
    frame.to_csv(buffer)
    return buffer.getvalue()


def write_navsim_csv(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write ``frame`` as NavSim's score CSV to ``path``."""
    path = Path(path)
    path.write_text(to_navsim_csv(frame), encoding="utf-8")
    return path


def canonical_lines(text: str) -> list[str]:
    """The header and every row of a NavSim score CSV with the index field removed, rows sorted by token (summary
    rows, whose token is not a scene token, keep their relative order at the end): the form two CSVs are compared in."""
    lines = text.splitlines()
    header, body = lines[0], lines[1:]
    stripped = [line.split(",", 1)[1] for line in body]
    tokens = [line.split(",", 1)[0] for line in stripped]
    summary = {AVERAGE_TOKEN, "extended_pdm_score_stage_one", "extended_pdm_score_stage_two",
               "extended_pdm_score_combined"}
    rows = sorted(line for line, tok in zip(stripped, tokens) if tok not in summary)
    tail = [line for line, tok in zip(stripped, tokens) if tok in summary]
    return [header.split(",", 1)[1], *rows, *tail]


#: Summary rows of NavSim's two-stage CSV (``run_pdm_score``), in order.
TWO_STAGE_SUMMARY_TOKENS: tuple[str, ...] = (
    "extended_pdm_score_stage_one", "extended_pdm_score_stage_two", "extended_pdm_score_combined",
)


def two_stage_frame(
    stage_one: Sequence[TokenRow], stage_two: Sequence[TokenRow], mean_one: dict[str, float],
    mean_two: dict[str, float], combined: float, valid: bool = True,
) -> pd.DataFrame:
    """NavSim's two-stage CSV: ``token, valid``, each metric as ``<col>_stage_one`` then ``<col>_stage_two`` (filled
    for rows of that stage), ``score``; then the stage-one, stage-two and combined summary rows."""
    metrics = [c for c in SCORE_COLUMNS if c != "score"]
    columns = ["token", "valid", *(f"{c}_stage_one" for c in metrics), *(f"{c}_stage_two" for c in metrics), "score"]
    records = []
    for suffix, rows in (("_stage_one", stage_one), ("_stage_two", stage_two)):
        for r in rows:
            record: dict[str, object] = {"token": r.token, "valid": bool(r.valid), "score": float(r.values[-1])}
            record.update({f"{c}{suffix}": float(v) for c, v in zip(SCORE_COLUMNS[:-1], r.values[:-1])})
            records.append(record)
    frame = pd.DataFrame.from_records(records, columns=columns)
    summary = []
    for token, parts in zip(TWO_STAGE_SUMMARY_TOKENS, ((mean_one, None), (None, mean_two), (mean_one, mean_two))):
        row = pd.Series(index=frame.columns, dtype=object)
        row["token"], row["valid"] = token, valid
        row["score"] = combined if token.endswith("combined") else (parts[0] or parts[1])["score"]
        for suffix, values in zip(("_stage_one", "_stage_two"), parts):
            for c in metrics:
                if values is not None:
                    row[f"{c}{suffix}"] = values[c]
        summary.append(row)
    return pd.concat([frame, pd.DataFrame(summary)], ignore_index=True)
