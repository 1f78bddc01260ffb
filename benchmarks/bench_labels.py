"""Label throughput end to end (filter + simulate + 8-horizon scoring + Parquet writing), one core, per stage.

Usage: python benchmarks/bench_labels.py [--scenes 40] [--k 256] [--seed 0] [--baseline-tree DIR --rounds 3]
       python benchmarks/bench_labels.py --driver 500 2000 [--workers 2] [--shard-size 256]
The vocabulary is an analytic 8192-entry arc lattice (32 speeds x 256 curvatures), so that >= K candidates
survive the filter without the 100k scenes a k-means 8192 vocabulary needs. Prints ms per scene per stage (wall),
process CPU time per scene, scenes/s on one core and the ratio to the 5 scenes/s/core target.

``--driver SMALL LARGE`` measures the scale-out costs: the driver process's own CPU per scene as the slope between
two runs of ``--workers`` workers on the first SMALL and LARGE scenes of ``scenes synth --seed 11`` (a V = 256
k-means vocabulary of the LARGE scenes, the default filter), the workers' CPU per scene (from the pool's finished
processes), and the navtrain projections on 32 and 256 cores.

``--baseline-tree DIR`` (a checkout of another version, e.g. ``git worktree add DIR <commit>``) times that version
and this one in the same run, each only through its command line, so that a change to the data layer (shards,
label schema) on either side does not break the comparison: per tree, ``python -m dreamerad scenes synth`` writes
the same ``--scenes`` scenes (same seed) and a one-scene set, then every round runs ``python -m dreamerad labels
--workers 0`` (one process, BLAS pinned to one thread) on both sets with the same vocabulary file, in a child
process with ``PYTHONPATH=<tree>`` and a working directory outside both trees, the trees taking turns (the first
one alternates between rounds). Throughput is scenes / CPU time of the child (user + system); the one-scene run
measures the fixed cost (interpreter, imports, vocabulary, writer), which is subtracted:
(N - 1) / (CPU(N) - CPU(1)). Prints both throughputs and this tree / baseline per round, the median over
``--rounds`` and whether it meets the 0.95 bar; the ratio with the fixed cost included is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Throughput the labels issue asks for [scenes/s per core, 256 candidates x 8 horizons, incl. writing].
TARGET_SCENES_PER_S = 5.0
#: With --baseline-tree: the bar for this tree's throughput against the baseline's (median of the rounds).
MIN_RATIO_TO_BASELINE = 0.95
REPO_ROOT = Path(__file__).resolve().parents[1]
BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                    "NUMEXPR_NUM_THREADS")
WROTE_LINE = re.compile(r"^labels: wrote (\d+) scenes", re.M)


def arc_vocabulary(num_poses: int = 8, num_speeds: int = 32, num_curvatures: int = 256) -> np.ndarray:
    """Constant-speed, constant-curvature arcs ``[S * C, num_poses, 3]`` ending at 4 s (0.5 s steps for 8 poses,
    0.1 s for 40): speeds 0.5..20 m/s, |curvature| <= 0.04 /m."""
    t = np.arange(1, num_poses + 1) * (4.0 / num_poses)
    speed, curvature = np.meshgrid(np.linspace(0.5, 20.0, num_speeds), np.linspace(-0.04, 0.04, num_curvatures))
    s = speed.reshape(-1, 1) * t
    kappa = curvature.reshape(-1, 1)
    safe = np.where(np.abs(kappa) < 1e-9, 1e-9, kappa)
    heading = kappa * s
    x = np.where(np.abs(kappa) < 1e-9, s, np.sin(heading) / safe)
    y = np.where(np.abs(kappa) < 1e-9, 0.0, (1.0 - np.cos(heading)) / safe)
    return np.stack([x, y, heading], axis=-1)


@dataclass(frozen=True)
class CliRun:
    """One child process running a tree's ``dreamerad`` command: its wall and CPU (user + system) seconds."""

    wall_s: float
    cpu_s: float
    stdout: str


def _run_cli(tree: Path, cwd: Path, *args: str) -> CliRun:
    """``python -m dreamerad ARGS`` of ``tree`` in a child process, one BLAS thread, timed by getrusage deltas."""
    env = dict(os.environ, PYTHONPATH=str(tree), **{var: "1" for var in BLAS_THREAD_VARS})
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "dreamerad", *args], env=env, cwd=cwd, capture_output=True,
                          text=True)
    wall_s = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"dreamerad {' '.join(args)} failed in {tree}:\n{done.stdout}{done.stderr[-4000:]}")
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return CliRun(wall_s=wall_s, cpu_s=cpu_s, stdout=done.stdout)


