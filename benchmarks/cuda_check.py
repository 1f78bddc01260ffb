"""CUDA checks of the world model and the reward model, in one short run on a machine with a GPU (minutes).

Usage: python benchmarks/cuda_check.py [--device cuda] [--out cuda_check.json] [--quick] [--large-preset paper]

1. The tiny SF-WM trains from the same seed and latent shards on the CPU and on the device (two stages, fp32):
   the first step's loss agrees, and the device's loss falls.
2. The same run with bf16 autocast on the device: finite, falling loss.
3. The device-trained checkpoint loads on the CPU, and its rollout (same noise) agrees on both.
4. Several GPUs: ``torchrun --nproc_per_node=N`` on NCCL keeps the weights identical on every rank and only rank 0
   saves. With one GPU this is not run (NCCL takes one process per GPU) and is reported as such; on the CPU it runs
   2 gloo ranks.
5. AD-RM: the README's chain at tiny size (scenes, vocabulary, labels, autoencoder, candidate latents; the world
   model trained on the device), then the reward model from one seed on the CPU and on the device: the first step's
   loss agrees, the device's losses are finite, its checkpoint loads on the CPU.
6. The large preset (``paper`` by default) on the device under bf16 autocast: one flow-matching and one
   shortcut-forcing training step with AdamW (finite losses, peak memory), then the rollout latency per frame at 1,
   4 and 16 sampling steps as ratios measured in the run (paper: 0.03 s against 0.40 s, 13x). On fresh weights the
   shortcut step's loss is about 0: the adaLN-Zero output layers make student and teacher both predict ~0.

Checks 1-4 train on synthetic latents (``drifting_latents``: each clip drifts at its own speed); check 5 runs the
data pipeline on a few synthetic scenes. Prints one row per check and ends with ``cuda check: P passed, F failed,
S not run``; ``--out`` writes the rows as JSON; the exit status is 1 when a check failed. With ``--device cpu
--quick`` it runs on any machine in under a minute (the tests run it so).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.latents import FRAMES, HISTORY_FRAMES, LatentFrame, latent_writer, read_latent_clips
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, training_futures
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_reward_model import RewardTrainConfig, load_reward_model, train_reward_model
from dreamerad_models.train_world_model import (
    ShortcutObjective,
    WorldModelTrainConfig,
    load_world_model,
    noise_generator,
    train_world_model,
)
from dreamerad_models.world_model import PRESETS, WorldModel, tiny

REPO = Path(__file__).resolve().parents[1]

# Thresholds, fixed before the first GPU run.
#: |first-step loss on the device - on the CPU| / CPU loss (same weights, batches and noise; fp32, no TF32).
MAX_FIRST_LOSS_REL_DIFF = 1e-3
#: Largest |rollout latent on the device - on the CPU| (8 frames, same weights and noise, fp32).
MAX_ROLLOUT_ABS_DIFF = 1e-3
#: 16-step latency per frame must be at least this multiple of the 1-step latency (as bench_world_model.py).
MIN_LATENCY_RATIO_16 = 8.0


@dataclass(frozen=True)
class CheckConfig:
    """Sizes of one run: synthetic clips, tiny-model steps, the large preset's batch and latency repeats."""

    clips: int = 16
    flow_steps: int = 30
    shortcut_steps: int = 30
    batch_size: int = 8
    k_max: int = 16
    rollout_steps: int = 4
    large_preset: str = "paper"
    large_batch: int = 2
    latency_steps: tuple[int, ...] = (1, 4, 16)
    latency_repeats: int = 3
    scenes: int = 32  # the vocabulary's k-means needs >= 4 trajectories per entry
    vocabulary: int = 8
    autoencoder_steps: int = 40
    reward_steps: int = 20
    seed: int = 0


QUICK = CheckConfig(clips=6, flow_steps=24, shortcut_steps=4, batch_size=4, large_preset="tiny", latency_repeats=1,
                    scenes=16, vocabulary=4, autoencoder_steps=5, reward_steps=4)


@dataclass(frozen=True)
class Check:
    """One row of the report: ``status`` is "passed", "failed" or "not run"; ``values`` what was measured."""

    name: str
    status: str
    detail: str
    values: dict[str, Any]


def verdict(ok: bool) -> str:
    """"passed" / "failed"."""
    return "passed" if ok else "failed"


