"""``dreamerad imagine`` end to end on tiny checkpoints; IoU and colouring helpers on hand-built rasters."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from dreamerad.cli import root
from dreamerad_data.commands.scenes import synth
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import save_vocabulary
from dreamerad_models.imagine import CHANNEL_RGB, channel_iou, imagine, raster_rgb
from dreamerad_models.train_autoencoder import AutoencoderTrainConfig, encode_latents, train_autoencoder
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root_dir = tmp_path_factory.mktemp("imagine")
    synth(2, 0, "train", root_dir / "scenes", shard_size=2, progress=False)
    train_autoencoder(root_dir / "scenes", root_dir / "ae.pt", "tiny", AutoencoderTrainConfig(steps=3, batch_size=4))
    encode_latents(root_dir / "scenes", root_dir / "ae.pt", root_dir / "lat", 64)
    train_world_model(root_dir / "lat", root_dir / "wm.pt", "tiny", WorldModelTrainConfig(
        flow_steps=1, shortcut_steps=1, batch_size=4, threads=1, device="cpu"))
    scene = next(read_scenes(root_dir / "scenes"))
    future = np.asarray(scene.inputs.human_future, dtype=np.float64)
    shifted = future.copy()
    shifted[:, 1] += np.linspace(0.5, 4.0, 8)
    save_vocabulary(root_dir / "vocab.npy", np.stack([future, shifted]))
    return root_dir, scene.token


def _args(root_dir, token, *extra):
    return ["imagine", "--scenes", str(root_dir / "scenes"), "--autoencoder", str(root_dir / "ae.pt"),
            "--world-model", str(root_dir / "wm.pt"), "--token", token, *extra]


def test_cli_writes_the_strip_and_prints_one_summary_line(models, tmp_path):
    root_dir, token = models
    out = tmp_path / "rollout.png"
    done = CliRunner().invoke(root, _args(root_dir, token, "--steps", "2", "--out", str(out)))
    assert done.exit_code == 0, done.output
    lines = done.output.strip().splitlines()
    assert len(lines) == 1 and "2-step imagination of 8 frames" in lines[0] and "mean IoU" in lines[0]
    import matplotlib.image

    image = matplotlib.image.imread(out)
    assert image.shape[0] > 100 and image.shape[1] > image.shape[0], "8 columns side by side, 2 rows"


def test_ground_truth_has_the_ego_at_the_centre_and_iou_is_a_fraction(models, tmp_path):
    root_dir, token = models
    result = imagine(root_dir / "scenes", root_dir / "ae.pt", root_dir / "wm.pt", token, steps=1,
                     out=tmp_path / "h.png")
    assert result.truth.shape == result.imagined.shape == (8, 6, 64, 64)
    assert result.truth[:, 5, 31:33, 31:33].any(axis=(1, 2)).all(), "ego-centric truth shows the ego at the centre"
    finite = result.iou[np.isfinite(result.iou)]
    assert finite.size and ((finite >= 0) & (finite <= 1)).all() and np.isfinite(result.latent_mse)


def test_a_vocabulary_trajectory_shows_another_future(models, tmp_path):
    root_dir, token = models
    kwargs = dict(vocabulary=root_dir / "vocab.npy", steps=1)
    same = imagine(root_dir / "scenes", root_dir / "ae.pt", root_dir / "wm.pt", token, "vocab:0", out=tmp_path / "a.png", **kwargs)
    other = imagine(root_dir / "scenes", root_dir / "ae.pt", root_dir / "wm.pt", token, "vocab:1", out=tmp_path / "b.png", **kwargs)
    assert not np.array_equal(same.truth[-1], other.truth[-1]), "an ego 4 m to the left sees another raster"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--trajectory", "vocab:1"), "needs --vocab"),
        (("--trajectory", "left"), "--trajectory must be 'human' or 'vocab:IDX'"),
        (("--steps", "3"), "--steps must be one of"),
        (("--trajectory", "vocab:9", "--vocab", "VOCAB"), "vocabulary has 2 entries"),
    ],
)
def test_bad_flags_are_named(models, tmp_path, extra, message):
    root_dir, token = models
    extra = tuple(str(root_dir / "vocab.npy") if e == "VOCAB" else e for e in extra)
    done = CliRunner().invoke(root, _args(root_dir, token, "--out", str(tmp_path / "x.png"), *extra))
    assert isinstance(done.exception, ValueError) and message in str(done.exception), done.output


def test_unknown_token_names_the_flag(models, tmp_path):
    root_dir, _ = models
    with pytest.raises(ValueError, match="--token nope"):
        imagine(root_dir / "scenes", root_dir / "ae.pt", root_dir / "wm.pt", "nope", out=tmp_path / "x.png")


def test_channel_iou_on_hand_built_rasters():
    truth = np.zeros((2, 6, 4, 4), dtype=bool)
    pred = np.zeros_like(truth)
    truth[:, 0, :2, :] = True  # 16 pixels over 2 frames
    pred[:, 0, :1, :] = True  # 8 of them
    truth[0, 4, 0, 0] = True
    pred[1, 4, 3, 3] = True
    iou = channel_iou(pred, truth)
    assert iou[0] == pytest.approx(0.5) and iou[4] == 0.0
    assert np.isnan(iou[[1, 2, 3, 5]]).all()


def test_raster_rgb_paints_later_channels_over_earlier_ones():
    raster = np.zeros((6, 2, 2), dtype=bool)
    raster[0] = True
    raster[5, 1, 1] = True
    image = raster_rgb(raster)
    np.testing.assert_allclose(image[0, 0], CHANNEL_RGB[0])
    np.testing.assert_allclose(image[1, 1], CHANNEL_RGB[5])
