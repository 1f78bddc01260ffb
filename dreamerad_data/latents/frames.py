"""A scene's twelve 2 Hz frames (-1.5 s .. 4 s) as global ego poses, per-frame actions and BEV rasters (numpy).

History poses come from the logged past (nearest state in time, clamped to the earliest one); future poses from
the human future, or for a vocabulary candidate from its LQR + bicycle simulated states (``eval.pdm.simulate``, the
states its labels score) taken every 0.5 s. Rasters show the map from each frame's pose; agents are drawn at the
matching scoring frame for frames 0..8 and from the past detections (``SceneInputs.past_agents``) at the history
frames' own times (see ``frame_rasters``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dreamerad_data.latents.schema import FRAME_INTERVAL_S, FRAMES, HISTORY_FRAMES
from dreamerad_data.render.raster import RasterConfig, UInt8Array, rasterize_bev
from eval.pdm.inputs import AgentTracks, FloatArray, SceneInputs
from eval.pdm.simulate import simulate

#: Scoring frames (0.1 s) per latent frame (0.5 s).
_SCORING_FRAMES_PER_FRAME = 5


def compose(pose: FloatArray, local: FloatArray) -> FloatArray:
    """Global ``pose [3]`` and poses ``[N, 3]`` in its ego frame -> global poses ``[N, 3]``."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x = pose[0] + c * local[:, 0] - s * local[:, 1]
    y = pose[1] + s * local[:, 0] + c * local[:, 1]
    return np.stack([x, y, pose[2] + local[:, 2]], axis=-1)


def relative(pose: FloatArray, other: FloatArray) -> FloatArray:
    """Global poses ``[N, 3]`` ``other`` in the ego frames of ``pose [N, 3]`` -> ``[N, 3]`` (heading wrapped)."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    dx, dy = other[:, 0] - pose[:, 0], other[:, 1] - pose[:, 1]
    dtheta = np.angle(np.exp(1j * (other[:, 2] - pose[:, 2])))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, dtheta], axis=-1)


def frame_poses(inputs: SceneInputs) -> FloatArray:
    """Global rear-axle poses ``[12, 3]`` of frames -3..8."""
    initial = inputs.initial.states[0, :3]
    t0 = int(inputs.initial.time_us[0])
    past_t, past = inputs.past.time_us, inputs.past.states[:, :3]
    history = []
    for f in FRAMES:
        if f > 0:
            break
        target = t0 + int(round(f * FRAME_INTERVAL_S * 1e6))
        history.append(past[int(np.argmin(np.abs(past_t - target)))] if past.shape[0] and f < 0 else initial)
    future = compose(initial, np.asarray(inputs.human_future, dtype=np.float64))
    return np.concatenate([np.stack(history), future], axis=0)


def frame_actions(poses: FloatArray) -> FloatArray:
    """Poses ``[12, 3]`` -> actions ``[12, 3]``: motion to the next frame in this frame's ego coordinates (last 0)."""
    actions = np.zeros_like(poses)
    actions[:-1] = relative(poses[:-1], poses[1:])
    return actions


def agents_at(tracks: AgentTracks, time_us: int) -> AgentTracks:
    """The one frame of ``tracks`` nearest in time to ``time_us`` (ties: the earlier) -> ``AgentTracks`` with
    ``T = 1``; agents not valid at that frame stay listed but invalid, so they are not drawn."""
    if tracks.time_us.shape[0] == 0:
        raise ValueError("agents_at: the tracks have no frames")
    k = int(np.argmin(np.abs(tracks.time_us - int(time_us))))
    return AgentTracks(tracks.tokens, tracks.types, tracks.time_us[k : k + 1], tracks.states[:, k : k + 1],
                       tracks.valid[:, k : k + 1])


def has_past_agents(inputs: SceneInputs) -> bool:
    """Whether the scene carries past detections: at least one object and one frame before the planning frame."""
    past = inputs.past_agents
    return past.num_agents > 0 and bool((past.time_us < inputs.time_us).any())


def history_agent_inputs(inputs: SceneInputs, frame: int) -> SceneInputs:
    """``inputs`` whose scoring frame 0 holds the agents of history ``frame`` (< 0): the past detections' frame
    nearest to ``t0 + frame * 0.5 s``."""
    target = inputs.time_us + int(round(frame * FRAME_INTERVAL_S * 1e6))
    return dataclasses.replace(inputs, agents=agents_at(inputs.past_agents, target))


