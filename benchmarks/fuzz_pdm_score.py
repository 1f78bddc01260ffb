"""Long fuzz run of eval.pdm.score: random scenes x wild trajectories, every mode, filter on/off, all horizons.

Usage: python benchmarks/fuzz_pdm_score.py [--cases 10000] [--seed 0]
A case = one scene with 3 trajectories of one family. Prints the value counts seen per sub-score, the number of
crashes and allowed-set violations, and ends with ``fuzz: N cases, C crashes, V violations``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from eval.pdm import score
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.metrics.scorer import ALL_HORIZONS_S
from eval.pdm.testing import MAP_KINDS, TRAJECTORY_KINDS, check_allowed, random_scene_inputs, random_trajectories


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    crashes: list[str] = []
    violations: list[str] = []
    reference_not_one = 0
    seen: dict[str, Counter[str]] = {name: Counter() for name in SUB_SCORES}
    start = time.perf_counter()
    for case in range(args.cases):
        rng = np.random.default_rng(np.random.SeedSequence([args.seed, case]))
        map_kind = MAP_KINDS[case % len(MAP_KINDS)]
        kind = TRAJECTORY_KINDS[(case // len(MAP_KINDS)) % len(TRAJECTORY_KINDS)]
        mode = ("pairwise", "batch")[case % 2]
        try:
            inputs = random_scene_inputs(rng, map_kind)
            poses = random_trajectories(rng, inputs, kind, count=3)
            result = score(inputs, poses, mode=mode, human_filter=bool(case % 3), horizons_s=ALL_HORIZONS_S)
        except Exception as exc:  # a crash is what this script counts
            crashes.append(f"case {case} ({map_kind}, {kind}, {mode}): {type(exc).__name__}: {exc}")
            continue
        problems = check_allowed(result.sub_scores, SUB_SCORES)
        if problems:
            violations.append(f"case {case}: {problems}")
        if kind == "reference" and mode == "pairwise" and not (result.metric("ego_progress")[:, -1] == 1.0).all():
            reference_not_one += 1
        for j, name in enumerate(SUB_SCORES):
            values = result.sub_scores[..., j].ravel()
            labels = np.where((values > 0) & (values < 1) & (values != 0.5), "between", values.astype(str))
            seen[name].update(labels.tolist())
    elapsed = time.perf_counter() - start
    for name in SUB_SCORES:
        print(f"{name:<32} " + ", ".join(f"{k}: {v}" for k, v in sorted(seen[name].items())))
    for line in (crashes + violations)[:20]:
        print(line)
    print(f"reference-equal proposals without EP = 1: {reference_not_one}")
    print(f"{args.cases / elapsed:.1f} cases/s")
    print(f"fuzz: {args.cases} cases, {len(crashes)} crashes, {len(violations) + reference_not_one} violations")


if __name__ == "__main__":
    main()
