"""GRPO in imagination (DreamerAD, "Reinforcement Learning with Vocabulary Sampling"), starting from the SFT policy.

Reads top to bottom: check that the SFT policy, the vocabulary, the label and latent shards and the world model
belong together; per scene the candidate vocabulary (the valid label candidates that have a candidate clip in the
latent shards: the paper's spatially constrained vocabulary; all valid label candidates for human-only shards);
then each iteration

1. snapshots the policy (``tau_old``, the old policy of the ratio) on B sampled scenes,
2. samples a group of G trajectories per scene: g1 by softmax(-d) and g2 nearest in Mahalanobis distance to
   ``tau_old`` over the scene's candidates (or Gaussian perturbation of ``tau_old``, the WorldRFT-style ablation),
3. asks the reward source for step logits ``[B, G, 8, 8]``: AD-RM on the frozen world model's imagined rollouts, or
   the true labels (oracle), fused into r_total^t, aggregated into r_final and normalised per group,
4. takes ``updates_per_iteration`` AdamW steps on L_actor + w_bc L_bc + w_kl L_kl,

and saves a checkpoint in the SFT format (``stage = "grpo"``). Rewards never come from the scorer.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.latents.candidates import vocabulary_entry
from dreamerad_data.vocab import load_vocabulary
from dreamerad_models.checkpoint import optimiser_step
from dreamerad_models.grpo import (
    ORACLE_EPS,
    LossConfig,
    RewardConfig,
    SamplingConfig,
    aggregate_rewards,
    bc_loss,
    clipped_actor_loss,
    fuse_rewards,
    gaussian_sample,
    group_advantages,
    kl_loss,
    log_prob,
    mahalanobis,
    sigma_table,
    vocabulary_sample,
)
from dreamerad_models.imagination import FrozenWorldModel, load_frozen_world_model, reward_logits
from dreamerad_models.reward_model import RewardModel
from dreamerad_models.train_reward_model import load_reward_model
from dreamerad_models.train_policy import (
    PolicyData,
    check_latent_shape,
    check_vocabulary_entry,
    load_policy,
    load_policy_data,
    save_policy,
)
from dreamerad_models.world_model import WorldModel

#: Exploration modes: the paper's vocabulary sampling, or WorldRFT-style Gaussian perturbation.
EXPLORATIONS: tuple[str, ...] = ("vocabulary", "gaussian")


@dataclass(frozen=True)
class GrpoConfig:
    """GRPO settings: iterations, scenes per iteration (B), AdamW steps per sampled group, exploration mode, the
    sampling, reward and loss configs (``dreamerad_models.grpo``), world-model Euler steps per imagined frame."""

    iterations: int = 200
    scenes_per_iteration: int = 32
    updates_per_iteration: int = 2
    learning_rate: float = 1e-4
    weight_decay: float = 0.0
    exploration: str = "vocabulary"
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    rollout_steps: int = 1
    seed: int = 0
    threads: int = 1

    def validate(self) -> None:
        """ValueError naming the field (or flag) that is out of range."""
        if self.exploration not in EXPLORATIONS:
            raise ValueError(f"--exploration must be one of {', '.join(EXPLORATIONS)}, got {self.exploration!r}")
        for name in ("iterations", "scenes_per_iteration", "updates_per_iteration", "rollout_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"GrpoConfig.{name} must be >= 1, got {getattr(self, name)}")
        self.sampling.validate()


@dataclass(frozen=True)
class CandidateBatch:
    """One iteration's groups: ``tokens`` [B], ``history [B, 4, L, C]``, ``ego [B, 3, 3]``, sampled ``poses
    [B, G, 8, 3]`` and their ``vocab_index [B, G]`` (-1 for trajectories that are no vocabulary entry)."""

    tokens: tuple[str, ...]
    history: torch.Tensor
    ego: torch.Tensor
    poses: torch.Tensor
    vocab_index: torch.Tensor


class RewardSource(Protocol):
    """Where rewards come from: ``logits(batch) -> [B, G, 8 steps, 8 dims]`` in REWARD_DIMS order."""

    name: str

    def logits(self, batch: CandidateBatch) -> torch.Tensor: ...


class ModelRewards:
    """AD-RM on the frozen world model's imagined rollouts (``imagination.reward_logits``), one rollout per
    vocabulary candidate and scene, cached (the models are frozen); Gaussian samples are imagined every time."""

    name = "ad-rm"

    def __init__(self, reward_model: RewardModel, world_model: WorldModel, steps: int = 1, seed: int = 0) -> None:
        self.reward_model = reward_model.eval().requires_grad_(False)
        self.world_model = world_model
        self.steps = steps
        self.generator = torch.Generator().manual_seed(seed)
        self.cache: dict[tuple[str, int], torch.Tensor] = {}

    def logits(self, batch: CandidateBatch) -> torch.Tensor:
        b, g = batch.vocab_index.shape
        out = torch.empty(b, g, 8, 8)
        todo = [(i, j) for i in range(b) for j in range(g)
                if int(batch.vocab_index[i, j]) < 0 or (batch.tokens[i], int(batch.vocab_index[i, j])) not in self.cache]
        if todo:
            rows = torch.tensor([i for i, _ in todo])
            poses = torch.stack([batch.poses[i, j] for i, j in todo])[:, None]
            fresh = reward_logits(self.reward_model, self.world_model, batch.history[rows], batch.ego[rows], poses,
                                  self.steps, self.generator)[:, 0]
            for (i, j), value in zip(todo, fresh):
                out[i, j] = value
                if int(batch.vocab_index[i, j]) >= 0:
                    self.cache[(batch.tokens[i], int(batch.vocab_index[i, j]))] = value
        for i in range(b):
            for j in range(g):
                key = (batch.tokens[i], int(batch.vocab_index[i, j]))
                if key[1] >= 0 and key in self.cache:
                    out[i, j] = self.cache[key]
        return out


class OracleRewards:
    """The true multi-horizon labels as rewards: ``labels`` token -> vocabulary index -> sub-scores ``[8 horizons,
    8 dims]`` in [0, 1], returned as logit(clamp(p, eps, 1 - eps)) so the same fusion applies."""

    name = "oracle"

    def __init__(self, labels: dict[str, dict[int, np.ndarray]]) -> None:
        self.labels = labels

    def logits(self, batch: CandidateBatch) -> torch.Tensor:
        b, g = batch.vocab_index.shape
        out = np.empty((b, g, 8, 8))
        for i, token in enumerate(batch.tokens):
            for j in range(g):
                index = int(batch.vocab_index[i, j])
                if index < 0:
                    raise ValueError("oracle rewards exist for vocabulary candidates only (use --exploration vocabulary)")
                out[i, j] = self.labels[token][index]
        p = np.clip(out, ORACLE_EPS, 1 - ORACLE_EPS)
        return torch.from_numpy(np.log(p) - np.log1p(-p)).float()


@dataclass(frozen=True)
class SceneCandidates:
    """Per training scene (``tokens`` order): vocabulary indices ``[K_i]`` and poses ``[K_i, 8, 3]``, plus the label
    sub-scores per candidate (token -> index -> ``[8, 8]``) for the oracle; ``skipped`` scenes had K < G."""

    tokens: tuple[str, ...]
    indices: tuple[np.ndarray, ...]
    poses: tuple[torch.Tensor, ...]
    labels: dict[str, dict[int, np.ndarray]]
    skipped: tuple[str, ...]


@dataclass(frozen=True)
class GrpoRun:
    """What a GRPO run produced: checkpoint, per-iteration mean r_final of the sampled groups, the loss of every
    update, scenes trained on and scenes skipped (fewer than G candidates)."""

    checkpoint: Path
    rewards: tuple[float, ...]
    losses: tuple[float, ...]
    scenes: int
    skipped: tuple[str, ...]


def load_reward_source(path: str | Path, frozen: FrozenWorldModel, vocabulary: dict[str, Any], steps: int,
                       seed: int) -> ModelRewards:
    """AD-RM checkpoint -> ModelRewards; ValueError naming --reward-model when it was trained with another world
    model or vocabulary."""
    model, record = load_reward_model(path)
    trained_with = (record.get("world_model") or {}).get("sha256")
    if trained_with is not None and trained_with != frozen.sha256:
        raise ValueError(f"--reward-model {path} was trained on world model {trained_with}, --world-model is "
                         f"{frozen.sha256}")
    check_vocabulary_entry(record.get("vocabulary"), vocabulary, f"--reward-model {path}")
    return ModelRewards(model, frozen.model, steps, seed)


def scene_candidates(
    labels_dir: str | Path, vocabulary: np.ndarray, data: PolicyData, group_size: int
) -> SceneCandidates:
    """Each labelled scene's candidate vocabulary (valid label candidates with a clip in the latent shards, or all
    valid ones for human-only shards); scenes with fewer than ``group_size`` are skipped."""
    tokens, indices, poses, skipped = [], [], [], []
    labels: dict[str, dict[int, np.ndarray]] = {}
    for sample in LabelReader(labels_dir, shuffle=False):
        token = sample["token"]
        data.index([token])  # every labelled scene needs its human clip
        valid = np.asarray(sample["valid"], dtype=bool)
        index = np.asarray(sample["candidate_index"], dtype=np.int64)[valid]
        scores = np.asarray(sample["sub_scores"], dtype=np.float64)[valid]
        if scores.shape[1:] != (8, 8):
            raise ValueError(f"--labels {labels_dir}: scene {token} has sub_scores {list(scores.shape[1:])}, GRPO "
                             "needs [8 horizons (0.5 .. 4 s), 8 metrics]")
        if data.candidates:
            keep = np.isin(index, data.candidates.get(token, np.zeros(0, np.int64)))
            index, scores = index[keep], scores[keep]
        labels[token] = dict(zip(index.tolist(), scores))
        if index.shape[0] < group_size:
            skipped.append(token)
            continue
        tokens.append(token)
        indices.append(index)
        poses.append(torch.from_numpy(vocabulary[index]).float())
    if not tokens:
        raise ValueError(f"--labels {labels_dir}: no scene has >= {group_size} candidates (G = g1 + g2)")
    return SceneCandidates(tuple(tokens), tuple(indices), tuple(poses), labels, tuple(skipped))


def sample_groups(
    tau_old: torch.Tensor, rows: list[int], candidates: SceneCandidates, sigma: torch.Tensor, config: GrpoConfig,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Step 2: ``tau_old [B, 8, 3]`` -> sampled poses ``[B, G, 8, 3]`` and vocabulary indices ``[B, G]``."""
    s = config.sampling
    if config.exploration == "gaussian":
        poses = gaussian_sample(tau_old, sigma, s.group_size, generator)
        return poses, torch.full(poses.shape[:2], -1, dtype=torch.long)
    poses, index = [], []
    for b, row in enumerate(rows):
        d = mahalanobis(candidates.poses[row], tau_old[b], sigma)
        picked = vocabulary_sample(d, s.g1, s.g2, s.temperature, generator).indices
        poses.append(candidates.poses[row][picked])
        index.append(torch.from_numpy(candidates.indices[row][picked.numpy()]))
    return torch.stack(poses), torch.stack(index)


