"""Leaderboard throughput: ``dreamerad evaluate`` of a human-agent submission on synthetic scenes, in scenes/s.

Usage: python benchmarks/bench_leaderboard.py [--n 1000] [--workers 2] [--scenes DIR] [--filter/--no-filter]
Synthesises ``n`` test-split scenes (pairs of frames, so EC is evaluated for half of them) unless ``--scenes`` names
an existing shard directory, writes the human futures as a Parquet submission, and times the whole evaluation
(index, checks, reading, scoring in a process pool, CSV and summary). Prints scenes/s, CPU-seconds per scene, and
the projection of a navtest-sized set (12,146 scenes) on 8 cores against the 10-minute target, once from the
measured per-worker wall rate (assuming linear scaling) and once from the CPU time per scene of a serial run on the
first ``--serial-n`` scenes (independent of how busy the machine is; excludes worker start-up).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.submission import Submission, write_submission_table
from dreamerad_data.scene_shards import read_scenes
from eval.leaderboard.commands import run_evaluate
from eval.leaderboard.evaluate import EvaluateOptions

NAVTEST_SCENES = 12_146
TARGET_S = 600.0
TARGET_CORES = 8


def _evaluate(scenes: Path, work: Path, workers: int, human_filter: bool):
    """Evaluate the human futures of ``scenes`` -> (result, wall s, CPU s of this process)."""
    human = {s.token: np.array(s.inputs.human_future) for s in read_scenes(scenes) if s.identity.stage != 2}
    submission = write_submission_table(Submission(human), work / f"human-{workers}.parquet")
    cpu0, start = time.process_time(), time.perf_counter()
    result = run_evaluate(scenes, submission, work / f"out-{workers}", options=EvaluateOptions(
        human_filter=human_filter, workers=workers, progress=False), overwrite=True)
    return result, time.perf_counter() - start, time.process_time() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenes", type=Path, default=None, help="Existing scene shards (skip synthesis).")
    parser.add_argument("--serial-n", type=int, default=200, help="Scenes of the serial CPU-time run.")
    parser.add_argument("--filter", action=argparse.BooleanOptionalAction, default=True, help="Human filter.")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        scenes = args.scenes
        if scenes is None:
            scenes = work / "scenes"
            start = time.perf_counter()
            synth(args.n, args.seed, "test", scenes, progress=False)
            print(f"synthesised {args.n} scenes in {time.perf_counter() - start:.1f} s (not timed below)")
        result, wall, _ = _evaluate(scenes, work, args.workers, args.filter)
        serial_dir = work / "serial"
        synth(min(args.n, args.serial_n), args.seed, "test", serial_dir, progress=False)
        serial, _, serial_cpu = _evaluate(serial_dir, work, 1, args.filter)
    counts = result.summary.counts
    rate = counts["scored"] / wall
    per_worker = rate / args.workers
    projected = NAVTEST_SCENES / (per_worker * TARGET_CORES)
    cpu_per_scene = serial_cpu / serial.summary.counts["scored"]
    print(f"{counts['scored']} scenes ({counts['with_extended_comfort']} with EC), {args.workers} workers, "
          f"filter {'on' if args.filter else 'off'}: {wall:.1f} s wall, {rate:.2f} scenes/s, "
          f"EPDMS {100 * result.summary.headline:.1f}")
    print(f"serial, first {serial.summary.counts['scored']} scenes in one process: "
          f"{cpu_per_scene * 1000:.1f} ms CPU per scene (index, checks, reading, scoring, CSV, summary)")
    by_cpu = NAVTEST_SCENES * cpu_per_scene / TARGET_CORES
    print(f"navtest ({NAVTEST_SCENES} scenes) on {TARGET_CORES} cores: ~{projected:.0f} s projected from the "
          f"per-worker wall rate, ~{by_cpu:.0f} s from CPU time per scene "
          f"({'within' if max(projected, by_cpu) <= TARGET_S else 'over'} the {TARGET_S:.0f} s target)")


if __name__ == "__main__":
    main()