def _scene_tokens(scenes_dir: Path) -> list[str] | None:
    """The ``token`` column of every Parquet file under ``scenes_dir``, sorted (None where no file has one)."""
    import pyarrow.parquet as pq

    tokens, found = [], False
    for path in sorted(scenes_dir.rglob("*.parquet")):
        if "token" in pq.read_schema(path).names:
            found = True
            tokens += pq.read_table(path, columns=["token"]).column("token").to_pylist()
    return sorted(tokens) if found else None


def _label(tree: Path, work: Path, scenes_dir: Path, vocab: Path, out: Path, count: int,
           args: argparse.Namespace) -> CliRun:
    """``dreamerad labels --workers 0`` of ``tree`` on ``count`` scenes into ``out`` (removed afterwards)."""
    run = _run_cli(tree, work, "labels", "--scenes", str(scenes_dir), "--vocab", str(vocab), "--out", str(out),
                   "--workers", "0", "--k", str(args.k), "--shard-size", str(max(args.scenes // 2, 1)))
    shutil.rmtree(out, ignore_errors=True)
    match = WROTE_LINE.search(run.stdout)
    if match is not None and int(match.group(1)) != count:
        raise RuntimeError(f"labels of {tree} wrote {match.group(1)} of {count} scenes")
    return run


def _compare(args: argparse.Namespace) -> None:
    """Label throughput of this tree and ``--baseline-tree``, each through its own CLI, alternating rounds."""
    trees = {"baseline": args.baseline_tree.resolve(), "this tree": REPO_ROOT}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        vocab = work / "vocab.npy"
        np.save(vocab, arc_vocabulary())
        scene_sets = {}
        for name, tree in trees.items():
            for count in (args.scenes, 1):
                out = work / f"scenes-{name.replace(' ', '-')}-{count}"
                _run_cli(tree, work, "scenes", "synth", "--n", str(count), "--seed", str(args.seed), "--split",
                         "train", "--out", str(out), "--shard-size", str(max(args.scenes // 2, 1)))
                scene_sets[name, count] = out
        tokens = {name: _scene_tokens(scene_sets[name, args.scenes]) for name in trees}
        if None in tokens.values():
            print(f"scene sets: {args.scenes} scenes per tree, same seed (no token column to compare)")
        elif tokens["baseline"] != tokens["this tree"]:
            raise RuntimeError(f"the two trees synthesise different scenes from --seed {args.seed}")
        else:
            print(f"scene sets: {args.scenes} scenes per tree, the same tokens in both")

        def label(name: str, count: int, tag: str) -> CliRun:
            out = work / f"labels-{name.replace(' ', '-')}-{tag}-{count}"
            return _label(trees[name], work, scene_sets[name, count], vocab, out, count, args)

        for name in trees:  # warm-up: byte-compiles each tree's modules, fills the page cache
            label(name, 1, "warm-up")
        print(f"labels --workers 0 --k {args.k}: scenes/s = (N - 1) / (CPU of the {args.scenes}-scene run - CPU "
              f"of the one-scene run), CPU of the child process")
        ratios, ratios_with_fixed = [], []
        for round_idx in range(args.rounds):
            rate, rate_with_fixed = {}, {}
            order = list(trees) if round_idx % 2 == 0 else list(trees)[::-1]
            for name in order:
                fixed, full = label(name, 1, f"round{round_idx}"), label(name, args.scenes, f"round{round_idx}")
                rate[name] = (args.scenes - 1) / max(full.cpu_s - fixed.cpu_s, 1e-9)
                rate_with_fixed[name] = args.scenes / full.cpu_s
                print(f"round {round_idx + 1}  {name:9s} {rate[name]:6.2f} scenes/s CPU  (with the fixed cost "
                      f"{fixed.cpu_s:.2f} s: {rate_with_fixed[name]:5.2f} scenes/s; wall {full.wall_s:5.1f} s)")
            ratios.append(rate["this tree"] / rate["baseline"])
            ratios_with_fixed.append(rate_with_fixed["this tree"] / rate_with_fixed["baseline"])
            print(f"round {round_idx + 1}  this tree / baseline: {ratios[-1]:.3f}  "
                  f"(with the fixed cost: {ratios_with_fixed[-1]:.3f})")
    median = float(np.median(ratios))
    verdict = "met" if median >= MIN_RATIO_TO_BASELINE else "missed"
    print(f"median of {args.rounds} rounds, this tree / baseline: {median:.3f}  (with the fixed cost: "
          f"{float(np.median(ratios_with_fixed)):.3f}); bar >= {MIN_RATIO_TO_BASELINE:g}: {verdict}")


def _single_tree(args: argparse.Namespace) -> None:
    """This tree's label pipeline in this process, per stage."""
    from threadpoolctl import threadpool_limits

    from dreamerad_data.commands.scenes import synth
    from dreamerad_data.labels.filter import FilterConfig, filter_vocabulary
    from dreamerad_data.labels.job import run_labels
    from dreamerad_data.labels.pipeline import LabelConfig
    from dreamerad_data.scene_shards import read_scenes
    from eval.pdm.simulate import SimulatorConfig, simulate_states, trajectory_to_states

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


#: Scenes of navtrain, for the projections of ``--driver``.
NAVTRAIN_SCENES = 103_288
#: The driver's own CPU per scene the scale-out issue allows [ms].
MAX_DRIVER_MS_PER_SCENE = 0.5


def _driver(args: argparse.Namespace) -> None:
    """Driver CPU per scene as the slope between a small and a large run (the same first scenes), worker CPU per
    scene, scenes/s/core, and navtrain projections on 32 cores and a 256-core Ray cluster."""
    from dreamerad_data.commands.scenes import synth
    from dreamerad_data.labels.job import run_labels
    from dreamerad_data.labels.pipeline import LabelConfig
    from dreamerad_data.vocab import KMeansConfig, build_vocabulary, training_futures

    small, large = args.driver
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        runs = {}
        for n in (small, large):
            synth(n, 11, "train", root / f"scenes-{n}", progress=False)
        size = min(256, large // 4)  # k-means needs 4 trajectories per entry; 256 from 1024 scenes on
        vocabulary = build_vocabulary(training_futures(root / f"scenes-{large}"), KMeansConfig(k=size, seed=0))
        for n in (small, large):
            children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu0, wall0 = time.process_time(), time.perf_counter()
            result = run_labels(root / f"scenes-{n}", vocabulary, root / f"labels-{n}", config=LabelConfig(),
                                workers=args.workers, shard_size=args.shard_size)
            children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            worker_cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
            runs[n] = (time.process_time() - cpu0, worker_cpu, time.perf_counter() - wall0, result.scenes_written)
    (d_small, w_small, _, _), (d_large, w_large, wall_large, done) = runs[small], runs[large]
    assert done == large
    slope_ms = 1000 * (d_large - d_small) / (large - small)
    worker_ms = 1000 * (w_large - w_small) / (large - small)
    per_core = 1000 / worker_ms
    print(f"labels --workers {args.workers} --shard-size {args.shard_size}, V = {size} k-means, default filter "
          f"(K = 256), scenes synth --seed 11: {small} and {large} scenes")
    for n, (driver_s, worker_s, wall_s, _) in runs.items():
        print(f"  {n:>5} scenes: driver CPU {driver_s:7.2f} s, worker CPU {worker_s:8.2f} s, wall {wall_s:7.1f} s")
    verdict = "met" if slope_ms <= MAX_DRIVER_MS_PER_SCENE else "NOT met"
    print(f"driver CPU slope {slope_ms:.3f} ms/scene (bar <= {MAX_DRIVER_MS_PER_SCENE} ms/scene: {verdict})")
    print(f"worker CPU {worker_ms:.1f} ms/scene = {per_core:.1f} scenes/s/core; wall {large / wall_large:.1f} scenes/s "
          f"on {args.workers} workers")
    for cores in (32, 256):
        # the driver is one core; it saturates at 1 / slope scenes/s
        rate = min(cores * per_core, 1000 / max(slope_ms, 1e-9))
        print(f"navtrain ({NAVTRAIN_SCENES} scenes) on {cores} cores: {NAVTRAIN_SCENES / rate / 60:.1f} min "
              f"({rate:.0f} scenes/s; the driver alone would allow {1000 / max(slope_ms, 1e-9):.0f} scenes/s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--k", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--baseline-tree", type=Path, default=None,
                        help="Checkout of another version: time its `dreamerad labels` and this tree's, alternating.")
    parser.add_argument("--rounds", type=int, default=3, help="Rounds with --baseline-tree.")
    parser.add_argument("--driver", type=int, nargs=2, metavar=("SMALL", "LARGE"), default=None,
                        help="Driver CPU slope between a SMALL- and a LARGE-scene run (e.g. 500 2000).")
    parser.add_argument("--workers", type=int, default=2, help="Workers with --driver.")
    parser.add_argument("--shard-size", type=int, default=256, help="Scenes per label shard with --driver.")
    args = parser.parse_args()
    if args.driver is not None:
        _driver(args)
        return
    if args.baseline_tree is not None:
        if not (args.baseline_tree / "dreamerad" / "__main__.py").is_file():
            parser.error(f"--baseline-tree {args.baseline_tree}: no dreamerad/__main__.py there")
        if args.scenes < 2 or args.rounds < 1:
            parser.error("--baseline-tree needs --scenes >= 2 and --rounds >= 1")
        _compare(args)
        return
    _single_tree(args)


if __name__ == "__main__":
    main()
