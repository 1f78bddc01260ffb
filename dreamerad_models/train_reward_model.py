"""Train and evaluate the Autoregressive Dense Reward Model (AD-RM) on label shards and candidate latent clips.

Reads top to bottom: check that labels, latents and the world model agree (vocabulary hash, latent shape, preset);
pair every candidate clip (trajectory_id = 1 + vocabulary index) with its label row by (token, vocabulary index);
imagine frames 1 .. 8 with the frozen world model (or take them from a rollout cache, ``imagination.cache_rollouts``);
fit AD-RM with AdamW on the weighted soft-target BCE; save a checkpoint carrying the model and training configs,
the vocabulary hash and the world model's identity. ``evaluate_reward_model`` scores a checkpoint on held-out
shards per (dimension, horizon): AUC, accuracy and ECE (``reward_metrics``).

Loss (DreamerAD, "Reward Model Training"): ``sum_k w_k gamma(t) BCEWithLogits(logit_t,k, r_t,k)`` summed over the
eight dimensions and averaged over steps and clips; labels are soft (NC / DDC 0.5, continuous EP).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.labels.schema import METRIC_COLUMNS
from dreamerad_data.latents import HISTORY_FRAMES, LatentClip, read_latent_clips
from dreamerad_data.shards import read_manifest
from dreamerad_models.checkpoint import load_model, optimiser_step, save_checkpoint
from dreamerad_models.imagination import (
    ROLLOUT_SOURCE,
    FrozenWorldModel,
    RolloutConfig,
    clip_poses,
    imagine_clips,
    load_frozen_world_model,
)
from dreamerad_models.grpo import ORACLE_EPS, aggregate_rewards, fuse_rewards
from dreamerad_models.reward_metrics import RewardMetrics, RewardMetricsConfig, reward_metrics, within_group_spearman
from dreamerad_models.reward_model import PRESETS, REWARD_STEPS, RewardModel, config_from_dict, config_to_dict

#: Label horizons AD-RM predicts, one per step t = 1 .. 8 [s].
HORIZONS_S: tuple[float, ...] = tuple(0.5 * (h + 1) for h in range(REWARD_STEPS))


class RewardDataError(ValueError):
    """Labels, latents and world model do not fit together (message names the flag, token or field)."""


@dataclass(frozen=True)
class RewardTrainConfig:
    """Optimiser and loss settings. The paper trains 12 epochs with batch 320 and lr 3e-4 (AdamW); the CPU default
    batch is small. The run lasts ``steps`` optimiser steps when given, otherwise ``epochs`` passes over the clips
    (ceil(epochs * clips / batch_size) steps). ``dimension_weights`` w_k (METRIC_COLUMNS order) and
    ``step_weights`` gamma(t) (t = 1 .. 8) are 1: the paper names them without values, so every dimension and
    horizon counts alike."""

    steps: int | None = None
    epochs: float = 12.0  # the paper's
    batch_size: int = 32
    learning_rate: float = 3e-4
    weight_decay: float = 1e-2  # torch's AdamW default; the paper gives none
    dimension_weights: tuple[float, ...] = (1.0,) * len(METRIC_COLUMNS)
    step_weights: tuple[float, ...] = (1.0,) * REWARD_STEPS
    rollout_steps: int = 1  # world-model Euler steps per imagined frame (one-step inference)
    rollout_batch_size: int = 64
    seed: int = 0
    threads: int = 2
    device: str = "auto"  # "auto": CUDA when available, else CPU

    def validate(self) -> None:
        """Positive sizes and weight tuples of length 8 (ValueError naming the field otherwise)."""
        for name in ("batch_size", "rollout_batch_size", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"RewardTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"RewardTrainConfig.steps must be >= 1 (or None: use epochs), got {self.steps}")
        if not (np.isfinite(self.epochs) and self.epochs > 0):
            raise ValueError(f"RewardTrainConfig.epochs must be > 0, got {self.epochs}")
        if not self.learning_rate > 0:
            raise ValueError(f"RewardTrainConfig.learning_rate must be > 0, got {self.learning_rate}")
        for name, size in (("dimension_weights", len(METRIC_COLUMNS)), ("step_weights", REWARD_STEPS)):
            values = getattr(self, name)
            if len(values) != size or any(not np.isfinite(v) or v < 0 for v in values):
                raise ValueError(f"RewardTrainConfig.{name} needs {size} finite values >= 0, got {values}")

    def resolve_device(self) -> torch.device:
        """The training device: ``device``, with "auto" meaning CUDA when available."""
        if self.device == "auto":
            return torch.device("cuda" if torch.cuda.is_available() else "cpu")
        try:
            return torch.device(self.device)
        except RuntimeError:
            raise ValueError(f"RewardTrainConfig.device: unknown device {self.device!r} (auto, cpu, cuda, cuda:N)") from None

    def total_steps(self, clips: int) -> int:
        """Optimiser steps of a run on ``clips`` clips: ``steps``, or ceil(epochs * clips / batch_size)."""
        return self.steps if self.steps is not None else max(1, math.ceil(self.epochs * clips / self.batch_size))

    def rollout(self) -> RolloutConfig:
        """The imagination settings of this run (noise seeded by ``seed``)."""
        return RolloutConfig(steps=self.rollout_steps, seed=self.seed, batch_size=self.rollout_batch_size)


@dataclass(frozen=True)
class RewardData:
    """Paired training data: ``history [N, 4, L, C]``, ``imagined [N, 8, L, C]``, ``poses [N, 8, 3]`` float32,
    soft ``labels [N, 8, 8]`` (step, METRIC_COLUMNS), ``tokens`` and ``vocabulary_index`` per clip."""

    history: torch.Tensor
    imagined: torch.Tensor
    poses: torch.Tensor
    labels: torch.Tensor
    tokens: tuple[str, ...]
    vocabulary_index: tuple[int, ...]
    vocabulary: dict[str, Any]


@dataclass(frozen=True)
class RewardModelRun:
    """What a training run produced: checkpoint, loss per step, clips trained on, the vocabulary hash."""

    checkpoint: Path
    losses: tuple[float, ...]
    clips: int
    vocabulary_hash: str


@dataclass(frozen=True)
class RewardEvaluation:
    """Held-out metrics of a checkpoint: RewardMetrics with ``[8 dims, 8 horizons]`` arrays, and ``ranking``: the
    mean within-scene Spearman correlation of the fused GRPO reward r_final (``grpo``'s default RewardConfig) from
    AD-RM against r_final from the true labels, over ``ranked_scenes`` scenes — what GRPO's group advantages use."""

    metrics: RewardMetrics
    checkpoint: Path
    ranking: float
    ranked_scenes: int


def reward_loss(
    logits: torch.Tensor, labels: torch.Tensor, dimension_weights: torch.Tensor, step_weights: torch.Tensor
) -> torch.Tensor:
    """``logits, labels [B, T, K]``, w ``[K]``, gamma ``[T]`` -> mean over B and T of sum_k w_k gamma_t BCE."""
    bce = F.binary_cross_entropy_with_logits(logits, labels, reduction="none")
    return (bce * dimension_weights[None, None, :] * step_weights[None, :, None]).sum(-1).mean()


def latent_vocabulary(latents_dir: str | Path) -> tuple[dict[str, Any], tuple[int, int]]:
    """Latent manifest config and (L, C); RewardDataError when it records no candidate vocabulary."""
    config = read_manifest(latents_dir).config
    if not config.get("vocabulary"):
        raise RewardDataError(f"--latents {latents_dir}: manifest config records no 'vocabulary' (no candidate clips; "
                              f"encode latents with the label candidates)")
    return config, (int(config["latent_tokens"]), int(config["latent_channels"]))


def label_rows(labels_dir: str | Path) -> tuple[dict[str, Any], dict[str, dict[int, np.ndarray]]]:
    """Label manifest vocabulary and, per token, vocabulary index -> ``sub_scores [8, 8]`` of its valid candidates;
    RewardDataError when the labels hold other horizons than 0.5 .. 4 s."""
    config = open_label_shards(labels_dir).config
    horizons = tuple(float(h) for h in config.get("labels", {}).get("horizons_s", ()))
    if horizons != HORIZONS_S:
        raise RewardDataError(f"--labels {labels_dir}: horizons_s {list(horizons)}, AD-RM needs {list(HORIZONS_S)}")
    rows: dict[str, dict[int, np.ndarray]] = {}
    for scene in LabelReader(labels_dir, shuffle=False):
        valid = scene["valid"]
        rows[scene["token"]] = dict(zip(scene["candidate_index"][valid].tolist(), scene["sub_scores"][valid]))
    return config["vocabulary"], rows


def pair_labels(clips: list[LatentClip], rows: dict[str, dict[int, np.ndarray]], labels_dir: str | Path) -> np.ndarray:
    """Candidate clips -> their labels ``[N, 8, 8]``; RewardDataError naming a token without labels or a
    vocabulary index that is not among the token's valid candidates."""
    out = []
    for clip in clips:
        if clip.token not in rows:
            raise RewardDataError(f"token {clip.token!r}: candidate clips in --latents but no label row in {labels_dir}")
        index = clip.trajectory_id - 1
        if index not in rows[clip.token]:
            raise RewardDataError(f"token {clip.token!r}: trajectory_id {clip.trajectory_id} (vocabulary index {index}) "
                                  f"is not a valid label candidate of this scene in {labels_dir}")
        out.append(rows[clip.token][index])
    return np.stack(out).astype(np.float32)


def load_reward_data(
    labels_dir: str | Path, latents_dir: str | Path, frozen: FrozenWorldModel, rollout: RolloutConfig
) -> RewardData:
    """Check vocabularies, pair candidate clips with labels, imagine (or read cached) frames 1 .. 8."""
    latent_config, _ = latent_vocabulary(latents_dir)
    vocabulary, rows = label_rows(labels_dir)
    if latent_config["vocabulary"].get("hash") != vocabulary.get("hash"):
        raise RewardDataError(f"--labels {labels_dir} index vocabulary {vocabulary.get('hash')}, --latents "
                              f"{latents_dir} vocabulary {latent_config['vocabulary'].get('hash')}: not the same")
    clips = [c for c in read_latent_clips(latents_dir) if c.trajectory_id >= 1]
    if not clips:
        raise RewardDataError(f"--latents {latents_dir}: no candidate clips (trajectory_id >= 1)")
    labels = pair_labels(clips, rows, labels_dir)
    latents = torch.from_numpy(np.stack([c.latents for c in clips]).astype(np.float32))
    if latent_config.get("source") == ROLLOUT_SOURCE:
        cached = latent_config.get("world_model", {}).get("sha256")
        if cached != frozen.sha256:
            raise RewardDataError(f"--latents {latents_dir} were imagined by world model {cached}, --world-model is "
                                  f"{frozen.sha256}")
        imagined = latents[:, HISTORY_FRAMES:]
    else:
        imagined = imagine_clips(frozen.model, clips, rollout.steps, rollout.seed, rollout.batch_size)
    return RewardData(
        history=latents[:, :HISTORY_FRAMES], imagined=imagined, poses=clip_poses(clips),
        labels=torch.from_numpy(labels), tokens=tuple(c.token for c in clips),
        vocabulary_index=tuple(c.trajectory_id - 1 for c in clips), vocabulary=vocabulary,
    )


def train_reward_model(
    labels_dir: str | Path, latents_dir: str | Path, world_model_ckpt: str | Path, out: str | Path,
    preset: str = "tiny", config: RewardTrainConfig = RewardTrainConfig(), progress: bool = False,
) -> RewardModelRun:
    """Train the ``preset`` AD-RM on candidate clips of ``latents_dir`` paired with ``labels_dir``; save ``out``."""
    from tqdm import tqdm

    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    config.validate()
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    generator = torch.Generator().manual_seed(config.seed)
    device = config.resolve_device()
    # 1. World model (frozen) of the same preset and latent shape as the shards.
    _, latent_shape = latent_vocabulary(latents_dir)
    frozen = load_frozen_world_model(world_model_ckpt, latent_shape, preset)
    frozen.model.to(device)
    # 2. Data: candidate clips with their labels and imagined futures.
    data = load_reward_data(labels_dir, latents_dir, frozen, config.rollout())
    # 3. Model and optimiser.
    model_config = PRESETS[preset]()
    model = RewardModel(model_config).to(device)
    optimiser = torch.optim.AdamW(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    w = torch.tensor(config.dimension_weights, dtype=torch.float32, device=device)
    gamma = torch.tensor(config.step_weights, dtype=torch.float32, device=device)
    # 4. Loop: random clips, all eight steps at once (the model masks frames after t), weighted BCE.
    losses = []
    steps = config.total_steps(data.labels.shape[0])
    bar = tqdm(range(steps), desc="reward-model", unit="step", disable=not progress, mininterval=0.5)
    for _ in bar:
        i = torch.randint(data.labels.shape[0], (config.batch_size,), generator=generator)
        logits = model(data.history[i].to(device), data.imagined[i].to(device), data.poses[i].to(device))
        losses.append(optimiser_step(optimiser, reward_loss(logits, data.labels[i].to(device), w, gamma)))
        bar.set_postfix(loss=f"{losses[-1]:.4f}", refresh=False)
    bar.close()
    # 5. Checkpoint with both configs, the vocabulary and the world model it was trained with.
    train_record = {**asdict(config), "preset": preset, "vocabulary": data.vocabulary,
                    "world_model": frozen.identity(), "clips": len(data.tokens), "optimiser_steps": steps}
    path = save_checkpoint(out, model.cpu(), config_to_dict(model_config), train_record)
    return RewardModelRun(checkpoint=path, losses=tuple(losses), clips=len(data.tokens),
                          vocabulary_hash=str(data.vocabulary.get("hash")))


def load_reward_model(path: str | Path) -> tuple[RewardModel, dict[str, Any]]:
    """Checkpoint -> (model in eval mode, its train record: config fields, preset, vocabulary, world_model)."""
    return load_model(path, lambda config: RewardModel(config_from_dict(config)))


@torch.no_grad()
def predict_probabilities(model: RewardModel, data: RewardData, batch_size: int = 256) -> torch.Tensor:
    """sigmoid(AD-RM logits) ``[N, 8, 8]`` (CPU) of every clip of ``data``, computed on the model's device."""
    device = next(model.parameters()).device
    out = []
    for s in range(0, data.labels.shape[0], batch_size):
        part = (data.history[s : s + batch_size], data.imagined[s : s + batch_size], data.poses[s : s + batch_size])
        out.append(torch.sigmoid(model(*(x.to(device) for x in part))).cpu())
    return torch.cat(out)


def evaluate_reward_model(
    checkpoint: str | Path, labels_dir: str | Path, latents_dir: str | Path, world_model_ckpt: str | Path,
    metrics_config: RewardMetricsConfig = RewardMetricsConfig(),
) -> RewardEvaluation:
    """Score a checkpoint on held-out shards: per (dimension, horizon) AUC, accuracy, ECE (``reward_metrics``)."""
    model, record = load_reward_model(checkpoint)
    # 1. The world model the reward model was trained with, and the same vocabulary.
    _, latent_shape = latent_vocabulary(latents_dir)
    frozen = load_frozen_world_model(world_model_ckpt, latent_shape, record["preset"])
    if frozen.sha256 != record["world_model"]["sha256"]:
        raise RewardDataError(f"--world-model {world_model_ckpt} ({frozen.sha256}) is not the world model "
                              f"{checkpoint} was trained with ({record['world_model']['sha256']})")
    rollout = RolloutConfig(steps=record["rollout_steps"], seed=record["seed"], batch_size=record["rollout_batch_size"])
    data = load_reward_data(labels_dir, latents_dir, frozen, rollout)
    if data.vocabulary.get("hash") != record["vocabulary"].get("hash"):
        raise RewardDataError(f"--eval-labels {labels_dir} index vocabulary {data.vocabulary.get('hash')}, the reward "
                              f"model was trained on vocabulary {record['vocabulary'].get('hash')}")
    # 2. Predictions and metrics.
    probabilities = predict_probabilities(model, data)
    ranking, ranked = within_group_spearman(fused_reward(probabilities), fused_reward(data.labels),
                                            np.asarray(data.tokens))
    return RewardEvaluation(metrics=reward_metrics(probabilities.numpy(), data.labels.numpy(), metrics_config),
                            checkpoint=Path(checkpoint), ranking=ranking, ranked_scenes=ranked)


def fused_reward(probabilities: torch.Tensor, eps: float = ORACLE_EPS) -> np.ndarray:
    """Per-step probabilities ``[N, 8 steps, 8 dims]`` (clamped to [eps, 1 - eps]) -> GRPO's r_final ``[N]``."""
    p = probabilities.double().clamp(eps, 1 - eps)
    return aggregate_rewards(fuse_rewards(torch.log(p) - torch.log1p(-p))).numpy()


def format_table(metrics: RewardMetrics) -> str:
    """AUC, accuracy and ECE as three blocks of rows (dimensions) x columns (horizons 0.5 .. 4 s); '-' where the
    AUC is undefined (one class only)."""
    header = "metric " + " ".join(f"{h:>5.1f}s" for h in HORIZONS_S)
    lines = [f"AD-RM on {metrics.count} clips (labels >= 0.5 are positives)"]
    for title, values in (("AUC", metrics.auc), ("accuracy", metrics.accuracy), ("ECE", metrics.ece)):
        lines += [f"{title}", header]
        for name, row in zip(METRIC_COLUMNS, values):
            lines.append(f"{name:<6} " + " ".join("     -" if np.isnan(v) else f"{v:6.3f}" for v in row))
    return "\n".join(lines)
