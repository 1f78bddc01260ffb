"""Exponential moving average of a model's weights, used as the shortcut teacher (kvfrans/shortcut-models option).

``ema <- decay * ema + (1 - decay) * weights`` after every optimiser step; the copy is in eval mode, never trained.
"""

from __future__ import annotations

import copy

import torch


def ema_copy(model: torch.nn.Module) -> torch.nn.Module:
    """A frozen deep copy of ``model`` (eval mode, no gradients) to hold the average."""
    teacher = copy.deepcopy(model)
    teacher.eval().requires_grad_(False)
    return teacher


@torch.no_grad()
def ema_update(teacher: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """``teacher <- decay * teacher + (1 - decay) * model``, parameter by parameter (buffers copied)."""
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"EMA decay must lie in [0, 1), got {decay}")
    for avg, new in zip(teacher.parameters(), model.parameters(), strict=True):
        avg.lerp_(new.detach(), 1.0 - decay)
    for avg, new in zip(teacher.buffers(), model.buffers(), strict=True):
        avg.copy_(new)
