"""Shortcut-forcing targets for the SF-WM velocity network (DreamerAD Sec. "Shortcut Forcing World Model").

The network ``phi(x_t, t, d) -> v`` is passed in as a callable; this module owns the noise schedule, the (t, d)
sampling, the self-consistency target and the loss weight, and nothing of the model. Time runs from noise
(t = 0) to data (t = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

#: phi(x_t [B, ...], t [B], d [B]) -> velocity [B, ...]
VelocityFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]

#: w(t) = WEIGHT_SLOPE * t + WEIGHT_FLOOR (the paper's omega(t) = 0.9 t + 0.1).
WEIGHT_SLOPE = 0.9
WEIGHT_FLOOR = 0.1


@dataclass(frozen=True)
class ShortcutTargets:
    """One training batch of the shortcut objective: ``x_t`` [B, ...] network input, ``t`` [B] signal level,
    ``d`` [B] step size, ``v_target`` [B, ...] (detached), ``weight`` [B] = w(t), ``is_flow`` [B] True where
    d = d_min (plain flow-matching target)."""

    x_t: torch.Tensor
    t: torch.Tensor
    d: torch.Tensor
    v_target: torch.Tensor
    weight: torch.Tensor
    is_flow: torch.Tensor


def step_counts(k_max: int) -> tuple[int, ...]:
    """The step-count grid {1, 2, 4, ..., K_max}; ValueError unless K_max is a power of two >= 1."""
    if k_max < 1 or k_max & (k_max - 1):
        raise ValueError(f"K_max must be a power of two >= 1, got {k_max}")
    return tuple(2**i for i in range(k_max.bit_length()))


def _expand(values: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """[B] -> [B, 1, ..., 1] broadcastable against ``like``."""
    return values.reshape(values.shape[0], *([1] * (like.dim() - 1)))


def check_bootstrap_fraction(fraction: float) -> float:
    """``fraction`` in [0, 1]; ValueError naming the option otherwise."""
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"bootstrap fraction must lie in [0, 1], got {fraction}")
    return float(fraction)


def sample_step_and_time(
    batch: int, k_max: int, generator: torch.Generator | None = None, bootstrap_fraction: float = 1.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(d [B], t [B]): d ~ 1 / U{1, 2, 4, ..., K_max} for the first ``round(bootstrap_fraction * B)`` samples and
    d = d_min = 1 / K_max for the rest, then t ~ U{0, d, 2d, ..., 1 - d} (float32, CPU)."""
    counts = torch.tensor(step_counts(k_max), dtype=torch.float32)
    k = counts[torch.randint(len(counts), (batch,), generator=generator)]
    k[int(round(check_bootstrap_fraction(bootstrap_fraction) * batch)) :] = float(k_max)
    d = 1.0 / k
    t = torch.floor(torch.rand(batch, generator=generator) * k).clamp(max=k - 1) * d
    return d, t


def shortcut_targets(
    velocity: VelocityFn,
    x1: torch.Tensor,
    k_max: int,
    generator: torch.Generator | None = None,
    bootstrap_fraction: float = 1.0,
) -> ShortcutTargets:
    """Inputs and targets for ``E[w(t) || phi(x_t, t, d) - v_target ||^2]`` from clean latents ``x1`` [B, ...].

    ``velocity`` is the teacher (the trained network itself in the paper, or an EMA copy); ``bootstrap_fraction``
    of the batch draws d from the whole grid (1: the paper's shortcut forcing; 0: plain flow matching, stage 1).
    """
    batch, device = x1.shape[0], x1.device
    # 1. x_0 ~ N(0, I) and x_t = t x_1 + (1 - t) x_0.
    x0 = torch.randn(x1.shape, generator=generator, dtype=x1.dtype).to(device)
    # 2. d ~ 1 / U{1, 2, 4, ..., K_max}, t ~ U{0, d, ..., 1 - d}; d_min = 1 / K_max.
    d, t = (v.to(device=device, dtype=x1.dtype) for v in sample_step_and_time(batch, k_max, generator, bootstrap_fraction))
    x_t = _expand(t, x1) * x1 + (1 - _expand(t, x1)) * x0
    d_min = 1.0 / k_max
    is_flow = d <= d_min
    # 3. d = d_min: the flow-matching velocity v = x_1 - x_0.
    v_target = x1 - x0
    # 4. d > d_min: two teacher half-steps, target sg((v_1 + v_2) / 2).
    if not bool(is_flow.all()):
        with torch.no_grad():
            half = d / 2
            v1 = velocity(x_t, t, half)
            x_mid = x_t + v1 * _expand(half, x_t)
            v2 = velocity(x_mid, t + half, half)
            v_teacher = (v1 + v2) / 2
        v_target = torch.where(_expand(is_flow, x1), v_target, v_teacher.to(v_target.dtype))
    # 5. w(t) = 0.9 t + 0.1.
    weight = WEIGHT_SLOPE * t + WEIGHT_FLOOR
    return ShortcutTargets(x_t=x_t, t=t, d=d, v_target=v_target.detach(), weight=weight, is_flow=is_flow)


def shortcut_loss(prediction: torch.Tensor, targets: ShortcutTargets) -> torch.Tensor:
    """Scalar ``mean_B[w(t) * mean((phi - v_target)^2)]`` for ``prediction`` [B, ...] = phi(x_t, t, d)."""
    per_sample = (prediction.float() - targets.v_target.float()).pow(2).flatten(1).mean(dim=1)
    return (targets.weight * per_sample).mean()


def integrate(velocity: VelocityFn, noise: torch.Tensor, steps: int) -> torch.Tensor:
    """Euler from t = 0 to 1 in ``steps`` equal steps of size d = 1 / steps, asking phi for step size d."""
    step_counts(steps)
    x = noise
    d = torch.full((noise.shape[0],), 1.0 / steps, dtype=noise.dtype, device=noise.device)
    for k in range(steps):
        x = x + velocity(x, d * k, d) * _expand(d, x)
    return x
