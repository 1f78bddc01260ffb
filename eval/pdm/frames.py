"""Ego-frame <-> global-frame pose transforms and NavSim's trajectory time stamps.

Conventions follow nuPlan: poses are ``(x, y, heading)`` of the rear axle; ``relative_to_absolute_poses`` composes
3x3 homogeneous matrices and reads the heading back as ``atan2`` of the composed rotation; time stamps are integer
microseconds built from float seconds with ``int(t_s * 1e6)`` (truncation, so some come out 1 us early).
"""

from __future__ import annotations

import numpy as np

from eval.pdm.inputs import STATE_SIZE, EgoStates, FloatArray, IntArray, StateIndex


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Wrap radians to [-pi, pi) as nuPlan's ``principal_value`` does: [...] -> [...]."""
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def normalize_angle(angle: FloatArray) -> FloatArray:
    """Wrap radians to [-pi, pi] as NavSim's ``normalize_angle`` does (``atan2(sin, cos)``): [...] -> [...]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def ego_to_global(origin: FloatArray, poses: FloatArray) -> FloatArray:
    """Ego-frame poses -> global. ``origin: [3]`` (x, y, heading) rear axle; ``poses: [..., 3]`` -> [..., 3].

    As nuPlan's ``relative_to_absolute_poses``: the global pose is ``T(origin) @ T(pose)`` and its heading is
    ``atan2(M[1, 0], M[0, 0])`` of the composed rotation (in (-pi, pi]).
    """
    x0, y0, h0 = float(origin[0]), float(origin[1]), float(origin[2])
    c0, s0 = np.cos(h0), np.sin(h0)
    px, py, ph = poses[..., 0], poses[..., 1], poses[..., 2]
    c, s = np.cos(ph), np.sin(ph)
    gx = c0 * px + (-s0) * py + x0
    gy = s0 * px + c0 * py + y0
    gh = np.arctan2(s0 * c + c0 * s, c0 * c + (-s0) * s)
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

    As NavSim's ``transform_trajectory`` (nuPlan ``_get_fixed_timesteps`` + ``_se2_vel_acc_to_ego_state``):
    ``t_s = arange(0, num_poses * interval, interval) + interval + start_us * 1e-6`` and ``int(t_s * 1e6)``; some
    stamps come out 1 us early. ``arange`` may yield one extra stamp for some (num_poses, interval); NavSim's ``zip``
    drops it, and so does this function.
    """
    horizon_s = num_poses * interval_s
    times_s = np.arange(0.0, horizon_s, interval_s) + interval_s
    times_s += start_time_us * 1e-6
    times_us = np.array([int(t) for t in (times_s * 1e6).tolist()], dtype=np.int64)
    return times_us[:num_poses]


def sample_times_us(start_time_us: int, horizon_s: float, interval_s: float) -> IntArray:
    """Resampling stamps of NavSim's ``get_trajectory_as_array``, before clipping: [horizon / interval + 1] int64.

    ``t_s = arange(0, horizon + interval, interval) + start_us * 1e-6`` and ``int(t_s * 1e6)`` (1 us early at times).
    """
    times_s = np.arange(0.0, horizon_s + interval_s, interval_s)
    times_s += start_time_us * 1e-6
    return np.array([int(t) for t in (times_s * 1e6).tolist()], dtype=np.int64)


def poses_to_ego_states(initial: EgoStates, poses: FloatArray, interval_s: float) -> EgoStates:
    """Ego-frame poses ``[N, 3]`` -> timed global states ``[N + 1, 11]`` with the initial state prepended.

    Velocities, accelerations and steering of the poses are zero, as in NavSim's ``transform_trajectory``.
    """
    origin = initial.states[0, : StateIndex.HEADING + 1]
    pose_times = pose_times_us(int(initial.time_us[0]), poses.shape[0], interval_s)
    states = np.zeros((poses.shape[0] + 1, STATE_SIZE), dtype=np.float64)
    states[0] = initial.states[0]
    states[1:, : StateIndex.HEADING + 1] = ego_to_global(origin, poses)
    times = np.concatenate([initial.time_us[:1], pose_times])
    return EgoStates(time_us=times.astype(np.int64), states=states)
