"""Golden gate: every sub-score equals the real NavSim PDMScorer on the stored rounded simulated states.

Covers ``scorer_only_pair`` (pairwise mode), ``scorer_only_batch`` (one batch), every ``horizons`` entry, the
scorer diagnostics, two-frame extended comfort and the EPDMS aggregation of the stored pipeline rows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eval.pdm import aggregate
from eval.pdm.golden import iter_records, record_to_inputs
from eval.pdm.metrics import (
    ALL_HORIZONS_S,
    METRIC_NAMES,
    ScorerConfig,
    prepare_scene,
    score_states,
    two_frame_extended_comfort,
)

GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"
TOL = 1e-9
BINARY = METRIC_NAMES[:4] + ("time_to_collision_within_bound", "lane_keeping", "history_comfort")


def _flags(mask: np.ndarray) -> str:
    return "".join("1" if v else "0" for v in mask)


def _time(value: int) -> int | None:
    return None if value < 0 else int(value)


@pytest.fixture(scope="module")
def mismatches() -> dict[str, list[str]]:
    """Run every scene once; collect mismatch descriptions per check."""
    if not GOLDEN.exists():
        pytest.skip(f"golden file missing: {GOLDEN.name}")
    cfg = ScorerConfig()
    out: dict[str, list[str]] = {
        k: [] for k in ("pair", "diagnostics", "batch", "horizons", "ec", "aggregate", "count")
    }
    for rec in iter_records(GOLDEN):
        sid = rec["scene_id"]
        prepared = prepare_scene(record_to_inputs(rec), cfg)
        ref = np.asarray(rec["outputs"]["reference_simulated_states"], dtype=np.float64)
        props = np.asarray([p["results"]["simulated_states"] for p in rec["proposals"]], dtype=np.float64)
        states = np.concatenate([ref[None], props])
        pair = score_states(prepared, states, cfg, horizons_s=ALL_HORIZONS_S, pairwise=True)
        batch = score_states(prepared, states, cfg, horizons_s=(4.0,), pairwise=False)
        out["count"].append(sid)
        for i, prop in enumerate(rec["proposals"], start=1):
            res = prop["results"]
            g = res["scorer_only_pair"]
            for m in METRIC_NAMES:
                v = getattr(pair, m)[i, -1]
                bad = v != g[m] if m in BINARY else abs(v - g[m]) > TOL
                if bad:
                    out["pair"].append(f"{sid}/{prop['name']}/{m}: {v} != {g[m]}")
            if np.abs(pair.weighted_metrics[i, -1] - np.asarray(g["weighted_metrics"])).max() > TOL:
                out["pair"].append(f"{sid}/{prop['name']}/weighted_metrics")
            d = g["diagnostics"]
            got = {
                "progress_raw_m": pair.progress_raw_m[i, -1],
                "at_fault_collision_time_idx": _time(
                    pair.explanations["no_at_fault_collisions"].time_idx[i, -1]
                ),
                "ttc_infraction_time_idx": _time(
                    pair.explanations["time_to_collision_within_bound"].time_idx[i, -1]
                ),
                "ego_area_multiple_lanes": _flags(pair.ego_areas.multiple_lanes[i]),
                "ego_area_non_drivable": _flags(pair.ego_areas.non_drivable[i]),
                "ego_area_oncoming": _flags(pair.ego_areas.oncoming[i]),
            }
            for k, v in got.items():
                bad = abs(v - d[k]) > TOL if k == "progress_raw_m" else v != d[k]
                if bad:
                    out["diagnostics"].append(f"{sid}/{prop['name']}/{k}: {v} != {d[k]}")
            for j, h in enumerate(ALL_HORIZONS_S):
                gh = res["horizons"][f"{h:.1f}"]
                for m in METRIC_NAMES + ("progress_raw_m",):
                    v = getattr(pair, m)[i, j]
                    bad = v != gh[m] if m in BINARY else abs(v - gh[m]) > TOL
                    if bad:
                        out["horizons"].append(f"{sid}/{prop['name']}/{h}/{m}: {v} != {gh[m]}")
            # Aggregation of the stored pipeline rows (EC injected as compute_final_scores does).
            pf = res["pipeline_human_filter"]
            wm = np.asarray(pf["weighted_metrics"], dtype=np.float64)
            for ec, key in ((1.0, "final_score_ec1"), (0.0, "final_score_ec0")):
                v = aggregate.epdms(np.float64(pf["multiplicative_metrics_prod"]), wm, ec, cfg)
                if abs(v - pf[key]) > TOL:
                    out["aggregate"].append(f"{sid}/{prop['name']}/{key}: {v} != {pf[key]}")
            pp = res["pipeline"]
            prod = aggregate.multiplicative_product(
                np.float64(pp["no_at_fault_collisions"]),
                np.float64(pp["drivable_area_compliance"]),
                np.float64(pp["driving_direction_compliance"]),
                np.float64(pp["traffic_light_compliance"]),
            )
            score = aggregate.pdm_score_without_ec(
                prod, np.asarray(pp["weighted_metrics"], dtype=np.float64), cfg
            )
            if prod != pp["multiplicative_metrics_prod"] or abs(score - pp["pdm_score"]) > TOL:
                out["aggregate"].append(
                    f"{sid}/{prop['name']}/pipeline pdm_score: {score} != {pp['pdm_score']}"
                )
        for j, g in enumerate(rec["scorer_only_batch"]["results"]):
            for m in METRIC_NAMES + ("progress_raw_m",):
                v = getattr(batch, m)[j, 0]
                bad = v != g[m] if m in BINARY else abs(v - g[m]) > TOL
                if bad:
                    out["batch"].append(f"{sid}/{rec['scorer_only_batch']['order'][j]}/{m}: {v} != {g[m]}")
        by_name = {p["name"]: p for p in rec["proposals"]}
        for pr in rec["two_frame_pairs"]:
            cur = np.asarray(by_name[pr["current_proposal"]]["results"]["simulated_states"], dtype=np.float64)
            prev = np.asarray(pr["previous_simulated_states"], dtype=np.float64)
            v = two_frame_extended_comfort(cur[None], prev[None], cfg)[0]
            if v != pr["two_frame_extended_comfort"]:
                out["ec"].append(
                    f"{sid}/{pr['current_proposal']}/{pr['kind']}: {v} != {pr['two_frame_extended_comfort']}"
                )
    return out


def test_golden_file_has_scenes(mismatches: dict[str, list[str]]) -> None:
    assert len(mismatches["count"]) > 0


@pytest.mark.parametrize("check", ["pair", "diagnostics", "batch", "horizons", "ec", "aggregate"])
def test_golden_agreement(mismatches: dict[str, list[str]], check: str) -> None:
    bad = mismatches[check]
    assert not bad, f"{len(bad)} mismatches, first: {bad[:5]}"
