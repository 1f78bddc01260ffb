"""Label throughput end to end (filter + simulate + 8-horizon scoring + Parquet writing), one core, per stage.

Usage: python benchmarks/bench_labels.py [--scenes 40] [--k 256] [--seed 0]
The vocabulary is an analytic 8192-entry arc lattice (32 speeds x 256 curvatures), so that >= K candidates
survive the filter without the 100k scenes a k-means 8192 vocabulary needs. Prints ms per scene per stage (wall),
process CPU time per scene, scenes/s on one core and the ratio to the 5 scenes/s/core target.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig, filter_vocabulary
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.scene_shards import read_scenes
from eval.pdm.simulate import SimulatorConfig, simulate_states, trajectory_to_states

#: Throughput the labels issue asks for [scenes/s per core, 256 candidates x 8 horizons, incl. writing].
TARGET_SCENES_PER_S = 5.0


def arc_vocabulary(num_speeds: int = 32, num_curvatures: int = 256) -> np.ndarray:
    """Constant-speed, constant-curvature arcs ``[S * C, 8, 3]`` at 0.5 s: speeds 0.5..20 m/s, |curvature| <= 0.04 /m."""
    t = np.arange(1, 9) * 0.5
    speed, curvature = np.meshgrid(np.linspace(0.5, 20.0, num_speeds), np.linspace(-0.04, 0.04, num_curvatures))
    s = speed.reshape(-1, 1) * t
    kappa = curvature.reshape(-1, 1)
    safe = np.where(np.abs(kappa) < 1e-9, 1e-9, kappa)
    heading = kappa * s
    x = np.where(np.abs(kappa) < 1e-9, s, np.sin(heading) / safe)
    y = np.where(np.abs(kappa) < 1e-9, 0.0, (1.0 - np.cos(heading)) / safe)
    return np.stack([x, y, heading], axis=-1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--k", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    vocabulary = arc_vocabulary()
    config = LabelConfig(filter=FilterConfig(k=args.k))
    with tempfile.TemporaryDirectory() as tmp:
        scenes_dir = Path(tmp) / "scenes"
        synth(args.scenes, args.seed, "train", scenes_dir, shard_size=max(args.scenes // 2, 1), progress=False)
        scenes = list(read_scenes(scenes_dir))
        candidates = [filter_vocabulary(vocabulary, s.inputs.human_future, config.filter) for s in scenes]
        # simulation alone on the same candidates (to split "simulate + score")
        sim_start = time.perf_counter()
        with threadpool_limits(limits=1):  # as the label backends run
            for scene, chosen in zip(scenes, candidates):
                inp = scene.inputs
                poses = np.concatenate([vocabulary[chosen.indices[chosen.valid]], inp.human_future[None]])
                sampled = trajectory_to_states(inp.initial_state, inp.time_us, poses, 0.5, 4.0, 0.1, inp.token)
                simulate_states(inp.initial_state, sampled, inp.vehicle, SimulatorConfig(), inp.token)
        simulate_s = time.perf_counter() - sim_start
        cpu_start = time.process_time()
        result = run_labels(scenes_dir, vocabulary, Path(tmp) / "labels", config=config, workers=0,
                            shard_size=max(args.scenes // 2, 1))
        cpu_s = time.process_time() - cpu_start
    n = result.scenes_written
    stages = result.stages
    other_s = result.wall_s - stages.filter_s - stages.prepare_s - stages.score_s
    valid = np.array([c.num_valid for c in candidates])
    per_scene = {
        "filter": stages.filter_s,
        "prepare (validate + map structures)": stages.prepare_s,
        "simulate": simulate_s,
        "score 8 horizons": stages.score_s - simulate_s,
        "read scenes + pack + write Parquet": other_s,
    }
    print(f"scenes {n}, candidates per scene mean {valid.mean():.1f} (min {valid.min()}, K = {args.k}), 8 horizons")
    for name, seconds in per_scene.items():
        print(f"  {name:<38} {1000 * seconds / n:8.2f} ms/scene")
    rate = n / result.wall_s
    print(f"process CPU {1000 * cpu_s / n:.1f} ms/scene = {n / cpu_s:.2f} scenes/s/core (robust to a busy machine)")
    print(f"end to end {1000 * result.wall_s / n:.1f} ms/scene = {rate:.2f} scenes/s/core, "
          f"{rate / TARGET_SCENES_PER_S:.2f} x the {TARGET_SCENES_PER_S:g} scenes/s/core target")


if __name__ == "__main__":
    main()
