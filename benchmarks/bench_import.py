"""Parallel import and preparation: scenes/s and scenes/s/core of ``import navsim-cache`` and ``scenes prepare`` at
``--workers 1`` and ``--workers 2`` (a ``spawn`` process pool), with the one-process run (``--workers 0``) beside.

Usage: python benchmarks/bench_import.py [--copies 6] [--scenes 400] [--rounds 1]

* import: NavSim's own metric caches of ``../../shared/fixtures/navsim_logs`` (81 caches, 3 logs), copied
  ``--copies`` times under new log names and tokens (same-length byte substitution inside the pickles, so every
  copy goes through the allow-list unpickler and converter as the original does), so the pool start is small
  against the work;
* prepare: ``--scenes`` synthetic test scenes written with ``scenes synth --no-prepare`` (row groups of 64).

Each run is timed end to end (wall: pool start, reading, unpickling / PDM-Closed, Parquet writing; CPU: this
process and its workers). A worker is one core, so scenes/s/core is scenes/s over the worker count (one for the
one-process run). The ratios 2 workers / 1 worker are of runs of this process, in alternating order per round.
Every run's shards are checked to be the same bytes as the one-process run's.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse
import lzma
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from dreamerad_data.commands.importers import import_navsim_cache
from dreamerad_data.commands.scenes import synth
from dreamerad_data.importers.navsim import read_cache_index
from dreamerad_data.prepare import prepare_directory
from dreamerad_data.shards import sha256_file

LOGS_CACHE = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "navsim_logs" / "metric_cache"
WORKER_COUNTS = (1, 2)


def replicated_cache(source: Path, into: Path, copies: int) -> Path:
    """``source`` and ``copies - 1`` copies of it under new log names (``veh-`` -> ``vNN-``) and tokens (first two
    characters -> ``x`` and the copy number in hex), in one cache folder with one index."""
    index = read_cache_index(source)
    cache = into / source.name
    lines = ["file_name"]
    for copy in range(copies):
        for entry in index.entries:
            log = entry.log_name.replace("veh-", f"v{copy:02d}-", 1) if copy else entry.log_name
            token = f"x{copy:x}{entry.token[2:]}" if copy else entry.token
            target = cache / log / entry.scenario_type / token / entry.path.name
            target.parent.mkdir(parents=True)
            if copy:
                data = lzma.decompress(entry.path.read_bytes())
                data = data.replace(entry.log_name.encode(), log.encode()).replace(entry.token.encode(), token.encode())
                target.write_bytes(lzma.compress(data, preset=0))
            else:
                shutil.copyfile(entry.path, target)
            lines.append(f"/cache/{log}/{entry.scenario_type}/{token}/{entry.path.name}")
    (cache / "metadata").mkdir()
    (cache / "metadata" / "index.csv").write_text("\n".join(lines) + "\n")
    return cache


def cpu_s() -> float:
    """User + system CPU of this process and its waited-for children."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def files(directory: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted(directory.iterdir())}


def timed(run, out: Path, workers: int) -> tuple[float, float]:
    """(wall s, CPU s) of ``run(out, workers)``; ``out`` removed first."""
    shutil.rmtree(out, ignore_errors=True)
    wall, cpu = time.perf_counter(), cpu_s()
    run(out, workers)
    return time.perf_counter() - wall, cpu_s() - cpu


def bench(name: str, run, scenes: int, work: Path, rounds: int) -> None:
    """Time ``run`` at 0, 1 and 2 workers; print a table and the 2 / 1 ratios."""
    reference = work / f"{name}-0"
    wall0, cpu0 = timed(run, reference, 0)
    expected = files(reference)
    walls: dict[int, list[float]] = {w: [] for w in WORKER_COUNTS}
    cpus: dict[int, list[float]] = {w: [] for w in WORKER_COUNTS}
    for round_ in range(rounds):
        for workers in WORKER_COUNTS if round_ % 2 == 0 else WORKER_COUNTS[::-1]:
            out = work / f"{name}-{workers}"
            wall, cpu = timed(run, out, workers)
            assert files(out) == expected, f"{name}: {workers} workers wrote other bytes"
            walls[workers].append(wall)
            cpus[workers].append(cpu)
    print(f"\n{name}: {scenes} scenes, {rounds} round(s), median wall; shards identical to the one-process run")
    print("| workers | wall s | CPU s | scenes/s | scenes/s/core |")
    print("|---|---|---|---|---|")
    print(f"| 0 (this process) | {wall0:.2f} | {cpu0:.2f} | {scenes / wall0:.1f} | {scenes / wall0:.1f} |")
    rate = {}
    for workers in WORKER_COUNTS:
        wall = statistics.median(walls[workers])
        rate[workers] = scenes / wall
        print(f"| {workers} | {wall:.2f} | {statistics.median(cpus[workers]):.2f} | {rate[workers]:.1f} | "
              f"{rate[workers] / workers:.1f} |")  # fmt: skip
    print(f"{name}: 2 workers / 1 worker: scenes/s {rate[2] / rate[1]:.2f}x, scenes/s/core {rate[2] / 2 / rate[1]:.2f}; "
          f"1 worker / this process: {rate[1] * wall0 / scenes:.2f}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--copies", type=int, default=6, choices=range(1, 17), metavar="1..16",
                        help="copies of the 81 fixture caches to import")
    parser.add_argument("--scenes", type=int, default=400, help="synthetic scenes to prepare")
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    if not (LOGS_CACHE / "metadata").is_dir():
        raise SystemExit(f"NavSim log fixtures not found at {LOGS_CACHE}")
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cache = replicated_cache(LOGS_CACHE, work / "cache", args.copies)
        scenes = len(read_cache_index(cache).entries)

        def run_import(out: Path, workers: int) -> None:
            result = import_navsim_cache(cache, out, progress=False, workers=workers)
            assert result.scenes_written == scenes and not result.bad

        bench("import navsim-cache", run_import, scenes, work, args.rounds)
        raw = work / "raw"
        synth(args.scenes, 0, "test", raw, progress=False, prepare=False)

        def run_prepare(out: Path, workers: int) -> None:
            assert prepare_directory(raw, out, workers=workers).scenes == args.scenes

        bench("scenes prepare", run_prepare, args.scenes, work, args.rounds)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
