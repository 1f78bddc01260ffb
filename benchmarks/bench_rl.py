"""GRPO vs SFT on synthetic scenes, the paper's ablations in miniature and AD-RM AUC, tiny presets, several seeds.

Usage: python benchmarks/bench_rl.py [--quick] [--seeds 0 1 2] [--out DIR] [--workers N] [--resume]
    [--variants NAME ...]

Data (built once): train / val / test scene splits and a larger policy split (its first rows are the train split),
a k-means vocabulary of a pool of human futures, labels with the paper's filter (K candidates per scene), the BEV
autoencoder, latent shards (train and val with a clip per candidate; policy and test human clips only). Per seed:
SF-WM and AD-RM on 100 / 40 / 20 % of the train scenes; the SFT policy on the policy split; then GRPO runs on the
policy split — vocabulary sampling + dense AD-RM reward with the paper's unit KL weight (the paper's setting),
Gaussian perturbation instead of vocabulary sampling, the 4 s reward only, AD-RM trained on 40 % and 20 %, oracle
rewards from the true labels, and Flow-GRPO's KL weight of 0.04 instead of 1.
Every policy writes a submission for the test split, scored by eval.leaderboard (eval.pdm, human filter on); SFT,
GRPO and oracle GRPO are also scored on seen scenes (the first rows of the train split) to separate fitting from
generalising. Prints per seed and as mean +- sample std over seeds: EPDMS and NC, DAC, TTC, EP (%) per policy,
AD-RM AUC at 4 s per dimension (val split), and wall times. ``--quick`` is a one-minute smoke configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader
from dreamerad_data.latents import LatentFrame, latent_writer, read_latent_clips
from dreamerad_data.latents.schema import FRAMES
from dreamerad_data.shards import read_manifest
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, save_vocabulary, training_futures
from dreamerad_models.grpo import RewardConfig, SamplingConfig
from dreamerad_models.policy_submission import evaluate_policy
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_grpo import GrpoConfig, train_grpo
from dreamerad_models.train_policy import SftConfig, train_policy
from dreamerad_models.train_reward_model import RewardTrainConfig, evaluate_reward_model, train_reward_model
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model

#: Table columns (EPDMS view names) shown per policy.
COLUMNS: tuple[str, ...] = ("EPDMS", "NC", "DAC", "TTC", "EP")
#: Policies also scored on seen scenes (fitting vs generalising).
SEEN_POLICIES: tuple[str, ...] = ("SFT", "GRPO", "GRPO oracle")
#: AD-RM data scales of the paper's Table 5 ablation.
DATA_SCALES: tuple[float, ...] = (1.0, 0.4, 0.2)


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one benchmark run (scenes per split, vocabulary, candidates, training steps)."""

    vocab_pool_scenes: int = 1024
    train_scenes: int = 240  # world model and AD-RM (labels and a latent clip per candidate)
    policy_scenes: int = 960  # SFT and GRPO (labels, human clips); the first train_scenes rows are the train split
    seen_scenes: int = 120  # first rows of the train split, scored for SFT, GRPO and oracle GRPO
    val_scenes: int = 32
    test_scenes: int = 120
    vocab_size: int = 256
    candidates: int = 12
    autoencoder_steps: int = 1000
    world_model_flow_steps: int = 150
    world_model_shortcut_steps: int = 50
    reward_epochs: float = 36.0  # 3x the paper's 12, which underfit here (docs/reward_model.md)
    sft_steps: int = 800
    grpo: GrpoConfig = GrpoConfig()

    def data_record(self) -> str:
        """JSON of the fields the data stage depends on (data of an equal record is reused)."""
        fields = ("vocab_pool_scenes", "train_scenes", "policy_scenes", "seen_scenes", "val_scenes", "test_scenes",
                  "vocab_size", "candidates", "autoencoder_steps")
        return json.dumps({f: getattr(self, f) for f in fields}, sort_keys=True)


#: Smoke configuration: every stage runs, in about a minute.
QUICK = BenchConfig(
    vocab_pool_scenes=128, train_scenes=32, policy_scenes=48, seen_scenes=8, val_scenes=8, test_scenes=8,
    vocab_size=32, candidates=6, autoencoder_steps=5, world_model_flow_steps=4, world_model_shortcut_steps=0,
    reward_epochs=1.0, sft_steps=30,
    grpo=GrpoConfig(iterations=3, scenes_per_iteration=8, sampling=SamplingConfig(g1=2, g2=2)),
)


def timed(times: dict[str, float], name: str, start: float) -> None:
    """Add the seconds since ``start`` to ``times[name]``."""
    times[name] = times.get(name, 0.0) + time.perf_counter() - start


