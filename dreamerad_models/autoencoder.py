"""BEV raster autoencoder: raster ``[B, 6, H, W]`` uint8 -> latent tokens ``[B, L, C]`` -> raster logits ``[B, 6, H, W]``.

``L = (H / 2^n) * (W / 2^n)`` for ``n`` stride-2 stages, ``C`` latent channels; tokens are the latent grid in
row-major order, so a latent shard written from it has the same ``[L, C]`` layout as camera latents.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Callable, Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F


@dataclass(frozen=True)
class AutoencoderConfig:
    """Raster ``in_channels x image_px x image_px``; one stride-2 stage per entry of ``widths``; ``latent_channels`` C."""

    in_channels: int = 6
    image_px: int = 64
    widths: tuple[int, ...] = (16, 32, 32, 32)
    latent_channels: int = 8

    @property
    def grid_px(self) -> int:
        """Side of the latent grid."""
        return self.image_px // 2 ** len(self.widths)

    @property
    def latent_tokens(self) -> int:
        """L = grid_px ** 2."""
        return self.grid_px**2

    def validate(self) -> None:
        """At least one stage; image side divisible by 2 ** stages."""
        if not self.widths or self.image_px % 2 ** len(self.widths):
            raise ValueError(f"AutoencoderConfig: image_px {self.image_px} must be divisible by 2 ** {len(self.widths)}")


def _stage(cin: int, cout: int, transpose: bool) -> nn.Sequential:
    conv = nn.ConvTranspose2d(cin, cout, 4, 2, 1) if transpose else nn.Conv2d(cin, cout, 4, 2, 1)
    return nn.Sequential(conv, nn.GroupNorm(1, cout), nn.SiLU(), nn.Conv2d(cout, cout, 3, 1, 1), nn.SiLU())


class Autoencoder(nn.Module):
    """Conv encoder/decoder; ``encode`` gives ``[B, L, C]`` tokens, ``decode`` per-channel occupancy logits."""

    def __init__(self, config: AutoencoderConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        widths = config.widths
        chans_in = (config.in_channels, *widths[:-1])
        self.encoder = nn.Sequential(*[_stage(a, b, False) for a, b in zip(chans_in, widths)])
        self.to_latent = nn.Conv2d(widths[-1], config.latent_channels, 1)
        self.from_latent = nn.Conv2d(config.latent_channels, widths[-1], 1)
        rev = widths[::-1]
        self.decoder = nn.Sequential(*[_stage(a, b, True) for a, b in zip(rev, (*rev[1:], rev[-1]))])
        self.to_logits = nn.Conv2d(rev[-1], config.in_channels, 3, 1, 1)

    @staticmethod
    def normalise(raster: torch.Tensor) -> torch.Tensor:
        """uint8 raster ``[B, 6, H, W]`` -> float in {0, 1}."""
        return (raster > 0).float()

    def encode(self, raster: torch.Tensor) -> torch.Tensor:
        """``[B, 6, H, W]`` uint8 or float -> latent tokens ``[B, L, C]``."""
        x = self.normalise(raster) if raster.dtype == torch.uint8 else raster
        z = torch.tanh(self.to_latent(self.encoder(x)))
        return z.flatten(2).transpose(1, 2)

    def decode(self, tokens: torch.Tensor) -> torch.Tensor:
        """Latent tokens ``[B, L, C]`` -> raster logits ``[B, 6, H, W]``."""
        b, g = tokens.shape[0], self.config.grid_px
        z = tokens.transpose(1, 2).reshape(b, self.config.latent_channels, g, g)
        return self.to_logits(self.decoder(self.from_latent(z)))

    def forward(self, raster: torch.Tensor) -> torch.Tensor:
        """Raster ``[B, 6, H, W]`` -> reconstruction logits ``[B, 6, H, W]``."""
        return self.decode(self.encode(raster))


#: Default weight of an occupied pixel per BEV channel (drivable, lanes, route, red lights, agents, ego): sparse
#: channels weigh more so that a small latent grid keeps agents and red lights (docs/world_model.md, the study).
CHANNEL_POSITIVE_WEIGHTS: tuple[float, ...] = (1.0, 2.0, 5.0, 20.0, 20.0, 5.0)


def reconstruction_loss(
    logits: torch.Tensor, raster: torch.Tensor, positive_weight: float | Sequence[float] = 1.0
) -> torch.Tensor:
    """Scalar binary cross-entropy of logits ``[B, 6, H, W]`` against the raster's occupancy; occupied pixels
    weigh ``positive_weight``, one value for every channel or one per channel (> 1 keeps small, sparse objects
    such as agents from vanishing)."""
    channels = logits.shape[1]
    weights = [float(positive_weight)] * channels if isinstance(positive_weight, (int, float)) else list(positive_weight)
    if len(weights) != channels:
        raise ValueError(f"positive_weight: {len(weights)} values for {channels} raster channels")
    weight = torch.tensor(weights, dtype=logits.dtype, device=logits.device).view(channels, 1, 1)
    return F.binary_cross_entropy_with_logits(logits, Autoencoder.normalise(raster), pos_weight=weight)


def tiny() -> AutoencoderConfig:
    """64 px raster -> L = 64 tokens (8 x 8) of C = 8: matches the ``tiny`` world model (a 4 x 4 grid cannot hold
    agents, docs/world_model.md)."""
    return AutoencoderConfig(widths=(16, 32, 32))


def base() -> AutoencoderConfig:
    """64 px raster -> L = 64 tokens (8 x 8) of C = 16: matches the ``base`` world model."""
    return AutoencoderConfig(widths=(32, 64, 128), latent_channels=16)


#: Preset name -> config factory.
PRESETS: dict[str, Callable[[], AutoencoderConfig]] = {"tiny": tiny, "base": base}


def config_to_dict(config: AutoencoderConfig) -> dict[str, Any]:
    """JSON-ready dict of a config."""
    return asdict(config)


def config_from_dict(data: dict[str, Any]) -> AutoencoderConfig:
    """Inverse of ``config_to_dict`` (lists back to tuples)."""
    return AutoencoderConfig(**{**data, "widths": tuple(data["widths"])})
