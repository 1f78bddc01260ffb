"""Train the Shortcut Forcing World Model on latent shards, in the paper's two stages.

Reads top to bottom: hold the clips on the host (all of them, or a shuffle buffer streamed from the shards), draw (history window, next frame) pairs with teacher-forced history, build
shortcut targets (``dreamerad_models.shortcut``): stage 1 plain flow matching (every sample d = d_min), stage 2
shortcut forcing; AdamW step on the weighted loss; optional EMA teacher; save a checkpoint carrying the model and
training configs beside the weights. Under ``torchrun`` every rank trains on its own slice of each global batch
with DDP (``dreamerad_models.distributed``) and rank 0 saves.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn

from dreamerad_data.latents import HISTORY_FRAMES
from dreamerad_models.checkpoint import load_checkpoint, optimiser_step, save_checkpoint
from dreamerad_models.clip_store import in_memory_clips, streaming_clips
from dreamerad_models.distributed import DistributedContext, barrier, init_from_env, rank_slice, shutdown, wrap
from dreamerad_models.ema import ema_copy, ema_update
from dreamerad_models.shortcut import check_bootstrap_fraction, shortcut_loss, shortcut_targets
from dreamerad_models.world_model import PRESETS, WorldModel, WorldModelConfig, config_from_dict, config_to_dict


@dataclass(frozen=True)
class WorldModelTrainConfig:
    """Schedule, optimiser and precision (paper: AdamW, lr 3e-5, weight decay 5e-2, batch 128 on 32 GPUs).

    Stage 1 runs ``flow_steps`` steps of flow matching (every sample d = d_min), stage 2 ``shortcut_steps`` steps
    of shortcut forcing. Paper defaults: the teacher is the trained network itself (``ema_decay`` None) and every
    stage-2 sample draws d from the whole grid (``bootstrap_fraction`` 1.0), so every d > d_min sample gets the
    teacher target. kvfrans/shortcut-models choices: ``ema_decay`` 0.999 (EMA teacher), ``bootstrap_fraction``
    0.125 (the rest of the batch flow matching). ``batch_size`` is per process; ``bf16`` autocasts to bfloat16 on
    the training device; ``device`` "auto" takes CUDA when available. ``init`` starts from the weights of a world-model
    checkpoint of the same model config instead of a fresh initialisation (the paper fine-tunes SF-WM from a trained
    flow-matching model: ``flow_steps=0`` runs its shortcut stage alone); the optimiser starts afresh.
    """

    flow_steps: int = 50
    shortcut_steps: int = 150
    batch_size: int = 16
    buffer_clips: int = 0
    learning_rate: float = 3e-4
    weight_decay: float = 5e-2
    bootstrap_fraction: float = 1.0
    ema_decay: float | None = None
    bf16: bool = False
    device: str = "auto"
    seed: int = 0
    threads: int = 2
    init: str | None = None

    @property
    def steps(self) -> int:
        """Both stages."""
        return self.flow_steps + self.shortcut_steps

    def validate(self) -> None:
        """Non-negative stage lengths with at least one step, positive batch, fraction in [0, 1], decay in [0, 1)."""
        if self.flow_steps < 0 or self.shortcut_steps < 0 or self.steps < 1:
            raise ValueError(f"--flow-steps and --shortcut-steps must be >= 0 with >= 1 in all, got "
                             f"{self.flow_steps}, {self.shortcut_steps}")
        if self.batch_size < 1:
            raise ValueError(f"--batch-size must be >= 1, got {self.batch_size}")
        if self.buffer_clips < 0:
            raise ValueError(f"--buffer-clips must be >= 0 (0 = every clip in memory), got {self.buffer_clips}")
        check_bootstrap_fraction(self.bootstrap_fraction)
        if self.ema_decay is not None and not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"--ema-decay must lie in [0, 1), got {self.ema_decay}")


@dataclass(frozen=True)
class WorldModelRun:
    """What a training run produced: the checkpoint path (None on ranks other than 0), the loss at each step (this
    rank's batch), the stage of each step ("flow" or "shortcut") and the trained model (eval mode)."""

    checkpoint: Path | None
    losses: tuple[float, ...]
    stages: tuple[str, ...]
    model: WorldModel


def sample_pairs(num_clips: int, num_frames: int, batch_size: int, history: int, generator: torch.Generator) -> torch.Tensor:
    """Random (clip, predicted frame index) pairs ``[B, 2]`` int64; frame indices in [history, num_frames)."""
    clip = torch.randint(num_clips, (batch_size,), generator=generator)
    nxt = torch.randint(history, num_frames, (batch_size,), generator=generator)
    return torch.stack([clip, nxt], dim=1)


def check_shapes(config: WorldModelConfig, latents: torch.Tensor) -> None:
    """ValueError naming the preset's L, C when the shards hold other latents."""
    shape = (config.latent_tokens, config.latent_channels)
    if tuple(latents.shape[2:]) != shape:
        raise ValueError(f"--preset expects latents [L, C] = {list(shape)}, the shards hold {list(latents.shape[2:])}")


def init_state(path: str | Path, config: WorldModelConfig | None) -> tuple[WorldModelConfig, dict[str, torch.Tensor]]:
    """(model config, trained weights) of world-model checkpoint ``path``, read once. ``config`` None takes the
    checkpoint's config; otherwise it must equal it (ValueError naming the checkpoint and each differing field)."""
    state = load_checkpoint(path)
    theirs = state["model_config"]
    if config is None:
        return config_from_dict(theirs), state["model"]
    ours = config_to_dict(config)
    differ = sorted(k for k in ours.keys() | theirs.keys() if theirs.get(k) != ours.get(k))
    if differ:
        raise ValueError(f"--init {path}: the checkpoint's model differs from the one to train in "
                         + ", ".join(f"{k} ({theirs.get(k)!r} there, {ours.get(k)!r} here)" for k in differ))
    return config, state["model"]


def stage_at(step: int, train: WorldModelTrainConfig) -> str:
    """"flow" for the first ``flow_steps`` steps (stage 1), then "shortcut" (stage 2)."""
    return "flow" if step < train.flow_steps else "shortcut"


def bootstrap_fraction_at(step: int, train: WorldModelTrainConfig) -> float:
    """Share of the batch drawing d from the whole grid at ``step``: 0 in stage 1, ``bootstrap_fraction`` after."""
    return 0.0 if stage_at(step, train) == "flow" else train.bootstrap_fraction


def noise_generator(seed: int, rank: int) -> torch.Generator:
    """The generator of x_0, d and t of one rank: seeded by (seed, rank), so ranks draw different noise."""
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, rank]).generate_state(1)[0]))


