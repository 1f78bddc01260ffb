"""Check PDM-Closed against NavSim's golden records (``kind == "pdm_closed"``); ``dreamerad golden FILE`` dispatches
here for such files.

A scene agrees when the corrected route, route lanes, drivable-map token order, starting lane, centreline (lane ids
and vertices), observation tokens, all 15 proposals' IDM arrays, simulated states and metrics, the chosen index and
the 51-state trajectory match. Tolerances: x, y 1e-4 m, heading 1e-6 rad, other state fields and IDM arrays 1e-5;
metrics exactly, EP / product / score / weighted metrics within 1e-9, raw progress within 1e-5 (stored rounded).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eval.pdm.closed.golden import iter_records, record_to_inputs
from eval.pdm.closed.planner import DEFAULT_BATCH_SIZE, ClosedPlan, plan, plan_many
from eval.pdm.frames import normalize_angle
from eval.pdm.inputs import FloatArray
from eval.pdm.metrics.scorer import METRIC_NAMES

XY_TOL_M = 1e-4
HEADING_TOL_RAD = 1e-6
OTHER_TOL = 1e-5
SCORE_TOL = 1e-9
PROGRESS_TOL_M = 1e-5
#: Metrics compared within SCORE_TOL; the others exactly.
_TOLERANT_METRICS = ("ego_progress", "multiplicative_metrics_prod", "pdm_score")


@dataclass
class ClosedRecordReport:
    """Per-scene outcome: checks run, mismatches (check, ours, navsim, difference) and worst state errors."""

    scene: str
    checks: int = 0
    mismatches: list[tuple[str, str, str, float]] = field(default_factory=list)
    worst: dict[str, float] = field(default_factory=dict)

    @property
    def agrees(self) -> bool:
        """Every check agreed."""
        return not self.mismatches

    def exact(self, name: str, ours: Any, navsim: Any) -> None:
        """Exact equality (lists, strings, ints, None)."""
        self.checks += 1
        if ours != navsim:
            self.mismatches.append((name, repr(ours)[:200], repr(navsim)[:200], float("inf")))

    def close(self, name: str, ours: Any, navsim: Any, tol: float, angle: bool = False) -> None:
        """Element-wise |ours - navsim| <= tol (angles wrapped); shapes must match."""
        self.checks += 1
        a = np.asarray(ours, dtype=np.float64)
        b = np.asarray(np.nan if navsim is None else navsim, dtype=np.float64)
        if a.shape != b.shape:
            self.mismatches.append((name, f"shape {a.shape}", f"shape {b.shape}", float("inf")))
            return
        diff = np.abs(normalize_angle(a - b)) if angle else np.abs(a - b)
        diff = np.where(np.isnan(a) & np.isnan(b), 0.0, diff)
        worst = float(np.nanmax(np.where(np.isnan(diff), np.inf, diff))) if diff.size else 0.0
        key = name.split("[")[0]
        self.worst[key] = max(self.worst.get(key, 0.0), worst)
        if worst > tol:
            k = int(np.argmax(np.where(np.isnan(diff), np.inf, diff)))
            self.mismatches.append((name, repr(a.reshape(-1)[k]), repr(b.reshape(-1)[k]), worst))

    def poses(self, name: str, ours: FloatArray, navsim: Any) -> None:
        """x, y within XY_TOL_M, heading within HEADING_TOL_RAD, further columns within OTHER_TOL."""
        ref = np.asarray(navsim, dtype=np.float64)
        if ours.shape != ref.shape:
            self.checks += 1
            self.mismatches.append((name, f"shape {ours.shape}", f"shape {ref.shape}", float("inf")))
            return
        self.close(f"{name}.xy", ours[..., :2], ref[..., :2], XY_TOL_M)
        self.close(f"{name}.heading", ours[..., 2], ref[..., 2], HEADING_TOL_RAD, angle=True)
        if ours.shape[-1] > 3:
            self.close(f"{name}.other", ours[..., 3:], ref[..., 3:], OTHER_TOL)


def _time_idx(value: int) -> int | None:
    return None if value < 0 else int(value)


def _compare(report: ClosedRecordReport, ours: ClosedPlan, out: dict[str, Any]) -> None:
    report.exact("route_roadblock_ids_corrected", ours.route_roadblock_ids.tolist(),
                 [str(x) for x in out["route_roadblock_ids_corrected"]])
    report.exact("route_lane_ids", ours.route_lane_ids.tolist(), [str(x) for x in out["route_lane_ids"]])
    report.exact("drivable_map", list(zip(ours.drivable_map.tokens.tolist(), ours.drivable_map.layers.tolist())),
                 [(str(d["token"]), d["layer"]) for d in out["drivable_map"]])
    report.exact("starting_lane_id", ours.starting_lane_id, str(out["starting_lane_id"]))
    report.exact("starting_lane_candidates", ours.starting_lane_candidates.tolist(),
                 [str(c["id"]) for c in out["starting_lane_candidates"]])
    report.exact("centerline_lane_ids", ours.centerline_lane_ids.tolist(), [str(x) for x in out["centerline_lane_ids"]])
    report.exact("centerline_path_found", ours.path_found, bool(out["centerline_path_found"]))
    report.exact("centerline_target_roadblock_id", ours.target_roadblock_id, str(out["centerline_target_roadblock_id"]))
    report.poses("centerline", ours.centerline, out["centerline"])
    report.exact("observation_tokens_t0", ours.observation_tokens.tolist(), [str(t) for t in out["observation_tokens_t0"]])
    report.exact("collided_track_ids", ours.collided_tokens.tolist(), [str(t) for t in out["collided_track_ids"]])
    report.close("starting_lane_speed_limit_mps", np.nan if ours.starting_lane_speed_limit_mps is None
                 else ours.starting_lane_speed_limit_mps, out["starting_lane_speed_limit_mps"], SCORE_TOL)
    report.close("target_velocities", ours.target_velocities_mps, out["target_velocities"], SCORE_TOL)
    u, s = ours.unrolled, ours.scores
    num_states = ours.simulated_states.shape[1]
    nc_time = s.explanations["no_at_fault_collisions"].time_idx[:, -1]
    ttc_time = s.explanations["time_to_collision_within_bound"].time_idx[:, -1]
    for g in out["proposals"]:
        i = int(g["index"])
        tag = f"[{i}]"
        report.poses(f"generated_poses{tag}", u.poses[i, :num_states], g["generated_poses"])
        report.close(f"idm_states{tag}", u.idm[i, :num_states], g["idm_states"], OTHER_TOL)
        report.close(f"leading_agent{tag}", u.lead[i, :num_states], g["leading_agent"], OTHER_TOL)
        report.poses(f"simulated_states{tag}", ours.simulated_states[i], g["simulated_states"])
        for name in METRIC_NAMES:
            ours_value = float(getattr(s, name)[i, -1])
            if name in _TOLERANT_METRICS:
                report.close(f"{name}{tag}", ours_value, g["metrics"][name], SCORE_TOL)
            else:
                report.exact(f"{name}{tag}", ours_value, float(g["metrics"][name]))
        report.close(f"weighted_metrics{tag}", s.weighted_metrics[i, -1, : len(g["weighted_metrics"])],
                     g["weighted_metrics"], SCORE_TOL)
        report.close(f"progress_raw_m{tag}", s.progress_raw_m[i, -1], g["progress_raw_m"], PROGRESS_TOL_M)
        report.exact(f"at_fault_collision_time_idx{tag}", _time_idx(int(nc_time[i])), g["at_fault_collision_time_idx"])
        report.exact(f"ttc_infraction_time_idx{tag}", _time_idx(int(ttc_time[i])), g["ttc_infraction_time_idx"])
    report.exact("chosen_proposal_index", ours.chosen, int(out["chosen_proposal_index"]))
    chosen = int(out["chosen_proposal_index"])
    report.close("chosen_idm_states_extended", u.idm[ours.chosen], out["chosen_idm_states_extended"], OTHER_TOL)
    report.close("chosen_leading_agent_extended", u.lead[ours.chosen], out["chosen_leading_agent_extended"], OTHER_TOL)
    report.exact("trajectory.time_us", ours.trajectory.time_us.tolist(), [int(t) for t in out["trajectory"]["time_us"]])
    report.poses("trajectory", ours.trajectory.states, out["trajectory"]["states"])
    del chosen


def check_closed_record(record: dict[str, Any]) -> ClosedRecordReport:
    """Run our PDM-Closed on one golden record and compare every stored output."""
    report = ClosedRecordReport(scene=str(record["scene_id"]))
    try:
        ours = plan(record_to_inputs(record))
    except Exception as error:  # noqa: BLE001 - a crash is a disagreement of the whole scene, reported with its message
        report.checks += 1
        report.mismatches.append(("plan", f"{type(error).__name__}: {error}", "a plan", float("inf")))
        return report
    _compare(report, ours, record["outputs"])
    return report


def check_closed_records(records: list[dict[str, Any]]) -> list[ClosedRecordReport]:
    """``check_closed_record`` of every record with one ``plan_many`` batch (the path metric caching takes); if
    the batch raises, record by record, so that the failing scene is the one reported."""
    try:
        plans = list(plan_many([record_to_inputs(r) for r in records], batch_size=max(len(records), 1)))
    except Exception:  # noqa: BLE001 - re-run one by one below to attribute the failure to its scene
        return [check_closed_record(r) for r in records]
    reports = []
    for record, ours in zip(records, plans, strict=True):
        report = ClosedRecordReport(scene=str(record["scene_id"]))
        _compare(report, ours, record["outputs"])
        reports.append(report)
    return reports


def run_closed_golden(path: str | Path, workers: int = 1) -> list[ClosedRecordReport]:
    """Check every record of a PDM-Closed golden file (in parallel over ``workers`` processes)."""
    records = list(iter_records(path))
    if not records:
        raise ValueError(f"{path}: no records")
    chunks = [records[k : k + DEFAULT_BATCH_SIZE] for k in range(0, len(records), DEFAULT_BATCH_SIZE)]
    if workers > 1:  # one chunk per worker at a time, so that each batch stays large
        size = max(1, -(-len(records) // workers))
        chunks = [records[k : k + size] for k in range(0, len(records), size)]
        with ProcessPoolExecutor(max_workers=workers) as pool:
            return [report for reports in pool.map(check_closed_records, chunks) for report in reports]
    return [report for chunk in chunks for report in check_closed_records(chunk)]


def format_closed_report(reports: list[ClosedRecordReport], worst: int = 10) -> str:
    """Worst differences per field, the mismatches, and the final ``agreement: A/B scenes`` line."""
    totals: dict[str, float] = {}
    for r in reports:
        for k, v in r.worst.items():
            totals[k] = max(totals.get(k, 0.0), v)
    lines = ["PDM-Closed golden check", "worst |difference| per field:"]
    lines += [f"  {k:<40} {v:.3e}" for k, v in sorted(totals.items())]
    bad = [(r.scene, m) for r in reports for m in r.mismatches]
    if bad:
        lines.append(f"mismatches ({len(bad)}):")
        for scene, (name, ours, navsim, diff) in bad[:worst]:
            lines.append(f"  {scene} / {name}: ours {ours} navsim {navsim}")
    agreed = sum(1 for r in reports if r.agrees)
    lines.append(f"agreement: {agreed}/{len(reports)} scenes")
    return "\n".join(lines)


def file_is_closed_golden(path: str | Path) -> bool:
    """True when the first record of ``path`` has ``kind == "pdm_closed"``."""
    for record in iter_records(path):
        return record.get("kind") == "pdm_closed"
    return False
