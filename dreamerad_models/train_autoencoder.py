"""Train the BEV raster autoencoder on scene shards, then encode scenes into latent shards.

Reads top to bottom: rasters of every frame of every scene, a seeded Adam loop on the reconstruction loss, a
checkpoint carrying both configs beside the weights; ``encode_latents`` writes the latent shards the world model
trains on (datasets.md, latent shards).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamerad_models.checkpoint import load_model, optimiser_step, save_checkpoint
from dreamerad_data.latents import FRAMES, HISTORY_FRAMES, LatentFrame, latent_writer
from dreamerad_data.latents.candidates import (
    HUMAN_TRAJECTORY_ID,
    candidate_trajectory_ids,
    label_candidates,
    vocabulary_entry,
)
from dreamerad_data.latents.frames import (
    candidate_frame_poses,
    frame_actions,
    frame_poses,
    frame_rasters,
    future_rasters,
    simulate_candidates,
)
from dreamerad_data.render.raster import RasterConfig
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import check_vocabulary, load_vocabulary
from dreamerad_models.autoencoder import CHANNEL_POSITIVE_WEIGHTS, PRESETS, Autoencoder, config_from_dict, config_to_dict, reconstruction_loss
from eval.pdm.inputs import FloatArray, IntArray


@dataclass(frozen=True)
class AutoencoderTrainConfig:
    """Optimiser and data settings; ``m_per_px`` sets the raster's ground resolution; occupied pixels weigh
    ``positive_weight`` in the loss, per channel (all 1: plain binary cross-entropy)."""

    steps: int = 1000
    batch_size: int = 16
    learning_rate: float = 2e-3
    m_per_px: float = 1.0
    positive_weight: tuple[float, ...] = CHANNEL_POSITIVE_WEIGHTS
    seed: int = 0
    threads: int = 2


@dataclass(frozen=True)
class AutoencoderRun:
    """What a training run produced: the checkpoint path and the loss at each step."""

    checkpoint: Path
    losses: tuple[float, ...]


def raster_config(image_px: int, m_per_px: float) -> RasterConfig:
    """Square raster of ``image_px`` pixels of ``m_per_px`` metres."""
    return RasterConfig(height_px=image_px, width_px=image_px, m_per_px=m_per_px)


def scene_rasters(scenes: str | Path, config: RasterConfig) -> np.ndarray:
    """Every frame -3..8 of every scene -> ``[N * 12, 6, H, W]`` uint8."""
    out = [frame_rasters(s.inputs, frame_poses(s.inputs), config) for s in read_scenes(scenes)]
    if not out:
        raise ValueError(f"{scenes}: no scenes")
    return np.concatenate(out)


def train_autoencoder(
    scenes: str | Path, out: str | Path, preset: str = "tiny", train: AutoencoderTrainConfig = AutoencoderTrainConfig()
) -> AutoencoderRun:
    """Fit the ``preset`` autoencoder to ``scenes``' rasters; save ``out`` (a .pt checkpoint); return the losses."""
    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    torch.set_num_threads(train.threads)
    torch.manual_seed(train.seed)
    generator = torch.Generator().manual_seed(train.seed)
    # 1. Data: rasters of every frame.
    model_config = PRESETS[preset]()
    rasters = torch.from_numpy(scene_rasters(scenes, raster_config(model_config.image_px, train.m_per_px)))
    # 2. Model and optimiser.
    model = Autoencoder(model_config)
    optimiser = torch.optim.Adam(model.parameters(), lr=train.learning_rate)
    # 3. Loop.
    losses = []
    for _ in range(train.steps):
        batch = rasters[torch.randint(rasters.shape[0], (train.batch_size,), generator=generator)]
        loss = reconstruction_loss(model(batch), batch, train.positive_weight)
        losses.append(optimiser_step(optimiser, loss))
    # 4. Checkpoint with both configs.
    path = save_checkpoint(out, model, config_to_dict(model_config), asdict(train))
    return AutoencoderRun(checkpoint=path, losses=tuple(losses))


def load_autoencoder(path: str | Path) -> tuple[Autoencoder, dict[str, Any]]:
    """Checkpoint -> (model in eval mode, its train config dict)."""
    return load_model(path, lambda config: Autoencoder(config_from_dict(config)))


