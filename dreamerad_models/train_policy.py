"""Supervised (SFT) policy: behaviour cloning of the human future from latent shards — the GRPO starting point.

Reads top to bottom: load every human clip (trajectory 0) as policy inputs (history latents of frames -3..0, ego
actions of frames -3..-1) and its target (the actions of frames 0..7 composed into 8 ego-frame poses, the
vocabulary's frame), a seeded AdamW loop on the L1 loss, a checkpoint carrying the model config, the training
config and the vocabulary's ``{"hash", "size"}``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamerad_data.latents import HISTORY_FRAMES, iter_latent_clips
from dreamerad_data.latents.candidates import CANDIDATE_ID_OFFSET, HUMAN_TRAJECTORY_ID, vocabulary_entry
from dreamerad_data.shards import read_manifest
from dreamerad_data.vocab import load_vocabulary
from dreamerad_models.checkpoint import load_model, optimiser_step, save_checkpoint
from dreamerad_models.grpo import bc_loss
from dreamerad_models.imagination import actions_to_poses
from dreamerad_models.policy import PRESETS, Policy, config_from_dict, config_to_dict

#: Ego-state actions: frames -3..-1 (indices 0..2 of a clip).
EGO_FRAMES = HISTORY_FRAMES - 1
#: Future poses (0.5 .. 4 s).
FUTURE_POSES = 8


@dataclass(frozen=True)
class SftConfig:
    """Optimiser settings of behaviour cloning (AdamW; ``threads`` torch CPU threads)."""

    steps: int = 300
    batch_size: int = 32
    learning_rate: float = 1e-3
    weight_decay: float = 1e-2
    seed: int = 0
    threads: int = 1


@dataclass(frozen=True)
class PolicyData:
    """Policy inputs of N scenes: ``history [N, 4, L, C]`` float32, ``ego [N, 3, 3]`` (actions of frames -3..-1),
    ``human [N, 8, 3]`` ego-frame human future poses, ``candidates`` token -> vocabulary indices ``[K]`` of the
    candidate clips in the shards (empty when the shards hold human clips only), ``vocabulary`` the manifest's entry."""

    tokens: tuple[str, ...]
    history: torch.Tensor
    ego: torch.Tensor
    human: torch.Tensor
    candidates: dict[str, np.ndarray]
    vocabulary: dict[str, Any] | None

    def index(self, tokens: list[str] | tuple[str, ...]) -> torch.Tensor:
        """Row indices ``[n]`` of ``tokens``; ValueError naming the first token without a human clip."""
        where = {t: i for i, t in enumerate(self.tokens)}
        missing = [t for t in tokens if t not in where]
        if missing:
            raise ValueError(f"scene {missing[0]}: no human latent clip (trajectory 0) in the latent shards")
        return torch.tensor([where[t] for t in tokens], dtype=torch.long)


@dataclass(frozen=True)
class PolicyRun:
    """What a training run produced: the checkpoint path and the loss at each step."""

    checkpoint: Path
    losses: tuple[float, ...]


def compose_actions(actions: np.ndarray) -> np.ndarray:
    """Per-frame actions ``[..., T, 3]`` (motion to the next frame in that frame's ego coordinates) from the
    planning frame on -> poses ``[..., T, 3]`` float64 in the planning frame's ego coordinates (heading accumulated;
    ``imagination.actions_to_poses`` on numpy)."""
    return actions_to_poses(torch.from_numpy(np.asarray(actions, dtype=np.float64))).numpy()


def latent_vocabulary(latents_dir: str | Path) -> dict[str, Any] | None:
    """The latent manifest's ``vocabulary`` entry ``{"hash", "size"}`` (None for human-only shards)."""
    return read_manifest(latents_dir).config.get("vocabulary")