def subset_latents(source: Path, out: Path, tokens: set[str]) -> None:
    """Rewrite the clips of ``tokens`` from latent shards ``source`` into ``out`` (same manifest config)."""
    config = read_manifest(source).config
    with latent_writer(out, config, shard_size=1 << 16) as writer:
        for clip in read_latent_clips(source):
            if clip.token in tokens:
                for frame, action, latent in zip(FRAMES, clip.actions, clip.latents):
                    writer.write(LatentFrame(clip.token, clip.trajectory_id, frame, action, latent))


def build_data(root: Path, cfg: BenchConfig, workers: int, times: dict[str, float]) -> None:
    """Scenes, vocabulary, labels (full and data-scale subsets), autoencoder and latent shards under ``root``
    (removed first)."""
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir(parents=True)
    start = time.perf_counter()
    for split, n, seed in (("train", cfg.train_scenes, 0), ("val", cfg.val_scenes, 1), ("test", cfg.test_scenes, 2)):
        synth(n, seed, split, root / f"{split}_scenes", shard_size=max(n, 1), progress=False)
    # synth row r depends on (seed, r) only, so the first n rows of the train split are its n-scene subset, and the
    # policy split (same seed, more rows) contains the train split.
    for name, n in [(scale_name(s), int(s * cfg.train_scenes)) for s in DATA_SCALES[1:]] + [
            ("policy", cfg.policy_scenes), ("seen", cfg.seen_scenes)]:
        synth(n, 0, "train", root / f"{name}_scenes", shard_size=max(n, 1), progress=False)
    timed(times, "scenes", start)
    start = time.perf_counter()
    # The vocabulary clusters a larger pool of human futures (the paper: 8192 entries from navtrain), so that the
    # per-scene filter (10 m, 5 m, 20 deg) leaves K candidates in almost every scene.
    synth(cfg.vocab_pool_scenes, 3, "train", root / "vocab_scenes", shard_size=cfg.vocab_pool_scenes, progress=False,
          prepare=False)
    vocabulary = build_vocabulary(training_futures(root / "vocab_scenes"), KMeansConfig(k=cfg.vocab_size, seed=0))
    save_vocabulary(root / "vocab.npy", vocabulary)
    labels = LabelConfig(filter=FilterConfig(k=cfg.candidates))
    for name in ["train", "val", "policy"] + [scale_name(s) for s in DATA_SCALES[1:]]:
        run_labels(root / f"{name}_scenes", vocabulary, root / f"{name}_labels", config=labels,
                   workers=0 if workers <= 1 else workers)
    timed(times, "labels", start)
    start = time.perf_counter()
    train_autoencoder(root / "train_scenes", root / "ae.pt", "tiny",
                      AutoencoderTrainConfig(steps=cfg.autoencoder_steps, threads=1))
    timed(times, "autoencoder", start)
    start = time.perf_counter()
    for split in ("train", "val"):
        encode_latents(root / f"{split}_scenes", root / "ae.pt", root / f"{split}_latents", 1 << 16,
                       root / "vocab.npy", root / f"{split}_labels")
    for split in ("policy", "test"):
        encode_latents(root / f"{split}_scenes", root / "ae.pt", root / f"{split}_latents", 1 << 16)
    for scale in DATA_SCALES[1:]:
        name = scale_name(scale)
        tokens = {s["token"] for s in LabelReader(root / f"{name}_labels", shuffle=False)}
        subset_latents(root / "train_latents", root / f"{name}_latents", tokens)
    timed(times, "latents", start)


def scale_name(scale: float) -> str:
    """Directory stem of a data scale: ``train`` for 100 %, ``train_40`` for 40 %."""
    return "train" if scale == 1.0 else f"train_{int(round(100 * scale))}"


def grpo_runs(cfg: GrpoConfig) -> dict[str, tuple[float | None, GrpoConfig]]:
    """Policy name -> (AD-RM data scale, None for oracle rewards; GRPO config). Gaussian exploration runs last: its
    samples are no vocabulary entries, so every one is imagined afresh (no rollout cache) and it is the slowest."""
    flow_grpo_kl = dataclasses.replace(cfg.loss, kl_weight=0.04)
    return {
        "GRPO": (1.0, cfg),
        "GRPO oracle": (None, cfg),
        "GRPO 4 s reward": (1.0, dataclasses.replace(cfg, reward=RewardConfig(final_only=True))),
        "GRPO AD-RM 40 %": (0.4, cfg),
        "GRPO AD-RM 20 %": (0.2, cfg),
        "GRPO KL 0.04": (1.0, dataclasses.replace(cfg, loss=flow_grpo_kl)),
        "GRPO gaussian": (1.0, dataclasses.replace(cfg, exploration="gaussian")),
    }


