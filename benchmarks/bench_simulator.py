"""Simulator benchmark: median wall time of resampling + simulating 16 / 64 / 256 proposals on one golden scene.

Plain script: ``python benchmarks/bench_simulator.py [--golden PATH] [--repeats N]``. Proposals are the ego-frame
poses of one golden scene (the intersection scene with the most agents, as in ``bench_scorer.py``) and the
reference, cycled and perturbed by small random offsets up to the batch size. "interpolate" is
``trajectory_to_states`` (NavSim: ``transform_trajectory`` + ``get_trajectory_as_array`` per proposal), "simulate"
is ``simulate_states`` (NavSim: one ``simulate_proposals`` call). Runs single-threaded (BLAS threads pinned to 1).
The NavSim anchor is the real code's time on a similar scene on a 2-core VM (golden README).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from eval.pdm.golden import iter_records, proposal_poses
from eval.pdm.inputs import TRAJECTORY_INTERVAL_S
from eval.pdm.simulate import simulate_states, trajectory_to_states

#: NavSim's interpolate / simulate times [s] (golden README, 2-core VM, single process).
NAVSIM_INTERPOLATE_S = {16: 0.027, 64: 0.108, 256: 0.429}
NAVSIM_SIMULATE_S = {16: 0.029, 64: 0.081, 256: 0.270}
BATCH_SIZES = (16, 64, 256)
DEFAULT_GOLDEN = Path(__file__).resolve().parents[1].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"


def pick_scene(path: Path) -> dict[str, Any]:
    """The intersection scene with the most agents (first one on ties)."""
    best, best_key = None, (-1, -1)
    for record in iter_records(path):
        key = (int(record["category"] == "intersection"), len(record["agents"]))
        if key > best_key:
            best, best_key = record, key
    if best is None:
        raise SystemExit(f"no scenes in {path}")
    return best


def make_poses(record: dict[str, Any], count: int, seed: int = 0) -> np.ndarray:
    """The scene's proposal and reference poses, cycled and jittered to ``count`` trajectories: [count, 8, 3]."""
    base = np.concatenate(
        [np.asarray(record["reference"]["poses"], dtype=np.float64)[None], proposal_poses(record)]
    )
    rng = np.random.default_rng(seed)
    poses = base[np.arange(count) % base.shape[0]].copy()
    ramp = np.linspace(0.125, 1.0, poses.shape[1])[None, :]
    poses[:, :, 1] += rng.normal(0.0, 0.2, size=(count, 1)) * ramp
    poses[:, :, 2] += rng.normal(0.0, 0.01, size=(count, 1)) * ramp
    return poses


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in ms (one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def time_batch(
    initial: np.ndarray, time_us: int, poses: np.ndarray, repeats: int
) -> tuple[float, float, float]:
    """Median ms of interpolation, of simulation, and of both together for one batch of poses."""
    states = trajectory_to_states(initial, time_us, poses, TRAJECTORY_INTERVAL_S)
    interp_ms = median_ms(
        lambda: trajectory_to_states(initial, time_us, poses, TRAJECTORY_INTERVAL_S), repeats
    )
    sim_ms = median_ms(lambda: simulate_states(initial, states), repeats)
    total_ms = median_ms(
        lambda: simulate_states(
            initial, trajectory_to_states(initial, time_us, poses, TRAJECTORY_INTERVAL_S)
        ),
        repeats,
    )
    return interp_ms, sim_ms, total_ms


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--golden", type=Path, default=DEFAULT_GOLDEN, help="golden .jsonl.gz file")
    parser.add_argument(
        "--repeats", type=int, default=20, help="timed calls per batch size (median reported)"
    )
    args = parser.parse_args()
    if not args.golden.exists():
        raise SystemExit(f"golden file not found: {args.golden} (pass --golden)")
    if args.repeats < 1:
        raise SystemExit("--repeats must be >= 1")

    record = pick_scene(args.golden)
    initial = np.asarray(record["ego_initial_state"], dtype=np.float64)
    time_us = int(record["time_us"])
    print(f"scene {record['scene_id']}: {args.repeats} repeats, median wall time, one thread")
    header = (
        f"{'P':>5} {'interp ms':>10} {'simulate ms':>12} {'total ms':>9} "
        f"{'NavSim interp+sim ms':>21} {'speed-up':>9}"
    )
    print(header)
    print("-" * len(header))
    totals = {}
    for count in BATCH_SIZES:
        interp_ms, sim_ms, total_ms = time_batch(initial, time_us, make_poses(record, count), args.repeats)
        navsim_ms = (NAVSIM_INTERPOLATE_S[count] + NAVSIM_SIMULATE_S[count]) * 1e3
        totals[count] = total_ms
        print(
            f"{count:>5} {interp_ms:>10.2f} {sim_ms:>12.2f} {total_ms:>9.2f} {navsim_ms:>21.0f} "
            f"{navsim_ms / total_ms:>8.0f}x"
        )
    navsim_ratio = (NAVSIM_INTERPOLATE_S[256] + NAVSIM_SIMULATE_S[256]) / (
        NAVSIM_INTERPOLATE_S[16] + NAVSIM_SIMULATE_S[16]
    )
    print(f"256/16 total-time ratio: {totals[256] / totals[16]:.2f} (NavSim: {navsim_ratio:.2f})")


if __name__ == "__main__":
    main()
