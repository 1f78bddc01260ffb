"""Autoregressive Dense Reward Model (AD-RM): latent history + imagined future + trajectory -> reward logits.

Shapes: ``B`` batch, ``L`` latent tokens, ``C`` latent channels, ``D`` model width, ``l`` compressed tokens per
frame, ``T = 8`` reward steps (t = 1 .. 8 at 0.5 s), ``K = 8`` reward dimensions in METRIC_COLUMNS order (nc, dac,
ddc, tlc, ep, ttc, lk, hc). Following DreamerAD ("Reward Model Training"):

1. ``his_enc``: an MLP over the tokens of every frame of concat[z_-3 .. z_0, z^_1 .. z^_8] ``[B, 12, L, C]`` ->
   ``[B, 12, L, D]`` (plus token and frame embeddings).
2. Learnable-query compression: ``l`` queries cross-attend to the ``L`` tokens of each frame -> ``[B, 12, l, D]``.
3. Reward queries ``Q_r = Q_base + C_dyn``: eight learnable bases ``Q_base [K, D]`` and, per step t,
   ``C_dyn = MLP_traj(traj_0:t) + Emb_step(t)`` where ``traj_0:t`` is the candidate's poses ``[8, 3]`` with the
   poses after t zeroed -> ``Q_r [B, T, K, D]``.
4. Cross-attention of ``Q_r`` to ``his_-3:t`` (the compressed tokens of frames -3 .. t only: autoregressive), MLP
   blocks, and an MLP head -> one logit per (step, dimension) ``[B, T, K]``.

Frames after t never reach step t (masked in step 4, zeroed in step 3), so all eight steps run in one pass.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable

import torch
import torch.nn as nn

from dreamerad_models.world_model import Attention, Mlp

#: Reward dimensions (METRIC_COLUMNS order) and reward steps (horizons 0.5 .. 4.0 s).
REWARD_DIMENSIONS = 8
REWARD_STEPS = 8


@dataclass(frozen=True)
class RewardModelConfig:
    """AD-RM sizes: latent ``[L, C]`` per frame (must match the world model), width ``D``, ``l`` compressed tokens
    per frame, reward-query blocks; positions are divided by ``position_scale_m`` before MLP_traj."""

    latent_tokens: int = 64  # L
    latent_channels: int = 8  # C
    history_frames: int = 4  # frames -3 .. 0
    reward_steps: int = REWARD_STEPS  # T (0.5 s .. 4 s)
    reward_dimensions: int = REWARD_DIMENSIONS  # K (nc, dac, ddc, tlc, ep, ttc, lk, hc)
    pose_dim: int = 3  # x [m], y [m], heading [rad]
    width: int = 32  # D
    compressed_tokens: int = 8  # l
    heads: int = 4
    layers: int = 2  # cross-attention + MLP blocks of the reward queries
    mlp_ratio: float = 4.0
    position_scale_m: float = 10.0

    @property
    def frames(self) -> int:
        """History plus imagined frames (12)."""
        return self.history_frames + self.reward_steps

    def validate(self) -> None:
        """Positive sizes, width divisible by heads (ValueError naming the field otherwise)."""
        for name in ("latent_tokens", "latent_channels", "history_frames", "reward_steps", "reward_dimensions",
                     "width", "compressed_tokens", "heads", "layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"RewardModelConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.width % self.heads:
            raise ValueError(f"RewardModelConfig.width {self.width} is not divisible by heads {self.heads}")
        if not self.position_scale_m > 0:
            raise ValueError(f"RewardModelConfig.position_scale_m must be > 0, got {self.position_scale_m}")


class QueryBlock(nn.Module):
    """``q [N, S, D], context [N, S', D] -> [N, S, D]``: pre-norm cross-attention then MLP, residual."""

    def __init__(self, width: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm_q, self.norm_mlp = nn.LayerNorm(width), nn.LayerNorm(width)
        self.attn = Attention(width, heads)
        self.mlp = Mlp(width, mlp_ratio)

    def forward(self, q: torch.Tensor, context: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        q = q + self.attn(self.norm_q(q), context, mask=mask)
        return q + self.mlp(self.norm_mlp(q))


class HistoryEncoder(nn.Module):
    """his_enc + compression: frames ``[B, F, L, C]`` -> compressed history tokens ``[B, F, l, D]``."""

    def __init__(self, config: RewardModelConfig) -> None:
        super().__init__()
        d = config.width
        self.mlp = nn.Sequential(nn.Linear(config.latent_channels, d), nn.GELU(approximate="tanh"), nn.Linear(d, d))
        self.token_pos = nn.Parameter(torch.zeros(config.latent_tokens, d))
        self.frame_pos = nn.Parameter(torch.zeros(config.frames, d))
        self.queries = nn.Parameter(torch.zeros(config.compressed_tokens, d))
        self.norm_tokens = nn.LayerNorm(d)
        self.compress = QueryBlock(d, config.heads, config.mlp_ratio)
        for p in (self.token_pos, self.frame_pos, self.queries):
            nn.init.normal_(p, std=0.02)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        b, f, n, _ = frames.shape
        # 1. his_enc: per-token MLP, token embedding, frame embedding -> [B, F, L, D].
        tokens = self.mlp(frames) + self.token_pos + self.frame_pos[:f, None, :]
        # 2. Per-frame learnable-query compression L -> l: [B * F, l, D] queries attend to [B * F, L, D].
        tokens = self.norm_tokens(tokens.reshape(b * f, n, -1))
        queries = self.queries.expand(b * f, -1, -1)
        return self.compress(queries, tokens).view(b, f, self.queries.shape[0], -1) + self.frame_pos[:f, None, :]


class RewardModel(nn.Module):
    """AD-RM: ``forward(history [B, 4, L, C], imagined [B, 8, L, C], poses [B, 8, 3]) -> logits [B, 8, 8]``
    (steps t = 1 .. 8, dimensions in METRIC_COLUMNS order); step t sees frames -3 .. t and poses 1 .. t only."""

    def __init__(self, config: RewardModelConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        d, t, k = config.width, config.reward_steps, config.reward_dimensions
        self.history = HistoryEncoder(config)
        self.norm_history = nn.LayerNorm(d)
        self.q_base = nn.Parameter(torch.zeros(k, d))
        self.traj_mlp = nn.Sequential(nn.Linear(t * config.pose_dim, d), nn.GELU(approximate="tanh"), nn.Linear(d, d))
        self.step_embed = nn.Embedding(t, d)
        self.blocks = nn.ModuleList(QueryBlock(d, config.heads, config.mlp_ratio) for _ in range(config.layers))
        self.head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(approximate="tanh"), nn.Linear(d, 1))
        nn.init.normal_(self.q_base, std=0.02)
        nn.init.normal_(self.step_embed.weight, std=0.02)
        # steps_seen[t - 1, j] = pose j (frame j + 1) is part of traj_0:t.
        steps_seen = torch.arange(t)[None, :] <= torch.arange(t)[:, None]
        # frames_seen[t - 1, f] = frame index f (frame f - 3) is part of his_-3:t.
        frames_seen = torch.arange(config.frames)[None, :] <= config.history_frames - 1 + torch.arange(1, t + 1)[:, None]
        mask = frames_seen.repeat_interleave(config.compressed_tokens, dim=1).repeat_interleave(k, dim=0)
        self.register_buffer("steps_seen", steps_seen, persistent=False)
        self.register_buffer("attention_mask", mask, persistent=False)  # [T * K, F * l]

    def check_inputs(self, history: torch.Tensor, imagined: torch.Tensor, poses: torch.Tensor) -> None:
        """ValueError naming the argument whose shape differs from [B, 4, L, C], [B, 8, L, C], [B, 8, 3]."""
        cfg = self.config
        b = history.shape[0] if history.ndim else -1
        expected = {
            "history": (history, (b, cfg.history_frames, cfg.latent_tokens, cfg.latent_channels)),
            "imagined": (imagined, (b, cfg.reward_steps, cfg.latent_tokens, cfg.latent_channels)),
            "poses": (poses, (b, cfg.reward_steps, cfg.pose_dim)),
        }
        for name, (tensor, shape) in expected.items():
            if tuple(tensor.shape) != shape:
                raise ValueError(f"RewardModel {name}: shape {list(tensor.shape)}, expected {list(shape)} "
                                 f"(B, frames, L, C from the model config)")

    def reward_queries(self, poses: torch.Tensor) -> torch.Tensor:
        """``poses [B, T, 3]`` -> ``Q_r = Q_base + MLP_traj(traj_0:t) + Emb_step(t)`` ``[B, T, K, D]``."""
        scale = poses.new_tensor([self.config.position_scale_m, self.config.position_scale_m, 1.0])
        seen = (poses / scale)[:, None, :, :] * self.steps_seen[None, :, :, None]  # [B, T, T, 3], poses after t zeroed
        c_dyn = self.traj_mlp(seen.flatten(2)) + self.step_embed.weight[None]  # [B, T, D]
        return self.q_base[None, None] + c_dyn[:, :, None, :]

    def forward(self, history: torch.Tensor, imagined: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """``history [B, 4, L, C], imagined [B, 8, L, C], poses [B, 8, 3]`` -> logits ``[B, 8, 8]``."""
        self.check_inputs(history, imagined, poses)
        cfg = self.config
        b = history.shape[0]
        # 1-2. his_-3:8: per-frame encoding and compression, flattened to [B, F * l, D].
        his = self.norm_history(self.history(torch.cat([history, imagined], dim=1)).flatten(1, 2))
        # 3. Reward queries [B, T * K, D].
        q = self.reward_queries(poses).flatten(1, 2)
        # 4. Cross-attention to frames -3 .. t only, then the head.
        for block in self.blocks:
            q = block(q, his, self.attention_mask)
        return self.head(q).view(b, cfg.reward_steps, cfg.reward_dimensions)


def tiny() -> RewardModelConfig:
    """CPU-sized AD-RM for the ``tiny`` world model's latents: L = 64, C = 8, D = 32, l = 8, 2 blocks."""
    return RewardModelConfig()


def base() -> RewardModelConfig:
    """Single-GPU AD-RM for the ``base`` world model's latents: L = 64, C = 16, D = 256, l = 32, 4 blocks."""
    return RewardModelConfig(latent_tokens=64, latent_channels=16, width=256, compressed_tokens=32, heads=8, layers=4)


def paper() -> RewardModelConfig:
    """DreamerAD scale: DCAE latents L = 512, C = 32 compressed to l = 32 (the paper's numbers); D = 1024, 16 heads
    and 4 blocks are our choice (the paper gives no width or depth for AD-RM)."""
    return RewardModelConfig(latent_tokens=512, latent_channels=32, width=1024, compressed_tokens=32, heads=16, layers=4)


#: Preset name -> config factory (names match ``world_model.PRESETS``: each fits that world model's latents).
PRESETS: dict[str, Callable[[], RewardModelConfig]] = {"tiny": tiny, "base": base, "paper": paper}


def config_from_dict(data: dict[str, Any]) -> RewardModelConfig:
    """Inverse of ``dataclasses.asdict`` (checkpoints store the config as a dict)."""
    return RewardModelConfig(**data)


def config_to_dict(config: RewardModelConfig) -> dict[str, Any]:
    """JSON-ready dict of a config."""
    return asdict(config)
