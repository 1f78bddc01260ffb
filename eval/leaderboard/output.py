"""Write an evaluation's files: ``scores.csv`` (NavSim's format), ``explanations.csv``, ``problems.csv``."""

from __future__ import annotations

import csv
from pathlib import Path

import pandas as pd

from eval.leaderboard.evaluate import Evaluation
from eval.leaderboard.navsim_csv import one_stage_frame, two_stage_frame, write_navsim_csv
from eval.leaderboard.summary import Summary, write_summary

EXPLANATION_COLUMNS: tuple[str, ...] = (
    "token", "stage", "metric", "value", "first_failing_step", "time_s", "cause", "set_to_1_by_human_filter",
)


def scores_frame(evaluation: Evaluation, summary: Summary) -> pd.DataFrame:
    """NavSim's one-stage CSV frame, or its two-stage CSV frame when the evaluation is two-stage."""
    first = [s.row for s in evaluation.stage(1)]
    if not evaluation.options.two_stage or summary.two_stage is None:
        return one_stage_frame(first)
    ts = summary.two_stage
    return two_stage_frame(first, [s.row for s in evaluation.stage(2)], ts["stage_one"], ts["stage_two"],
                           ts["extended_pdm_score_combined"], valid=bool(ts["groups"]))


def write_explanations(evaluation: Evaluation, path: str | Path) -> Path:
    """One line per metric below 1 per token (unfiltered values, first failing 0.1 s step, cause); a failed token
    gets one line ``metric = failed`` with the reason."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(EXPLANATION_COLUMNS)
        for score in evaluation.scores:
            if not score.valid:
                writer.writerow([score.token, score.stage, "failed", "", "", "", score.failure, ""])
            for e in score.explanations:
                time_s = "" if e.first_failing_step < 0 else repr(e.time_s)
                writer.writerow([score.token, score.stage, e.metric, repr(e.value), e.first_failing_step, time_s,
                                 e.cause, e.filtered])
    return path


def write_problems(evaluation: Evaluation, path: str | Path) -> Path:
    """The check report, one problem per line."""
    path = Path(path)
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["kind", "token", "stage", "detail"])
        for p in evaluation.report.problems:
            writer.writerow([p.kind, p.token or "", p.stage, p.detail])
    return path


def write_outputs(evaluation: Evaluation, summary: Summary, out: str | Path) -> dict[str, Path]:
    """Write every output file under ``out`` (created); name -> path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, js = write_summary(summary, out)
    return {
        "scores": write_navsim_csv(scores_frame(evaluation, summary), out / "scores.csv"),
        "explanations": write_explanations(evaluation, out / "explanations.csv"),
        "problems": write_problems(evaluation, out / "problems.csv"),
        "summary_md": md,
        "summary_json": js,
    }
