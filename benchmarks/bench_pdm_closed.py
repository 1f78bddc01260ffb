"""PDM-Closed per scene on one core: median over the PDM-Closed golden dev file, beside the scorer's share and
NavSim's own median (0.28 s per scene, measured on a 2-core x86-64 VM: PDM_CLOSED golden README, "NavSim timing").

Usage: python benchmarks/bench_pdm_closed.py [--file navsim_pdm_closed_dev.jsonl.gz] [--repeats 3] [--limit N]
Each scene is planned ``repeats`` times (after one warm-up) and its minimum taken, like NavSim's median of 3 runs
per scene timed PDM-Closed alone (planner inputs, initialize, compute_planner_trajectory). The scorer time is
``eval.pdm.closed.scoring.score_proposals`` (prepare_scene + score_states on the 15 simulated proposals) in the
same run. Target: >= 20x faster than NavSim.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import time
from pathlib import Path

import numpy as np

from eval.pdm.closed import DEFAULT_CLOSED_CONFIG, plan
from eval.pdm.closed.drivable import drivable_map, drivable_subset
from eval.pdm.closed.golden import iter_records, record_to_inputs
from eval.pdm.closed.lane_map import build_lane_map
from eval.pdm.closed.observation import build_observation, red_light_ids
from eval.pdm.closed.route import load_route
from eval.pdm.closed.scoring import score_proposals
from eval.pdm.geometry import ego_coords

NAVSIM_MEDIAN_S = 0.28
TARGET_SPEEDUP = 20.0
DEFAULT_FILE = Path(__file__).resolve().parents[1].parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"


def _best_of(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _scorer_call(inputs, closed):
    """The scorer call inside ``plan`` rebuilt from the plan's outputs (same arguments)."""
    config = DEFAULT_CLOSED_CONFIG
    lane_map = build_lane_map(inputs)
    route = load_route(lane_map, closed.route_roadblock_ids.tolist())
    dmap = drivable_map(lane_map, ego_coords(inputs.initial_state[None], inputs.vehicle)[0, 4], config)
    red = red_light_ids(inputs, closed.route_lane_ids)
    pos = {str(t): k for k, t in enumerate(lane_map.lane_ids.tolist())}
    polys = np.array([lane_map.lane_polygons[pos[c]] for c in red.tolist()] + [None], dtype=object)[:-1]
    observation = build_observation(inputs, red, polys, config)
    drivable = drivable_subset(inputs.map, dmap)
    return lambda: score_proposals(inputs, closed.simulated_states, observation, closed.centerline, route,
                                   lane_map, drivable, config)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--file", type=Path, default=DEFAULT_FILE)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--limit", type=int, default=0, help="Only the first N scenes (0 = all).")
    args = parser.parse_args()
    records = list(iter_records(args.file))
    if args.limit:
        records = records[: args.limit]
    planner_s, scorer_s = [], []
    for record in records:
        inputs = record_to_inputs(record)
        closed = plan(inputs)  # warm-up
        planner_s.append(_best_of(lambda inputs=inputs: plan(inputs), args.repeats))
        scorer_s.append(_best_of(_scorer_call(inputs, closed), args.repeats))
    med_plan, med_score = float(np.median(planner_s)), float(np.median(scorer_s))
    speedup = NAVSIM_MEDIAN_S / med_plan
    print(f"scenes: {len(records)} ({args.file.name}), one core, best of {args.repeats} per scene")
    print(f"PDM-Closed (ours)   median {med_plan * 1e3:8.1f} ms/scene  (range {min(planner_s) * 1e3:.1f} - "
          f"{max(planner_s) * 1e3:.1f} ms)")
    print(f"  of which scorer   median {med_score * 1e3:8.1f} ms/scene  ({med_score / med_plan:.0%} of the planner)")
    print(f"  planner w/o scorer median {(np.median(np.subtract(planner_s, scorer_s))) * 1e3:7.1f} ms/scene")
    print(f"NavSim PDM-Closed   median {NAVSIM_MEDIAN_S * 1e3:8.1f} ms/scene  (golden README)")
    verdict = "meets" if speedup >= TARGET_SPEEDUP else "misses"
    print(f"speed-up vs NavSim: {speedup:.1f}x ({verdict} the {TARGET_SPEEDUP:.0f}x target)")


if __name__ == "__main__":
    main()
