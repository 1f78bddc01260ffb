"""Scorer benchmark: median wall time of ``score_states`` for 16 / 64 / 256 proposals at 1 and 8 horizons.

Plain script: ``python benchmarks/bench_scorer.py [--golden PATH] [--repeats N]``. Proposals are the stored
simulated states of one golden scene (the one with the most agents, preferring intersections), perturbed by
small random lateral / heading offsets. Runs single-threaded (BLAS threads pinned to 1). The NavSim anchor is
the real scorer's time on a similar scene (golden README: LogReplay + ``score_proposals``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from eval.pdm.golden import iter_records, record_to_inputs
from eval.pdm.metrics import ALL_HORIZONS_S, ScorerConfig, prepare_scene, score_states

#: NavSim's own scoring time at one horizon [s] (golden README, 2-core VM, single process).
NAVSIM_SCORE_S = {16: 0.094, 64: 0.380, 256: 1.567}
DEFAULT_GOLDEN = Path(__file__).resolve().parents[1].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"


def pick_scene(path: Path) -> dict:
    """The intersection scene with the most agents (first one on ties)."""
    best, best_key = None, (-1, -1)
    for rec in iter_records(path):
        key = (int(rec["category"] == "intersection"), len(rec["agents"]))
        if key > best_key:
            best, best_key = rec, key
    assert best is not None, "no scenes in the golden file"
    return best


def make_states(rec: dict, count: int, seed: int = 0) -> np.ndarray:
    """Reference + ``count - 1`` perturbed stored proposals -> ``[count, 41, 11]``."""
    rng = np.random.default_rng(seed)
    ref = np.asarray(rec["outputs"]["reference_simulated_states"], dtype=np.float64)
    props = np.asarray([p["results"]["simulated_states"] for p in rec["proposals"]], dtype=np.float64)
    picks = props[rng.integers(0, props.shape[0], size=count - 1)].copy()
    ramp = np.linspace(0.0, 1.0, ref.shape[0])[None, :]
    lateral = rng.normal(0.0, 0.3, size=(count - 1, 1)) * ramp
    heading = picks[..., 2]
    picks[..., 0] += -np.sin(heading) * lateral
    picks[..., 1] += np.cos(heading) * lateral
    picks[..., 2] += rng.normal(0.0, 0.01, size=(count - 1, 1)) * ramp
    return np.concatenate([ref[None], picks])


def median_ms(fn, repeats: int, clock=time.perf_counter) -> float:
    """Median time of ``fn()`` in ms on ``clock`` (one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append((clock() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--golden", type=Path, default=DEFAULT_GOLDEN)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    rec = pick_scene(args.golden)
    cfg = ScorerConfig()
    inputs = record_to_inputs(rec)
    prep_ms = median_ms(lambda: prepare_scene(inputs, cfg), args.repeats)
    prepared = prepare_scene(inputs, cfg)
    print(
        f"scene {rec['scene_id']} ({rec['category']}, {len(rec['agents'])} agents, "
        f"{len(rec['map']['drivable_polygons'])} map polygons); prepare_scene {prep_ms:.1f} ms"
    )
    print("median wall ms (and median CPU ms of this process, robust to other load on the machine)")
    print(
        f"{'P':>5} {'1h wall':>9} {'1h cpu':>8} {'8h wall':>9} {'8h cpu':>8} {'8h/1h':>7} {'NavSim 1h':>10} {'speed-up':>9}"
    )
    one: dict[int, float] = {}
    for count in (16, 64, 256):
        states = make_states(rec, count)

        def run1(states: np.ndarray = states) -> None:
            score_states(prepared, states, cfg, horizons_s=(4.0,))

        def run8(states: np.ndarray = states) -> None:
            score_states(prepared, states, cfg, horizons_s=ALL_HORIZONS_S)

        t1, c1 = median_ms(run1, args.repeats), median_ms(run1, args.repeats, time.process_time)
        t8, c8 = median_ms(run8, args.repeats), median_ms(run8, args.repeats, time.process_time)
        one[count] = c1
        anchor = NAVSIM_SCORE_S[count] * 1e3
        print(
            f"{count:>5} {t1:>9.2f} {c1:>8.2f} {t8:>9.2f} {c8:>8.2f} {c8 / c1:>7.2f} {anchor:>10.0f} {anchor / t1:>8.1f}x"
        )
    print(f"ratio 256/16 at one horizon (CPU): {one[256] / one[16]:.2f}")
    states = make_states(rec, 256)
    cold = []
    for _ in range(max(args.repeats // 3, 1)):
        fresh = prepare_scene(inputs, cfg)
        t0 = time.perf_counter()
        score_states(fresh, states, cfg, horizons_s=(4.0,))
        cold.append((time.perf_counter() - t0) * 1e3)
    print(
        f"first call on a fresh prepare_scene, 256 proposals, one horizon (builds the map's containment raster): "
        f"{statistics.median(cold):.1f} ms wall"
    )


if __name__ == "__main__":
    main()