def load_policy_data(latents_dir: str | Path) -> PolicyData:
    """Latent shards -> PolicyData of every token with a human clip (token order). The shards are streamed, so
    only the human clips' history, ego actions and future are kept, not the candidate clips' latents."""
    rows = []
    candidates: dict[str, list[int]] = {}
    for clip in iter_latent_clips(latents_dir):
        if clip.trajectory_id != HUMAN_TRAJECTORY_ID:
            candidates.setdefault(clip.token, []).append(clip.trajectory_id - CANDIDATE_ID_OFFSET)
            continue
        rows.append((clip.token, clip.latents[:HISTORY_FRAMES].astype(np.float32), clip.actions[:EGO_FRAMES],
                     compose_actions(clip.actions[EGO_FRAMES : EGO_FRAMES + FUTURE_POSES])))
    if not rows:
        raise ValueError(f"--latents {latents_dir}: no human clips (trajectory 0)")
    tokens, history, ego, human = zip(*sorted(rows, key=lambda row: row[0]))
    return PolicyData(
        tokens=tuple(tokens),
        history=torch.from_numpy(np.stack(history)),
        ego=torch.from_numpy(np.stack(ego).astype(np.float32)),
        human=torch.from_numpy(np.stack(human).astype(np.float32)),
        candidates={t: np.asarray(sorted(v), dtype=np.int64) for t, v in candidates.items()},
        vocabulary=latent_vocabulary(latents_dir),
    )


def check_vocabulary_entry(recorded: dict[str, Any] | None, expected: dict[str, Any], what: str) -> None:
    """ValueError naming ``what`` when it records another vocabulary than ``expected`` (None: not recorded)."""
    if recorded is not None and recorded.get("hash") != expected["hash"]:
        raise ValueError(
            f"{what} was made with vocabulary hash {recorded.get('hash')!r} (size {recorded.get('size')}), "
            f"expected {expected['hash']!r} (size {expected['size']})"
        )


def check_latent_shape(model_config: Any, data: PolicyData, flag: str) -> None:
    """ValueError naming ``flag`` when the shards' latents [L, C] differ from the config's."""
    shape = (model_config.latent_tokens, model_config.latent_channels)
    if tuple(data.history.shape[2:]) != shape:
        raise ValueError(f"{flag} expects latents [L, C] = {list(shape)}, the shards hold {list(data.history.shape[2:])}")


def save_policy(path: str | Path, model: Policy, train_config: dict[str, Any], vocabulary: dict[str, Any]) -> Path:
    """Checkpoint with the policy config, ``train_config`` and the vocabulary entry (under train_config)."""
    return save_checkpoint(path, model, config_to_dict(model.config), {**train_config, "vocabulary": vocabulary})


def load_policy(path: str | Path) -> tuple[Policy, dict[str, Any]]:
    """Checkpoint -> (policy in eval mode, its train config dict incl. ``vocabulary``)."""
    return load_model(path, lambda config: Policy(config_from_dict(config)))


def train_policy(
    latents_dir: str | Path, vocab: str | Path, out: str | Path, preset: str = "tiny", train: SftConfig = SftConfig()
) -> PolicyRun:
    """Behaviour-clone the ``preset`` policy on the human clips of ``latents_dir``; save ``out``; return losses."""
    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    torch.set_num_threads(train.threads)
    torch.manual_seed(train.seed)
    generator = torch.Generator().manual_seed(train.seed)
    # 1. Data: every human clip; the vocabulary the policy will explore in GRPO.
    vocabulary = vocabulary_entry(load_vocabulary(vocab))
    data = load_policy_data(latents_dir)
    check_vocabulary_entry(data.vocabulary, vocabulary, f"--latents {latents_dir}")
    config = PRESETS[preset]()
    check_latent_shape(config, data, "--preset")
    # 2. Model and optimiser.
    model = Policy(config)
    optimiser = torch.optim.AdamW(model.parameters(), lr=train.learning_rate, weight_decay=train.weight_decay)
    # 3. Loop: L1 to the human future.
    losses = []
    for _ in range(train.steps):
        rows = torch.randint(len(data.tokens), (train.batch_size,), generator=generator)
        loss = bc_loss(model(data.history[rows], data.ego[rows]), data.human[rows])
        losses.append(optimiser_step(optimiser, loss))
    # 4. Checkpoint with both configs and the vocabulary.
    path = save_policy(out, model.eval(), {"stage": "sft", "preset": preset, **asdict(train)}, vocabulary)
    return PolicyRun(checkpoint=path, losses=tuple(losses))
