"""Ego-frame <-> global-frame pose transforms and NavSim's trajectory time stamps."""

from __future__ import annotations

import numpy as np

from eval.pdm.inputs import STATE_SIZE, EgoStates, FloatArray, IntArray, StateIndex


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Wrap radians to [-pi, pi) the way nuPlan's ``principal_value`` does: [...] -> [...]."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def ego_to_global(origin: FloatArray, poses: FloatArray) -> FloatArray:
    """Ego-frame poses -> global. ``origin: [3]`` (x, y, heading) rear axle; ``poses: [..., 3]`` -> [..., 3].

    Heading comes back as ``atan2`` of the composed rotation, as nuPlan's matrix-based
    ``relative_to_absolute_poses`` returns it (in (-pi, pi]).
    """
    x0, y0, h0 = float(origin[0]), float(origin[1]), float(origin[2])
    c, s = np.cos(h0), np.sin(h0)
    px, py, ph = poses[..., 0], poses[..., 1], poses[..., 2]
    gx = x0 + c * px - s * py
    gy = y0 + s * px + c * py
    total = h0 + ph
    gh = np.arctan2(np.sin(total), np.cos(total))
    return np.stack([gx, gy, gh], axis=-1)


def global_to_ego(origin: FloatArray, poses: FloatArray) -> FloatArray:
    """Global poses -> ego frame of ``origin: [3]``; ``poses: [..., 3]`` -> [..., 3], heading in (-pi, pi]."""
    x0, y0, h0 = float(origin[0]), float(origin[1]), float(origin[2])
    c, s = np.cos(h0), np.sin(h0)
    dx, dy = poses[..., 0] - x0, poses[..., 1] - y0
    rel = poses[..., 2] - h0
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np.arctan2(np.sin(rel), np.cos(rel))], axis=-1)


def pose_times_us(start_time_us: int, num_poses: int, interval_s: float) -> IntArray:
    """Timestamps of future poses 1..num_poses after ``start_time_us``: [num_poses] int64.

    Built as NavSim's ``transform_trajectory`` does: ``int((i * interval + start * 1e-6) * 1e6)``, so some samples
    are 1 us early through float truncation.
    """
    start_s = start_time_us * 1e-6
    return np.array([int(((i + 1) * interval_s + start_s) * 1e6) for i in range(num_poses)], dtype=np.int64)


def poses_to_ego_states(initial: EgoStates, poses: FloatArray, interval_s: float) -> EgoStates:
    """Ego-frame poses ``[N, 3]`` -> timed global states ``[N + 1, 11]`` with the initial state prepended.

    Velocities, accelerations and steering of the poses are zero, as in NavSim's ``transform_trajectory``.
    """
    origin = initial.states[0, : StateIndex.HEADING + 1]
    states = np.zeros((poses.shape[0] + 1, STATE_SIZE), dtype=np.float64)
    states[0] = initial.states[0]
    states[1:, : StateIndex.HEADING + 1] = ego_to_global(origin, poses)
    times = np.concatenate([initial.time_us[:1], pose_times_us(int(initial.time_us[0]), poses.shape[0], interval_s)])
    return EgoStates(time_us=times.astype(np.int64), states=states)
