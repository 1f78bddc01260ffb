"""``dreamerad evaluate``: check a submission, score it on a scene set, write NavSim's CSV and the summary table.

The output directory is owned as shard directories are (``results_dir``): its lock is held for the whole run, it
may not be or hold an input, and a directory that is not empty is replaced only with ``--overwrite`` and only when
it holds nothing but an earlier evaluate's files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import click

from dreamerad_data.output_lock import OutputLock
from dreamerad_data.shards import check_outside_inputs
from eval.leaderboard.checks import CheckReport, check_submission
from eval.leaderboard.evaluate import (
    DEFAULT_OPTIONS,
    EvaluateOptions,
    Evaluation,
    expected_tokens,
    read_scene_index,
)
from eval.leaderboard.evaluate import evaluate as evaluate_submission
from eval.leaderboard.output import OUTPUT_FILES, write_outputs
from eval.leaderboard.raw import read_raw
from eval.leaderboard.results_dir import claim_results
from eval.leaderboard.summary import METRICS, Summary, summarise, to_markdown


@dataclass(frozen=True)
class EvaluateResult:
    """What ``run_evaluate`` produced: the evaluation, its summary and the files written."""

    evaluation: Evaluation
    summary: Summary
    files: dict[str, Path]


def run_check(scenes: str | Path, submission: str | Path, two_stage: bool = False) -> CheckReport:
    """Only check ``submission`` against the scene set (nothing is scored); ``report.refusing(strict)`` says
    whether evaluate would refuse it."""
    index = read_scene_index(scenes)
    return check_submission(read_raw(submission), expected_tokens(index, two_stage))


def run_evaluate(
    scenes: str | Path, submission: str | Path, out: str | Path, metric: str = "epdms",
    options: EvaluateOptions = DEFAULT_OPTIONS, overwrite: bool = False,
) -> EvaluateResult:
    """Evaluate and write ``scores.csv``, ``explanations.csv``, ``problems.csv``, ``summary.md``, ``summary.json``
    and ``results_manifest.json``. ``out`` is checked before scoring and written under its lock (OutputLocked
    naming the holder when another writer has it); ValueError naming the path when it may not be written."""
    if metric not in METRICS:
        raise ValueError(f"--metric must be one of {', '.join(METRICS)}, got {metric!r}")
    if options.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {options.workers}")
    check_outside_inputs(out, [scenes, submission])
    with OutputLock(out):
        claim_results(out, OUTPUT_FILES.values(), overwrite)  # refuse before scoring; nothing is touched
        evaluation = evaluate_submission(scenes, submission, options)
        summary = summarise(evaluation, metric)
        files = write_outputs(evaluation, summary, out, inputs={"scenes": scenes, "submission": submission},
                              overwrite=overwrite)
    return EvaluateResult(evaluation, summary, files)


@click.command("evaluate")
@click.option("--scenes", "scenes_dir", required=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Scene shard directory.")
@click.option("--submission", required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="NavSim pickle (v2 or v1), Parquet or CSV submission.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Output directory (not with --check).")
@click.option("--overwrite", is_flag=True,
              help="Replace the results of an earlier evaluate in --out (nothing else there is touched).")
@click.option("--metric", type=click.Choice(METRICS), default="epdms", show_default=True, help="Table to show.")
@click.option("--human-filter/--no-human-filter", default=True, show_default=True,
              help="NavSim's human-penalty filter (its scorer default is on).")
@click.option("--two-stage", is_flag=True, help="Also score stage-2 scenes and aggregate as NavSim's two-stage.")
@click.option("--check", "check_only", is_flag=True, help="Only check the submission; list every problem.")
@click.option("--allow-missing", is_flag=True, help="Score anyway; missing or refused tokens count as failed.")
@click.option("--strict", is_flag=True,
              help="Refuse a submission with tokens not in the scene set (by default they are ignored, as NavSim does).")
@click.option("--workers", type=int, default=1, show_default=True, help="Worker processes.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
@click.pass_context
def evaluate_cli(
    ctx: click.Context, scenes_dir: Path, submission: Path, out: Path | None, overwrite: bool, metric: str,
    human_filter: bool, two_stage: bool, check_only: bool, allow_missing: bool, strict: bool, workers: int,
    no_progress: bool,
) -> None:
    """EPDMS leaderboard evaluation of a submission (or only its checks with --check)."""
    if check_only:
        report = run_check(scenes_dir, submission, two_stage)
        for problem in report.problems:
            click.echo(problem.line())
        refusing = report.refusing(strict)
        ignored = 0 if strict else len(report.extra_tokens)
        click.echo(f"check: {report.tokens_checked} trajectories, {len(report.problems)} problem(s)"
                   f"{'' if refusing else ', ok'}{f', {ignored} extra token(s) ignored' if ignored else ''}")
        ctx.exit(1 if refusing else 0)
        return
    if out is None:
        raise click.UsageError("--out is required unless --check is given")
    options = EvaluateOptions(human_filter=human_filter, two_stage=two_stage, allow_missing=allow_missing,
                              strict=strict, workers=workers, progress=not no_progress)
    result = run_evaluate(scenes_dir, submission, out, metric, options, overwrite=overwrite)
    click.echo(to_markdown(result.summary), nl=False)
    counts = result.summary.counts
    click.echo(f"evaluate: {counts['scored']}/{counts['tokens']} tokens scored, {counts['failed']} failed, "
               f"{counts['extra_ignored']} extra token(s) ignored, {metric.upper()} "
               f"{100 * result.summary.headline:.1f} -> {out}")


#: The name the root CLI maps ``evaluate`` to.
evaluate = evaluate_cli
