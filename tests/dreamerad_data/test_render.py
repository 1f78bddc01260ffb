"""The BEV rasteriser (analytic fills, channels, agents) and `dreamerad render` (PNG strip, GIF, labels, errors)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from dreamerad_data.commands.render import render, render_scene
from dreamerad_data.commands.scenes import synth
from dreamerad_data.render import BEV_CHANNELS, RasterConfig, rasterize_bev
from dreamerad_data.render.candidates import candidate_source, candidates_for_scene, metric_values
from dreamerad_data.render.draw import ViewConfig
from dreamerad_data.render.geometry import Polylines, box_corners
from dreamerad_data.render.raster import draw_polylines, fill_rings
from dreamerad_data.render.scene_view import render_figure
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.shards import ShardError
from eval.pdm.inputs import AgentTracks


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("render") / "scenes"
    synth(3, 5, "train", out, shard_size=2, progress=False)
    return out


@pytest.fixture(scope="module")
def scenes(scene_dir):
    return list(read_scenes(scene_dir))


@pytest.fixture(scope="module")
def vocabulary(scenes, tmp_path_factory):
    """Human futures of the scenes, each also stretched and shortened: [3 x 3, 8, 3]."""
    futures = np.stack([s.inputs.human_future for s in scenes])
    rows = [futures * np.array([scale, scale, 1.0]) for scale in (1.0, 0.5, 1.4)]
    path = tmp_path_factory.mktemp("vocab") / "vocab.npy"
    np.save(path, np.concatenate(rows))
    return path


def _without_agents(scene):
    inputs = scene.inputs
    empty = AgentTracks.empty(inputs.agents.time_us)
    return dataclasses.replace(scene, inputs=dataclasses.replace(inputs, agents=empty))


def test_fill_rings_fills_an_axis_aligned_square_exactly_and_keeps_its_hole():
    square = np.array([[2.0, 2.0], [12.0, 2.0], [12.0, 12.0], [2.0, 12.0]])
    hole = np.array([[5.0, 5.0], [9.0, 5.0], [9.0, 9.0], [5.0, 9.0]])
    mask = fill_rings(np.vstack([square, hole]), np.array([0, 4, 8]), np.array([0, 0]), 16, 16)
    expected = np.zeros((16, 16), dtype=bool)
    expected[2:12, 2:12] = True
    expected[5:9, 5:9] = False
    assert (mask == expected).all()


def test_fill_rings_unions_overlapping_polygons_and_clips_at_the_border():
    a = np.array([[-5.0, -5.0], [6.0, -5.0], [6.0, 6.0], [-5.0, 6.0]])
    b = a + 6.0
    mask = fill_rings(np.vstack([a, b]), np.array([0, 4, 8]), np.array([0, 1]), 10, 10)
    assert mask[:6, :6].all() and mask[1:, 1:].all() and not mask[8, 0] and not mask[0, 8]
    assert mask.sum() == 36 + 81 - 25


def test_oriented_box_area_matches_its_size_in_pixels():
    corners = box_corners(np.array([[0.0, 0.0]]), np.array([0.6]), np.array([8.0]), np.array([4.0]))
    config = RasterConfig(height_px=64, width_px=64, m_per_px=0.25)
    from dreamerad_data.render.raster import to_pixels

    px = to_pixels(corners.reshape(-1, 2), config)
    mask = fill_rings(px, np.array([0, 4]), np.array([0]), 64, 64)
    assert abs(mask.sum() * 0.25**2 - 32.0) < 1.0


def test_polylines_are_continuous():
    line = Polylines(np.array([[0.5, 0.5], [9.5, 9.5]]), np.array([0, 2]))
    image = draw_polylines(line, 10, 10)
    assert image[np.arange(10), np.arange(10)].all()


def test_rasterize_bev_channels_shape_ego_at_centre_and_agents(scenes):
    scene = max(scenes, key=lambda s: int(s.inputs.agents.valid[:, 0].sum()))
    config = RasterConfig(height_px=128, width_px=96, m_per_px=0.5)
    pose = scene.inputs.initial_state[:3]
    raster = rasterize_bev(scene.inputs, pose, 0, config)
    assert raster.shape == (len(BEV_CHANNELS), 128, 96) and raster.dtype == np.uint8
    assert set(np.unique(raster)) <= {0, 255}
    ego = raster[BEV_CHANNELS.index("ego")]
    assert ego[62:66, 46:50].all()
    length, width = scene.inputs.vehicle.length_m, scene.inputs.vehicle.width_m
    assert abs((ego > 0).sum() * 0.25 - length * width) < 3.0
    assert raster[BEV_CHANNELS.index("drivable_area"), 64, 48] == 255
    assert raster[BEV_CHANNELS.index("route")].any() and raster[BEV_CHANNELS.index("lanes")].any()
    bare = rasterize_bev(_without_agents(scene).inputs, pose, 0, config)
    assert raster[BEV_CHANNELS.index("agents")].any() and not bare[BEV_CHANNELS.index("agents")].any()
    assert (bare[BEV_CHANNELS.index("drivable_area")] == raster[BEV_CHANNELS.index("drivable_area")]).all()
    later = rasterize_bev(scene.inputs, pose, 40, config)
    assert (later[BEV_CHANNELS.index("agents")] != raster[BEV_CHANNELS.index("agents")]).any()
    with pytest.raises(ValueError, match="frame_index"):
        rasterize_bev(scene.inputs, pose, -1, config)
    with pytest.raises(ValueError, match="ego_pose"):
        rasterize_bev(scene.inputs, pose[:2], 0, config)


def test_figure_size_and_content_differ_with_and_without_agents(scenes):
    scene = max(scenes, key=lambda s: int(s.inputs.agents.valid[:, 0].sum()))

    def pixels(s):
        fig = render_figure(s, None, num_panels=1, view=ViewConfig(dpi=60))
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())

    with_agents, without = pixels(scene), pixels(_without_agents(scene))
    assert with_agents.shape == without.shape and with_agents.shape[0] > 400
    assert (with_agents != without).any(axis=-1).sum() > 50


def test_render_command_writes_png_strip_and_gif(scene_dir, scenes, tmp_path):
    from click.testing import CliRunner
    from PIL import Image

    token = scenes[0].token
    out = tmp_path / "one.png"
    done = CliRunner().invoke(render, ["--scenes", str(scene_dir), "--token", token, "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert f"rendered {token}" in done.output
    single = Image.open(out)
    strip = render_scene(scene_dir, token, tmp_path / "strip.png", frames=2)
    assert strip.frames == 2 and Image.open(strip.out).size[0] > 1.5 * single.size[0]
    gif = render_scene(scene_dir, token, tmp_path / "anim.gif", frames=3)
    image = Image.open(gif.out)
    assert gif.kind == "gif" and image.n_frames == 3


def test_labels_colour_candidates_like_the_scorer_and_other_scenes_labels_are_refused(
    scene_dir, scenes, vocabulary, tmp_path
):
    from dreamerad_data.labels.job import run_labels
    from dreamerad_data.vocab import load_vocabulary

    vocab = load_vocabulary(vocabulary)
    first = scenes[0]
    sub = tmp_path / "first"
    synth(1, 5, "train", sub, progress=False)
    labels = tmp_path / "labels"
    run_labels(sub, vocab, labels, candidates={first.token: np.arange(vocab.shape[0])}, workers=0)
    from_labels = candidates_for_scene(first, candidate_source(str(vocabulary), labels))
    scored = candidates_for_scene(first, candidate_source(str(vocabulary)))
    assert from_labels.source == "labels" and from_labels.poses.shape == (vocab.shape[0], 8, 3)
    np.testing.assert_allclose(metric_values(from_labels, "epdms", 4.0), metric_values(scored, "epdms", 4.0),
                               atol=1e-6)
    result = render_scene(scene_dir, first.token, tmp_path / "l.png", labels=labels, candidates=str(vocabulary),
                          metric="dac", horizon_s=2.0)
    assert result.source == "labels" and result.out.stat().st_size > 0
    with pytest.raises(ValueError, match="label other scenes"):
        render_scene(scene_dir, scenes[1].token, tmp_path / "x.png", labels=labels, candidates=str(vocabulary))
    with pytest.raises(ValueError, match="--candidates"):
        render_scene(scene_dir, first.token, tmp_path / "x.png", labels=labels)
    with pytest.raises(ValueError, match="--horizon"):
        render_scene(scene_dir, first.token, tmp_path / "x.png", labels=labels, candidates=str(vocabulary),
                     horizon_s=0.3)


def test_unknown_token_bad_options_and_empty_scene_set_are_clear_errors(scene_dir, tmp_path):
    from dreamerad_data.scene_shards import scene_writer

    with pytest.raises(ShardError, match="no scene with token 'nope'"):
        render_scene(scene_dir, "nope", tmp_path / "x.png")
    with pytest.raises(ValueError, match="--metric"):
        render_scene(scene_dir, "nope", tmp_path / "x.png", metric="bogus")
    with pytest.raises(ValueError, match="--out"):
        render_scene(scene_dir, "nope", tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="--candidates"):
        render_scene(scene_dir, next(read_scenes(scene_dir)).token, tmp_path / "x.png", candidates="missing.npy")
    empty = tmp_path / "empty"
    with scene_writer(empty, {"generator": "test"}, 2):
        pass
    with pytest.raises(ValueError, match="empty"):
        render_scene(empty, "nope", tmp_path / "x.png")
