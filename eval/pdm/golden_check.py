"""``dreamerad golden FILE``: run every configuration a golden file records and report agreement with NavSim.

Per record: simulated states (proposals, reference, human-filter reference, two-frame previous plans), the full
pipeline with and without the human filter (incl. NavSim's stale ``pdm_score`` column and the final scores with EC
= 1 / 0), the scorer alone on the stored states (pair, batch, every horizon, diagnostics), two-frame EC. Files of
40-pose 0.1 s proposals record no batch, horizons or EC pairs, and add ``subsampled_8``: the pipeline on every fifth
pose, scored as an 8-pose proposal. A proposal
agrees when every check that concerns it agrees; scene-level checks (reference, human reference, the batch's
reference row) concern every proposal of the scene. Tolerances: the golden README's for states; metrics exactly;
EP, raw progress and scores within 1e-6 (pipeline) and 1e-9 (scorer alone, horizons).
"""

from __future__ import annotations

import sys
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import numpy as np

from eval.pdm import aggregate
from eval.pdm.config import DEFAULT_CONFIG
from eval.pdm.golden import iter_records, proposal_interval_s, proposal_poses, record_to_inputs
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import EgoStates, FloatArray, SceneInputs, StateIndex
from eval.pdm.metrics.comfort import two_frame_extended_comfort
from eval.pdm.metrics.scorer import ALL_HORIZONS_S, METRIC_NAMES, ScoreResult, score_states
from eval.pdm.prepared import PreparedScene, prepare_scene
from eval.pdm.pipeline import PreviousPlans, score
from eval.pdm.simulate import simulate

#: Tolerances (golden README "Suggested comparison tolerances").
XY_TOL_M = 1e-4
HEADING_TOL_RAD = 1e-6
OTHER_STATE_TOL = 1e-5
PIPELINE_TOL = 1e-6
SCORER_TOL = 1e-9
#: Metrics compared exactly; the others (EP, product, pdm_score) within a tolerance.
EXACT = ("no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
         "traffic_light_compliance", "time_to_collision_within_bound", "lane_keeping", "history_comfort")


@dataclass(frozen=True)
class Mismatch:
    """One disagreement: where (scene, proposal or '*' for the whole scene), what check and field, how far."""

    scene: str
    proposal: str
    check: str
    field: str
    ours: float
    navsim: float

    @property
    def difference(self) -> float:
        """|ours - navsim| (inf when either is not a number)."""
        try:
            return abs(float(self.ours) - float(self.navsim))
        except (TypeError, ValueError):
            return float("inf")


@dataclass
class RecordReport:
    """Outcome for one record: proposal names, (check, field) -> [compared, agreed] counts, mismatches."""

    scene: str
    proposals: list[str]
    counts: dict[tuple[str, str], list[int]] = field(default_factory=dict)
    mismatches: list[Mismatch] = field(default_factory=list)
    max_state_error: dict[str, float] = field(default_factory=dict)

    def compare(self, proposal: str, check: str, name: str, ours: Any, navsim: Any, tol: float | None) -> None:
        """Record one comparison (exact when ``tol`` is None; None == None counts as equal)."""
        if navsim is None or ours is None:
            ok = ours is None and navsim is None
        elif isinstance(navsim, str):
            ok = ours == navsim
        elif tol is None:
            ok = float(ours) == float(navsim)
        else:
            ok = abs(float(ours) - float(navsim)) <= tol
        entry = self.counts.setdefault((check, name), [0, 0])
        entry[0] += 1
        entry[1] += int(ok)
        if not ok:
            self.mismatches.append(Mismatch(self.scene, proposal, check, name, ours, navsim))

    def compare_states(self, proposal: str, check: str, ours: FloatArray, navsim: Any) -> None:
        """Simulated states within the README tolerances."""
        ref = np.asarray(navsim, dtype=np.float64)
        diff = np.abs(ours - ref)
        xy = float(diff[:, : StateIndex.Y + 1].max())
        hd = float(diff[:, StateIndex.HEADING].max())
        other = float(diff[:, StateIndex.VELOCITY_X :].max())
        for name, value, tol in (("xy", xy, XY_TOL_M), ("heading", hd, HEADING_TOL_RAD), ("other", other, OTHER_STATE_TOL)):
            self.max_state_error[name] = max(self.max_state_error.get(name, 0.0), value)
            self.compare(proposal, check, f"states_{name}", value, 0.0, tol)


def _metric_tol(name: str, tol: float) -> float | None:
    return None if name in EXACT else tol