def train_grpo(
    labels_dir: str | Path,
    latents_dir: str | Path,
    vocab: str | Path,
    sft: str | Path,
    out: str | Path,
    world_model: str | Path | None = None,
    reward_model: str | Path | None = None,
    preset: str = "tiny",
    train: GrpoConfig = GrpoConfig(),
) -> GrpoRun:
    """GRPO from the SFT checkpoint ``sft``: AD-RM rewards from ``reward_model`` on ``world_model``'s rollouts
    (``reward_model`` None: oracle rewards from the labels, no world model needed); saves ``out``."""
    train.validate()
    torch.set_num_threads(train.threads)
    torch.manual_seed(train.seed)
    generator = torch.Generator().manual_seed(train.seed)
    # 1. Everything must share one vocabulary and one latent space.
    vocabulary = load_vocabulary(vocab)
    entry = vocabulary_entry(vocabulary)
    policy, sft_config = load_policy(sft)
    check_vocabulary_entry(sft_config.get("vocabulary"), entry, f"--sft {sft}")
    check_vocabulary_entry(open_label_shards(labels_dir).config.get("vocabulary") or {}, entry, f"--labels {labels_dir}")
    data = load_policy_data(latents_dir)
    check_vocabulary_entry(data.vocabulary, entry, f"--latents {latents_dir}")
    check_latent_shape(policy.config, data, f"--sft {sft}")
    latent_shape = (policy.config.latent_tokens, policy.config.latent_channels)
    if reward_model is not None and world_model is None:
        raise ValueError("--reward-model needs --world-model (AD-RM scores the world model's rollouts)")
    frozen = None if world_model is None else load_frozen_world_model(world_model, latent_shape, preset)
    # 2. Candidates per scene, the reward source, the frozen SFT reference.
    candidates = scene_candidates(labels_dir, vocabulary, data, train.sampling.group_size)
    rows_of = data.index(candidates.tokens)
    history, ego, human = data.history[rows_of], data.ego[rows_of], data.human[rows_of]
    source: RewardSource
    if reward_model is None or frozen is None:
        source = OracleRewards(candidates.labels)
    else:
        source = load_reward_source(reward_model, frozen, entry, train.rollout_steps, train.seed)
    sigma = sigma_table(train.sampling)
    with torch.no_grad():
        tau_sft = policy(history, ego)
    policy.train()
    optimiser = torch.optim.AdamW(policy.parameters(), lr=train.learning_rate, weight_decay=train.weight_decay)
    # 3. Iterations.
    rewards, losses = [], []
    n = len(candidates.tokens)
    for _ in range(train.iterations):
        rows = torch.randperm(n, generator=generator)[: train.scenes_per_iteration].tolist()
        # 3.1 Old policy: the snapshot at the start of the iteration.
        with torch.no_grad():
            tau_old = policy(history[rows], ego[rows])
        # 3.2 Group sampling.
        poses, vocab_index = sample_groups(tau_old, rows, candidates, sigma, train, generator)
        # 3.3 Rewards -> r_total^t -> r_final -> group-normalised advantages.
        batch = CandidateBatch(tuple(candidates.tokens[r] for r in rows), history[rows], ego[rows], poses, vocab_index)
        r_final = aggregate_rewards(fuse_rewards(source.logits(batch).double(), train.reward), train.reward).float()
        advantages = group_advantages(r_final)
        log_old = log_prob(poses, tau_old, sigma)
        rewards.append(float(r_final.mean()))
        # 3.4 Clipped actor loss + BC + KL to the SFT policy.
        for _ in range(train.updates_per_iteration):
            tau = policy(history[rows], ego[rows])
            loss = (
                clipped_actor_loss(log_prob(poses, tau, sigma), log_old, advantages, train.loss.clip,
                                   train.loss.max_log_ratio)
                + train.loss.bc_weight * bc_loss(tau, human[rows])
                + train.loss.kl_weight * kl_loss(tau, tau_sft[rows], sigma)
            )
            losses.append(optimiser_step(optimiser, loss))
        if not math.isfinite(losses[-1]):
            raise ValueError(f"GRPO loss became {losses[-1]} (lower --lr)")
    # 4. Checkpoint in the SFT format.
    train_record: dict[str, Any] = {
        "stage": "grpo", "preset": preset, **asdict(train), "sft": str(sft), "reward_source": source.name,
        "world_model": None if frozen is None else frozen.identity(), "reward_model": None if reward_model is None else str(reward_model),
    }
    path = save_policy(out, copy.deepcopy(policy).eval(), train_record, entry)
    return GrpoRun(path, tuple(rewards), tuple(losses), n, candidates.skipped)
