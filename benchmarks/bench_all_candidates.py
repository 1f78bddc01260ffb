"""Whole-vocabulary labels (``dreamerad labels --all-candidates``): peak RSS and throughput at V = 8192 x 8 horizons.

Usage: python benchmarks/bench_all_candidates.py [--scenes 200 2000] [--workers 2] [--poses 8|40] [--seed 0]

The vocabulary is the analytic 8192-entry arc lattice of ``bench_labels.py`` (32 speeds x 256 curvatures), at
0.5 s (``--poses 8``) or at GTRS's 0.1 s (``--poses 40``, scored on its 40 poses). For every scene count, a child
process writes the scenes (``python -m dreamerad scenes synth``), then another labels them
(``python -m dreamerad labels --all-candidates --workers W``, BLAS pinned to one thread); ``os.wait4`` gives that
labelling child's own resource usage: ``ru_maxrss`` is the peak RSS of the largest process of the run (the
driver or one of its workers) and user + system time its CPU, workers included. A one-scene run measures the
fixed cost (interpreter, imports, vocabulary, pool start), so throughput is (N - 1) / (CPU(N) - CPU(1)) scenes/s
per core; N / CPU(N) is printed beside it. The bar: peak RSS at most 2 GiB and within 10 % between the smallest
and the largest scene count.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_labels import arc_vocabulary  # the same analytic lattice

REPO_ROOT = Path(__file__).resolve().parents[1]
BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                    "NUMEXPR_NUM_THREADS")
#: The issue's bounds: peak RSS per worker at V = 8192, and its spread between a small and a large run.
MAX_RSS_MIB = 2048.0
MAX_RSS_SPREAD = 0.10


@dataclass(frozen=True)
class ChildRun:
    """One ``dreamerad`` child process: wall and CPU seconds (user + system, its workers included) and the peak
    RSS [MiB] of its largest process."""

    wall_s: float
    cpu_s: float
    max_rss_mib: float


def run_child(work: Path, *args: str) -> ChildRun:
    """``python -m dreamerad ARGS`` in ``work`` with BLAS on one thread; its own rusage from ``os.wait4``."""
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT), **{var: "1" for var in BLAS_THREAD_VARS})
    start = time.perf_counter()
    with open(work / "child.log", "wb") as log:
        child = subprocess.Popen([sys.executable, "-m", "dreamerad", *args], env=env, cwd=work, stdout=log,
                                 stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
    wall_s = time.perf_counter() - start
    if child.returncode != 0:
        tail = (work / "child.log").read_text(errors="replace")[-4000:]
        raise RuntimeError(f"dreamerad {' '.join(args)} failed ({child.returncode}):\n{tail}")
    return ChildRun(wall_s, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0)  # ru_maxrss: KiB on Linux


def label_run(work: Path, vocab: Path, count: int, args: argparse.Namespace) -> ChildRun:
    """Synthesise ``count`` scenes, then label them with every vocabulary row; returns the labelling run."""
    scenes, out = work / f"scenes-{count}", work / f"labels-{count}"
    run_child(work, "scenes", "synth", "--n", str(count), "--seed", str(args.seed), "--split", "train", "--out",
              str(scenes))
    shard_size = max(1, min(args.shard_size, -(-count // max(args.workers, 1))))
    run = run_child(work, "labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out", str(out),
                    "--all-candidates", "--workers", str(args.workers), "--shard-size", str(shard_size))
    for directory in (scenes, out):
        subprocess.run(["rm", "-rf", str(directory)], check=True)
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, nargs="+", default=[200, 2000])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--poses", type=int, choices=(8, 40), default=8)
    parser.add_argument("--shard-size", type=int, default=32, help="Scenes per label shard (and task) at most.")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    vocabulary = arc_vocabulary(args.poses)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        vocab = work / "vocab.npy"
        np.save(vocab, vocabulary)
        print(f"vocabulary {vocabulary.shape} ({vocabulary.shape[1]} poses at {4.0 / vocabulary.shape[1]:g} s), "
              f"8 horizons, --workers {args.workers}, BLAS one thread per process")
        fixed = label_run(work, vocab, 1, args)
        print(f"1 scene (fixed cost): CPU {fixed.cpu_s:.1f} s, peak RSS {fixed.max_rss_mib:.0f} MiB")
        runs = {}
        for count in args.scenes:
            run = runs[count] = label_run(work, vocab, count, args)
            rate = (count - 1) / max(run.cpu_s - fixed.cpu_s, 1e-9)
            print(f"{count} scenes: wall {run.wall_s:.0f} s, CPU {run.cpu_s:.0f} s, {rate:.3f} scenes/s/core "
                  f"({count / run.cpu_s:.3f} with the fixed cost), peak RSS {run.max_rss_mib:.0f} MiB")
    peaks = [r.max_rss_mib for r in runs.values()]
    spread = max(peaks) / min(peaks) - 1.0
    verdict = "met" if max(peaks) <= MAX_RSS_MIB and spread <= MAX_RSS_SPREAD else "missed"
    print(f"peak RSS {min(peaks):.0f}-{max(peaks):.0f} MiB (spread {100 * spread:.1f} %); bar <= {MAX_RSS_MIB:.0f} MiB "
          f"and <= {100 * MAX_RSS_SPREAD:.0f} %: {verdict}")


if __name__ == "__main__":
    main()
