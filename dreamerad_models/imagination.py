"""Imagination with the frozen world model: candidate clips -> imagined future latents, cached as latent shards.

A candidate clip (trajectory_id = 1 + vocabulary index) shares frames -3 .. 0 with the human clip; its actions at
frames 0 .. 7 follow the candidate. The frozen SF-WM rolls it out from the history latents (frames -3 .. 0) and the
actions of frames -3 .. 7, ``steps`` Euler steps per frame (1 by default, DreamerAD's one-step inference).

The reward of a trajectory the policy proposes, for GRPO::

    logits = reward_logits(reward_model, world_model, history, history_actions, poses, steps=1, generator=None)

``history [B, 4, L, C]`` latents of frames -3 .. 0, ``history_actions [B, 3, 3]`` the logged actions of frames
-3 .. -1 (dx [m], dy [m], dtheta [rad] to the next frame, as in latent shards), ``poses [B, G, 8, 3]`` G candidate
trajectories per sample in the ego frame at t = 0 (x, y, heading at 0.5 .. 4 s). The actions of frames 0 .. 7 are
derived from the poses (``poses_to_actions``); the result ``[B, G, 8, 8]`` holds AD-RM logits per step t = 1 .. 8
and dimension (METRIC_COLUMNS order), computed without gradients.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamerad_data.latents import (
    FRAMES,
    HISTORY_FRAMES,
    LATENT_SHARD_KIND,
    LatentClip,
    LatentFrame,
    latent_writer,
    read_latent_clips,
)
from dreamerad_data.shards import prepare_output_directory, read_manifest, sha256_file
from dreamerad_models.checkpoint import load_checkpoint
from dreamerad_models.reward_model import RewardModel
from dreamerad_models.world_model import PRESETS as WORLD_MODEL_PRESETS
from dreamerad_models.world_model import WorldModel, config_from_dict, config_to_dict

#: ``source`` of a latent manifest whose frames 1 .. 8 were imagined by a world model.
ROLLOUT_SOURCE = "world_model_rollout"
#: Future frames imagined per clip (0.5 .. 4 s) and actions a rollout consumes (frames -3 .. 7).
IMAGINED_FRAMES = len(FRAMES) - HISTORY_FRAMES
ROLLOUT_ACTIONS = len(FRAMES) - 1


@dataclass(frozen=True)
class RolloutConfig:
    """How clips are imagined: Euler ``steps`` per frame, noise ``seed``, clips per rollout batch (the noise of a
    clip depends on its batch, so the batch size is part of the result)."""

    steps: int = 1
    seed: int = 0
    batch_size: int = 64


@dataclass(frozen=True)
class FrozenWorldModel:
    """A world model loaded for imagination (eval mode, no gradients) with the checkpoint's ``sha256`` (16 hex
    digits) and the name of the preset its config equals (None when it equals none)."""

    model: WorldModel
    sha256: str
    preset: str | None

    def identity(self) -> dict[str, Any]:
        """JSON-ready record of this world model for manifests and checkpoints."""
        return {"sha256": self.sha256, "preset": self.preset, "config": config_to_dict(self.model.config)}


@dataclass(frozen=True)
class RolloutCache:
    """A written rollout cache: directory, clips imagined, latent rows written."""

    out: Path
    clips: int
    rows: int


def world_model_preset(config_dict: dict[str, Any]) -> str | None:
    """Name of the world-model preset whose config equals ``config_dict``, else None. Fields a checkpoint lacks
    take their defaults (it predates them), and ``token_condition`` / ``residual_target`` are variants of a preset
    (how the condition enters, what the flow generates), not other presets."""
    found = dataclasses.replace(config_from_dict(config_dict), token_condition=False, residual_target=False)
    for name, factory in WORLD_MODEL_PRESETS.items():
        if factory() == found:
            return name
    return None


def load_frozen_world_model(
    path: str | Path, latent_shape: tuple[int, int] | None = None, preset: str | None = None
) -> FrozenWorldModel:
    """World-model checkpoint -> FrozenWorldModel; ValueError naming ``--world-model`` when its latents ``[L, C]``
    differ from ``latent_shape`` or its preset is not ``preset``."""
    state = load_checkpoint(path)
    config = config_from_dict(state["model_config"])
    found = world_model_preset(state["model_config"])
    shape = (config.latent_tokens, config.latent_channels)
    if latent_shape is not None and shape != tuple(latent_shape):
        raise ValueError(
            f"--world-model {path}: latents [L, C] = {list(shape)}, the latent shards hold {list(latent_shape)}"
        )
    if preset is not None and found != preset:
        raise ValueError(
            f"--world-model {path} is the {found or 'custom'!r} world model, --preset is {preset!r} "
            f"(train the world model with --preset {preset})"
        )
    model = WorldModel(config)
    model.load_state_dict(state["model"])
    model.eval().requires_grad_(False)
    return FrozenWorldModel(model=model, sha256=sha256_file(Path(path))[:16], preset=found)


def _relative(pose: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """Poses ``other [..., 3]`` in the ego frames of ``pose [..., 3]`` -> ``[..., 3]`` (heading wrapped)."""
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    dx, dy, dh = other[..., 0] - pose[..., 0], other[..., 1] - pose[..., 1], other[..., 2] - pose[..., 2]
    return torch.stack([c * dx + s * dy, -s * dx + c * dy, torch.atan2(torch.sin(dh), torch.cos(dh))], dim=-1)


def _compose(pose: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """``local [..., 3]`` given in the ego frames of ``pose [..., 3]`` -> the same poses in pose's frame."""
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    x = pose[..., 0] + c * local[..., 0] - s * local[..., 1]
    y = pose[..., 1] + s * local[..., 0] + c * local[..., 1]
    return torch.stack([x, y, pose[..., 2] + local[..., 2]], dim=-1)