def run_seed(root: Path, out: Path, cfg: BenchConfig, seed: int, times: dict[str, float],
             resume: bool = False, variants: Iterable[str] | None = None) -> dict[str, object]:
    """Models of one seed under ``out`` (replaced, or with ``resume`` kept: checkpoints already there are reused,
    and a finished seed's result.json is returned as is when it holds every requested variant), every policy scored
    on the test split of the data in ``root``: {"policies": name -> columns, "auc_4s": AD-RM AUC per dimension,
    "ranking": within-scene Spearman}."""
    runs = grpo_runs(dataclasses.replace(cfg.grpo, seed=seed))
    chosen = set(runs) if variants is None else set(variants)
    if resume and (out / "result.json").is_file():
        finished = json.loads((out / "result.json").read_text())
        if chosen <= set(finished["policies"]):
            return finished
    if not resume:
        shutil.rmtree(out, ignore_errors=True)

    def missing(path: Path) -> bool:
        return not (resume and path.is_file())

    start = time.perf_counter()
    wm = out / "wm.pt"
    if missing(wm):
        train_world_model(root / "train_latents", wm, "tiny", WorldModelTrainConfig(
            flow_steps=cfg.world_model_flow_steps, shortcut_steps=cfg.world_model_shortcut_steps, batch_size=16,
            seed=seed, threads=1, device="cpu"))
    timed(times, "world model", start)
    start = time.perf_counter()
    reward_models = {}
    for scale in DATA_SCALES:
        name = scale_name(scale)
        reward_models[scale] = out / f"rm_{name}.pt"
        if missing(reward_models[scale]):
            train_reward_model(root / f"{name}_labels", root / f"{name}_latents", wm, reward_models[scale], "tiny",
                               RewardTrainConfig(epochs=cfg.reward_epochs, batch_size=32, seed=seed, threads=1))
    timed(times, "reward models", start)
    start = time.perf_counter()
    evaluation = evaluate_reward_model(reward_models[1.0], root / "val_labels", root / "val_latents", wm)
    auc = evaluation.metrics.auc[:, -1]
    timed(times, "reward-model eval", start)
    start = time.perf_counter()
    sft = out / "sft.pt"
    if missing(sft):
        train_policy(root / "policy_latents", root / "vocab.npy", sft, "tiny",
                     SftConfig(steps=cfg.sft_steps, batch_size=32, seed=seed))
    timed(times, "sft", start)
    policies = {"SFT": sft}
    for name, (scale, grpo) in ((n, r) for n, r in runs.items() if n in chosen):
        start = time.perf_counter()
        reward_model = None if scale is None else reward_models[scale]
        policies[name] = out / f"{name.replace(' ', '_').replace('%', 'pct')}.pt"
        if missing(policies[name]):
            train_grpo(root / "policy_labels", root / "policy_latents", root / "vocab.npy", sft, policies[name], wm,
                       reward_model, "tiny", grpo)
        timed(times, "grpo", start)
    start = time.perf_counter()
    columns = {}
    for name, checkpoint in policies.items():
        result = evaluate_policy(checkpoint, root / "test_scenes", root / "test_latents", out / "eval",
                                 name.replace(" ", "_").replace("%", "pct")).result  # in process: no pool start-up
        columns[name] = {c: 100 * float(result.summary.columns[c]) for c in COLUMNS}
    seen = {}
    for name in SEEN_POLICIES:
        result = evaluate_policy(policies[name], root / "seen_scenes", root / "policy_latents", out / "eval_seen",
                                 name.replace(" ", "_")).result
        seen[name] = {c: 100 * float(result.summary.columns[c]) for c in COLUMNS}
    timed(times, "evaluate", start)
    result = {"policies": columns, "seen": seen, "auc_4s": [float(a) for a in auc], "ranking": evaluation.ranking}
    (out / "result.json").write_text(json.dumps(result, indent=2))
    return result


def mean_spread(values: Iterable[float]) -> str:
    """``mean +- sample std`` (just the value for one seed)."""
    v = np.asarray(list(values), dtype=np.float64)
    return f"{v.mean():.1f}" if v.size == 1 else f"{v.mean():.1f} +- {v.std(ddof=1):.1f}"