def drifting_latents(path: Path, clips: int, tokens: int, channels: int, seed: int) -> Path:
    """Latent shards of ``clips`` clips ``[12, L, C]``: frame f of clip k is 0.8 sin(f * speed_k + phase), with a
    seeded phase per clip and the speed as the action's dx."""
    rng = np.random.default_rng(seed)
    with latent_writer(path, {"latent_tokens": tokens, "latent_channels": channels}, 64) as writer:
        for k in range(clips):
            speed = 0.2 + 0.8 * k / max(clips - 1, 1)
            phase = rng.uniform(0.0, np.pi, (tokens, channels))
            for f in FRAMES:
                writer.write(LatentFrame(f"clip{k}", 0, f, np.array([speed, 0.0, 0.0]), 0.8 * np.sin(f * speed + phase)))
    return path


def all_finite(losses: tuple[float, ...]) -> bool:
    """Every loss finite."""
    return all(math.isfinite(v) for v in losses)


def falls(losses: tuple[float, ...]) -> bool:
    """Finite losses whose last quarter has a lower mean than the first quarter (one stage: the shortcut stage's
    self-consistency loss is of another scale)."""
    q = max(len(losses) // 4, 1)
    return all_finite(losses) and float(np.mean(losses[-q:])) < float(np.mean(losses[:q]))


def train_tiny(latents: Path, out: Path, cfg: CheckConfig, device: str, bf16: bool) -> tuple[float, ...]:
    """Train the tiny preset (K_max ``cfg.k_max``) on ``device``; returns the per-step losses."""
    train = WorldModelTrainConfig(flow_steps=cfg.flow_steps, shortcut_steps=cfg.shortcut_steps,
                                  batch_size=cfg.batch_size, bf16=bf16, device=device, seed=cfg.seed, threads=1)
    model_config = dataclasses.replace(tiny(), max_steps=cfg.k_max)
    return train_world_model(latents, out, "tiny", train, model_config).losses


def check_training(latents: Path, tmp: Path, cfg: CheckConfig, device: str) -> list[Check]:
    """Checks 1 and 2: CPU against device in fp32, and bf16 autocast on the device."""
    cpu = train_tiny(latents, tmp / "cpu.pt", cfg, "cpu", bf16=False)
    dev = train_tiny(latents, tmp / "device.pt", cfg, device, bf16=False)
    rel = abs(dev[0] - cpu[0]) / abs(cpu[0])
    drift = max(abs(a - b) / abs(b) for a, b in zip(dev, cpu))
    bf16 = train_tiny(latents, tmp / "bf16.pt", cfg, device, bf16=True)
    flow = cfg.flow_steps
    return [
        Check("tiny fp32: first-step loss, CPU vs device", verdict(rel <= MAX_FIRST_LOSS_REL_DIFF),
              f"relative difference {rel:.2e} (<= {MAX_FIRST_LOSS_REL_DIFF:.0e}); largest over the run {drift:.2e}",
              {"cpu_losses": cpu, "device_losses": dev, "first_rel_diff": rel, "max_rel_diff": drift}),
        Check("tiny fp32: loss falls on the device", verdict(falls(dev[:flow]) and all_finite(dev)),
              stage_detail(dev, flow), {"losses": dev}),
        Check("tiny bf16 autocast: finite, falling loss on the device", verdict(falls(bf16[:flow]) and all_finite(bf16)),
              stage_detail(bf16, flow), {"losses": bf16}),
    ]


def stage_detail(losses: tuple[float, ...], flow_steps: int) -> str:
    """One line: the flow-matching stage's first and last loss (the one that must fall), the shortcut stage's last."""
    return (f"flow matching {losses[0]:.4f} -> {losses[flow_steps - 1]:.4f} over {flow_steps} steps, then "
            f"{len(losses) - flow_steps} shortcut steps (last {losses[-1]:.4f}, finite)")


def check_rollout(latents: Path, tmp: Path, cfg: CheckConfig, device: str) -> Check:
    """Check 3: the device-trained checkpoint on the CPU and on the device, same history, actions and noise."""
    model, _ = load_world_model(tmp / "device.pt")
    clip = next(read_latent_clips(latents))
    history = torch.from_numpy(clip.latents[None, :HISTORY_FRAMES].astype(np.float32))
    actions = torch.from_numpy(clip.actions[None, :-1].astype(np.float32))
    on_cpu = model.rollout(history, actions, cfg.rollout_steps, torch.Generator().manual_seed(0))
    model = model.to(device)
    on_device = model.rollout(history.to(device), actions.to(device), cfg.rollout_steps,
                              torch.Generator().manual_seed(0)).cpu()
    diff = float((on_device - on_cpu).abs().max())
    return Check("checkpoint from the device: rollout on CPU vs device", verdict(diff <= MAX_ROLLOUT_ABS_DIFF),
                 f"{cfg.rollout_steps}-step rollout of 8 frames, largest latent difference {diff:.2e} "
                 f"(<= {MAX_ROLLOUT_ABS_DIFF:.0e})", {"max_abs_diff": diff})


_RANK_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import torch
    from dreamerad_models.distributed import init_from_env, shutdown
    from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model

    latents, out, dump, device = sys.argv[1:5]
    ctx = init_from_env(device)
    run = train_world_model(latents, out, "tiny", WorldModelTrainConfig(flow_steps=3, shortcut_steps=3, batch_size=4,
                                                                       device=device, threads=1), context=ctx)
    torch.save({k: v.cpu() for k, v in run.model.state_dict().items()}, f"{dump}/rank{ctx.rank}.pt")
    with open(f"{dump}/rank{ctx.rank}.json", "w") as f:
        json.dump({"world": ctx.world_size, "backend": str(torch.distributed.get_backend()) if ctx.enabled else "",
                   "saved": run.checkpoint is not None}, f)
    shutdown(ctx)
    """
)


def check_ddp(latents: Path, tmp: Path, device: str) -> Check:
    """Check 4: ``torchrun`` with one rank per GPU on NCCL (needs 2 or more GPUs); on the CPU, 2 gloo ranks."""
    ranks = torch.cuda.device_count() if device == "cuda" else 2
    backend = "nccl" if device == "cuda" else "gloo"
    name = f"torchrun on {backend}: identical weights on every rank"
    if ranks < 2:
        return Check(name, "not run", f"needs >= 2 GPUs (NCCL takes one process per GPU), this machine has {ranks}",
                     {"ranks": ranks})
    script = tmp / "rank.py"
    script.write_text(_RANK_SCRIPT)
    torchrun = Path(sys.executable).parent / "torchrun"
    command = [str(torchrun) if torchrun.exists() else "torchrun", "--standalone", f"--nproc_per_node={ranks}",
               str(script), str(latents), str(tmp / "ddp.pt"), str(tmp), device]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, env=env, cwd=tmp, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        return Check(name, "failed", f"torchrun exit status {done.returncode}: {done.stderr[-500:]}", {"ranks": ranks})
    reports = [json.loads((tmp / f"rank{r}.json").read_text()) for r in range(ranks)]
    weights = [torch.load(tmp / f"rank{r}.pt", weights_only=True) for r in range(ranks)]
    same = all(torch.equal(w[k], weights[0][k]) for w in weights[1:] for k in w)
    saved = [r["saved"] for r in reports]
    ok = same and saved == [True] + [False] * (ranks - 1) and [r["backend"] for r in reports] == [backend] * ranks
    return Check(name, verdict(ok), f"{ranks} ranks, backend {reports[0]['backend']}, identical weights {same}, "
                 f"saved by rank 0 only {saved[0] and not any(saved[1:])}", {"ranks": ranks, "reports": reports})


def check_reward_model(tmp: Path, cfg: CheckConfig, device: str) -> Check:
    """Check 5: the README's chain at tiny size (scenes, vocabulary, labels, autoencoder and candidate latents on
    the CPU, the world model on the device), then AD-RM from one seed on the CPU and on the device (its frozen
    world model imagines on the training device)."""
    scenes, labels, latents = tmp / "rm_scenes", tmp / "rm_labels", tmp / "rm_latents"
    synth(cfg.scenes, cfg.seed, "train", scenes, shard_size=64, progress=False)
    vocabulary = build_vocabulary(training_futures(scenes), KMeansConfig(k=cfg.vocabulary, seed=cfg.seed))
    run_labels(scenes, vocabulary, labels, config=LabelConfig(filter=FilterConfig(k=cfg.vocabulary)), workers=0)
    train_autoencoder(scenes, tmp / "ae.pt", "tiny", AutoencoderTrainConfig(steps=cfg.autoencoder_steps, batch_size=8,
                                                                           seed=cfg.seed, threads=1))
    encode_latents(scenes, tmp / "ae.pt", latents, vocabulary=vocabulary, labels_dir=labels)
    train_world_model(latents, tmp / "rm_wm.pt", "tiny", WorldModelTrainConfig(
        flow_steps=cfg.flow_steps, shortcut_steps=cfg.shortcut_steps, batch_size=cfg.batch_size, device=device,
        seed=cfg.seed, threads=1))
    runs = {}
    for where in ("cpu", device):
        config = RewardTrainConfig(steps=cfg.reward_steps, batch_size=8, seed=cfg.seed, threads=1, device=where)
        runs[where] = train_reward_model(labels, latents, tmp / "rm_wm.pt", tmp / f"rm_{where}.pt", "tiny", config)
    cpu, dev = runs["cpu"].losses, runs[device].losses
    rel = abs(dev[0] - cpu[0]) / abs(cpu[0])
    model, record = load_reward_model(runs[device].checkpoint)  # on the CPU
    loads = next(model.parameters()).device.type == "cpu" and record["steps"] == cfg.reward_steps
    ok = rel <= MAX_FIRST_LOSS_REL_DIFF and all_finite(dev) and loads
    return Check("AD-RM from shards: first-step loss, CPU vs device", verdict(ok),
                 f"{runs[device].clips} candidate clips of {cfg.scenes} scenes; relative difference {rel:.2e} (<= "
                 f"{MAX_FIRST_LOSS_REL_DIFF:.0e}); device losses {dev[0]:.4f} -> {dev[-1]:.4f} over {len(dev)} steps, "
                 f"finite; its checkpoint loads on the CPU: {loads}",
                 {"cpu_losses": cpu, "device_losses": dev, "first_rel_diff": rel, "clips": runs[device].clips})


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (no-op on the CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def check_large(cfg: CheckConfig, device_name: str) -> list[Check]:
    """Check 6: the large preset built on the device, two bf16-autocast AdamW steps, then sampling latency."""
    device = torch.device(device_name)
    config = dataclasses.replace(PRESETS[cfg.large_preset](), max_steps=max(cfg.latency_steps))
    torch.manual_seed(cfg.seed)
    with device:
        model = WorldModel(config)
    params = sum(p.numel() for p in model.parameters())
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    gen = torch.Generator().manual_seed(cfg.seed)
    shape = (cfg.large_batch, config.history_frames, config.latent_tokens, config.latent_channels)
    history = torch.randn(shape, generator=gen).to(device)
    actions = torch.randn((cfg.large_batch, config.history_frames, config.action_dim), generator=gen).to(device)
    target = torch.randn(shape[:1] + shape[2:], generator=gen).to(device)
    objective = ShortcutObjective(model)
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-5, weight_decay=5e-2)
    noise = noise_generator(cfg.seed, 0)
    losses, step_s = [], []
    for fraction in (0.0, 1.0):  # one flow-matching step, one shortcut-forcing step (teacher half-steps)
        synchronize(device)
        t0 = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.bfloat16):
            loss = objective(history, actions, target, fraction, noise)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        synchronize(device)
        step_s.append(time.perf_counter() - t0)
        losses.append(float(loss.item()))
    peak_gb = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else None
    peak = "n/a on the CPU" if peak_gb is None else f"{peak_gb:.1f} GiB"
    detail = (f"{params:,} parameters, batch {cfg.large_batch}; losses {losses[0]:.3f} (flow) / {losses[1]:.3f} "
              f"(shortcut); {step_s[0]:.2f} / {step_s[1]:.2f} s per step; peak memory {peak}")
    train_row = Check(f"{cfg.large_preset} preset: bf16 training steps on the device", verdict(all_finite(tuple(losses))),
                      detail, {"parameters": params, "losses": losses, "step_s": step_s, "peak_memory_gib": peak_gb})
    del optimiser, objective
    model.eval()
    hist1, acts1 = history[:1], torch.randn((1, config.history_frames + config.rollout_frames - 1,
                                             config.action_dim), generator=gen).to(device)
    best = {s: float("inf") for s in cfg.latency_steps}
    with torch.autocast(device.type, dtype=torch.bfloat16):
        for s in cfg.latency_steps:
            model.rollout(hist1, acts1, steps=s)  # warm-up
        for _ in range(cfg.latency_repeats):
            for s in cfg.latency_steps:
                synchronize(device)
                t0 = time.perf_counter()
                model.rollout(hist1, acts1, steps=s)
                synchronize(device)
                best[s] = min(best[s], time.perf_counter() - t0)
    per_frame_ms = {s: 1e3 * t / config.rollout_frames for s, t in best.items()}
    ratios = {s: per_frame_ms[s] / per_frame_ms[cfg.latency_steps[0]] for s in cfg.latency_steps}
    last = cfg.latency_steps[-1]
    latency_row = Check(f"{cfg.large_preset} preset: sampling latency per frame (bf16, batch 1)",
                        verdict(ratios[last] >= MIN_LATENCY_RATIO_16),
                        " / ".join(f"{per_frame_ms[s]:.1f}" for s in cfg.latency_steps)
                        + f" ms at {' / '.join(map(str, cfg.latency_steps))} steps; {last} / 1 steps = "
                          f"{ratios[last]:.1f}x (>= {MIN_LATENCY_RATIO_16:.0f}x; paper 13x)",
                        {"ms_per_frame": per_frame_ms, "ratios": ratios})
    return [train_row, latency_row]


def environment(device: str) -> Check:
    """The first row: versions and the device; failed when a CUDA device was asked for and none is there."""
    available = torch.cuda.is_available()
    name = torch.cuda.get_device_name(0) if available else "none"
    ok = device == "cpu" or available
    return Check("environment", verdict(ok), f"torch {torch.__version__}, CUDA {torch.version.cuda}, GPU {name}, "
                 f"{torch.cuda.device_count()} GPU(s); checks on {device}",
                 {"torch": torch.__version__, "cuda": torch.version.cuda, "gpu": name,
                  "gpus": torch.cuda.device_count(), "device": device})


def guarded(name: str, check: Callable[[], Check | list[Check]]) -> list[Check]:
    """The rows of ``check()``, or one failed row ``name`` carrying the exception when it raised (an out-of-memory
    error in one check still leaves the others' rows)."""
    try:
        rows = check()
    except Exception as error:  # noqa: BLE001 - reported as the check's result, never swallowed
        return [Check(name, "failed", f"raised {type(error).__name__}: {error}"[:800], {"error": repr(error)[:2000]})]
    return rows if isinstance(rows, list) else [rows]


def report(row: Check) -> Check:
    """Print one row as soon as it is known (a run cut short still shows the rows before)."""
    print(f"[{row.status:>7}] {row.name}: {row.detail}", flush=True)
    return row


def run_checks(cfg: CheckConfig, device: str) -> list[Check]:
    """Every check in order, each row printed when it is known; after a failed environment row nothing else runs."""
    rows = [report(environment(device))]
    if rows[0].status != "passed":
        return rows
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        base = tiny()
        latents = drifting_latents(tmp / "latents", cfg.clips, base.latent_tokens, base.latent_channels, cfg.seed)
        # The labels name a check's row when it raises (its own rows carry their own names).
        checks = [
            ("checks 1-2: tiny SF-WM training", lambda: check_training(latents, tmp, cfg, device)),
            ("check 3: checkpoint rollout", lambda: check_rollout(latents, tmp, cfg, device)),
            ("check 4: torchrun", lambda: check_ddp(latents, tmp, device)),
            ("check 5: AD-RM from shards", lambda: check_reward_model(tmp, cfg, device)),
            (f"check 6: {cfg.large_preset} preset", lambda: check_large(cfg, device)),
        ]
        for name, check in checks:
            rows += [report(row) for row in guarded(name, check)]
    return rows


def summary(rows: list[Check]) -> str:
    """The last line: counts per status."""
    count = {s: sum(r.status == s for r in rows) for s in ("passed", "failed", "not run")}
    return f"cuda check: {count['passed']} passed, {count['failed']} failed, {count['not run']} not run"


def main(argv: list[str] | None = None) -> list[Check]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", choices=["cuda", "cpu"], default="cuda")
    parser.add_argument("--quick", action="store_true", help="Tiny sizes (the large check uses the tiny preset).")
    parser.add_argument("--large-preset", choices=sorted(PRESETS), default=None,
                        help=f"Preset of check 6, default {CheckConfig.large_preset} ({QUICK.large_preset} with --quick).")
    parser.add_argument("--out", type=Path, default=None, help="Write the rows as JSON here.")
    args = parser.parse_args(argv)
    cfg = QUICK if args.quick else CheckConfig()
    if args.large_preset is not None:
        cfg = dataclasses.replace(cfg, large_preset=args.large_preset)
    started = time.perf_counter()
    rows = run_checks(cfg, args.device)
    line = summary(rows)
    print(f"{line} ({time.perf_counter() - started:.0f} s)")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": line, "config": dataclasses.asdict(cfg),
                                        "checks": [dataclasses.asdict(r) for r in rows]}, indent=1, default=str))
    return rows


if __name__ == "__main__":
    sys.exit(1 if any(row.status == "failed" for row in main()) else 0)
