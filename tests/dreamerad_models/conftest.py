"""Fixtures shared by the world-model tests."""

from __future__ import annotations

import numpy as np
import pytest

from dreamerad_data.latents import FRAMES, LatentFrame, latent_writer

#: Latent shape of the ``tiny`` presets.
TINY_L, TINY_C = 64, 8


@pytest.fixture(scope="module")
def drifting_latents(tmp_path_factory):
    """Six tiny-shaped clips whose latents drift with the action: frame f of clip k is 0.8 sin(f * speed_k + phase)."""
    path = tmp_path_factory.mktemp("drift") / "latents"
    phase = np.linspace(0, np.pi, TINY_L * TINY_C).reshape(TINY_L, TINY_C)
    with latent_writer(path, {"latent_tokens": TINY_L, "latent_channels": TINY_C}, 64) as writer:
        for k in range(6):
            speed = 0.2 + 0.1 * k
            for f in FRAMES:
                writer.write(LatentFrame(f"s{k}", 0, f, np.array([speed, 0.0, 0.0]), 0.8 * np.sin(f * speed + phase)))
    return path
