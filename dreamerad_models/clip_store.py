"""Latent clips for training: all of them in host memory, or a seeded shuffle buffer streamed from the shards.

``in_memory_clips`` holds every clip as float16 on the host, in (token, trajectory_id) order. That is half of
float32, and nothing sits on the accelerator. ``streaming_clips`` holds at most ``capacity`` clips. It fills them
from the shards, pass after pass, each pass in a seeded shard order (``iter_latent_clips``). After every step the
clips that step's batch drew are replaced by the next ones from the stream. Memory stays bounded at paper scale,
where the latents do not fit in memory. Batches are gathered on the host and moved to the training device as
float32 (float16 -> float32 is exact, so an in-memory run trains as if the clips were float32 on the device).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dreamerad_data.latents import FRAMES, LatentClip, iter_latent_clips, read_latent_clips
from dreamerad_data.latents.reader import open_latent_shards


@dataclass(frozen=True)
class ClipBatch:
    """Teacher-forced pairs: ``history [B, P, L, C]``, ``actions [B, P, 3]``, ``target [B, L, C]`` (the next frame)."""

    history: torch.Tensor
    actions: torch.Tensor
    target: torch.Tensor


class ClipStore:
    """Clips on the host: ``latents [N, F, L, C]`` float16 and ``actions [N, F, 3]`` float32 (F = 12 frames), and
    the stream that refills them (None: every clip is held and ``refresh`` does nothing)."""

    def __init__(self, latents: torch.Tensor, actions: torch.Tensor, stream: Iterator[LatentClip] | None) -> None:
        self.latents = latents
        self.actions = actions
        self.stream = stream
        self.streamed = latents.shape[0]  # clips taken from the shards so far

    @property
    def num_clips(self) -> int:
        """N: clips held now."""
        return int(self.latents.shape[0])

    @property
    def num_frames(self) -> int:
        """F: frames per clip."""
        return int(self.latents.shape[1])

    def batch(self, pairs: torch.Tensor, history: int, device: torch.device) -> ClipBatch:
        """(clip, predicted frame) ``pairs [B, 2]`` -> the ``history`` frames before each predicted frame, their
        actions and the frame, float32 on ``device``."""
        clip, nxt = pairs[:, 0], pairs[:, 1]
        window = nxt[:, None] - history + torch.arange(history)[None]
        return ClipBatch(
            history=self.latents[clip[:, None], window].to(device=device, dtype=torch.float32),
            actions=self.actions[clip[:, None], window].to(device=device, dtype=torch.float32),
            target=self.latents[clip, nxt].to(device=device, dtype=torch.float32),
        )

    def refresh(self, used: torch.Tensor) -> None:
        """Replace the clips at buffer indices ``used`` (repeats count once) by the next clips of the stream."""
        if self.stream is None:
            return
        for slot in torch.unique(used).tolist():
            clip = next(self.stream)
            self.latents[slot] = torch.from_numpy(clip.latents)
            self.actions[slot] = torch.from_numpy(clip.actions)
            self.streamed += 1


def _stack(clips: list[LatentClip], directory: str | Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Clips -> (latents [N, F, L, C] float16, actions [N, F, 3] float32); ValueError naming an empty directory."""
    if not clips:
        raise ValueError(f"{directory}: no latent clips")
    latents = torch.from_numpy(np.stack([c.latents for c in clips]).astype(np.float16))
    actions = torch.from_numpy(np.stack([c.actions for c in clips]).astype(np.float32))
    return latents, actions


def in_memory_clips(directory: str | Path) -> ClipStore:
    """Every clip of the latent shards ``directory``, in (token, trajectory_id) order."""
    return ClipStore(*_stack(list(read_latent_clips(directory)), directory), stream=None)


def shard_passes(directory: str | Path, seed: int) -> Iterator[LatentClip]:
    """The clips of ``directory`` pass after pass without end, pass k in the shard order of a permutation drawn
    from (seed, k); shard hashes are checked on the first pass."""
    manifest = open_latent_shards(directory, check_hash=False)
    num_shards = len(manifest.shards)  # the hashes are checked once, by the first pass
    k = 0
    while True:
        order = np.random.default_rng([seed, k]).permutation(num_shards)
        yield from iter_latent_clips(directory, check_hash=k == 0, shard_order=order.tolist())
        k += 1


def streaming_clips(directory: str | Path, capacity: int, seed: int) -> ClipStore:
    """A shuffle buffer of ``capacity`` clips fed by ``shard_passes``. When the shards hold no more clips than
    that (their frames / 12), it is ``in_memory_clips``: every clip once, no refills."""
    if capacity < 1:
        raise ValueError(f"--buffer-clips must be >= 1, got {capacity}")
    frames = open_latent_shards(directory, check_hash=False).total_rows
    if frames // len(FRAMES) <= capacity:
        return in_memory_clips(directory)
    stream = shard_passes(directory, seed)
    return ClipStore(*_stack([next(stream) for _ in range(capacity)], directory), stream=stream)