def report(results: dict[int, dict[str, object]]) -> str:
    """Markdown tables: policies x columns per seed and mean +- std; AD-RM AUC at 4 s per dimension."""
    seeds = sorted(results)
    names = list(results[seeds[0]]["policies"])  # type: ignore[arg-type]
    lines = [f"## Test split, EPDMS and sub-scores [%], seeds {seeds}", "",
             "| policy | " + " | ".join(COLUMNS) + " | EPDMS per seed | dEPDMS vs SFT |", "|---|" + "---:|" * (len(COLUMNS) + 2)]
    for name in names:
        per = [results[s]["policies"][name] for s in seeds]  # type: ignore[index]
        sft = [results[s]["policies"]["SFT"]["EPDMS"] for s in seeds]  # type: ignore[index]
        delta = mean_spread(p["EPDMS"] - b for p, b in zip(per, sft))
        cells = [mean_spread(p[c] for p in per) for c in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " | " + " / ".join(f"{p['EPDMS']:.1f}" for p in per)
                     + f" | {delta} |")
    if all("seen" in results[s] for s in seeds):
        lines += ["", f"## Seen scenes (first rows of the train split), EPDMS and sub-scores [%], seeds {seeds}", "",
                  "| policy | " + " | ".join(COLUMNS) + " | dEPDMS vs SFT |", "|---|" + "---:|" * (len(COLUMNS) + 1)]
        for name in results[seeds[0]]["seen"]:  # type: ignore[union-attr]
            per = [results[s]["seen"][name] for s in seeds]  # type: ignore[index]
            sft = [results[s]["seen"]["SFT"]["EPDMS"] for s in seeds]  # type: ignore[index]
            lines.append(f"| {name} | " + " | ".join(mean_spread(p[c] for p in per) for c in COLUMNS)
                         + f" | {mean_spread(p['EPDMS'] - b for p, b in zip(per, sft))} |")
    dims = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")
    lines += ["", "## AD-RM AUC at 4 s (val split, 100 % data)", "", "| " + " | ".join(dims) + " |", "|" + "---:|" * 8]
    aucs = np.array([results[s]["auc_4s"] for s in seeds], dtype=np.float64)  # type: ignore[misc]
    cells = []
    for col in aucs.T:
        col = col[np.isfinite(col)]
        cells.append("-" if not col.size else (f"{col.mean():.3f}" if col.size == 1 else f"{col.mean():.3f} +- {col.std(ddof=1):.3f}"))
    lines.append("| " + " | ".join(cells) + " |")
    ranking = [results[s].get("ranking") for s in seeds]
    if all(r is not None for r in ranking):
        lines += ["", "AD-RM within-scene ranking of r_final (Spearman against the true labels' r_final, val split): "
                  + " / ".join(f"{r:.3f}" for r in ranking) + f" (mean {np.mean(ranking):.3f})"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="Smoke configuration (one seed unless --seeds).")
    parser.add_argument("--seeds", type=int, nargs="+", default=None)
    parser.add_argument("--out", type=Path, default=None, help="Work directory (default: a temporary one).")
    parser.add_argument("--resume", action="store_true",
                        help="With --out: keep the seeds' checkpoints and finished results already there.")
    parser.add_argument("--variants", nargs="+", default=None, metavar="NAME",
                        # argparse %-formats help strings, so the names' "%" is doubled
                        help="GRPO variants to run (default all): "
                        + ", ".join(repr(n) for n in grpo_runs(GrpoConfig())).replace("%", "%%"))
    parser.add_argument("--workers", type=int, default=None,
                        help="Label processes (default 2; 1 with --quick, where a pool's start-up costs more).")
    args = parser.parse_args()
    if args.resume and args.out is None:
        parser.error("--resume needs --out")
    unknown = set(args.variants or ()) - set(grpo_runs(GrpoConfig())) - {"SFT"}
    if unknown or (args.variants is not None and not {"GRPO", "GRPO oracle"} <= set(args.variants)):
        parser.error(f"--variants: unknown {sorted(unknown)}, or missing GRPO / GRPO oracle (scored on seen scenes)")
    torch.set_num_threads(1)
    cfg = QUICK if args.quick else BenchConfig()
    workers = args.workers if args.workers is not None else (1 if args.quick else 2)
    seeds = args.seeds if args.seeds is not None else ([0] if args.quick else [0, 1, 2])
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out if args.out is not None else Path(tmp)
        times: dict[str, float] = {}
        started = time.perf_counter()
        data = root / "data"
        marker = root / "data.json"
        record = cfg.data_record()
        if not (marker.is_file() and marker.read_text() == record):  # --out with data of this config: reuse it
            build_data(data, cfg, workers, times)
            marker.write_text(record)
        results = {seed: run_seed(data, root / f"seed{seed}", cfg, seed, times, args.resume, args.variants)
                   for seed in seeds}
        text = report(results)
        total = time.perf_counter() - started
    print(f"# bench_rl ({'quick' if args.quick else 'full'}): {cfg.train_scenes} train / {cfg.policy_scenes} policy / "
          f"{cfg.val_scenes} val / {cfg.test_scenes} test scenes, vocabulary {cfg.vocab_size}, K = {cfg.candidates}, G = "
          f"{cfg.grpo.sampling.group_size}, {cfg.grpo.iterations} GRPO iterations x {cfg.grpo.scenes_per_iteration} scenes")
    print()
    print(text)
    print("Wall time [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in times.items()) + f"; total {total:.0f}")
    if args.out is not None:
        (args.out / "results.json").write_text(json.dumps({str(k): v for k, v in results.items()}, indent=2))


if __name__ == "__main__":
    main()