def poses_to_actions(poses: torch.Tensor) -> torch.Tensor:
    """Ego-frame poses ``[..., T, 3]`` at frames 1 .. T -> actions ``[..., T, 3]`` of frames 0 .. T-1 (motion to the
    next frame in this frame's ego coordinates; frame 0 is the origin)."""
    previous = torch.cat([torch.zeros_like(poses[..., :1, :]), poses[..., :-1, :]], dim=-2)
    return _relative(previous, poses)


def actions_to_poses(actions: torch.Tensor) -> torch.Tensor:
    """Actions ``[..., T, 3]`` of frames 0 .. T-1 -> ego-frame poses ``[..., T, 3]`` of frames 1 .. T."""
    pose = torch.zeros_like(actions[..., 0, :])
    poses = []
    for k in range(actions.shape[-2]):
        pose = _compose(pose, actions[..., k, :])
        poses.append(pose)
    return torch.stack(poses, dim=-2)


def clip_poses(clips: Sequence[LatentClip]) -> torch.Tensor:
    """Clips -> their trajectories' ego-frame poses ``[N, 8, 3]`` float32 from the actions of frames 0 .. 7."""
    actions = torch.from_numpy(np.stack([c.actions[HISTORY_FRAMES - 1 : ROLLOUT_ACTIONS] for c in clips]))
    return actions_to_poses(actions.double()).float()


