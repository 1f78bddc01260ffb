"""Counterfactual machinery: the SE(2) warp and hold baselines, the five named candidates' BEV truth, IoU and
action sensitivity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from dreamerad_data.latents.counterfactual import (
    CANDIDATE_NAMES,
    action_sensitivity,
    counterfactual_truth,
    hold_last_frame,
    iou_matrix,
    named_candidates,
    raster_iou,
    warp_in_view,
    warp_raster,
    warp_rollout,
)
from dreamerad_data.latents.frames import frame_actions, frame_poses, relative
from dreamerad_data.latents.schema import FRAMES
from dreamerad_data.render.raster import BEV_CHANNELS, RasterConfig, rasterize_bev
from dreamerad_data.synthetic.generator import generate_scene

_DRIVABLE, _LANES, _ROUTE, _EGO = (BEV_CHANNELS.index(n) for n in ("drivable_area", "lanes", "route", "ego"))
_F0 = FRAMES.index(0)
#: Synthetic scenes (seed 0): straight at 15 m/s, slow junction, straight with a lateral drift, and turning
#: (dtheta 0.13 rad from frame 0 to 1).
_WARP_SCENES = (1, 2, 30, 147)


def _masked_iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _tolerant_overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Share of the on-pixels of either mask within one pixel (8-neighbourhood) of the other's."""
    near_a, near_b = binary_dilation(a, np.ones((3, 3))), binary_dilation(b, np.ones((3, 3)))
    return float(((a & near_b).sum() + (b & near_a).sum()) / max(a.sum() + b.sum(), 1))


@pytest.mark.parametrize("index", _WARP_SCENES)
def test_warping_frame_0_by_the_ego_motion_matches_frame_1_map(index):
    config = RasterConfig()
    inputs = generate_scene(0, index, "train").inputs
    poses = frame_poses(inputs)
    motion = frame_actions(poses)[_F0]
    frame0 = rasterize_bev(inputs, poses[_F0], 0, config)
    frame1 = rasterize_bev(inputs, poses[_F0 + 1], 5, config)
    warped, view = warp_raster(frame0, motion, config), warp_in_view(motion, config)
    assert warped.dtype == np.uint8 and warped.shape == frame0.shape
    on_w, on_1 = (warped > 127) & view, (frame1 > 127) & view
    assert _masked_iou(on_w[_DRIVABLE], on_1[_DRIVABLE]) >= 0.95
    # 1-px lines: bilinear resampling and the rasteriser's stamping differ by up to a pixel, so they are compared
    # within one pixel.
    for channel in (_LANES, _ROUTE):
        assert on_1[channel].any()
        assert _tolerant_overlap(on_w[channel], on_1[channel]) >= 0.95


def test_warp_follows_a_sideways_turning_motion_that_holding_misses():
    config = RasterConfig(height_px=128, width_px=128, m_per_px=0.5)
    inputs = generate_scene(0, 1, "train").inputs
    pose = frame_poses(inputs)[_F0]
    motion = np.array([4.0, 3.0, 0.35])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    moved = np.array([pose[0] + c * motion[0] - s * motion[1], pose[1] + s * motion[0] + c * motion[1],
                      pose[2] + motion[2]])
    before, after = rasterize_bev(inputs, pose, 0, config), rasterize_bev(inputs, moved, 0, config)
    view = warp_in_view(motion, config)
    warped = (warp_raster(before, motion, config) > 127) & view
    held = (hold_last_frame(before, 1)[0] > 127) & view
    truth = (after > 127) & view
    assert _masked_iou(warped[_DRIVABLE], truth[_DRIVABLE]) >= 0.95
    assert _tolerant_overlap(warped[_LANES], truth[_LANES]) >= 0.95
    assert _tolerant_overlap(held[_LANES], truth[_LANES]) < 0.6


def test_warp_keeps_float_dtype_zero_fills_and_rolls_out_without_blur():
    config = RasterConfig(height_px=32, width_px=32, m_per_px=1.0)
    raster = np.ones((2, 32, 32), dtype=np.float32)
    np.testing.assert_array_equal(warp_raster(raster, np.zeros(3), config), raster)
    ahead = warp_raster(raster, np.array([8.0, 0.0, 0.0]), config)
    assert ahead.dtype == np.float32 and not ahead[:, :8].any() and (ahead[:, 8:] == 1).all()
    rollout = warp_rollout(raster, np.tile([2.0, 0.0, 0.0], (4, 1)), config)
    np.testing.assert_array_equal(rollout[3], ahead)
    assert hold_last_frame(raster).shape == (8, 2, 32, 32)


