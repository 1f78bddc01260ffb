"""Latent shards: round trip, and clear errors for wrong sizes, missing, repeated or out-of-range frames."""

from __future__ import annotations


import numpy as np
import pytest
from shard_files import manifest_json, write_manifest_json

from dreamerad_data.latents import FRAMES, LatentFrame, LatentShardError, latent_writer, read_latent_clips
from dreamerad_data.shards import ShardError

L, C = 4, 3
CONFIG = {"latent_tokens": L, "latent_channels": C, "source": "test"}


def _frames(token: str, trajectory: int = 0, frames=FRAMES, size=(L, C)) -> list[LatentFrame]:
    return [
        LatentFrame(token, trajectory, f, np.array([f, 0.0, 0.0]), np.full(size, f / 8, dtype=np.float32)) for f in frames
    ]


def _write(path, rows, config=CONFIG, shard_size=5):
    with latent_writer(path, config, shard_size) as writer:
        for row in rows:
            writer.write(row)
    return path


def test_clips_round_trip_across_shards_in_any_row_order(tmp_path):
    rows = _frames("b", 1)[::-1] + _frames("a") + _frames("b", 0)
    clips = list(read_latent_clips(_write(tmp_path / "l", rows)))
    assert [(c.token, c.trajectory_id) for c in clips] == [("a", 0), ("b", 0), ("b", 1)]
    for clip in clips:
        assert clip.latents.shape == (12, L, C) and clip.latents.dtype == np.float16
        np.testing.assert_allclose(clip.latents[:, 0, 0], np.array(FRAMES) / 8, atol=1e-3)
        np.testing.assert_array_equal(clip.actions[:, 0], np.array(FRAMES, dtype=np.float32))
    manifest = manifest_json(tmp_path / "l")
    assert manifest["kind"] == "latents" and manifest["config"]["latent_tokens"] == L


def test_missing_frame_is_named(tmp_path):
    rows = [r for r in _frames("a") if r.frame != 5]
    with pytest.raises(LatentShardError, match=r"'a' trajectory 0: missing frames \[5\]"):
        list(read_latent_clips(_write(tmp_path / "l", rows)))


def test_repeated_frame_is_named(tmp_path):
    rows = _frames("a") + _frames("a", frames=(2,))
    with pytest.raises(LatentShardError, match="frame 2 appears twice"):
        list(read_latent_clips(_write(tmp_path / "l", rows)))


def test_latent_of_the_wrong_size_is_refused_when_written():
    with pytest.raises(ValueError, match="5 values, expected 12"):
        _write_rows_of_size((5,))


def _write_rows_of_size(size):
    from dreamerad_data.latents import latents_to_table

    return latents_to_table(_frames("a", size=size), L * C)


def test_frame_outside_the_window_is_refused_when_written():
    from dreamerad_data.latents import latents_to_table

    with pytest.raises(ValueError, match="frame 9 outside -3..8"):
        latents_to_table(_frames("a", frames=(9,)), L * C)


def test_manifest_shape_that_disagrees_with_the_column_is_named(tmp_path):
    path = _write(tmp_path / "l", _frames("a"))
    manifest = manifest_json(path)
    manifest["config"]["latent_channels"] = C + 1
    write_manifest_json(path, manifest)
    with pytest.raises(ShardError, match=r"part-00000.parquet: column 'latent' is .*\[12\], expected .*\[16\]"):
        list(read_latent_clips(path))


def test_config_without_latent_shape_is_refused(tmp_path):
    with pytest.raises(LatentShardError, match="latent_tokens"):
        latent_writer(tmp_path / "l", {"source": "x"}, 4)


def test_other_shard_kinds_are_refused(tmp_path):
    from dreamerad_data.commands.scenes import synth

    synth(1, 0, "train", tmp_path / "s", shard_size=1, progress=False)
    with pytest.raises(ShardError, match="expected 'latents'"):
        list(read_latent_clips(tmp_path / "s"))
