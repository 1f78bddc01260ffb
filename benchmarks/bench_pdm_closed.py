"""PDM-Closed per scene on one core: median over the PDM-Closed golden dev file, beside the scorer's share and
NavSim's own median (0.28 s per scene, measured on a 2-core x86-64 VM: PDM_CLOSED golden README, "NavSim timing").

Usage: python benchmarks/bench_pdm_closed.py [--file navsim_pdm_closed_dev.jsonl.gz] [--repeats 3] [--limit N]
                                             [--batch-size 64] [--baseline-tree DIR --rounds 3 [--parallel]]
Each scene is planned ``repeats`` times (after one warm-up) and its minimum taken, like NavSim's median of 3 runs
per scene timed PDM-Closed alone (planner inputs, initialize, compute_planner_trajectory): the latency of one
scene. Then every scene is planned with ``plan_many`` (``--batch-size`` scenes per batch, as metric caching over a
split would call it), best of ``repeats`` passes, total time / scenes: the throughput per scene on one core. The scorer time is
``eval.pdm.closed.scoring.score_proposals`` (prepare_scene + score_states on the 15 simulated proposals) and the
simulator time ``eval.pdm.simulate.simulate_states`` on the 15 IDM proposals, both in the same run. Wall and CPU
(process) time are both reported; on a shared machine trust CPU time and ratios. Target: >= 20x faster than NavSim.

``--baseline-tree DIR`` (a folder holding another version's ``eval/`` package, e.g. from
``git archive <commit> eval | tar -x -C DIR``) times that version and this one in alternating child processes,
``--rounds`` times each, and prints both medians per round and their ratio. ``--parallel`` runs the two at the
same time, one per core: on a VM whose speed drifts with the host's load, both then see the same moment.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import re
import subprocess
import sys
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
from eval.pdm.inputs import STATE_SIZE
from eval.pdm.simulate import SimulatorConfig, simulate_states

try:  # a --baseline-tree from before plan_many is timed one scene per call only
    from eval.pdm.closed import plan_many
    from eval.pdm.closed.planner import DEFAULT_BATCH_SIZE
except ImportError:
    plan_many, DEFAULT_BATCH_SIZE = None, 64

NAVSIM_MEDIAN_S = 0.28
TARGET_SPEEDUP = 20.0
REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILE = REPO_ROOT.parent / "shared" / "golden" / "navsim_pdm_closed_dev.jsonl.gz"
MEDIAN_LINE = re.compile(r"^PDM-Closed \(ours\)\s+median\s+([0-9.]+) ms/scene wall, ([0-9.]+) ms/scene CPU", re.M)
BATCH_LINE = re.compile(r"^PDM-Closed plan_many\s+([0-9.]+) ms/scene wall, ([0-9.]+) ms/scene CPU", re.M)


def _best_of(fn, repeats: int) -> tuple[float, float]:
    """Minimum wall and CPU seconds of ``repeats`` calls of ``fn``."""
    best_wall = best_cpu = np.inf
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        best_wall = min(best_wall, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    return best_wall, best_cpu


def _simulator_call(inputs, closed):
    """The simulator call inside ``plan`` rebuilt from the plan's outputs (the 41 IDM poses of each proposal)."""
    poses = closed.unrolled.poses[:, : closed.simulated_states.shape[1]]
    states = np.zeros(poses.shape[:2] + (STATE_SIZE,))
    states[..., :3] = poses
    config = SimulatorConfig()
    return lambda: simulate_states(inputs.initial_state, states, inputs.vehicle, config, inputs.token)


