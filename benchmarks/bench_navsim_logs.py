"""``import navsim-logs`` throughput: scenes/s/core of building scenes from NavSim logs and nuPlan maps (read, cut,
map neighbourhood, PDM-Closed, Parquet), against NavSim's own metric caching of the same fixture.

Usage: python benchmarks/bench_navsim_logs.py [--copies 8] [--workers 2]

* Input: the 3 logs of ``../../shared/fixtures/navsim_logs`` (81 scenes) and ``--copies - 1`` copies of them under
  new log names and tokens, so the per-scene work dominates the run.
* End to end: the ``dreamerad`` command line in a child process on the 81 fixture scenes (interpreter start,
  imports, map reading and indexing included), CPU = the child's user + system time; NavSim's caching of the same
  81 scenes took about 50 s on one CPU thread (fixture README, section 2), fixed costs included likewise.
* Per scene: ``import_navsim_logs`` in this process with the maps already read and indexed (a worker reads and
  indexes each map once), one core; the ratio to NavSim's 50 s / 81 scenes per scene (an average that includes
  NavSim's own fixed costs, so this ratio is the favourable one; the end-to-end ratio is the other bound).
* ``--workers N``: the same copies on a pool of N processes, shards checked to be the one-process bytes.
* navtrain (103,288 scenes) projected on 32 cores from the per-scene CPU, plus one map read per worker.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse
import pickle
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dreamerad_data.commands.importers import import_navsim_logs
from dreamerad_data.importers.navsim_builder import process_maps
from dreamerad_data.maps import DEFAULT_MAP_VERSION
from dreamerad_data.shards import sha256_file

FIXTURE = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "navsim_logs"
LOGS, MAPS = FIXTURE / "navsim_logs" / "test", FIXTURE / "maps"
REPO = Path(__file__).resolve().parents[1]
#: NavSim's metric caching of the fixture: 81 scenes in about 50 s on one CPU thread (fixture README, section 2).
NAVSIM_SCENES, NAVSIM_S = 81, 50.0
NAVTRAIN_SCENES, NAVTRAIN_CORES = 103_288, 32
#: Goal: at least this many times NavSim's scenes/s per core.
GOAL_RATIO = 20.0


def replicated_logs(into: Path, copies: int) -> Path:
    """The fixture logs and ``copies - 1`` copies under new log names (``veh-`` -> ``vNN-``) and tokens (first two
    characters -> ``x`` and the copy number in hex), each copy a log file of its own."""
    logs = into / "logs"
    logs.mkdir(parents=True)
    for path in sorted(LOGS.glob("*.pkl")):
        shutil.copyfile(path, logs / path.name)
        frames = pickle.loads(path.read_bytes())  # the fixture's own logs
        for copy in range(1, copies):
            name = path.stem.replace("veh-", f"v{copy:02d}-", 1)
            renamed = [{**f, "log_name": name, "token": f"x{copy:x}{f['token'][2:]}"} for f in frames]
            (logs / f"{name}.pkl").write_bytes(pickle.dumps(renamed, protocol=4))
    return logs


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def own_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def end_to_end(out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of ``dreamerad import navsim-logs`` on the 81 fixture scenes in a child process."""
    command = [sys.executable, "-m", "dreamerad", "import", "navsim-logs", "--logs", str(LOGS), "--maps", str(MAPS),
               "--split", "test", "--out", str(out)]  # fmt: skip
    wall, cpu = time.perf_counter(), children_cpu_s()
    subprocess.run(command, cwd=REPO, check=True, capture_output=True)
    return time.perf_counter() - wall, children_cpu_s() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--copies", type=int, default=8, help="copies of the 3 fixture logs (81 scenes each)")
    parser.add_argument("--workers", type=int, default=2, help="pool size of the scaling run (0: skip it)")
    args = parser.parse_args()
    if not LOGS.is_dir():
        raise SystemExit(f"NavSim log fixtures not found at {FIXTURE}")
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()[0]:.2f}")
    navsim_per_scene_s = NAVSIM_S / NAVSIM_SCENES
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        wall, cpu = end_to_end(work / "cli")
        print(f"end to end (CLI, 81 scenes, one process, start-up and maps included): {wall:.2f} s wall, "
              f"{cpu:.2f} s CPU = {NAVSIM_S / cpu:.1f}x NavSim's {NAVSIM_S:.0f} s")  # fmt: skip

        start = time.perf_counter()
        process_maps(MAPS, DEFAULT_MAP_VERSION).get("us-nv-las-vegas-strip")
        process_maps(MAPS, DEFAULT_MAP_VERSION).get("us-pa-pittsburgh-hazelwood")
        maps_s = time.perf_counter() - start
        print(f"maps read and indexed (2 fixture towns, once per process): {maps_s:.2f} s")

        logs = replicated_logs(work, args.copies)
        scenes = NAVSIM_SCENES * args.copies
        wall, cpu = time.perf_counter(), own_cpu_s()
        result = import_navsim_logs(logs, MAPS, work / "one", "test", progress=False)
        wall, cpu = time.perf_counter() - wall, own_cpu_s() - cpu
        assert result.scenes_written == scenes and not result.bad
        per_scene_ms = 1e3 * cpu / scenes
        rate = scenes / cpu
        ratio = navsim_per_scene_s * rate
        print(f"per scene ({scenes} scenes, one core, maps indexed): {wall:.2f} s wall, {cpu:.2f} s CPU, "
              f"{per_scene_ms:.1f} ms/scene = {rate:.1f} scenes/s/core")  # fmt: skip
        print(f"NavSim: {1e3 * navsim_per_scene_s:.0f} ms/scene = {1 / navsim_per_scene_s:.2f} scenes/s/core; "
              f"ratio {ratio:.1f}x (goal >= {GOAL_RATIO:.0f}x: {'met' if ratio >= GOAL_RATIO else 'missed'})")
        hours = (NAVTRAIN_SCENES / (rate * NAVTRAIN_CORES) + maps_s) / 3600
        navsim_hours = NAVTRAIN_SCENES * navsim_per_scene_s / NAVTRAIN_CORES / 3600
        print(f"navtrain ({NAVTRAIN_SCENES:,} scenes) on {NAVTRAIN_CORES} cores: {60 * hours:.1f} min "
              f"(NavSim at its per-core rate: {navsim_hours:.2f} h); real nuPlan maps take longer to index than "
              "the fixture towns, once per worker")  # fmt: skip

        if args.workers:
            wall = time.perf_counter()
            import_navsim_logs(logs, MAPS, work / "pool", "test", progress=False, workers=args.workers)
            wall = time.perf_counter() - wall
            one = {p.name: sha256_file(p) for p in sorted((work / "one").iterdir())}
            pool = {p.name: sha256_file(p) for p in sorted((work / "pool").iterdir())}
            assert one == pool, "the pool wrote other bytes"
            print(f"{args.workers} workers: {wall:.2f} s wall = {scenes / wall:.1f} scenes/s "
                  f"({scenes / wall / args.workers:.1f} scenes/s/core, pool start and map reads included); "
                  "shards identical to the one-process run")  # fmt: skip


if __name__ == "__main__":
    main()