def _compare_scorer(report: RecordReport, proposal: str, check: str, result: ScoreResult, row: int, col: int,
                    golden: dict[str, Any], tol: float) -> None:
    for name in METRIC_NAMES:
        report.compare(proposal, check, name, getattr(result, name)[row, col], golden[name], _metric_tol(name, tol))
    if "progress_raw_m" in golden:
        report.compare(proposal, check, "progress_raw_m", result.progress_raw_m[row, col], golden["progress_raw_m"], tol)


def _flags(mask: np.ndarray) -> str:
    return "".join("1" if v else "0" for v in mask)


def _time(value: int) -> int | None:
    return None if value < 0 else int(value)


def _compare_diagnostics(report: RecordReport, proposal: str, check: str, result: ScoreResult, row: int,
                         golden: dict[str, Any], tol: float) -> None:
    got = {
        "progress_raw_m": result.progress_raw_m[row, -1],
        "at_fault_collision_time_idx": _time(result.explanations["no_at_fault_collisions"].time_idx[row, -1]),
        "ttc_infraction_time_idx": _time(result.explanations["time_to_collision_within_bound"].time_idx[row, -1]),
        "ego_area_multiple_lanes": _flags(result.ego_areas.multiple_lanes[row]),
        "ego_area_non_drivable": _flags(result.ego_areas.non_drivable[row]),
        "ego_area_oncoming": _flags(result.ego_areas.oncoming[row]),
    }
    for name, value in got.items():
        report.compare(proposal, check, f"diag_{name}", value, golden[name], tol if name == "progress_raw_m" else None)


def _compare_subsampled(report: RecordReport, inputs: SceneInputs, prepared: PreparedScene, record: dict[str, Any],
                        names: list[str], poses: FloatArray) -> None:
    """``subsampled_8``: the 0.1 s proposals reduced to every fifth pose, scored as 8-pose proposals (no filter)."""
    sub = score(inputs, poses[:, 4::5], interval_s=0.5, human_filter=False, prepared=prepared).unfiltered
    sub_scores = np.stack([getattr(sub, name) for name in SUB_SCORES], axis=-1)
    for i, proposal in enumerate(record["proposals"]):
        golden = proposal["results"]["subsampled_8"]
        for j, name in enumerate(SUB_SCORES):
            report.compare(names[i], "subsampled_8", name, sub_scores[i, 0, j], golden[name], _metric_tol(name, PIPELINE_TOL))
        report.compare(names[i], "subsampled_8", "multiplicative_metrics_prod", sub.multiplicative_metrics_prod[i, 0],
                       golden["multiplicative_metrics_prod"], PIPELINE_TOL)
        report.compare(names[i], "subsampled_8", "pdm_score", sub.pdm_score[i, 0], golden["pdm_score"], PIPELINE_TOL)
        for k, value in enumerate(golden["weighted_metrics"]):
            report.compare(names[i], "subsampled_8", f"weighted_metrics[{k}]", sub.weighted_metrics[i, 0, k], value,
                           PIPELINE_TOL)
        _compare_diagnostics(report, names[i], "subsampled_8_diagnostics", sub, i, golden["diagnostics"], PIPELINE_TOL)