@pytest.fixture(scope="module")
def vocabulary() -> np.ndarray:
    """A generic grid of straight ego-frame trajectories ``[455, 8, 3]``: initial speed, constant acceleration (to a
    stop) and a smooth lateral shift."""
    t = 0.5 * np.arange(1, 9)
    out = []
    for v0 in np.arange(0.0, 26.0, 2.0):
        for a in (-4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0):
            stop = t if a >= 0 else np.minimum(t, v0 / -a)
            x = v0 * stop + 0.5 * a * stop**2
            for lateral in (-3.5, -1.75, 0.0, 1.75, 3.5):
                u = t / 4.0
                y = lateral * (3 * u**2 - 2 * u**3)
                out.append(np.stack([x, y, np.zeros_like(t)], axis=-1))
    return np.stack(out)


@pytest.fixture(scope="module")
def truth(vocabulary):
    """The counterfactual set of the first straight multi-lane synthetic scene at 8 .. 13 m/s, 1 m pixels."""
    for index in range(100):
        scene = generate_scene(0, index, "train")
        speed = scene.inputs.initial_state[3]
        if scene.identity.kind == "straight" and "multi_lane" in scene.provenance.tags and 8.0 < speed < 13.0:
            config = RasterConfig(height_px=160, width_px=160, m_per_px=1.0)
            return scene.inputs, config, counterfactual_truth(scene.inputs, vocabulary, config)
    raise AssertionError("no straight multi-lane scene at 8 .. 13 m/s")


def test_the_five_candidates_are_distinct_vocabulary_entries(truth):
    _, _, cf = truth
    assert cf.names == CANDIDATE_NAMES
    assert len(set(cf.vocabulary_index.tolist())) == 5
    assert cf.rasters.shape[:3] == (5, 8, len(BEV_CHANNELS)) and cf.frame_poses.shape == (5, 12, 3)


def test_named_candidates_follow_their_definitions():
    future = np.stack([10.0 * 0.5 * np.arange(1, 9), np.zeros(8), np.zeros(8)], axis=-1)
    keep, left, right, brake, accelerate = named_candidates(future, 10.0)
    np.testing.assert_array_equal(keep, future)
    np.testing.assert_allclose(left[-1, :2], [40.0, 3.5])
    np.testing.assert_allclose(right[-1, :2], [40.0, -3.5])
    np.testing.assert_allclose(brake[-1, :2], [100.0 / 6.0, 0.0])  # stopped after v^2 / 2a
    np.testing.assert_allclose(accelerate[-1, :2], [40.0 + 0.75 * 16.0, 0.0])  # beyond the path: straight on


def test_brake_truth_shows_the_ego_behind_accelerate_at_frame_8(truth):
    _, config, cf = truth
    brake, accelerate = CANDIDATE_NAMES.index("brake"), CANDIDATE_NAMES.index("accelerate")
    rows = {}
    for a in (brake, accelerate):
        # The frame-8 truth re-sampled into the frame-0 ego frame: where the ego box stands then.
        to_frame0 = relative(cf.frame_poses[a, -1:], cf.frame_poses[a, _F0 : _F0 + 1])[0]
        ego = warp_raster(cf.rasters[a, -1], to_frame0, config)[_EGO] > 127
        assert ego.any()
        rows[a] = float(np.nonzero(ego)[0].mean())
    assert rows[brake] > rows[accelerate] + 10  # row 0 is the far front; 1 m pixels
    ahead = relative(cf.frame_poses[:, _F0], cf.frame_poses[:, -1])[:, 0]
    assert ahead[brake] + 10.0 < ahead[accelerate]


def test_action_sensitivity_is_positive_for_a_perfect_and_zero_for_an_action_blind_predictor(truth):
    _, _, cf = truth
    perfect = iou_matrix(cf.rasters, cf.rasters)
    np.testing.assert_array_equal(np.diagonal(perfect), 1.0)
    assert action_sensitivity(perfect) > 0
    blind = np.broadcast_to(cf.rasters[:1], cf.rasters.shape)
    assert action_sensitivity(iou_matrix(blind, cf.rasters)) == 0.0


def test_raster_iou_per_channel_on_hand_built_masks():
    truth = np.zeros((2, 4, 4), dtype=np.uint8)
    truth[0, :2] = 255
    prediction = np.zeros((2, 4, 4), dtype=np.float64)
    prediction[0, 1:3] = 0.9
    prediction[0, 3] = 0.4  # below the threshold
    iou = raster_iou(prediction, truth)
    assert iou[0] == pytest.approx(4 / 12) and np.isnan(iou[1])
    np.testing.assert_allclose(action_sensitivity(np.array([[1.0, 0.2], [0.5, 0.8]])), ((1.0 - 0.5) + (0.8 - 0.2)) / 2)