def _compare(args: argparse.Namespace) -> None:
    """This tree and ``--baseline-tree`` in child processes, ``--rounds`` times each: one after the other, or with
    ``--parallel`` both at once, one per core, so both see the same moment of a shared machine."""
    forwarded = ["--file", str(args.file), "--repeats", str(args.repeats), "--limit", str(args.limit),
                 "--batch-size", str(args.batch_size)]
    trees = {"baseline": args.baseline_tree.resolve(), "this tree": REPO_ROOT}

    def start(tree: Path) -> subprocess.Popen:
        env = dict(os.environ, PYTHONPATH=str(tree))
        return subprocess.Popen([sys.executable, __file__, *forwarded], env=env, cwd=tree,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    for round_idx in range(args.rounds):
        outputs = {}
        if args.parallel:
            running = {name: start(tree) for name, tree in trees.items()}
            outputs = {name: proc.communicate() for name, proc in running.items()}
            codes = {name: proc.returncode for name, proc in running.items()}
        else:
            codes = {}
            for name, tree in trees.items():
                proc = start(tree)
                outputs[name] = proc.communicate()
                codes[name] = proc.returncode
        cpu = {}
        for name, tree in trees.items():
            stdout, stderr = outputs[name]
            match = MEDIAN_LINE.search(stdout)
            if codes[name] != 0 or match is None:
                raise RuntimeError(f"no median line in the output of {tree}:\n{stdout}{stderr}")
            cpu[name] = float(match.group(2))
            batch = BATCH_LINE.search(stdout)  # absent in trees without plan_many
            if batch is not None:
                cpu[f"{name} batch"] = float(batch.group(2))
            throughput = f", plan_many {cpu[f'{name} batch']:6.1f} ms CPU" if batch is not None else ""
            print(f"round {round_idx + 1}  {name:9s} median {float(match.group(1)):6.1f} ms wall, "
                  f"{cpu[name]:6.1f} ms CPU per scene{throughput}")
        print(f"round {round_idx + 1}  this tree / baseline (CPU, one scene per call): "
              f"{cpu['this tree'] / cpu['baseline']:.2f}")
        if "this tree batch" in cpu:
            print(f"round {round_idx + 1}  this tree plan_many / baseline one scene per call (CPU): "
                  f"{cpu['this tree batch'] / cpu['baseline']:.2f}")
        if "this tree batch" in cpu and "baseline batch" in cpu:
            print(f"round {round_idx + 1}  this tree plan_many / baseline plan_many (CPU): "
                  f"{cpu['this tree batch'] / cpu['baseline batch']:.2f}")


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
    parser.add_argument("--batch-size", type=int, default=DEFAULT_BATCH_SIZE,
                        help="Scenes per plan_many batch in the throughput measurement.")
    parser.add_argument("--baseline-tree", type=Path, default=None,
                        help="Folder holding another version's eval/ package: time both, alternating.")
    parser.add_argument("--rounds", type=int, default=3, help="Alternating rounds with --baseline-tree.")
    parser.add_argument("--parallel", action="store_true",
                        help="With --baseline-tree: run both trees at once, one per core (needs two idle cores), "
                             "so both see the same moment of a shared machine.")
    args = parser.parse_args()
    if args.baseline_tree is not None:
        if not (args.baseline_tree / "eval" / "pdm" / "closed").is_dir():
            parser.error(f"--baseline-tree {args.baseline_tree}: no eval/pdm/closed package there")
        _compare(args)
        return
    records = list(iter_records(args.file))
    if args.limit:
        records = records[: args.limit]
    planner, scorer, simulator = [], [], []  # (wall, cpu) per scene
    for record in records:
        inputs = record_to_inputs(record)
        closed = plan(inputs)  # warm-up
        planner.append(_best_of(lambda inputs=inputs: plan(inputs), args.repeats))
        scorer.append(_best_of(_scorer_call(inputs, closed), args.repeats))
        simulator.append(_best_of(_simulator_call(inputs, closed), args.repeats))
    scenes = [record_to_inputs(record) for record in records]
    if plan_many is not None:
        batch_wall, batch_cpu = _best_of(lambda: list(plan_many(scenes, batch_size=args.batch_size)), args.repeats)
        batch_wall, batch_cpu = batch_wall / len(scenes), batch_cpu / len(scenes)
    planner_s, scorer_s, simulator_s = (np.asarray(x) for x in (planner, scorer, simulator))
    med_plan, med_cpu = float(np.median(planner_s[:, 0])), float(np.median(planner_s[:, 1]))
    med_score, med_sim = float(np.median(scorer_s[:, 1])), float(np.median(simulator_s[:, 1]))
    print(f"scenes: {len(records)} ({args.file.name}), one core, best of {args.repeats} per scene")
    print(f"PDM-Closed (ours)   median {med_plan * 1e3:8.1f} ms/scene wall, {med_cpu * 1e3:.1f} ms/scene CPU  "
          f"(CPU range {planner_s[:, 1].min() * 1e3:.1f} - {planner_s[:, 1].max() * 1e3:.1f} ms)")
    print(f"  of which scorer   median {med_score * 1e3:8.1f} ms/scene CPU  ({med_score / med_cpu:.0%} of the planner)")
    print(f"  of which simulator median {med_sim * 1e3:7.1f} ms/scene CPU  ({med_sim / med_cpu:.0%} of the planner)")
    rest = np.median(planner_s[:, 1] - scorer_s[:, 1] - simulator_s[:, 1])
    print(f"  the rest (map, observation, IDM) median {rest * 1e3:.1f} ms/scene CPU")
    timings = [("one scene per call", med_cpu)]
    if plan_many is not None:
        print(f"PDM-Closed plan_many {batch_wall * 1e3:7.1f} ms/scene wall, {batch_cpu * 1e3:.1f} ms/scene CPU  "
              f"(a mean: batches of {args.batch_size}, all {len(scenes)} scenes per pass, best of {args.repeats} "
              f"passes; one scene per call: mean {planner_s[:, 1].mean() * 1e3:.1f} ms CPU)")
        timings.append(("plan_many", batch_cpu))
    print(f"NavSim PDM-Closed   median {NAVSIM_MEDIAN_S * 1e3:8.1f} ms/scene  (golden README)")
    target_ms = NAVSIM_MEDIAN_S / TARGET_SPEEDUP * 1e3
    for label, seconds in timings:
        ratio = NAVSIM_MEDIAN_S / seconds
        verdict = "meets" if ratio >= TARGET_SPEEDUP else "misses"
        print(f"speed-up vs NavSim (CPU, {label}): {ratio:.1f}x ({verdict} the {TARGET_SPEEDUP:.0f}x target, "
              f"{target_ms:.0f} ms/scene)")


if __name__ == "__main__":
    main()