def imagine(
    world_model: WorldModel, history: torch.Tensor, actions: torch.Tensor, steps: int = 1,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Frozen rollout: ``history [B, 4, L, C]`` and ``actions [B, 11, 3]`` (frames -3 .. 7) -> ``[B, 8, L, C]``."""
    cfg = world_model.config
    shape = (history.shape[0], cfg.history_frames, cfg.latent_tokens, cfg.latent_channels)
    if tuple(history.shape) != shape:
        raise ValueError(f"imagine history: shape {list(history.shape)}, expected {list(shape)}")
    if tuple(actions.shape) != (shape[0], ROLLOUT_ACTIONS, 3):
        raise ValueError(f"imagine actions: shape {list(actions.shape)}, expected {[shape[0], ROLLOUT_ACTIONS, 3]}")
    with torch.no_grad():
        return world_model.rollout(history, actions, steps=steps, generator=generator)


def _batches(clips: Iterable[LatentClip], size: int) -> Iterator[list[LatentClip]]:
    batch: list[LatentClip] = []
    for clip in clips:
        batch.append(clip)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def iter_imagined(
    world_model: WorldModel, clips: Iterable[LatentClip], config: RolloutConfig = RolloutConfig()
) -> Iterator[tuple[list[LatentClip], torch.Tensor]]:
    """Clips in batches of ``config.batch_size`` -> (batch, imagined ``[b, 8, L, C]`` float32), one generator
    seeded by ``config.seed`` drawn batch after batch (on the world model's device, results on the CPU)."""
    generator = torch.Generator().manual_seed(config.seed)
    device = next(world_model.parameters()).device
    for batch in _batches(clips, config.batch_size):
        history = torch.from_numpy(np.stack([c.latents[:HISTORY_FRAMES] for c in batch]).astype(np.float32))
        actions = torch.from_numpy(np.stack([c.actions[:ROLLOUT_ACTIONS] for c in batch]).astype(np.float32))
        yield batch, imagine(world_model, history.to(device), actions.to(device), config.steps, generator).cpu()


def imagine_clips(
    world_model: WorldModel, clips: Sequence[LatentClip], steps: int = 1, seed: int = 0, batch_size: int = 64
) -> torch.Tensor:
    """Clips -> imagined latents of frames 1 .. 8 ``[N, 8, L, C]`` float32 (rounded through float16, as a cache
    stores them, so cached and in-memory imagination agree)."""
    if not clips:
        raise ValueError("imagine_clips: no clips")
    config = RolloutConfig(steps=steps, seed=seed, batch_size=batch_size)
    return torch.cat([z.half().float() for _, z in iter_imagined(world_model, clips, config)])


def cache_rollouts(
    world_model_ckpt: str | Path, latents_dir: str | Path, out: str | Path, config: RolloutConfig = RolloutConfig(),
    shard_size: int = 4096, overwrite: bool = False,
) -> RolloutCache:
    """Imagine every candidate clip (trajectory_id >= 1) of ``latents_dir`` with the frozen world model and write
    latent shards at ``out``: frames -3 .. 0 and all actions kept, frames 1 .. 8 imagined; manifest ``source`` =
    ``world_model_rollout`` with the world model's identity and the rollout config. Clips are imagined in the
    reader's (token, trajectory_id) order, as ``imagine_clips`` does for the trainer, so both draw the same noise."""
    source = read_manifest(latents_dir).config
    if source.get("source") == ROLLOUT_SOURCE:
        raise ValueError(f"--latents {latents_dir}: already imagined by a world model; give the encoded latents")
    frozen = load_frozen_world_model(world_model_ckpt, (int(source["latent_tokens"]), int(source["latent_channels"])))
    manifest_config = {
        **source,
        "source": ROLLOUT_SOURCE,
        "imagined_from": {"source": source.get("source"), "latents": str(latents_dir)},
        "world_model": frozen.identity(),
        "rollout": {"steps": config.steps, "seed": config.seed, "batch_size": config.batch_size},
    }
    inputs = [latents_dir, world_model_ckpt]
    directory = prepare_output_directory(out, kind=LATENT_SHARD_KIND, resume=False, overwrite=overwrite, inputs=inputs)
    clips = rows = 0
    # The human clip (trajectory 0) is not imagined: AD-RM trains on the label candidates only.
    with latent_writer(directory, manifest_config, shard_size, overwrite=overwrite, inputs=inputs) as writer:
        candidates = (c for c in read_latent_clips(latents_dir) if c.trajectory_id >= 1)
        for batch, imagined in iter_imagined(frozen.model, candidates, config):
            future = imagined.half().numpy()
            for clip, latents in zip(batch, future):
                frames = np.concatenate([clip.latents[:HISTORY_FRAMES], latents])
                for frame, action, latent in zip(FRAMES, clip.actions, frames):
                    writer.write(LatentFrame(clip.token, clip.trajectory_id, frame, action, latent))
                    rows += 1
                clips += 1
    return RolloutCache(out=directory, clips=clips, rows=rows)


@torch.no_grad()
def reward_logits(
    reward_model: RewardModel, world_model: WorldModel, history: torch.Tensor, history_actions: torch.Tensor,
    poses: torch.Tensor, steps: int = 1, generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Imagine G candidates per sample with the frozen world model, then score them with AD-RM:
    ``history [B, 4, L, C], history_actions [B, 3, 3], poses [B, G, 8, 3]`` -> logits ``[B, G, 8, 8]``."""
    rm, wm = reward_model.config, world_model.config
    if (rm.latent_tokens, rm.latent_channels) != (wm.latent_tokens, wm.latent_channels):
        raise ValueError(f"reward model latents [L, C] = {[rm.latent_tokens, rm.latent_channels]} differ from the "
                         f"world model's {[wm.latent_tokens, wm.latent_channels]}")
    if poses.ndim != 4 or poses.shape[0] != history.shape[0] or tuple(poses.shape[2:]) != (IMAGINED_FRAMES, 3):
        raise ValueError(f"reward_logits poses: shape {list(poses.shape)}, expected [B={history.shape[0]}, G, 8, 3]")
    if tuple(history_actions.shape) != (history.shape[0], HISTORY_FRAMES - 1, 3):
        raise ValueError(f"reward_logits history_actions: shape {list(history_actions.shape)}, expected "
                         f"[{history.shape[0]}, {HISTORY_FRAMES - 1}, 3] (frames -3 .. -1)")
    b, g = poses.shape[:2]
    flat_poses = poses.reshape(b * g, IMAGINED_FRAMES, 3)
    past = history_actions.repeat_interleave(g, dim=0)
    actions = torch.cat([past, poses_to_actions(flat_poses.double()).to(past.dtype)], dim=1)  # frames -3 .. 7
    flat_history = history.repeat_interleave(g, dim=0)
    imagined = imagine(world_model, flat_history, actions, steps, generator)
    return reward_model(flat_history, imagined, flat_poses.to(history.dtype)).view(b, g, rm.reward_steps, -1)
