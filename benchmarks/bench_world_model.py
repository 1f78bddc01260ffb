"""World-model quality and latency, tiny preset: SF-WM (two stages) against plain flow matching, 1 .. 16 steps.

Usage: python benchmarks/bench_world_model.py [--seeds 0 1] [--quick] [--bootstrap-fraction F] [--flow-steps N]
                                              [--shortcut-steps N] [--finetune-lr LR] [--ema-decay D] [--train-scenes N]
                                              [--token-condition] [--residual-target]
Synthetic scenes train a BEV autoencoder (one, shared by every seed) and, per seed, a flow-matching starting point
(stage 1, the analogue of the paper's Epona baseline, K_max = 16). From its weights (``--init``) two models train
for the same number of steps on the same batches and noise: SF-WM (stage 2, shortcut forcing, as the paper
fine-tunes Epona) and a plain flow-matching model (FM, more of stage 1, sampled with the d = d_min it was trained
on): equal size and budget. On held-out scenes each model imagines the 8
future frames autoregressively from the true history; reported: per-channel IoU of the decoded rasters against
the ground-truth rasters (pooled over scenes and frames), latent MSE against the encoded truth, the autoencoder's
own reconstruction IoU (the ceiling), a trivial model that holds frame 0's latent (the floor), and latency per
frame at 1, 4, 16 steps as ratios. Writes a comparison strip to benchmarks/results/world_model_strip.png. One
thread.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dreamerad_data.commands.scenes import synth
from dreamerad_data.latents import HISTORY_FRAMES
from dreamerad_data.latents.frames import frame_actions, frame_poses, frame_rasters
from dreamerad_data.render.raster import BEV_CHANNELS
from dreamerad_data.scene_shards import read_scenes
from dreamerad_models.autoencoder import CHANNEL_POSITIVE_WEIGHTS, Autoencoder
from dreamerad_models.imagine import channel_iou, encode_frames, imagine_rasters, save_strip
from dreamerad_models.train_autoencoder import (
    AutoencoderTrainConfig,
    encode_latents,
    load_autoencoder,
    raster_config,
    train_autoencoder,
)
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model
from dreamerad_models.world_model import WorldModel, tiny

# Thresholds, fixed before the first run (the measured claims).
#: SF-WM one-step mean IoU must be at least this fraction of its own 16-step mean IoU ("within 10 %").
MIN_ONE_STEP_IOU_FRACTION = 0.90
#: ... and at least this multiple of the flow-matching model's one-step mean IoU ("clearly above").
MIN_ONE_STEP_GAIN_OVER_FM = 1.10
#: 16-step latency per frame must be at least this multiple of the 1-step latency (paper: 13x).
MIN_LATENCY_RATIO_16 = 8.0

STRIP = Path(__file__).resolve().parent / "results" / "world_model_strip.png"


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one benchmark run: scenes, autoencoder and world-model steps, the step counts evaluated."""

    train_scenes: int = 96
    test_scenes: int = 16
    ae_steps: int = 1000
    ae_batch: int = 16
    ae_learning_rate: float = 2e-3
    ae_m_per_px: float = 0.5
    ae_positive_weight: tuple[float, ...] = CHANNEL_POSITIVE_WEIGHTS
    flow_steps: int = 150
    shortcut_steps: int = 250
    bootstrap_fraction: float = 1.0  # the paper's: every stage-2 sample draws d from the grid
    ema_decay: float | None = None  # the paper's: the teacher is the trained network itself
    token_condition: bool = False  # WorldModelConfig.token_condition (the condition through cross-attention only)
    residual_target: bool = False  # WorldModelConfig.residual_target (the flow generates the next frame itself)
    wm_batch: int = 16
    wm_learning_rate: float = 1e-3
    finetune_learning_rate: float | None = None  # SF-WM's stage 2 and FM's continuation; None: wm_learning_rate
    k_max: int = 16
    eval_steps: tuple[int, ...] = (1, 2, 4, 16)
    latency_steps: tuple[int, ...] = (1, 4, 16)
    latency_repeats: int = 15


