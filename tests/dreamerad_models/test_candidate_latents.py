"""Candidate latents: one clip per valid label candidate, history shared with the human clip, future from the
candidate's LQR + bicycle states as the scorer simulates them; poses_to_frame_actions; clear errors."""

from __future__ import annotations


import numpy as np
import pytest
from shard_files import manifest_json
import torch
from click.testing import CliRunner

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.reader import LabelReader
from dreamerad_data.latents import read_latent_clips
from dreamerad_data.latents.frames import (
    frame_actions,
    frame_poses,
    poses_to_frame_actions,
    relative,
)
from dreamerad_data.render.raster import rasterize_bev
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import save_vocabulary
from dreamerad_models.commands import latents as latents_command
from dreamerad_models.train_autoencoder import (
    AutoencoderTrainConfig,
    encode_latents,
    load_autoencoder,
    raster_config,
    train_autoencoder,
)
from eval.pdm import score

#: Lateral offsets [m] of the vocabulary entries built around each human future (all within the 5 m filter).
_OFFSETS_M = (-2.0, 0.0, 1.5)


def _vocabulary(scenes) -> np.ndarray:
    """Every scene's human future shifted sideways by _OFFSETS_M, growing linearly with time: [3 S, 8, 3]."""
    out = []
    for scene in scenes:
        future = np.asarray(scene.inputs.human_future, dtype=np.float64)
        for offset in _OFFSETS_M:
            shifted = future.copy()
            shifted[:, 1] += offset * np.arange(1, 9) / 8
            out.append(shifted)
    return np.stack(out)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("cand")
    synth(2, 0, "train", root / "scenes", shard_size=2, progress=False)
    scenes = list(read_scenes(root / "scenes"))
    vocab = _vocabulary(scenes)
    save_vocabulary(root / "vocab.npy", vocab)
    run_labels(root / "scenes", vocab, root / "labels", workers=0)
    train_autoencoder(root / "scenes", root / "ae.pt", "tiny", AutoencoderTrainConfig(steps=2, batch_size=4))
    rows = encode_latents(root / "scenes", root / "ae.pt", root / "lat", 64, vocab, root / "labels")
    labels = {s["token"]: s for s in LabelReader(root / "labels", shuffle=False)}
    clips = {(c.token, c.trajectory_id): c for c in read_latent_clips(root / "lat")}
    return {"root": root, "scenes": scenes, "vocab": vocab, "labels": labels, "clips": clips, "rows": rows}


def test_every_valid_candidate_gets_a_clip_with_id_one_plus_its_vocabulary_index(world):
    expected = set()
    for scene in world["scenes"]:
        label = world["labels"][scene.token]
        assert not label["valid"].all(), "the filter pads K = 256 slots, so some slots are invalid"
        expected |= {(scene.token, 0)} | {(scene.token, 1 + int(i)) for i in label["candidate_index"][label["valid"]]}
    assert set(world["clips"]) == expected
    assert world["rows"] == 12 * len(expected)
    manifest = manifest_json(world["root"] / "lat")
    label_manifest = manifest_json(world["root"] / "labels")
    assert manifest["config"]["trajectories"] == "human+candidates"
    assert manifest["config"]["vocabulary"] == label_manifest["config"]["vocabulary"]


def test_candidate_history_is_the_human_history(world):
    for (token, trajectory), clip in world["clips"].items():
        human = world["clips"][(token, 0)]
        np.testing.assert_array_equal(clip.latents[:4], human.latents[:4])
        np.testing.assert_array_equal(clip.actions[:3], human.actions[:3])
        assert (clip.actions[-1] == 0).all()