def check_record(record: dict[str, Any]) -> RecordReport:
    """Run every configuration of one golden record against our scorer."""
    inputs = record_to_inputs(record)
    names = [str(p["name"]) for p in record["proposals"]]
    report = RecordReport(scene=inputs.token, proposals=names)
    prepared = prepare_scene(inputs, DEFAULT_CONFIG)
    poses = proposal_poses(record)
    interval_s = proposal_interval_s(record)
    by_name = {n: k for k, n in enumerate(names)}

    # Full pipeline with the human filter; its unfiltered part is the pipeline without the filter.
    filtered = score(inputs, poses, interval_s=interval_s, human_filter=True, prepared=prepared)
    assert filtered.human is not None
    unfiltered = filtered.unfiltered
    plain_sub = np.stack([getattr(unfiltered, name) for name in SUB_SCORES], axis=-1)
    plain = (plain_sub, unfiltered.multiplicative_metrics_prod, unfiltered.pdm_score, unfiltered.weighted_metrics)
    with_filter = (filtered.sub_scores, filtered.multiplicative_metrics_prod, filtered.navsim_pdm_score_raw,
                   filtered.weighted_metrics)
    report.compare_states("*", "reference_states", filtered.reference_states, record["outputs"]["reference_simulated_states"])
    human = record["outputs"]["human_filter_reference"]
    human_states = simulate(inputs.initial_state, inputs.time_us, inputs.human_future[None], 0.5, inputs.vehicle)[0]
    report.compare_states("*", "human_reference_states", human_states, human["simulated_states"])
    for name in METRIC_NAMES:
        report.compare("*", "human_reference", name, getattr(filtered.human, name)[0, 0], human["metrics"][name],
                       _metric_tol(name, PIPELINE_TOL))
    for i, proposal in enumerate(record["proposals"]):
        res = proposal["results"]
        report.compare_states(names[i], "states", filtered.simulated_states[i], res["simulated_states"])
        for check, (sub, product, pdm_column, weighted), golden in (
            ("pipeline", plain, res["pipeline"]),
            ("pipeline_human_filter", with_filter, res["pipeline_human_filter"]),
        ):
            for j, name in enumerate(SUB_SCORES):
                report.compare(names[i], check, name, sub[i, 0, j], golden[name], _metric_tol(name, PIPELINE_TOL))
            report.compare(names[i], check, "multiplicative_metrics_prod", product[i, 0],
                           golden["multiplicative_metrics_prod"], PIPELINE_TOL)
            report.compare(names[i], check, "pdm_score", pdm_column[i, 0], golden["pdm_score"], PIPELINE_TOL)
            for k, value in enumerate(golden["weighted_metrics"]):
                report.compare(names[i], check, f"weighted_metrics[{k}]", weighted[i, 0, k], value, PIPELINE_TOL)
        pf = res["pipeline_human_filter"]
        for ec, key in ((1.0, "final_score_ec1"), (0.0, "final_score_ec0")):
            final = aggregate.epdms(filtered.multiplicative_metrics_prod[i, 0], filtered.weighted_metrics[i, 0], ec)
            report.compare(names[i], "final_scores", key, final, pf[key], PIPELINE_TOL)
        _compare_diagnostics(report, names[i], "pipeline_diagnostics", unfiltered, i,
                             res["pipeline"]["diagnostics"], PIPELINE_TOL)
    if all("subsampled_8" in p["results"] for p in record["proposals"]):
        _compare_subsampled(report, inputs, prepared, record, names, poses)
    # The scorer alone on the stored (rounded) states: pairs with every horizon, one batch.
    ref = np.asarray(record["outputs"]["reference_simulated_states"], dtype=np.float64)
    stored = np.asarray([p["results"]["simulated_states"] for p in record["proposals"]], dtype=np.float64)
    states = np.concatenate([ref[None], stored])
    pair = score_states(prepared, states, DEFAULT_CONFIG, ALL_HORIZONS_S, pairwise=True)
    full = ALL_HORIZONS_S.index(4.0)
    for i, proposal in enumerate(record["proposals"]):
        res = proposal["results"]
        _compare_scorer(report, names[i], "scorer_only_pair", pair, i + 1, full, res["scorer_only_pair"], SCORER_TOL)
        _compare_diagnostics(report, names[i], "scorer_only_pair_diagnostics", pair, i + 1,
                             res["scorer_only_pair"]["diagnostics"], SCORER_TOL)
        for j, h in enumerate(ALL_HORIZONS_S if "horizons" in res else ()):
            _compare_scorer(report, names[i], f"horizon_{h:.1f}", pair, i + 1, j, res["horizons"][f"{h:.1f}"], SCORER_TOL)
    if "scorer_only_batch" in record:
        batch_order = record["scorer_only_batch"]["order"]
        rows = [0 if n == "reference" else by_name[n] + 1 for n in batch_order]
        batch = score_states(prepared, states[rows], DEFAULT_CONFIG, (4.0,), pairwise=False)
        for k, (n, golden) in enumerate(zip(batch_order, record["scorer_only_batch"]["results"])):
            _compare_scorer(report, "*" if n == "reference" else n, "scorer_only_batch", batch, k, 0, golden, SCORER_TOL)

    # Two-frame extended comfort: the pipeline with the previous plans (grouped by previous frame), and EC on the
    # stored states.
    groups: dict[int, list[dict[str, Any]]] = {}
    for pair_record in record.get("two_frame_pairs", ()):
        groups.setdefault(int(pair_record["previous_initial_state"]["time_us"]), []).append(pair_record)
    for group in groups.values():
        first = group[0]["previous_initial_state"]
        previous = PreviousPlans(
            EgoStates(np.array([first["time_us"]], dtype=np.int64), np.array([first["state"]], dtype=np.float64)),
            np.asarray([p["previous_poses"] for p in group], dtype=np.float64),
        )
        rows = [by_name[p["current_proposal"]] for p in group]
        ours = score(inputs, poses[rows], human_filter=False, previous=previous, prepared=prepared)
        prev_states = simulate(previous.initial.states[0], int(previous.initial.time_us[0]), previous.poses, 0.5,
                               inputs.vehicle)
        stored_prev = np.asarray([p["previous_simulated_states"] for p in group], dtype=np.float64)
        ec_stored = two_frame_extended_comfort(stored[rows], stored_prev)
        for k, pair_record in enumerate(group):
            name, golden_ec = pair_record["current_proposal"], pair_record["two_frame_extended_comfort"]
            report.compare(name, "two_frame_ec_pipeline", "two_frame_extended_comfort",
                           ours.two_frame_extended_comfort[k], golden_ec, None)
            report.compare_states(name, "previous_states", prev_states[k], pair_record["previous_simulated_states"])
            report.compare(name, "two_frame_ec_scorer", "two_frame_extended_comfort", ec_stored[k], golden_ec, None)
    return report


