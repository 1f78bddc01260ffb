"""Training clips: the streaming latent reader, the shuffle buffer, and world-model training through it."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dreamerad_data.latents import FRAMES, LatentFrame, LatentShardError, iter_latent_clips, latent_writer, read_latent_clips
from dreamerad_models.clip_store import in_memory_clips, shard_passes, streaming_clips
from dreamerad_models.commands import train as train_command
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model
from dreamerad_models.world_model import PRESETS

TINY = PRESETS["tiny"]()
NUM_CLIPS = 10


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    """Ten tiny-shaped clips, 12 frames each, 30 frames per shard (clips straddle shard boundaries)."""
    path = tmp_path_factory.mktemp("clips") / "latents"
    phase = np.linspace(0, np.pi, TINY.latent_tokens * TINY.latent_channels).reshape(
        TINY.latent_tokens, TINY.latent_channels)
    with latent_writer(path, {"latent_tokens": TINY.latent_tokens, "latent_channels": TINY.latent_channels}, 30) as w:
        for k in range(NUM_CLIPS):
            speed = 0.2 + 0.05 * k
            for f in FRAMES:
                w.write(LatentFrame(f"s{k:02d}", 0, f, np.array([speed, 0.0, 0.0]), 0.8 * np.sin(f * speed + phase)))
    return path


def test_streaming_reader_yields_every_clip_once_in_any_shard_order(clip_dir):
    sorted_clips = list(read_latent_clips(clip_dir))
    assert len(sorted_clips) == NUM_CLIPS
    for order in (None, [3, 0, 2, 1]):
        streamed = {c.token: c for c in iter_latent_clips(clip_dir, shard_order=order)}
        assert sorted(streamed) == [c.token for c in sorted_clips]
        for clip in sorted_clips:
            np.testing.assert_array_equal(streamed[clip.token].latents, clip.latents)
            np.testing.assert_array_equal(streamed[clip.token].actions, clip.actions)


def test_streaming_reader_yields_clips_before_reading_the_last_shard(clip_dir, tmp_path):
    # The last shard replaced by a copy of the first (same row count, repeated frames): the stream hands out the
    # first clips before it reads that shard, so it does not read ahead.
    import shutil

    copy = tmp_path / "latents"
    shutil.copytree(clip_dir, copy)
    shards = sorted(copy.glob("part-*.parquet"))
    assert len(shards) == 4
    shutil.copyfile(shards[0], shards[-1])
    stream = iter_latent_clips(copy, check_hash=False)
    assert [next(stream).token for _ in range(7)] == [f"s{k:02d}" for k in range(7)]
    with pytest.raises(LatentShardError, match="appears twice"):
        list(stream)


def test_a_clip_missing_frames_at_the_end_of_the_stream_is_named(tmp_path):
    path = tmp_path / "l"
    with latent_writer(path, {"latent_tokens": 2, "latent_channels": 2}, 8) as writer:
        for f in FRAMES[:-1]:
            writer.write(LatentFrame("a", 0, f, np.zeros(3), np.zeros((2, 2))))
    with pytest.raises(LatentShardError, match=r"'a' trajectory 0: missing frames \[8\]"):
        list(iter_latent_clips(path))


def test_shuffle_buffer_holds_capacity_clips_and_refills_the_ones_drawn(clip_dir):
    store = streaming_clips(clip_dir, capacity=4, seed=0)
    assert store.num_clips == 4 and store.latents.dtype == torch.float16
    held = {tuple(store.actions[k, 0].tolist()) for k in range(4)}
    store.refresh(torch.tensor([1, 1, 3]))  # two distinct slots: two new clips
    assert store.streamed == 6 and store.num_clips == 4
    assert {tuple(store.actions[k, 0].tolist()) for k in (0, 2)} <= held
    for _ in range(12):  # past the end of a pass: the stream starts the next one
        store.refresh(torch.arange(4))
    assert store.streamed == 6 + 48


def test_passes_cycle_through_every_clip_in_seeded_shard_orders(clip_dir):
    stream = shard_passes(clip_dir, seed=3)
    first, second = [next(stream).token for _ in range(NUM_CLIPS)], [next(stream).token for _ in range(NUM_CLIPS)]
    assert sorted(first) == sorted(second) == [f"s{k:02d}" for k in range(NUM_CLIPS)]
    again = shard_passes(clip_dir, seed=3)
    assert [next(again).token for _ in range(NUM_CLIPS)] == first


def test_a_buffer_as_large_as_the_data_is_the_in_memory_store(clip_dir):
    store = streaming_clips(clip_dir, capacity=NUM_CLIPS, seed=0)
    assert store.stream is None
    assert torch.equal(store.latents, in_memory_clips(clip_dir).latents)
    with pytest.raises(ValueError, match="--buffer-clips"):
        streaming_clips(clip_dir, capacity=0, seed=0)


def test_world_model_trains_through_a_shuffle_buffer(clip_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=10, shortcut_steps=10, batch_size=8, learning_rate=1e-3, seed=2,
                                   buffer_clips=3)
    run = train_world_model(clip_dir, tmp_path / "wm.pt", "tiny", config)
    assert np.mean(run.losses[-4:]) < 0.8 * np.mean(run.losses[:4])
    again = train_world_model(clip_dir, tmp_path / "wm2.pt", "tiny", config)
    assert run.losses == again.losses  # seeded, stream included
    whole = WorldModelTrainConfig(flow_steps=2, shortcut_steps=0, batch_size=8, seed=2)
    fits = WorldModelTrainConfig(flow_steps=2, shortcut_steps=0, batch_size=8, seed=2, buffer_clips=NUM_CLIPS)
    assert (train_world_model(clip_dir, tmp_path / "a.pt", "tiny", whole).losses
            == train_world_model(clip_dir, tmp_path / "b.pt", "tiny", fits).losses)
    with pytest.raises(ValueError, match="--buffer-clips must be >= 0"):
        WorldModelTrainConfig(buffer_clips=-1).validate()


def test_buffer_clips_flag_reaches_the_checkpoint(clip_dir, tmp_path):
    result = CliRunner().invoke(train_command, ["world-model", "--latents", str(clip_dir), "--out",
                                                str(tmp_path / "wm.pt"), "--flow-steps", "2", "--shortcut-steps", "0",
                                                "--buffer-clips", "3", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert torch.load(tmp_path / "wm.pt", weights_only=True)["train_config"]["buffer_clips"] == 3