def test_candidate_future_follows_the_states_the_scorer_simulates(world):
    model, train = load_autoencoder(world["root"] / "ae.pt")
    raster = raster_config(model.config.image_px, float(train["m_per_px"]))
    scene = world["scenes"][0]
    label = world["labels"][scene.token]
    indices = label["candidate_index"][label["valid"]]
    result = score(scene.inputs, world["vocab"][indices], mode="pairwise", horizons_s=(4.0,), human_filter=False)
    human_poses = frame_poses(scene.inputs)
    for k, v in enumerate(indices):
        clip = world["clips"][(scene.token, 1 + int(v))]
        poses = np.concatenate([human_poses[:4], result.simulated_states[k, 5::5, :3]])
        np.testing.assert_allclose(clip.actions[3:11], relative(poses[3:11], poses[4:]), atol=1e-5)
        if k == 0:
            rasters = np.stack([rasterize_bev(scene.inputs, poses[4 + i], 5 * (i + 1), raster) for i in range(8)])
            with torch.no_grad():
                future = model.encode(torch.from_numpy(rasters)).numpy()
            np.testing.assert_allclose(clip.latents[4:].astype(np.float32), future, atol=2e-3)
    offsets = [world["clips"][(scene.token, 1 + int(v))].actions[3:11, 1].sum() for v in indices]
    assert len(set(np.round(offsets, 3))) == len(indices), "different candidates must give different actions"


def test_max_candidates_keeps_the_first_valid_slots_and_the_cli_writes_them(world):
    root = world["root"]
    args = ["--scenes", str(root / "scenes"), "--autoencoder", str(root / "ae.pt"), "--vocab", str(root / "vocab.npy"),
            "--labels", str(root / "labels"), "--max-candidates", "1", "--out", str(root / "lat1")]
    done = CliRunner().invoke(latents_command, args)
    assert done.exit_code == 0, done.output
    ids = {(c.token, c.trajectory_id) for c in read_latent_clips(root / "lat1")}
    for scene in world["scenes"]:
        label = world["labels"][scene.token]
        first = int(label["candidate_index"][label["valid"]][0])
        assert {i for t, i in ids if t == scene.token} == {0, 1 + first}
    assert f"{12 * len(ids)} latent rows" in done.output


def test_labels_of_another_vocabulary_are_refused(world):
    root = world["root"]
    other = world["vocab"].copy()
    other[0, -1, 0] += 1.0
    with pytest.raises(ValueError, match="vocabulary hash"):
        encode_latents(root / "scenes", root / "ae.pt", root / "bad", 64, other, root / "labels")


def test_a_scene_without_labels_is_named(world, tmp_path):
    root = world["root"]
    synth(1, 5, "train", tmp_path / "other", shard_size=1, progress=False)
    token = next(read_scenes(tmp_path / "other")).token
    with pytest.raises(ValueError, match=f"scene {token}: no label row"):
        encode_latents(tmp_path / "other", root / "ae.pt", tmp_path / "bad", 64, root / "vocab.npy", root / "labels")


def test_vocab_without_labels_names_the_missing_flag(world, tmp_path):
    root = world["root"]
    with pytest.raises(ValueError, match="--labels is missing"):
        encode_latents(root / "scenes", root / "ae.pt", tmp_path / "bad", 64, root / "vocab.npy")


def test_poses_to_frame_actions_matches_frame_actions_on_the_human_clip(world):
    for scene in world["scenes"]:
        actions = frame_actions(frame_poses(scene.inputs))
        mine = poses_to_frame_actions(actions[:3], scene.inputs.human_future)
        assert mine.shape == (12, 3) and (mine[-1] == 0).all()
        np.testing.assert_allclose(mine, actions, atol=1e-9)
        np.testing.assert_allclose(world["clips"][(scene.token, 0)].actions, mine, atol=1e-5)


def test_poses_to_frame_actions_of_a_straight_line_is_constant():
    future = np.stack([np.arange(1, 9) * 2.0, np.zeros(8), np.zeros(8)], axis=1)
    actions = poses_to_frame_actions(np.zeros((3, 3)), future)
    np.testing.assert_allclose(actions[3:11], np.tile([2.0, 0.0, 0.0], (8, 1)))
    with pytest.raises(ValueError, match="future_poses"):
        poses_to_frame_actions(np.zeros((3, 3)), future[:7])