@dataclass(frozen=True)
class GoldenReport:
    """Whole-file outcome: agreeing / total proposals, per-(check, field) counts, all mismatches, worst state errors."""

    agreed: int
    total: int
    counts: dict[tuple[str, str], tuple[int, int]]
    mismatches: tuple[Mismatch, ...]
    max_state_error: dict[str, float]


def _agreeing(report: RecordReport) -> int:
    bad = {m.proposal for m in report.mismatches}
    if "*" in bad:
        return 0
    return sum(1 for p in report.proposals if p not in bad)


def run_golden(path: str | Path, workers: int = 1, progress: bool = False) -> GoldenReport:
    """Check every record of ``path`` (records in parallel over ``workers`` processes)."""
    records = list(iter_records(path))
    if not records:
        raise ValueError(f"{path}: no records")
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            reports = list(pool.map(check_record, records, chunksize=max(1, len(records) // (4 * workers))))
    else:
        reports = []
        for k, record in enumerate(records):
            reports.append(check_record(record))
            if progress:
                click.echo(f"\r{k + 1}/{len(records)} scenes", nl=False, err=True)
        if progress:
            click.echo("", err=True)
    counts: Counter[tuple[str, str]] = Counter()
    agreed_counts: Counter[tuple[str, str]] = Counter()
    worst: dict[str, float] = {}
    for report in reports:
        for key, (n, ok) in report.counts.items():
            counts[key] += n
            agreed_counts[key] += ok
        for name, value in report.max_state_error.items():
            worst[name] = max(worst.get(name, 0.0), value)
    return GoldenReport(
        agreed=sum(_agreeing(r) for r in reports),
        total=sum(len(r.proposals) for r in reports),
        counts={key: (agreed_counts[key], counts[key]) for key in sorted(counts)},
        mismatches=tuple(m for r in reports for m in r.mismatches),
        max_state_error=worst,
    )


def format_report(report: GoldenReport, worst: int = 10) -> str:
    """Per-check agreement table, worst differences by scene and proposal, the final agreement line."""
    lines = ["check                          field                              agree / total"]
    for (check, name), (ok, n) in report.counts.items():
        flag = "" if ok == n else "   <--"
        lines.append(f"{check:<30} {name:<34} {ok:>6} / {n:<6}{flag}")
    lines.append("max simulated-state error: " + ", ".join(f"{k} {v:.2e}" for k, v in sorted(report.max_state_error.items())))
    if report.mismatches:
        lines.append(f"worst differences ({len(report.mismatches)} mismatches):")
        for m in sorted(report.mismatches, key=lambda m: -m.difference)[:worst]:
            lines.append(f"  {m.scene} / {m.proposal} / {m.check} / {m.field}: ours {m.ours} navsim {m.navsim}")
    lines.append(f"agreement: {report.agreed}/{report.total} proposals")
    return "\n".join(lines)


@click.command("golden")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--workers", type=int, default=1, show_default=True, help="Processes over records.")
def golden_command(file: Path, workers: int) -> None:
    """Check eval.pdm against a NavSim golden-vector file; exit 1 unless every proposal (scene) agrees."""
    from eval.pdm.closed.golden_check import file_is_closed_golden, format_closed_report, run_closed_golden

    if file_is_closed_golden(file):  # PDM-Closed records (``kind == "pdm_closed"``)
        closed = run_closed_golden(file, workers=workers)
        click.echo(format_closed_report(closed))
        if not all(r.agrees for r in closed):
            raise click.exceptions.Exit(1)
        return
    report = run_golden(file, workers=workers, progress=workers == 1 and sys.stderr.isatty())
    click.echo(format_report(report))
    if report.agreed < report.total:
        raise click.exceptions.Exit(1)
