"""History frames -3..-1 draw the agents from the past detections at their own times; t = 0 agents otherwise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dreamerad_data.latents.frames import agents_at, frame_poses, frame_rasters, has_past_agents
from dreamerad_data.latents.schema import FRAMES
from dreamerad_data.render.geometry import box_corners, to_ego_xy
from dreamerad_data.render.raster import BEV_CHANNELS, RasterConfig, fill_rings, rasterize_bev, to_pixels
from dreamerad_data.synthetic.generator import generate_scene
from eval.pdm.inputs import AgentIndex, AgentTracks

_AGENTS = BEV_CHANNELS.index("agents")
_CONFIG = RasterConfig(height_px=128, width_px=128, m_per_px=0.5)
_FRAME_MINUS_2 = FRAMES.index(-2)
_FRAME_0 = FRAMES.index(0)


def _moving_scene():
    """The first synthetic scene with an agent moving > 3 m/s within 20 m of the ego at t = 0."""
    for index in range(50):
        inputs = generate_scene(0, index, "train").inputs
        now = inputs.agents.states[:, 0]
        near = np.linalg.norm(now[:, :2] - inputs.initial_state[:2], axis=1) < 20.0
        fast = np.linalg.norm(now[:, AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1], axis=1) > 3.0
        if (near & fast & inputs.agents.valid[:, 0]).any():
            return inputs
    raise AssertionError("no synthetic scene with a nearby moving agent")


def _static_past(inputs):
    """``inputs`` whose past detections are the t = 0 boxes, unmoved, at the same past times."""
    past = inputs.past_agents
    t = past.time_us.shape[0]
    states = np.repeat(inputs.agents.states[:, :1], t, axis=1)
    valid = np.repeat(inputs.agents.valid[:, :1], t, axis=1)
    tracks = AgentTracks(inputs.agents.tokens, inputs.agents.types, past.time_us, states, valid)
    return dataclasses.replace(inputs, past_agents=tracks)


def _agents_drawn_by_hand(tracks: AgentTracks, column: int, ego_pose, config: RasterConfig) -> np.ndarray:
    """The boxes valid at ``tracks`` frame ``column`` seen from ``ego_pose``: [H, W] bool."""
    states = tracks.states[tracks.valid[:, column], column]
    centre = to_ego_xy(ego_pose, states[:, :2])
    corners = box_corners(centre, states[:, AgentIndex.HEADING] - ego_pose[2], states[:, AgentIndex.LENGTH],
                          states[:, AgentIndex.WIDTH])
    q = corners.shape[0]
    return fill_rings(to_pixels(corners.reshape(-1, 2), config), np.arange(0, 4 * q + 1, 4), np.arange(q),
                      config.height_px, config.width_px)


def test_history_frame_draws_the_past_agents_at_its_own_time():
    inputs = _moving_scene()
    poses = frame_poses(inputs)
    rasters = frame_rasters(inputs, poses, _CONFIG)
    past = inputs.past_agents
    column = int(np.flatnonzero(past.time_us == inputs.time_us - 1_000_000)[0])
    expected = _agents_drawn_by_hand(past, column, poses[_FRAME_MINUS_2], _CONFIG)
    assert expected.any()
    np.testing.assert_array_equal(rasters[_FRAME_MINUS_2, _AGENTS] > 0, expected)
    at_t0 = rasterize_bev(inputs, poses[_FRAME_MINUS_2], 0, _CONFIG)[_AGENTS]
    assert not np.array_equal(rasters[_FRAME_MINUS_2, _AGENTS], at_t0), "the old t = 0 drawing"
    assert not np.array_equal(rasters[_FRAME_MINUS_2, _AGENTS], rasters[_FRAME_0, _AGENTS])
    # Every other channel is as before.
    others = [c for c in range(len(BEV_CHANNELS)) if c != _AGENTS]
    np.testing.assert_array_equal(rasters[_FRAME_MINUS_2, others],
                                  rasterize_bev(inputs, poses[_FRAME_MINUS_2], 0, _CONFIG)[others])


@pytest.mark.parametrize("variant", ["static_agents", "no_past_detections"])
def test_history_frames_draw_t0_agents_when_the_past_equals_now_or_is_missing(variant):
    inputs = _moving_scene()
    if variant == "static_agents":
        inputs = _static_past(inputs)
        assert has_past_agents(inputs)
    else:
        inputs = dataclasses.replace(inputs, past_agents=AgentTracks.empty(inputs.past_agents.time_us))
        assert not has_past_agents(inputs)
    poses = frame_poses(inputs)
    expected = np.stack([rasterize_bev(inputs, poses[i], max(f, 0) * 5, _CONFIG) for i, f in enumerate(FRAMES)])
    np.testing.assert_array_equal(frame_rasters(inputs, poses, _CONFIG), expected)


def test_agents_at_takes_the_nearest_frame_and_keeps_absent_agents_invalid():
    inputs = generate_scene(0, 1, "train").inputs
    past = inputs.past_agents
    valid = past.valid.copy()
    valid[0, 1] = False
    tracks = dataclasses.replace(past, valid=valid)
    one = agents_at(tracks, int(past.time_us[1]) + 200_000)
    assert one.time_us.tolist() == [int(past.time_us[1])]
    np.testing.assert_array_equal(one.states[:, 0], past.states[:, 1])
    assert not one.valid[0, 0] and one.valid[1:, 0].all()
    assert agents_at(tracks, int(past.time_us[0]) - 10_000_000).time_us.tolist() == [int(past.time_us[0])]
