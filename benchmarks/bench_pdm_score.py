"""Full-pipeline benchmark: ``eval.pdm.score`` (interpolate + simulate + score + human filter) for 16 / 64 / 256
proposals at 1 and 8 horizons, median ms beside NavSim's own times, with the 8h/1h and 256/16 ratios measured here.

Usage: ``python benchmarks/bench_pdm_score.py [--golden PATH] [--repeats N] [--sizes 16 64 256]``.
Proposals are the golden scene's proposal poses with small random perturbations; the per-scene structures
(``prepare_scene``) are built once, as the label pipeline does, and timed on their own line. Single-threaded.
NavSim anchor (golden README, same kind of 2-core VM): interpolate + simulate + LogReplay + ``score_proposals``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import time
from pathlib import Path

import numpy as np
from bench_scorer import DEFAULT_GOLDEN, median_ms, pick_scene

from eval.pdm import score, validate_for_scoring
from eval.pdm.golden import proposal_poses, record_to_inputs
from eval.pdm.metrics import ALL_HORIZONS_S, ScorerConfig, prepare_scene

#: NavSim's full per-scene time [s] for N proposals (golden README "NavSim reference timing", total column).
NAVSIM_TOTAL_S = {16: 0.150, 64: 0.580, 256: 2.274}


def make_poses(rec: dict, count: int, seed: int = 0) -> np.ndarray:
    """``count`` ego-frame trajectories [count, 8, 3]: golden proposals with random lateral / speed changes."""
    rng = np.random.default_rng(seed)
    base = proposal_poses(rec)
    picks = base[rng.integers(0, base.shape[0], size=count)].copy()
    picks[..., 0] *= rng.uniform(0.9, 1.1, size=(count, 1))
    picks[..., 1] += rng.normal(0, 0.3, size=(count, 1)) * np.linspace(0.1, 1.0, 8)[None]
    return picks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--golden", type=Path, default=DEFAULT_GOLDEN)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 256])
    args = parser.parse_args()
    rec = pick_scene(args.golden)
    inputs = record_to_inputs(rec)
    config = ScorerConfig()
    validate_for_scoring(inputs)
    prepare_ms = median_ms(lambda: prepare_scene(inputs, config), args.repeats)
    prepared = prepare_scene(inputs, config)
    print(f"scene {rec['scene_id']} ({len(rec['agents'])} agents, {len(rec['map']['drivable_polygons'])} map polygons); "
          f"prepare_scene {prepare_ms:.1f} ms (once per scene)")
    print(f"{'P':>5} {'1h ms':>9} {'8h ms':>9} {'8h/1h':>7} {'NavSim 1h ms':>13} {'speed-up 1h':>12}")
    one: dict[int, float] = {}
    for count in args.sizes:
        poses = make_poses(rec, count)

        def run(horizons: tuple[float, ...], poses: np.ndarray = poses) -> None:
            score(inputs, poses, horizons_s=horizons, human_filter=True, prepared=prepared)

        t1 = median_ms(lambda: run((4.0,)), args.repeats, time.process_time)
        t8 = median_ms(lambda: run(ALL_HORIZONS_S), args.repeats, time.process_time)
        one[count] = t1
        anchor = NAVSIM_TOTAL_S.get(count)
        navsim = f"{anchor * 1e3:>13.0f} {anchor * 1e3 / t1:>11.1f}x" if anchor else f"{'-':>13} {'-':>12}"
        print(f"{count:>5} {t1:>9.2f} {t8:>9.2f} {t8 / t1:>7.2f} {navsim}")
    small, large = min(one), max(one)
    print(f"ratio 8h/1h at P={large}: see the table; ratio {large}/{small} at one horizon: {one[large] / one[small]:.2f}")


if __name__ == "__main__":
    main()
