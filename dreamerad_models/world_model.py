"""Shortcut Forcing World Model (SF-WM): latent history + actions -> next-frame latent, in 1 .. K_max steps.

Shapes: ``B`` batch, ``P`` history frames, ``L`` latent tokens, ``C`` latent channels, ``D`` model width,
``F`` rollout frames. Following DreamerAD (after Epona, Zhang et al., ICCV 2025):

1. ``Z [B, P, L, C]`` is projected to ``[B, P, L, D]``; the actions ``A [B, P, 3]`` (dx, dy, dtheta of each frame
   to the next) become ``a = MLP(A) [B, P, 3, D]``; concatenated along tokens they give ``E [B, P, L + 3, D]``.
2. A spatio-temporal transformer (causal over frames, full over tokens) mixes ``E``; its last frame is the
   condition ``F [B, L + 3, D]``.
3. A DiT-style velocity network ``phi(x_t, t, d | F) -> [B, L, C]`` is conditioned on the signal level ``t`` and the
   step size ``d`` through two timestep embeddings (adaLN-Zero) and on ``F`` through cross-attention; with
   ``token_condition`` also by adding F's L latent tokens (projected) to its input tokens, as video diffusion
   models concatenate the conditioning frame's latent to the noisy one (the paper does not say how F enters).
4. Rollout predicts frame after frame with ``steps`` in {1, 2, 4, ..., K_max} Euler steps of size 1 / steps.
   With ``residual_target`` the flow generates the change from the last history frame, ``z_next - z_last``, and
   the rollout adds it back (an option; the paper's model generates ``z_next`` itself).

The noise schedule and training targets live in ``dreamerad_models.shortcut``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Callable

import torch
import torch.nn as nn
import torch.nn.functional as F

from dreamerad_models.shortcut import integrate, step_counts


@dataclass(frozen=True)
class WorldModelConfig:
    """SF-WM sizes: latent ``[L, C]`` per frame, ``P`` history frames, width ``D``, layer and head counts."""

    latent_tokens: int = 64  # L
    latent_channels: int = 8  # C
    history_frames: int = 4  # P (-1.5 s .. 0 s at 2 Hz)
    action_dim: int = 3  # dx, dy, dtheta
    width: int = 64  # D
    heads: int = 4
    temporal_layers: int = 2  # spatio-temporal condition blocks
    dit_layers: int = 2  # velocity-network blocks
    mlp_ratio: float = 4.0
    max_steps: int = 8  # K_max
    rollout_frames: int = 8  # F (0.5 s .. 4 s)
    frequency_dim: int = 256  # sinusoidal features of t and d
    token_condition: bool = False  # also add F's L latent tokens to phi's input tokens, token by token
    residual_target: bool = False  # the flow generates z_next - z_last (the rollout adds z_last back)

    def validate(self) -> None:
        """Positive sizes, width divisible by heads, K_max a power of two."""
        for name in ("latent_tokens", "latent_channels", "history_frames", "width", "heads", "rollout_frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"WorldModelConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.width % self.heads:
            raise ValueError(f"WorldModelConfig.width {self.width} is not divisible by heads {self.heads}")
        step_counts(self.max_steps)


class Mlp(nn.Module):
    """``[..., D] -> [..., D]`` two-layer GELU MLP of hidden width ``mlp_ratio * D``."""

    def __init__(self, width: int, mlp_ratio: float) -> None:
        super().__init__()
        hidden = int(width * mlp_ratio)
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x), approximate="tanh"))


class Attention(nn.Module):
    """Multi-head attention ``q [N, S, D], kv [N, S', D] -> [N, S, D]``; causal, or ``mask [S, S']`` bool (True = may
    attend)."""

    def __init__(self, width: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def forward(
        self, x: torch.Tensor, context: torch.Tensor | None = None, causal: bool = False, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        context = x if context is None else context
        n, s, d = x.shape
        q = self.q(x).view(n, s, self.heads, d // self.heads).transpose(1, 2)
        k, v = self.kv(context).view(n, context.shape[1], 2, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=causal)
        return self.out(y.transpose(1, 2).reshape(n, s, d))


class SpaceTimeBlock(nn.Module):
    """``[B, P, S, D] -> [B, P, S, D]``: causal attention over frames per token, full attention over tokens per
    frame, MLP; pre-norm residuals."""

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        d = config.width
        self.norm_time, self.norm_space, self.norm_mlp = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.time_attn = Attention(d, config.heads)
        self.space_attn = Attention(d, config.heads)
        self.mlp = Mlp(d, config.mlp_ratio)

    def forward(self, e: torch.Tensor, last_only: bool = False) -> torch.Tensor:
        """``last_only``: return only the last frame ``[B, 1, S, D]``. Causal time attention lets the last frame see
        every frame, and space attention and MLP act per frame, so this equals the full output's last frame while
        skipping the other frames' space attention and MLP (the condition encoder's last block needs no more)."""
        b, p, s, d = e.shape
        per_token = e.transpose(1, 2).reshape(b * s, p, d)
        if last_only:
            normed = self.norm_time(per_token)
            per_token = per_token[:, -1:] + self.time_attn(normed[:, -1:], normed)
            p = 1
        else:
            per_token = per_token + self.time_attn(self.norm_time(per_token), causal=True)
        e = per_token.view(b, s, p, d).transpose(1, 2).reshape(b * p, s, d)
        e = e + self.space_attn(self.norm_space(e))
        e = e + self.mlp(self.norm_mlp(e))
        return e.view(b, p, s, d)


class ConditionEncoder(nn.Module):
    """History latents ``Z [B, P, L, C]`` and actions ``A [B, P, 3]`` -> condition ``F [B, L + 3, D]``."""

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        d = config.width
        self.action_dim = config.action_dim
        self.latent_in = nn.Linear(config.latent_channels, d)  # temporal projection Z -> Z_proj
        self.action_mlp = nn.Sequential(nn.Linear(config.action_dim, d), nn.SiLU(), nn.Linear(d, config.action_dim * d))
        self.token_pos = nn.Parameter(torch.zeros(config.latent_tokens + config.action_dim, d))
        self.frame_pos = nn.Parameter(torch.zeros(config.history_frames, d))
        self.blocks = nn.ModuleList(SpaceTimeBlock(config) for _ in range(config.temporal_layers))
        self.norm = nn.LayerNorm(d)
        nn.init.normal_(self.token_pos, std=0.02)
        nn.init.normal_(self.frame_pos, std=0.02)

    def forward(self, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        b, p = latents.shape[:2]
        # 1. Z_proj [B, P, L, D] and a = MLP(A) [B, P, 3, D]; E = concat along tokens [B, P, L + 3, D].
        z_proj = self.latent_in(latents)
        a = self.action_mlp(actions).view(b, p, self.action_dim, -1)
        e = torch.cat([z_proj, a], dim=2) + self.token_pos + self.frame_pos[:p, None, :]
        # 2. Spatio-temporal mixing; the last frame is the condition F (the last block computes only that frame).
        for i, block in enumerate(self.blocks):
            e = block(e, last_only=i == len(self.blocks) - 1)
        return self.norm(e[:, -1])


def timestep_features(values: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal features ``[B] in [0, 1] -> [B, dim]`` of ``1000 * values`` (DiT's timestep embedding)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=values.device) / half)
    angles = 1000.0 * values.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(angles), torch.sin(angles)], dim=-1)


class TimestepEmbedder(nn.Module):
    """``[B] -> [B, D]``: sinusoidal features then a two-layer SiLU MLP."""

    def __init__(self, width: int, frequency_dim: int) -> None:
        super().__init__()
        self.frequency_dim = frequency_dim
        self.mlp = nn.Sequential(nn.Linear(frequency_dim, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, values: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_features(values, self.frequency_dim))


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """adaLN: ``x [B, S, D] * (1 + scale [B, D]) + shift [B, D]``."""
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    """``x [B, L, D], c [B, D], F [B, L + 3, D] -> [B, L, D]``: adaLN-Zero self-attention, cross-attention to F, MLP."""

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        d = config.width
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False)
        self.norm_cross = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False)
        self.self_attn = Attention(d, config.heads)
        self.cross_attn = Attention(d, config.heads)
        self.mlp = Mlp(d, config.mlp_ratio)
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(d, 6 * d))
        nn.init.zeros_(self.ada[-1].weight)
        nn.init.zeros_(self.ada[-1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada(c).chunk(6, dim=-1)
        x = x + gate1[:, None] * self.self_attn(modulate(self.norm1(x), shift1, scale1))
        x = x + self.cross_attn(self.norm_cross(x), cond)
        return x + gate2[:, None] * self.mlp(modulate(self.norm2(x), shift2, scale2))


class VelocityNet(nn.Module):
    """phi: ``x_t [B, L, C], t [B], d [B], F [B, L + 3, D] -> v [B, L, C]``."""

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        d = config.width
        self.x_in = nn.Linear(config.latent_channels, d)
        self.pos = nn.Parameter(torch.zeros(config.latent_tokens, d))
        self.latent_tokens = config.latent_tokens
        self.cond_in = nn.Linear(d, d) if config.token_condition else None
        self.t_embed = TimestepEmbedder(d, config.frequency_dim)  # signal level t
        self.d_embed = TimestepEmbedder(d, config.frequency_dim)  # step size d
        self.blocks = nn.ModuleList(DiTBlock(config) for _ in range(config.dit_layers))
        self.norm_out = nn.LayerNorm(d, elementwise_affine=False)
        self.ada_out = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
        self.out = nn.Linear(d, config.latent_channels)
        nn.init.normal_(self.pos, std=0.02)
        for layer in (self.ada_out[-1], self.out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, d: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        c = self.t_embed(t) + self.d_embed(d)
        x = self.x_in(x_t) + self.pos
        if self.cond_in is not None:  # token i of the next frame sees token i of the condition directly
            x = x + self.cond_in(cond[:, : self.latent_tokens])
        for block in self.blocks:
            x = block(x, c, cond)
        shift, scale = self.ada_out(c).chunk(2, dim=-1)
        return self.out(modulate(self.norm_out(x), shift, scale))


class WorldModel(nn.Module):
    """SF-WM: condition encoder + velocity network; ``rollout`` predicts F future latents autoregressively."""

    def __init__(self, config: WorldModelConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        self.encoder = ConditionEncoder(config)
        self.velocity_net = VelocityNet(config)

    def condition(self, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``Z [B, P, L, C], A [B, P, 3] -> F [B, L + 3, D]``."""
        return self.encoder(latents, actions)

    def velocity(self, x_t: torch.Tensor, t: torch.Tensor, d: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """phi(x_t [B, L, C], t [B], d [B] | F [B, L + 3, D]) -> [B, L, C]."""
        return self.velocity_net(x_t, t, d, cond)

    def forward(
        self, latents: torch.Tensor, actions: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor, d: torch.Tensor
    ) -> torch.Tensor:
        """Velocity for the next frame: ``Z [B, P, L, C], A [B, P, 3], x_t [B, L, C], t [B], d [B] -> [B, L, C]``."""
        return self.velocity(x_t, t, d, self.condition(latents, actions))

    def flow_target(self, latents: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """The x_1 the flow generates for the next frame ``target [B, L, C]`` after history ``Z [B, P, L, C]``:
        the frame itself, or with ``residual_target`` its change from the last history frame."""
        return target - latents[:, -1] if self.config.residual_target else target

    def next_frame(self, latents: torch.Tensor, x1: torch.Tensor) -> torch.Tensor:
        """Inverse of ``flow_target``: a generated ``x1 [B, L, C]`` -> the next frame's latent."""
        return latents[:, -1] + x1 if self.config.residual_target else x1

    def velocity_fn(self, cond: torch.Tensor) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
        """phi with the condition bound: ``(x_t, t, d) -> v`` for ``dreamerad_models.shortcut``."""
        return lambda x_t, t, d: self.velocity(x_t, t, d, cond)

    @torch.no_grad()
    def rollout(
        self,
        latents: torch.Tensor,
        actions: torch.Tensor,
        steps: int = 1,
        generator: torch.Generator | None = None,
        step_input: float | None = None,
    ) -> torch.Tensor:
        """``Z [B, P, L, C]`` history and ``A [B, P + F - 1, 3]`` actions (frame -P+1 .. F-1, each to the next
        frame) -> ``[B, F, L, C]`` predicted future latents, each frame in ``steps`` Euler steps. The network is
        told the step size d = 1 / steps, or ``step_input`` when given (a plain flow-matching model only ever saw
        d = d_min, so it is sampled with ``step_input = 1 / K_max`` whatever the Euler step)."""
        cfg = self.config
        if steps not in step_counts(cfg.max_steps):
            raise ValueError(f"steps must be one of {step_counts(cfg.max_steps)}, got {steps}")
        p, frames = cfg.history_frames, actions.shape[1] - cfg.history_frames + 1
        if latents.shape[1] != p or frames < 1:
            raise ValueError(f"rollout needs {p} history frames and >= {p} actions, got {latents.shape[1]}, {actions.shape[1]}")
        window, future = latents, []
        for k in range(frames):
            cond = self.condition(window, actions[:, k : k + p])
            noise = torch.randn(latents[:, 0].shape, generator=generator, dtype=latents.dtype).to(latents.device)
            velocity = self.velocity_fn(cond)
            if step_input is not None:
                velocity = _fixed_step_input(velocity, step_input)
            nxt = self.next_frame(window, integrate(velocity, noise, steps))
            future.append(nxt)
            window = torch.cat([window[:, 1:], nxt[:, None]], dim=1)
        return torch.stack(future, dim=1)


def _fixed_step_input(
    velocity: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor], d_input: float
) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
    """phi that ignores the requested step size and is always told ``d_input``."""
    return lambda x_t, t, d: velocity(x_t, t, torch.full_like(d, d_input))


def tiny() -> WorldModelConfig:
    """CPU-sized model for tests: L = 64, C = 8, D = 64, 2 + 2 layers."""
    return WorldModelConfig()


def base() -> WorldModelConfig:
    """Single-GPU model for the BEV autoencoder's ``base`` latents: L = 64, C = 16, D = 512, 6 + 6 layers."""
    return WorldModelConfig(latent_tokens=64, latent_channels=16, width=512, heads=8, temporal_layers=6, dit_layers=6)


def paper() -> WorldModelConfig:
    """DreamerAD/Epona scale: DCAE latents L = 512, C = 32 (a 512 x 1024 image), 2048-wide transformers as in
    Epona's public configuration (Zhang et al., ICCV 2025, github.com/Kevin-thu/Epona); 16 heads, 12 + 12 layers."""
    return WorldModelConfig(
        latent_tokens=512, latent_channels=32, width=2048, heads=16, temporal_layers=12, dit_layers=12
    )


#: Preset name -> config factory.
PRESETS: dict[str, Callable[[], WorldModelConfig]] = {"tiny": tiny, "base": base, "paper": paper}


def config_from_dict(data: dict[str, Any]) -> WorldModelConfig:
    """Inverse of ``dataclasses.asdict`` (checkpoints store the config as a dict)."""
    return WorldModelConfig(**data)


def config_to_dict(config: WorldModelConfig) -> dict[str, Any]:
    """JSON-ready dict of a config."""
    return asdict(config)
