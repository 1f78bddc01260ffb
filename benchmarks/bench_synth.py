"""Synthetic scene throughput (generation + validation + Parquet writing) and memory while streaming.

Usage: python benchmarks/bench_synth.py [--n 5000] [--shard-size 500]
Prints scenes/s per stage, the total (generation + writing) against the 50 scenes/s target, scene preparation
(PDM-Closed, what ``scenes synth`` runs by default: ``prepare_all``, batches of 64 scenes) as its own stage, and
RSS after 1k and after n scenes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dreamerad_data.prepare import prepare_all
from dreamerad_data.scene_shards import scene_writer
from dreamerad_data.synthetic import SynthConfig, generate_scene
from eval.pdm.closed.planner import DEFAULT_BATCH_SIZE

#: Throughput the foundation issue asks for [scenes/s, one core, incl. Parquet writing].
TARGET_SCENES_PER_S = 50.0


def rss_mib() -> float:
    """Current resident set size [MiB] (Linux /proc; falls back to the peak from getrusage)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=5000)
    parser.add_argument("--shard-size", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--prepare", action=argparse.BooleanOptionalAction, default=True,
                        help="Also time scene preparation (PDM-Closed) as its own stage.")
    args = parser.parse_args()
    config = SynthConfig()
    gen_s = write_s = prepare_s = 0.0
    rss_at: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        with scene_writer(Path(tmp) / "scenes", {"bench": True}, args.shard_size) as writer:
            for start in range(0, args.n, DEFAULT_BATCH_SIZE):  # the batches ``scenes synth`` prepares
                stop = min(start + DEFAULT_BATCH_SIZE, args.n)
                t0 = time.perf_counter()
                scenes = [generate_scene(args.seed, i, "train", config) for i in range(start, stop)]
                for scene in scenes:
                    scene.validate()
                t1 = time.perf_counter()
                if args.prepare:
                    scenes = list(prepare_all(scenes))
                t2 = time.perf_counter()
                for scene in scenes:
                    writer.write(scene)
                write_s += time.perf_counter() - t2
                prepare_s += t2 - t1
                gen_s += t1 - t0
                for mark in (1000, args.n):
                    if start < mark <= stop:
                        rss_at[mark] = rss_mib()
            t3 = time.perf_counter()
        write_s += time.perf_counter() - t3
    total = gen_s + write_s
    print(f"scenes: {args.n}, shard size {args.shard_size}")
    print(f"generate+validate: {args.n / gen_s:8.1f} scenes/s ({1e3 * gen_s / args.n:.2f} ms/scene)")
    print(f"arrow+parquet:     {args.n / write_s:8.1f} scenes/s ({1e3 * write_s / args.n:.2f} ms/scene)")
    print(f"total:             {args.n / total:8.1f} scenes/s = {args.n / total / TARGET_SCENES_PER_S:.2f}x the "
          f"{TARGET_SCENES_PER_S:.0f} scenes/s target (generation + writing)")
    if args.prepare:
        print(f"prepare (own stage, PDM-Closed reference): {args.n / prepare_s:8.1f} scenes/s "
              f"({1e3 * prepare_s / args.n:.2f} ms/scene); with it {args.n / (total + prepare_s):.1f} scenes/s")
    if len(rss_at) == 2 and 1000 in rss_at:
        first, last = rss_at[1000], rss_at[args.n]
        print(f"RSS after 1000 scenes {first:.1f} MiB, after {args.n} {last:.1f} MiB: ratio {last / first:.3f}")


if __name__ == "__main__":
    main()
