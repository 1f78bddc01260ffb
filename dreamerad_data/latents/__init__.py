"""Latent shards: per-frame latent tokens of a scene (any encoder: BEV autoencoder, DCAE/Epona camera latents)."""

from dreamerad_data.latents.reader import (
    LatentClip,
    LatentShardError,
    iter_latent_clips,
    latent_writer,
    read_latent_clips,
)
from dreamerad_data.latents.schema import (
    FRAME_INTERVAL_S,
    FRAMES,
    HISTORY_FRAMES,
    LATENT_SCHEMA,
    LATENT_SHARD_KIND,
    LatentFrame,
    latent_schema,
    latents_to_table,
)

__all__ = [
    "FRAMES", "FRAME_INTERVAL_S", "HISTORY_FRAMES", "LATENT_SCHEMA", "LATENT_SHARD_KIND", "LatentClip", "LatentFrame",
    "LatentShardError", "iter_latent_clips", "latent_schema", "latent_writer", "latents_to_table", "read_latent_clips",
]
