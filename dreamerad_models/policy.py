"""Trajectory policy: latent history and the ego's own past motion -> 8 ego-frame poses (the SFT and GRPO actor).

Shapes: ``B`` batch, ``P = 4`` history frames (-1.5 s .. 0 s), ``L`` latent tokens, ``C`` latent channels, ``D``
width, ``T = 8`` poses (0.5 .. 4 s). Inputs are only what the world model sees of the past:

* ``history [B, P, L, C]``: latents of frames -3..0 (the human clip's, i.e. what was observed);
* ``ego [B, 3, 3]``: the actions of frames -3..-1 (dx [m], dy [m], dtheta [rad] of each frame to the next, in that
  frame's ego coordinates). This is the ego state: speed, yaw rate and their change over the last 1.5 s. No scene
  arrays and no human future are read.

The head is deterministic (the simpler alternative to Epona's TrajDiT that the issue allows; GRPO makes it
stochastic as N(tau_act, sigma^2), ``dreamerad_models.grpo``):

1. latents -> ``[B, P * L, D]`` tokens (+ token and frame positions); the ego actions -> one ``[B, 1, D]`` token.
2. T learnable pose queries (+ the ego embedding) pass ``layers`` blocks: self-attention, cross-attention to the
   tokens, MLP (pre-norm residuals).
3. A linear head gives a residual ``[B, T, 3]`` scaled by ``pose_scale`` on top of a constant-velocity prior
   (x_t = t * |(dx, dy)| of frame -1, as NavSim's ConstantVelocityAgent): ``tau_act [B, T, 3]``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable

import torch
import torch.nn as nn

from dreamerad_models.world_model import Attention, Mlp


@dataclass(frozen=True)
class PolicyConfig:
    """Policy sizes: latent ``[L, C]`` per frame, ``P`` history frames, ``T`` output poses, width ``D``, heads,
    layers; ``pose_scale`` (x [m], y [m], heading [rad]) scales the ego input and the residual output."""

    latent_tokens: int = 64  # L
    latent_channels: int = 8  # C
    history_frames: int = 4  # P (-1.5 s .. 0 s)
    ego_frames: int = 3  # actions of frames -3..-1
    poses: int = 8  # T (0.5 .. 4 s)
    width: int = 64  # D
    heads: int = 4
    layers: int = 2
    mlp_ratio: float = 4.0
    pose_scale: tuple[float, float, float] = (5.0, 1.0, 0.1)

    def validate(self) -> None:
        """Positive sizes and width divisible by heads (ValueError naming the field)."""
        for name in ("latent_tokens", "latent_channels", "history_frames", "ego_frames", "poses", "width", "heads", "layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"PolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.width % self.heads:
            raise ValueError(f"PolicyConfig.width {self.width} is not divisible by heads {self.heads}")


class QueryBlock(nn.Module):
    """``q [B, T, D], context [B, S, D] -> [B, T, D]``: self-attention, cross-attention, MLP; pre-norm residuals."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        d = config.width
        self.norm_self, self.norm_cross, self.norm_context, self.norm_mlp = (nn.LayerNorm(d) for _ in range(4))
        self.self_attn = Attention(d, config.heads)
        self.cross_attn = Attention(d, config.heads)
        self.mlp = Mlp(d, config.mlp_ratio)

    def forward(self, q: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        q = q + self.self_attn(self.norm_self(q))
        q = q + self.cross_attn(self.norm_cross(q), self.norm_context(context))
        return q + self.mlp(self.norm_mlp(q))


def constant_velocity_prior(ego: torch.Tensor, poses: int, interval_frames: int = 1) -> torch.Tensor:
    """``ego [B, 3, 3]`` actions of frames -3..-1 -> ``[B, T, 3]`` poses (t * |(dx, dy)| of frame -1, 0, 0)."""
    step = ego[:, -1, :2].norm(dim=-1)
    t = torch.arange(1, poses + 1, dtype=ego.dtype, device=ego.device) * interval_frames
    prior = torch.zeros(ego.shape[0], poses, 3, dtype=ego.dtype, device=ego.device)
    prior[..., 0] = step[:, None] * t[None]
    return prior


class Policy(nn.Module):
    """Deterministic trajectory head: ``forward(history [B, P, L, C], ego [B, 3, 3]) -> tau_act [B, T, 3]``."""

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        d = config.width
        self.latent_in = nn.Linear(config.latent_channels, d)
        self.token_pos = nn.Parameter(torch.zeros(config.latent_tokens, d))
        self.frame_pos = nn.Parameter(torch.zeros(config.history_frames, d))
        self.ego_in = nn.Sequential(nn.Linear(3 * config.ego_frames, d), nn.SiLU(), nn.Linear(d, d))
        self.queries = nn.Parameter(torch.zeros(config.poses, d))
        self.blocks = nn.ModuleList(QueryBlock(config) for _ in range(config.layers))
        self.norm_out = nn.LayerNorm(d)
        self.head = nn.Linear(d, 3)
        self.register_buffer("scale", torch.tensor(config.pose_scale, dtype=torch.float32), persistent=False)
        for p in (self.token_pos, self.frame_pos, self.queries):
            nn.init.normal_(p, std=0.02)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def check_inputs(self, history: torch.Tensor, ego: torch.Tensor) -> None:
        """ValueError naming ``history`` or ``ego`` when a shape differs from the config's."""
        cfg = self.config
        expected = (cfg.history_frames, cfg.latent_tokens, cfg.latent_channels)
        if history.dim() != 4 or tuple(history.shape[1:]) != expected:
            raise ValueError(f"history: expected [B, {', '.join(map(str, expected))}], got {list(history.shape)}")
        if ego.dim() != 3 or tuple(ego.shape[1:]) != (cfg.ego_frames, 3) or ego.shape[0] != history.shape[0]:
            raise ValueError(f"ego: expected [{history.shape[0]}, {cfg.ego_frames}, 3], got {list(ego.shape)}")

    def forward(self, history: torch.Tensor, ego: torch.Tensor) -> torch.Tensor:
        self.check_inputs(history, ego)
        b, p = history.shape[:2]
        # 1. Tokens: latents [B, P * L, D] and the ego token [B, 1, D].
        z = self.latent_in(history) + self.token_pos + self.frame_pos[:p, None, :]
        ego_token = self.ego_in((ego / self.scale).flatten(1))[:, None]
        context = torch.cat([z.reshape(b, -1, z.shape[-1]), ego_token], dim=1)
        # 2. Pose queries attend to the context.
        q = self.queries[None].expand(b, -1, -1) + ego_token
        for block in self.blocks:
            q = block(q, context)
        # 3. Residual on the constant-velocity prior.
        return constant_velocity_prior(ego, self.config.poses) + self.head(self.norm_out(q)) * self.scale


def tiny() -> PolicyConfig:
    """CPU-sized policy for the world model's tiny latents: L = 64, C = 8, D = 64, 2 blocks."""
    return PolicyConfig()


def base() -> PolicyConfig:
    """Single-GPU policy for the autoencoder's base latents: L = 64, C = 16, D = 256, 4 blocks."""
    return PolicyConfig(latent_tokens=64, latent_channels=16, width=256, heads=8, layers=4)


def paper() -> PolicyConfig:
    """DCAE latents L = 512, C = 32 (Epona's scale); D = 1024, 16 heads, 6 blocks."""
    return PolicyConfig(latent_tokens=512, latent_channels=32, width=1024, heads=16, layers=6)


#: Preset name -> config factory.
PRESETS: dict[str, Callable[[], PolicyConfig]] = {"tiny": tiny, "base": base, "paper": paper}


def config_from_dict(data: dict[str, Any]) -> PolicyConfig:
    """Inverse of ``config_to_dict`` (tuples restored)."""
    data = dict(data)
    data["pose_scale"] = tuple(data.get("pose_scale", PolicyConfig.pose_scale))
    return PolicyConfig(**data)


def config_to_dict(config: PolicyConfig) -> dict[str, Any]:
    """JSON-ready dict of a config."""
    out = asdict(config)
    out["pose_scale"] = list(config.pose_scale)
    return out
