"""Write an evaluation's files: ``scores.csv`` (NavSim's format), ``explanations.csv``, ``problems.csv``, the
summary, and the results manifest listing them (``results_dir``)."""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pandas as pd

from eval.leaderboard.evaluate import Evaluation
from eval.leaderboard.navsim_csv import one_stage_frame, two_stage_frame, write_navsim_csv
from eval.leaderboard.results_dir import Writers, claim_results, write_results
from eval.leaderboard.summary import Summary, to_json, to_markdown

#: role -> name of every output file (``results_manifest.json`` lists them).
OUTPUT_FILES: Mapping[str, str] = {
    "scores": "scores.csv", "explanations": "explanations.csv", "problems": "problems.csv",
    "summary_md": "summary.md", "summary_json": "summary.json",
}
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


def output_writers(evaluation: Evaluation, summary: Summary) -> Writers:
    """role -> (file name, writer) of every output file."""
    write: dict[str, Callable[[Path], object]] = {
        "scores": lambda path: write_navsim_csv(scores_frame(evaluation, summary), path),
        "explanations": lambda path: write_explanations(evaluation, path),
        "problems": lambda path: write_problems(evaluation, path),
        "summary_md": lambda path: path.write_text(to_markdown(summary), encoding="utf-8"),
        "summary_json": lambda path: path.write_text(to_json(summary), encoding="utf-8"),
    }
    return {role: (name, write[role]) for role, name in OUTPUT_FILES.items()}


def manifest_options(evaluation: Evaluation, summary: Summary) -> dict[str, Any]:
    """The evaluation options the results manifest records (the metric shown, everything but the progress bar)."""
    options = dataclasses.asdict(evaluation.options)
    options.pop("progress", None)
    return {"metric": summary.metric, **options}


def write_outputs(
    evaluation: Evaluation, summary: Summary, out: str | Path, *, inputs: Mapping[str, str | Path] | None = None,
    overwrite: bool = False,
) -> dict[str, Path]:
    """Write every output file and ``results_manifest.json`` under ``out`` (created); role -> path. ``out`` must be
    absent, empty or (``overwrite``) hold only an earlier evaluate's files (``results_dir.claim_results``); the
    caller holds the output's lock (``run_evaluate`` does). ``inputs`` (name -> path) are recorded."""
    writers = output_writers(evaluation, summary)
    previous = claim_results(out, OUTPUT_FILES.values(), overwrite)
    recorded = {name: str(path) for name, path in (inputs or {}).items()}
    recorded.update(scene_set_hash=evaluation.scene_hash, submission_hash=evaluation.submission_hash)
    return write_results(out, writers, manifest_options(evaluation, summary), recorded, previous)