class ShortcutObjective(nn.Module):
    """The training loss as one forward pass (what DDP wraps): a clip_store.ClipBatch -> scalar weighted shortcut loss; the
    condition F is computed once and shared by the student and, without an EMA teacher, the teacher."""

    def __init__(self, model: WorldModel) -> None:
        super().__init__()
        self.model = model

    def forward(
        self,
        history: torch.Tensor,
        actions: torch.Tensor,
        target: torch.Tensor,
        bootstrap_fraction: float,
        generator: torch.Generator,
        teacher: WorldModel | None = None,
    ) -> torch.Tensor:
        cond = self.model.condition(history, actions)
        if teacher is None:
            teacher_fn = self.model.velocity_fn(cond)
        else:
            with torch.no_grad():
                teacher_fn = teacher.velocity_fn(teacher.condition(history, actions))
        x1 = self.model.flow_target(history, target)
        targets = shortcut_targets(teacher_fn, x1, self.model.config.max_steps, generator, bootstrap_fraction)
        return shortcut_loss(self.model.velocity(targets.x_t, targets.t, targets.d, cond), targets)


def train_world_model(
    latents_dir: str | Path,
    out: str | Path,
    preset: str = "tiny",
    train: WorldModelTrainConfig = WorldModelTrainConfig(),
    model_config: WorldModelConfig | None = None,
    context: DistributedContext | None = None,
) -> WorldModelRun:
    """Train the ``preset`` SF-WM (or ``model_config``; with ``train.init``, the checkpoint's model) on
    ``latents_dir``: ``train.flow_steps`` flow-matching steps, then ``train.shortcut_steps`` shortcut-forcing steps;
    rank 0 saves ``out``; returns the losses.

    ``context`` defaults to ``init_from_env(train.device)`` (torchrun's environment, or one process)."""
    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    train.validate()
    ctx = init_from_env(train.device) if context is None else context
    torch.set_num_threads(train.threads)
    torch.manual_seed(train.seed)
    data_generator = torch.Generator().manual_seed(train.seed)  # identical on every rank
    generator = noise_generator(train.seed, ctx.rank)
    try:
        # 1. Data on the host: every clip, or a shuffle buffer streamed from the shards (same on every rank).
        if train.init is None:
            config, weights = (PRESETS[preset]() if model_config is None else model_config), None
        else:  # the checkpoint's model (model_config, when given, must be it) and its trained weights
            config, weights = init_state(train.init, model_config)
        clips = (in_memory_clips(latents_dir) if train.buffer_clips == 0
                 else streaming_clips(latents_dir, train.buffer_clips, train.seed))
        check_shapes(config, clips.latents)
        # 2. Model (same initial weights on every rank, or the init checkpoint's), EMA teacher, DDP wrapper, optimiser.
        model = WorldModel(config)
        if weights is not None:
            model.load_state_dict(weights)
        model = model.to(ctx.device)
        teacher = None if train.ema_decay is None else ema_copy(model)
        objective = wrap(ShortcutObjective(model), ctx)
        optimiser = torch.optim.AdamW(model.parameters(), lr=train.learning_rate, weight_decay=train.weight_decay)
        # 3. Loop: stage 1 flow matching, stage 2 shortcut forcing; each rank its slice of the global batch.
        losses, stages = [], []
        for step in range(train.steps):
            pairs = sample_pairs(clips.num_clips, clips.num_frames, train.batch_size * ctx.world_size,
                                 HISTORY_FRAMES, data_generator)
            batch = clips.batch(rank_slice(pairs, ctx), HISTORY_FRAMES, ctx.device)
            with torch.autocast(ctx.device.type, dtype=torch.bfloat16, enabled=train.bf16):
                loss = objective(batch.history, batch.actions, batch.target, bootstrap_fraction_at(step, train),
                                 generator, teacher)
            losses.append(optimiser_step(optimiser, loss))
            stages.append(stage_at(step, train))
            if teacher is not None and train.ema_decay is not None:
                ema_update(teacher, model, train.ema_decay)
            clips.refresh(pairs[:, 0])  # streaming: the clips this step drew make room for new ones
        # 4. Checkpoint with both configs and the EMA weights when there are any (rank 0 only).
        extra = None if teacher is None else {"ema_model": teacher.state_dict()}
        path = save_checkpoint(out, model, config_to_dict(config), asdict(train), extra) if ctx.is_main else None
        barrier(ctx)
    finally:
        if context is None:
            shutdown(ctx)
    return WorldModelRun(checkpoint=path, losses=tuple(losses), stages=tuple(stages), model=model.eval())


def load_world_model(path: str | Path, ema: bool = False) -> tuple[WorldModel, dict[str, Any]]:
    """Checkpoint -> (model in eval mode, its train config dict); ``ema`` loads the EMA weights of a run trained
    with ``ema_decay`` (ValueError naming the checkpoint when it has none)."""
    state = load_checkpoint(path)
    if ema and "ema_model" not in state:
        raise ValueError(f"{path}: no EMA weights (the run was trained without --ema-decay)")
    model = WorldModel(config_from_dict(state["model_config"]))
    model.load_state_dict(state["ema_model"] if ema else state["model"])
    return model.eval(), state["train_config"]