QUICK = BenchConfig(train_scenes=8, test_scenes=2, ae_steps=5, flow_steps=3, shortcut_steps=3, latency_repeats=2)


@dataclass(frozen=True)
class Quality:
    """One model at one step count: per-channel IoU ``[6]`` and latent MSE over the held-out clips."""

    iou: np.ndarray
    latent_mse: float

    @property
    def mean_iou(self) -> float:
        """Mean over the channels present in truth or prediction."""
        return float(np.nanmean(self.iou))


def held_out(scenes: Path, image_px: int, m_per_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Rasters ``[N, 12, 6, H, W]`` uint8 and actions ``[N, 12, 3]`` of every held-out scene (human drive)."""
    raster = raster_config(image_px, m_per_px)
    rasters, actions = [], []
    for scene in read_scenes(scenes):
        poses = frame_poses(scene.inputs)
        rasters.append(frame_rasters(scene.inputs, poses, raster))
        actions.append(frame_actions(poses))
    return np.stack(rasters), np.stack(actions)


def evaluate(ae: Autoencoder, model: WorldModel, rasters: np.ndarray, actions: np.ndarray, steps: int,
             step_input: float | None) -> tuple[Quality, np.ndarray]:
    """Quality of ``steps``-step rollouts of every held-out clip, and the imagined rasters ``[N, 8, 6, H, W]``."""
    imagined, future, truth_latents = imagine_rasters(ae, model, rasters, actions, steps,
                                                      torch.Generator().manual_seed(0), step_input)
    truth = rasters[:, 4:] > 0
    return Quality(channel_iou(imagined, truth), float((future - truth_latents).pow(2).mean())), imagined


@torch.no_grad()
def reconstruction_quality(ae: Autoencoder, rasters: np.ndarray) -> np.ndarray:
    """Per-channel IoU ``[6]`` of decode(encode(truth)) over the future frames: the ceiling of any rollout."""
    future = torch.from_numpy(rasters[:, 4:].reshape(-1, *rasters.shape[2:]))
    decoded = (ae(future) > 0).numpy()
    return channel_iou(decoded, future.numpy() > 0)


@torch.no_grad()
def hold_last_quality(ae: Autoencoder, rasters: np.ndarray) -> Quality:
    """The trivial world model: frame 0's latent held for every future frame (decoded), against the truth."""
    b, frames = rasters.shape[:2]
    latents = encode_frames(ae, rasters)
    future = frames - HISTORY_FRAMES
    held = latents[:, HISTORY_FRAMES - 1 : HISTORY_FRAMES].expand(-1, future, -1, -1)
    decoded = (ae.decode(held.reshape(-1, *held.shape[2:])) > 0).numpy().reshape(b, future, *rasters.shape[2:])
    return Quality(channel_iou(decoded, rasters[:, HISTORY_FRAMES:] > 0),
                   float((held - latents[:, HISTORY_FRAMES:]).pow(2).mean()))


@torch.no_grad()
def latency_ms_per_frame(model: WorldModel, ae: Autoencoder, rasters: np.ndarray, actions: np.ndarray,
                         steps: tuple[int, ...], repeats: int) -> dict[int, float]:
    """Wall time [ms] per imagined frame of a one-clip, 8-frame rollout (latents in, latents out) at every step
    count: the step counts take turns ``repeats`` times and each keeps its fastest run, so a busy machine slows
    every count alike and the minimum discards the runs it interrupted (as ``timeit`` does)."""
    history = ae.encode(torch.from_numpy(rasters[0, :4]))[None]
    acts = torch.from_numpy(actions[:1, :-1].astype(np.float32))
    best = {s: float("inf") for s in steps}
    for s in steps:
        model.rollout(history, acts, steps=s)  # warm-up
    for _ in range(repeats):
        for s in steps:
            t0 = time.perf_counter()
            model.rollout(history, acts, steps=s)
            best[s] = min(best[s], time.perf_counter() - t0)
    return {s: 1e3 * t / model.config.rollout_frames for s, t in best.items()}


def ratio(numerator: float, denominator: float) -> float:
    """numerator / denominator, NaN when the denominator is 0."""
    return numerator / denominator if denominator else float("nan")


def iou_cells(quality: Quality) -> str:
    """Markdown cells: mean IoU, then each channel's IoU."""
    return " | ".join([f"{quality.mean_iou:.3f}"] + [f"{v:.3f}" for v in quality.iou])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--quick", action="store_true", help="Tiny sizes, to check that the script runs.")
    parser.add_argument("--strip", type=Path, default=None,
                        help=f"Comparison strip PNG (default {STRIP.name} in benchmarks/results; with --quick, a "
                             f"temporary folder, so that a check of the script leaves the documented strip alone).")
    parser.add_argument("--bootstrap-fraction", type=float, default=BenchConfig.bootstrap_fraction,
                        help="SF-WM stage 2: share of the batch with shortcut targets (kvfrans/shortcut-models: 0.25).")
    parser.add_argument("--flow-steps", type=int, default=None,
                        help=f"Stage 1 (flow matching, the shared starting point) steps, default {BenchConfig.flow_steps}.")
    parser.add_argument("--shortcut-steps", type=int, default=None,
                        help=f"Stage 2 (shortcut forcing) steps from the starting point, default "
                             f"{BenchConfig.shortcut_steps}; the plain flow-matching model trains as many more.")
    parser.add_argument("--finetune-lr", type=float, default=None,
                        help=f"Learning rate of both continuations from the start (SF-WM's stage 2, FM's further "
                             f"steps); default the start's, {BenchConfig.wm_learning_rate} (the paper fine-tunes at 3e-5).")
    parser.add_argument("--token-condition", action="store_true",
                        help="Both models also add the condition's latent tokens to the velocity network's input.")
    parser.add_argument("--residual-target", action="store_true",
                        help="Both models generate the change from the last history frame instead of the frame.")
    parser.add_argument("--train-scenes", type=int, default=None,
                        help=f"Training scenes (autoencoder and world models), default {BenchConfig.train_scenes}.")
    parser.add_argument("--ema-decay", type=float, default=None,
                        help="SF-WM stage 2: EMA teacher with this decay (kvfrans/shortcut-models); default none, "
                             "the paper's (the network is its own teacher).")
    args = parser.parse_args()
    if args.strip is None:
        args.strip = Path(tempfile.mkdtemp()) / STRIP.name if args.quick else STRIP
    overrides = {"flow_steps": args.flow_steps, "shortcut_steps": args.shortcut_steps, "train_scenes": args.train_scenes}
    for name, value in overrides.items():
        if value is not None and value < 1:  # SF-WM needs both stages, and training needs scenes
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.finetune_lr is not None and args.finetune_lr <= 0:
        parser.error(f"--finetune-lr must be > 0, got {args.finetune_lr}")
    cfg = dataclasses.replace(QUICK if args.quick else BenchConfig(), bootstrap_fraction=args.bootstrap_fraction,
                              finetune_learning_rate=args.finetune_lr,
                              ema_decay=args.ema_decay, token_condition=args.token_condition,
                              residual_target=args.residual_target,
                              **{k: v for k, v in overrides.items() if v is not None})
    torch.set_num_threads(1)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        # 1. Scenes: training and held-out sets from different seeds.
        synth(cfg.train_scenes, 0, "train", tmp / "train", shard_size=64, progress=False)
        synth(cfg.test_scenes, 1000, "test", tmp / "test", shard_size=64, progress=False)
        # 2. One autoencoder for every seed, then the training latents (human clips).
        ae_run = train_autoencoder(tmp / "train", tmp / "ae.pt", "tiny", AutoencoderTrainConfig(
            steps=cfg.ae_steps, batch_size=cfg.ae_batch, learning_rate=cfg.ae_learning_rate, m_per_px=cfg.ae_m_per_px,
            positive_weight=cfg.ae_positive_weight, threads=1))
        encode_latents(tmp / "train", tmp / "ae.pt", tmp / "latents", 4096)
        ae, ae_train = load_autoencoder(tmp / "ae.pt")
        rasters, actions = held_out(tmp / "test", ae.config.image_px, float(ae_train["m_per_px"]))
        ceiling = reconstruction_quality(ae, rasters)
        hold = hold_last_quality(ae, rasters)
        model_config = dataclasses.replace(tiny(), max_steps=cfg.k_max, token_condition=cfg.token_condition,
                                           residual_target=cfg.residual_target)
        d_min = 1.0 / cfg.k_max
        finetune_lr = cfg.finetune_learning_rate or cfg.wm_learning_rate
        setup_s = time.perf_counter() - started
        # 3. Per seed: a flow-matching start, then SF-WM and plain flow matching from it; quality and latency.
        rows: dict[int, dict[str, Quality]] = {}
        latency: dict[int, dict[int, float]] = {}
        train_s: dict[int, tuple[float, float, float]] = {}
        for seed in args.seeds:
            common = dict(batch_size=cfg.wm_batch, learning_rate=cfg.wm_learning_rate, seed=seed, threads=1, device="cpu")
            tuned = dict(common, learning_rate=finetune_lr)
            # Stage 1, flow matching: the starting point (the analogue of the paper's Epona baseline), then from the
            # same weights, batches and noise either stage 2 (SF-WM) or as many more flow-matching steps (FM).
            t0 = time.perf_counter()
            start = train_world_model(tmp / "latents", tmp / f"start{seed}.pt", "tiny", WorldModelTrainConfig(
                flow_steps=cfg.flow_steps, shortcut_steps=0, **common), model_config).model
            t1 = time.perf_counter()
            sf = train_world_model(tmp / "latents", tmp / f"sf{seed}.pt", "tiny", WorldModelTrainConfig(
                flow_steps=0, shortcut_steps=cfg.shortcut_steps, bootstrap_fraction=cfg.bootstrap_fraction,
                ema_decay=cfg.ema_decay, init=str(tmp / f"start{seed}.pt"), **tuned), model_config).model
            t2 = time.perf_counter()
            fm = train_world_model(tmp / "latents", tmp / f"fm{seed}.pt", "tiny", WorldModelTrainConfig(
                flow_steps=cfg.shortcut_steps, shortcut_steps=0, init=str(tmp / f"start{seed}.pt"), **tuned),
                model_config).model
            train_s[seed] = (t1 - t0, t2 - t1, time.perf_counter() - t2)
            rows[seed], strips = {}, {}
            for steps in cfg.eval_steps:
                rows[seed][f"SF-WM {steps}"], strips[f"SF-WM {steps}-step"] = evaluate(ae, sf, rasters, actions, steps, None)
            for steps in (1, cfg.k_max):
                rows[seed][f"FM {steps}"], strips[f"FM {steps}-step"] = evaluate(ae, fm, rasters, actions, steps, d_min)
            for steps in (1, cfg.k_max):
                rows[seed][f"FM start {steps}"] = evaluate(ae, start, rasters, actions, steps, d_min)[0]
            latency[seed] = latency_ms_per_frame(sf, ae, rasters, actions, cfg.latency_steps, cfg.latency_repeats)
            if seed == args.seeds[0]:
                save_strip(rasters[0, 4:] > 0, strips["SF-WM 1-step"][0], args.strip,
                           f"held-out scene, seed {seed}: ground truth, SF-WM 1-step, SF-WM {cfg.k_max}-step, FM 1-step",
                           rows={name: strips[name][0] for name in (f"SF-WM {cfg.k_max}-step", "FM 1-step")},
                           imagined_label="SF-WM 1-step")
    total_s = time.perf_counter() - started
    # 4. Tables and the thresholds.
    print(f"tiny preset, K_max {cfg.k_max}; {cfg.train_scenes} training / {cfg.test_scenes} held-out scenes; "
          f"autoencoder {cfg.ae_steps} steps at {cfg.ae_m_per_px} m/px, positive weight {cfg.ae_positive_weight} (loss "
          f"{ae_run.losses[0]:.3f} -> {ae_run.losses[-1]:.3f}); world models "
          f"from a {cfg.flow_steps}-step flow-matching start (lr {cfg.wm_learning_rate:g}), {cfg.shortcut_steps} more "
          f"steps of shortcut forcing (SF-WM) or of flow matching (FM) at lr {finetune_lr:g}, bootstrap "
          f"fraction {cfg.bootstrap_fraction}, EMA teacher {cfg.ema_decay}, token condition {cfg.token_condition}, "
          f"residual target {cfg.residual_target}, batch {cfg.wm_batch}; one thread")
    print(f"autoencoder reconstruction IoU (ceiling): mean {np.nanmean(ceiling):.3f} ("
          + ", ".join(f"{n} {v:.3f}" for n, v in zip(BEV_CHANNELS, ceiling)) + ")")
    print()
    print("| seed | model, steps | mean IoU | " + " | ".join(BEV_CHANNELS) + " | latent MSE |")
    print("|---|---|---|" + "---|" * len(BEV_CHANNELS) + "---|")
    print(f"| - | hold frame 0 (no model) | {iou_cells(hold)} | {hold.latent_mse:.4f} |")
    for seed, by_model in rows.items():
        for name, quality in by_model.items():
            print(f"| {seed} | {name} | {iou_cells(quality)} | {quality.latent_mse:.4f} |")
    print()
    print("| seed | SF 1-step / SF 16-step IoU | SF 1-step / FM 1-step IoU | FM 16-step / FM 1-step IoU (headroom) | "
          "SF 1-step / FM-start 1-step IoU | ms/frame at " + ", ".join(str(s) for s in cfg.latency_steps)
          + " steps | latency ratios vs 1 step | train s (start, SF stage 2, FM) |")
    print("|---|---|---|---|---|---|---|---|")
    verdicts = []
    for seed, by_model in rows.items():
        one, full, fm_one = by_model["SF-WM 1"].mean_iou, by_model[f"SF-WM {cfg.k_max}"].mean_iou, by_model["FM 1"].mean_iou
        lat = latency[seed]
        ratios = {s: ratio(lat[s], lat[1]) for s in cfg.latency_steps}
        start_one = by_model["FM start 1"].mean_iou
        headroom = ratio(by_model[f"FM {cfg.k_max}"].mean_iou, fm_one)
        print(f"| {seed} | {ratio(one, full):.3f} | {ratio(one, fm_one):.3f} | {headroom:.3f} | {ratio(one, start_one):.3f} | "
              + " / ".join(f"{lat[s]:.1f}" for s in cfg.latency_steps)
              + " | " + " / ".join(f"{ratios[s]:.1f}x" for s in cfg.latency_steps)
              + " | " + ", ".join(f"{v:.0f}" for v in train_s[seed]) + " |")
        verdicts.append((seed, ratio(one, full) >= MIN_ONE_STEP_IOU_FRACTION,
                         ratio(one, fm_one) >= MIN_ONE_STEP_GAIN_OVER_FM,
                         ratios[cfg.k_max] >= MIN_LATENCY_RATIO_16))
    print()
    for seed, within, above, slower in verdicts:
        print(f"seed {seed}: 1-step within {1 - MIN_ONE_STEP_IOU_FRACTION:.0%} of 16-step: {'met' if within else 'MISSED'}; "
              f"1-step >= {MIN_ONE_STEP_GAIN_OVER_FM:.2f}x FM 1-step: {'met' if above else 'MISSED'}; "
              f"16-step >= {MIN_LATENCY_RATIO_16:.0f}x 1-step latency: {'met' if slower else 'MISSED'}")
    print(f"strip: {args.strip}; wall {total_s:.0f} s (setup {setup_s:.0f} s)")


if __name__ == "__main__":
    main()
