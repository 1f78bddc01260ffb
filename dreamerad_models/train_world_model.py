"""Train the Shortcut Forcing World Model on latent shards (DreamerAD's shortcut-forcing stage).

Reads top to bottom: load every clip, draw (history window, next frame) pairs with teacher-forced history, build
shortcut targets (``dreamerad_models.shortcut``), AdamW step on the weighted loss, save a checkpoint carrying the
model and training configs beside the weights.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamerad_models.checkpoint import load_checkpoint, optimiser_step, save_checkpoint
from dreamerad_data.latents import HISTORY_FRAMES, read_latent_clips
from dreamerad_models.shortcut import shortcut_loss, shortcut_targets
from dreamerad_models.world_model import PRESETS, WorldModel, WorldModelConfig, config_from_dict, config_to_dict


@dataclass(frozen=True)
class WorldModelTrainConfig:
    """Optimiser settings (paper: AdamW, lr 3e-5, weight decay 5e-2, batch 128 on 32 GPUs)."""

    steps: int = 200
    batch_size: int = 16
    learning_rate: float = 3e-4
    weight_decay: float = 5e-2
    seed: int = 0
    threads: int = 2


@dataclass(frozen=True)
class WorldModelRun:
    """What a training run produced: the checkpoint path and the loss at each step."""

    checkpoint: Path
    losses: tuple[float, ...]


@dataclass(frozen=True)
class ClipBatch:
    """Teacher-forced pairs: ``history [B, P, L, C]``, ``actions [B, P, 3]``, ``target [B, L, C]`` (the next frame)."""

    history: torch.Tensor
    actions: torch.Tensor
    target: torch.Tensor


def load_clips(directory: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Latent shards -> (latents ``[N, 12, L, C]`` float32, actions ``[N, 12, 3]`` float32)."""
    clips = list(read_latent_clips(directory))
    if not clips:
        raise ValueError(f"{directory}: no latent clips")
    latents = torch.from_numpy(np.stack([c.latents for c in clips]).astype(np.float32))
    actions = torch.from_numpy(np.stack([c.actions for c in clips]))
    return latents, actions


def sample_batch(latents: torch.Tensor, actions: torch.Tensor, batch_size: int, history: int, generator: torch.Generator) -> ClipBatch:
    """Random clips and random next frames 1..8: the ``history`` frames before each, their actions, the frame."""
    clip = torch.randint(latents.shape[0], (batch_size,), generator=generator)
    nxt = torch.randint(history, latents.shape[1], (batch_size,), generator=generator)  # index of the predicted frame
    window = nxt[:, None] - history + torch.arange(history)[None]
    return ClipBatch(history=latents[clip[:, None], window], actions=actions[clip[:, None], window], target=latents[clip, nxt])


def check_shapes(config: WorldModelConfig, latents: torch.Tensor) -> None:
    """ValueError naming the preset's L, C when the shards hold other latents."""
    shape = (config.latent_tokens, config.latent_channels)
    if tuple(latents.shape[2:]) != shape:
        raise ValueError(f"--preset expects latents [L, C] = {list(shape)}, the shards hold {list(latents.shape[2:])}")


def train_world_model(
    latents_dir: str | Path, out: str | Path, preset: str = "tiny", train: WorldModelTrainConfig = WorldModelTrainConfig()
) -> WorldModelRun:
    """Train the ``preset`` SF-WM on ``latents_dir`` for ``train.steps`` steps; save ``out``; return the losses."""
    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    torch.set_num_threads(train.threads)
    torch.manual_seed(train.seed)
    generator = torch.Generator().manual_seed(train.seed)
    # 1. Data: every clip in memory.
    config = PRESETS[preset]()
    latents, actions = load_clips(latents_dir)
    check_shapes(config, latents)
    # 2. Model and optimiser.
    model = WorldModel(config)
    optimiser = torch.optim.AdamW(model.parameters(), lr=train.learning_rate, weight_decay=train.weight_decay)
    # 3. Loop: condition F, shortcut targets (teacher half-steps under no_grad), weighted loss.
    losses = []
    for _ in range(train.steps):
        batch = sample_batch(latents, actions, train.batch_size, HISTORY_FRAMES, generator)
        cond = model.condition(batch.history, batch.actions)
        targets = shortcut_targets(model.velocity_fn(cond), batch.target, config.max_steps, generator)
        loss = shortcut_loss(model.velocity(targets.x_t, targets.t, targets.d, cond), targets)
        losses.append(optimiser_step(optimiser, loss))
    # 4. Checkpoint with both configs.
    path = save_checkpoint(out, model, config_to_dict(config), asdict(train))
    return WorldModelRun(checkpoint=path, losses=tuple(losses))


def load_world_model(path: str | Path) -> tuple[WorldModel, dict[str, Any]]:
    """Checkpoint -> (model in eval mode, its train config dict)."""
    state = load_checkpoint(path)
    model = WorldModel(config_from_dict(state["model_config"]))
    model.load_state_dict(state["model"])
    return model.eval(), state["train_config"]