def frame_rasters(inputs: SceneInputs, poses: FloatArray, config: RasterConfig) -> UInt8Array:
    """BEV rasters ``[12, 6, H, W]`` uint8 of frames -3..8 from ``poses [12, 3]``.

    Frames 0..8 draw the agents at their scoring frame (0, 5, ..., 40). History frames -3..-1 draw them from the
    past detections frame nearest to the history frame's time (an object not detected there is not drawn); a scene
    without past detections (``has_past_agents`` false: none stored, as in the golden scenes) draws them at t = 0.
    Everything else of a history frame (map, traffic lights) is as at t = 0.
    """
    past = has_past_agents(inputs)
    out = []
    for i, f in enumerate(FRAMES):
        if f < 0 and past:
            out.append(rasterize_bev(history_agent_inputs(inputs, f), poses[i], 0, config))
        else:
            out.append(rasterize_bev(inputs, poses[i], max(f, 0) * _SCORING_FRAMES_PER_FRAME, config))
    return np.stack(out)


def poses_to_frame_actions(history_actions: FloatArray, future_poses: FloatArray) -> FloatArray:
    """History actions ``[3, 3]`` (frames -3..-1) and ego-frame future poses ``[8, 3]`` (0.5 .. 4 s, relative to
    the planning frame) -> actions ``[12, 3]`` of frames -3..8 (last row 0), as ``frame_actions`` would give."""
    history_actions = np.asarray(history_actions, dtype=np.float64)
    future_poses = np.asarray(future_poses, dtype=np.float64)
    future = len(FRAMES) - HISTORY_FRAMES
    if history_actions.shape != (HISTORY_FRAMES - 1, 3):
        raise ValueError(f"history_actions: expected shape ({HISTORY_FRAMES - 1}, 3), got {history_actions.shape}")
    if future_poses.shape != (future, 3):
        raise ValueError(f"future_poses: expected shape ({future}, 3), got {future_poses.shape}")
    poses = np.concatenate([np.zeros((1, 3)), future_poses], axis=0)
    return np.concatenate([history_actions, relative(poses[:-1], poses[1:]), np.zeros((1, 3))], axis=0)


def simulate_candidates(inputs: SceneInputs, poses: FloatArray) -> FloatArray:
    """Ego-frame candidates ``poses [P, 8, 3]`` at 0.5 s -> LQR + bicycle simulated states ``[P, 41, 11]`` (global,
    0.1 s, StateIndex order), exactly as ``eval.pdm.score`` (and so the labels) simulate them."""
    return simulate(inputs.initial_state, inputs.time_us, np.asarray(poses, dtype=np.float64), FRAME_INTERVAL_S,
                    vehicle=inputs.vehicle, token=inputs.token)


def candidate_frame_poses(history_poses: FloatArray, simulated_states: FloatArray) -> FloatArray:
    """Global poses of frames -3..0 ``[4, 3]`` and simulated states ``[P, 41, 11]`` -> global poses ``[P, 12, 3]``:
    the shared history, then the simulated rear axle at 0.5, 1.0, ..., 4.0 s."""
    if history_poses.shape != (HISTORY_FRAMES, 3):
        raise ValueError(f"history_poses: expected shape ({HISTORY_FRAMES}, 3), got {history_poses.shape}")
    future = simulated_states[:, _SCORING_FRAMES_PER_FRAME :: _SCORING_FRAMES_PER_FRAME, :3]
    if future.shape[1] != len(FRAMES) - HISTORY_FRAMES:
        raise ValueError(f"simulated_states: {simulated_states.shape[1]} states give {future.shape[1]} frames at "
                         f"{FRAME_INTERVAL_S} s, expected {len(FRAMES) - HISTORY_FRAMES}")
    return np.concatenate([np.broadcast_to(history_poses, (future.shape[0], HISTORY_FRAMES, 3)), future], axis=1)


def future_rasters(inputs: SceneInputs, poses: FloatArray, config: RasterConfig) -> UInt8Array:
    """BEV rasters ``[8, 6, H, W]`` uint8 of frames 1..8 from their global poses ``[8, 3]``."""
    future = [f for f in FRAMES if f > 0]
    return np.stack([rasterize_bev(inputs, poses[i], f * _SCORING_FRAMES_PER_FRAME, config) for i, f in enumerate(future)])