def _vocabulary_and_labels(
    vocabulary: FloatArray | str | Path | None, labels_dir: str | Path | None, max_candidates: int | None
) -> tuple[FloatArray | None, dict[str, IntArray] | None]:
    """The checked vocabulary and each scene's candidate indices, or (None, None) for human clips only."""
    if vocabulary is None and labels_dir is None:
        if max_candidates is not None:
            raise ValueError("--max-candidates needs --vocab and --labels")
        return None, None
    if vocabulary is None or labels_dir is None:
        missing = "--vocab" if vocabulary is None else "--labels"
        raise ValueError(f"candidate latents need both --vocab and --labels; {missing} is missing")
    if isinstance(vocabulary, (str, Path)):
        vocab = load_vocabulary(vocabulary)
    else:
        vocab = check_vocabulary(vocabulary, "--vocab")
    return vocab, label_candidates(labels_dir, vocab, max_candidates)


@torch.no_grad()
def encode_latents(
    scenes: str | Path,
    checkpoint: str | Path,
    out: str | Path,
    shard_size: int = 4096,
    vocabulary: FloatArray | str | Path | None = None,
    labels_dir: str | Path | None = None,
    max_candidates: int | None = None,
    overwrite: bool = False,
) -> int:
    """Encode every scene's frames -3..8 into latent shards; returns rows written.

    Trajectory 0 is the human drive. With ``vocabulary [V, 8, 3]`` (or its .npy path) and ``labels_dir``, every
    valid label candidate ``v`` of a scene (the first ``max_candidates``) adds trajectory ``1 + v``: history frames
    -3..0 as the human clip, actions 0..7 and rasters 1..8 from its LQR + bicycle simulated states at 0.5 s.
    """
    model, train = load_autoencoder(checkpoint)
    cfg = model.config
    raster = raster_config(cfg.image_px, float(train["m_per_px"]))
    vocab, candidates = _vocabulary_and_labels(vocabulary, labels_dir, max_candidates)
    manifest_config = {
        "latent_tokens": cfg.latent_tokens,
        "latent_channels": cfg.latent_channels,
        "source": "bev_autoencoder",
        "autoencoder": config_to_dict(cfg),
        "m_per_px": raster.m_per_px,
        "trajectories": "human" if vocab is None else "human+candidates",
        "vocabulary": None if vocab is None else vocabulary_entry(vocab),
        "max_candidates": max_candidates,
    }
    rows = 0
    inputs = [p for p in (scenes, checkpoint, labels_dir, vocabulary) if isinstance(p, (str, Path))]
    with latent_writer(out, manifest_config, shard_size, overwrite=overwrite, inputs=inputs) as writer:
        for scene in read_scenes(scenes):
            token = scene.identity.token
            # 1. The human clip.
            poses = frame_poses(scene.inputs)
            latents = model.encode(torch.from_numpy(frame_rasters(scene.inputs, poses, raster))).numpy()
            for i, (frame, action) in enumerate(zip(FRAMES, frame_actions(poses))):
                writer.write(LatentFrame(token, HUMAN_TRAJECTORY_ID, frame, action, latents[i]))
                rows += 1
            if candidates is None or vocab is None:
                continue
            # 2. Candidate clips: shared history, simulated future.
            if token not in candidates:
                raise ValueError(f"scene {token}: no label row in --labels {labels_dir}")
            indices = candidates[token]
            if not indices.size:
                continue
            clip_poses = candidate_frame_poses(poses[:HISTORY_FRAMES], simulate_candidates(scene.inputs, vocab[indices]))
            for trajectory, cand_poses in zip(candidate_trajectory_ids(indices), clip_poses):
                future = model.encode(torch.from_numpy(future_rasters(scene.inputs, cand_poses[HISTORY_FRAMES:], raster))).numpy()
                cand_latents = np.concatenate([latents[:HISTORY_FRAMES], future])
                for i, (frame, action) in enumerate(zip(FRAMES, frame_actions(cand_poses))):
                    writer.write(LatentFrame(token, int(trajectory), frame, action, cand_latents[i]))
                    rows += 1
    return rows
