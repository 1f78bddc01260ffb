"""The paper's table from an Evaluation: EPDMS view (NC DAC DDC TLC EP TTC LK HC EC EPDMS) or PDMS view
(NC DAC TTC Comf EP PDMS), with everything needed to reproduce it, as Markdown and JSON.

Averaging is NavSim's ``average_all_frames``: the plain mean over scored (valid) tokens of each column, NaN skipped
(so EC averages only the frames that have a previous frame). Failed tokens (missing or refused trajectories under
``--allow-missing``, or scoring failures) are NaN in NavSim's CSV and so drop out of that mean; the summary also
gives the score with every failed token counted as 0.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eval.leaderboard.evaluate import Evaluation
from eval.leaderboard.navsim_csv import one_stage_frame
from eval.leaderboard.scoring import PDMS_V1_FIELDS, TokenScore
from eval.leaderboard.stages import TwoStageResult, two_stage
from eval.pdm.config import DEFAULT_CONFIG
from eval.pdm.pipeline import config_hash
from eval.pdm.simulate import SimulatorConfig
from eval.pdm.versions import library_versions, toolkit_version

METRICS: tuple[str, ...] = ("epdms", "pdms")
#: Table column -> CSV column (EPDMS view).
EPDMS_VIEW: tuple[tuple[str, str], ...] = (
    ("NC", "no_at_fault_collisions"), ("DAC", "drivable_area_compliance"), ("DDC", "driving_direction_compliance"),
    ("TLC", "traffic_light_compliance"), ("EP", "ego_progress"), ("TTC", "time_to_collision_within_bound"),
    ("LK", "lane_keeping"), ("HC", "history_comfort"), ("EC", "two_frame_extended_comfort"), ("EPDMS", "score"),
)
#: Table column -> PDMS_V1_FIELDS entry (PDMS view, NavSim v1.1, no human filter).
PDMS_VIEW: tuple[tuple[str, str], ...] = (
    ("NC", "no_at_fault_collisions"), ("DAC", "drivable_area_compliance"), ("TTC", "time_to_collision_within_bound"),
    ("Comf", "comfort"), ("EP", "ego_progress"), ("PDMS", "pdms"),
)
AVERAGING = (
    "NavSim average_all_frames: plain mean over scored tokens per column, NaN skipped (EC over frames with a "
    "previous frame only); failed tokens are NaN there and drop out, 'score_failed_as_zero' counts them as 0"
)
TWO_STAGE_NOTE = (
    "stage two is scored with log-replay agents (not NavSim's reactive IDM agents): two-stage numbers are not "
    "comparable with NavSim's reactive two-stage leaderboard"
)


@dataclass(frozen=True)
class Summary:
    """The table (``columns`` -> value in [0, 1]), the headline metric, counts and the run record."""

    metric: str
    columns: Mapping[str, float]
    headline: float
    score_failed_as_zero: float
    counts: Mapping[str, int]
    record: Mapping[str, Any]
    two_stage: Mapping[str, Any] | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)


def _mean(values: Sequence[float]) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmean(np.asarray(values, dtype=np.float64))) if len(values) else math.nan


def _table(scores: Sequence[TokenScore], metric: str) -> dict[str, float]:
    if metric == "epdms":  # exactly the average_all_frames row of scores.csv
        average = one_stage_frame([s.row for s in scores]).iloc[-1]
        return {name: float(average[col]) for name, col in EPDMS_VIEW}
    return {name: _mean([s.pdms_v1[PDMS_V1_FIELDS.index(col)] for s in scores]) for name, col in PDMS_VIEW}


def _failed_as_zero(scores: Sequence[TokenScore], metric: str) -> float:
    if metric == "epdms":
        values = [s.value("score") if s.valid else 0.0 for s in scores]
    else:
        values = [s.pdms_v1[-1] if s.valid else 0.0 for s in scores]
    return _mean(values)


def _two_stage(evaluation: Evaluation) -> dict[str, Any]:
    entries = evaluation.scene_index.entries
    result: TwoStageResult = two_stage(
        evaluation.stage(1), evaluation.stage(2),
        {t: e.parent_token for t, e in entries.items() if e.stage == 2 and e.parent_token},
        {t: e.previous_token for t, e in entries.items() if e.stage == 1},
    )
    return {"groups": result.groups, "extended_pdm_score_combined": result.combined,
            "stage_one": dict(result.stage_one), "stage_two": dict(result.stage_two), "note": TWO_STAGE_NOTE}


def summarise(evaluation: Evaluation, metric: str = "epdms") -> Summary:
    """Build the summary of ``evaluation`` in the ``metric`` view."""
    if metric not in METRICS:
        raise ValueError(f"--metric must be one of {', '.join(METRICS)}, got {metric!r}")
    scores = evaluation.stage(1)
    columns = _table(scores, metric)
    report = evaluation.report
    failed = [s for s in scores if not s.valid]
    missing = sum(p.kind == "missing" and p.stage == 1 for p in report.problems)
    counts = {
        "tokens": len(scores), "scored": len(scores) - len(failed), "failed": len(failed),
        "missing": missing, "refused_trajectories": len(report.unscorable(1)) - missing,
        "extra_ignored": len(report.extra_tokens), "with_extended_comfort": len(evaluation.ec_tokens & {s.token for s in scores}),
        "stage_two_tokens": len(evaluation.stage(2)),
    }
    options = evaluation.options
    record = {
        "scorer_mode": "pairwise", "horizon_s": 4.0, "human_filter": options.human_filter, "filter_variant": "post_151",
        "config_hash": config_hash(DEFAULT_CONFIG, SimulatorConfig()), "toolkit_version": toolkit_version(),
        "library_versions": library_versions(), "scene_set_hash": evaluation.scene_hash,
        "submission_hash": evaluation.submission_hash, "averaging": AVERAGING, "two_stage": options.two_stage,
        "team_name": evaluation.submission_meta.get("team_name"),
    }
    notes = []
    if metric == "pdms":
        notes.append("PDMS view: NavSim v1.1 PDMS = NC x DAC x (5 EP + 5 TTC + 2 C) / 12, unfiltered sub-scores")
    if failed:
        notes.append(f"{len(failed)} of {len(scores)} tokens failed (missing or refused trajectories count as failed)")
    ts = None
    if options.two_stage:
        ts = _two_stage(evaluation)
        notes.append(TWO_STAGE_NOTE)
    headline = columns["EPDMS" if metric == "epdms" else "PDMS"]
    return Summary(metric, columns, headline, _failed_as_zero(scores, metric), counts, record, ts, tuple(notes))


def _cell(value: float) -> str:
    return "-" if value is None or math.isnan(value) else f"{100 * value:.1f}"


def to_markdown(summary: Summary) -> str:
    """The table and its record as Markdown (values in %)."""
    names = list(summary.columns)
    lines = [f"# Leaderboard summary ({summary.metric.upper()})", "",
             "| " + " | ".join(names) + " |", "|" + "---:|" * len(names),
             "| " + " | ".join(_cell(summary.columns[n]) for n in names) + " |", ""]
    lines.append(f"{summary.metric.upper()} with failed tokens as 0: {_cell(summary.score_failed_as_zero)}")
    lines += ["", f"Averaging: {summary.record['averaging']}.", ""]
    lines += [f"- {k}: {v}" for k, v in summary.counts.items()]
    if summary.two_stage:
        ts = summary.two_stage
        lines += ["", "## Two-stage", "",
                  f"- groups: {ts['groups']}", f"- extended PDM score (combined): {_cell(ts['extended_pdm_score_combined'])}",
                  f"- stage one score: {_cell(ts['stage_one']['score'])}", f"- stage two score: {_cell(ts['stage_two']['score'])}",
                  f"- {ts['note']}"]
    lines += ["", "## Record", ""]
    for key, value in ((k, v) for k, v in summary.record.items() if k != "averaging"):
        lines.append(f"- {key}: {json.dumps(value) if isinstance(value, dict) else value}")
    if summary.notes:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in summary.notes]
    return "\n".join(lines) + "\n"


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return None if math.isnan(value) else value
    if isinstance(value, Mapping):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def to_json(summary: Summary) -> str:
    """The summary as JSON (NaN as null)."""
    return json.dumps(_json_safe(asdict(summary)), indent=2, sort_keys=False) + "\n"


def write_summary(summary: Summary, out: str | Path) -> tuple[Path, Path]:
    """Write ``summary.md`` and ``summary.json`` under ``out``."""
    out = Path(out)
    md, js = out / "summary.md", out / "summary.json"
    md.write_text(to_markdown(summary), encoding="utf-8")
    js.write_text(to_json(summary), encoding="utf-8")
    return md, js
