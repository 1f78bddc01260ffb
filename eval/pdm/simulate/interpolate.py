"""Ego-frame trajectories -> resampled global states, as NavSim's ``transform_trajectory`` + ``get_trajectory_as_array``.

1. The ego-frame poses go to the global frame at the rear axle (nuPlan ``relative_to_absolute_poses``); their time
   stamps are NavSim's ``int(t_s * 1e6)`` stamps; velocity, acceleration and steering of every pose are zero.
2. The initial ego state is prepended, giving the knots of a nuPlan ``InterpolatedTrajectory``.
3. The knots are resampled at ``interval`` over ``horizon`` (stamps clipped to the knots' span): x, y, velocity,
   acceleration and steering angle linearly (scipy ``interp1d``), heading on the unwrapped knots, then wrapped to
   [-pi, pi); steering rate, angular velocity and angular acceleration of the samples are zero (``EgoState`` defaults).

Vectorised over proposals: all proposals share the knot and sample stamps.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.frames import ego_to_global, pose_times_us, sample_times_us, wrap_angle
from eval.pdm.inputs import STATE_SIZE, FloatArray, InputError, IntArray, StateIndex
from eval.pdm.simulate.validate import check_initial_state, check_initial_time, check_interval, check_poses

#: State columns nuPlan's ``EgoState.to_split_state`` interpolates linearly (heading is the angular one).
LINEAR_COLUMNS: tuple[int, ...] = (
    StateIndex.X,
    StateIndex.Y,
    StateIndex.VELOCITY_X,
    StateIndex.VELOCITY_Y,
    StateIndex.ACCELERATION_X,
    StateIndex.ACCELERATION_Y,
    StateIndex.STEERING_ANGLE,
)


def knot_times_us(initial_time_us: int, num_poses: int, interval_s: float) -> IntArray:
    """Stamps of the initial state and the poses: [N + 1] int64 [us]."""
    pose_times = pose_times_us(initial_time_us, num_poses, interval_s)
    return np.concatenate([np.array([initial_time_us], dtype=np.int64), pose_times])


def knot_states(initial_state: FloatArray, poses: FloatArray) -> FloatArray:
    """Initial state + ego-frame ``poses: [P, N, 3]`` -> knot states [P, N + 1, 11] float64, StateIndex order."""
    num_proposals, num_poses = poses.shape[:2]
    knots = np.zeros((num_proposals, num_poses + 1, STATE_SIZE), dtype=np.float64)
    knots[:, 0] = initial_state
    knots[:, 1:, : StateIndex.HEADING + 1] = ego_to_global(initial_state[: StateIndex.HEADING + 1], poses)
    return knots


def interpolate_linear(knot_times: IntArray, values: FloatArray, sample_times: IntArray) -> FloatArray:
    """scipy ``interp1d`` (linear) of ``values: [..., K]`` at ``knot_times: [K]`` -> [..., S] at ``sample_times: [S]``.

    Same arithmetic as scipy: ``slope = (y_hi - y_lo) / (x_hi - x_lo)``, ``y = slope * (x - x_lo) + y_lo`` with
    ``hi = clip(searchsorted(x, x_new), 1, K - 1)``; sample times must lie inside the knots' span.
    """
    x = knot_times.astype(np.float64)
    x_new = sample_times.astype(np.float64)
    hi = np.clip(np.searchsorted(x, x_new), 1, x.shape[0] - 1)
    lo = hi - 1
    y_lo = values[..., lo]
    return (values[..., hi] - y_lo) / (x[hi] - x[lo]) * (x_new - x[lo]) + y_lo


def interpolate_states(knot_times: IntArray, knots: FloatArray, sample_times: IntArray) -> FloatArray:
    """``knots: [P, K, 11]`` at ``knot_times: [K]`` -> states at ``sample_times: [S]`` (inside the span): [P, S, 11].

    Linear columns as ``interp1d``; heading on the unwrapped knots, wrapped to [-pi, pi) (nuPlan
    ``AngularInterpolator``); steering rate and angular velocity / acceleration zero.
    """
    states = np.zeros((knots.shape[0], sample_times.shape[0], STATE_SIZE), dtype=np.float64)
    linear = np.moveaxis(knots[:, :, LINEAR_COLUMNS], 1, 2)  # [P, 7, K]
    states[:, :, LINEAR_COLUMNS] = np.moveaxis(interpolate_linear(knot_times, linear, sample_times), 1, 2)
    headings = np.unwrap(knots[:, :, StateIndex.HEADING], axis=1)
    states[:, :, StateIndex.HEADING] = wrap_angle(interpolate_linear(knot_times, headings, sample_times))
    return states


def _resample_knots(
    initial_state: FloatArray, global_poses: FloatArray, knot_times: IntArray, sample_times: IntArray
) -> FloatArray:
    """``knot_states`` + ``interpolate_states`` for knots whose poses carry zero dynamics: [P, S, 11].

    Only x, y and heading differ between proposals; the other linear columns (initial value, then zero at every
    pose) are interpolated once and broadcast.
    """
    num_proposals = global_poses.shape[0]
    states = np.zeros((num_proposals, sample_times.shape[0], STATE_SIZE), dtype=np.float64)
    for column in (StateIndex.X, StateIndex.Y):
        values = np.empty((num_proposals, knot_times.shape[0]), dtype=np.float64)
        values[:, 0] = initial_state[column]
        values[:, 1:] = global_poses[:, :, column]
        states[:, :, column] = interpolate_linear(knot_times, values, sample_times)
    headings = np.empty((num_proposals, knot_times.shape[0]), dtype=np.float64)
    headings[:, 0] = initial_state[StateIndex.HEADING]
    headings[:, 1:] = global_poses[:, :, StateIndex.HEADING]
    headings = np.unwrap(headings, axis=1)
    states[:, :, StateIndex.HEADING] = wrap_angle(interpolate_linear(knot_times, headings, sample_times))
    dynamics_columns = [c for c in LINEAR_COLUMNS if c not in (StateIndex.X, StateIndex.Y)]
    dynamics = np.zeros((len(dynamics_columns), knot_times.shape[0]), dtype=np.float64)
    dynamics[:, 0] = initial_state[dynamics_columns]
    states[:, :, dynamics_columns] = interpolate_linear(knot_times, dynamics, sample_times).T[None]
    return states


def trajectory_to_states(
    initial_state: FloatArray,
    initial_time_us: int,
    poses: FloatArray,
    interval_s: float,
    horizon_s: float = 4.0,
    sample_interval_s: float = 0.1,
    token: str | None = None,
) -> FloatArray:
    """Ego-frame ``poses: [P, N, 3]`` at ``interval_s`` -> resampled global states [P, S, 11], StateIndex order.

    ``S = len(arange(0, horizon + sample_interval, sample_interval))`` (41 for NavSim's 4 s at 0.1 s); row 0 is the
    initial state with zero steering rate and angular velocity / acceleration, as ``get_trajectory_as_array`` returns.
    Raises ``InputError`` naming the field (and ``token``) on NaN/inf, wrong shapes or an empty batch.
    """
    initial_state = check_initial_state(initial_state, token)
    initial_time_us = check_initial_time(initial_time_us, token)
    poses = check_poses(poses, token)
    interval_s = check_interval(interval_s, "interval_s", token)
    horizon_s = check_interval(horizon_s, "horizon_s", token)
    sample_interval_s = check_interval(sample_interval_s, "sample_interval_s", token)
    knot_times = knot_times_us(initial_time_us, poses.shape[1], interval_s)
    if not (np.diff(knot_times) > 0).all():
        raise InputError(
            "interval_s", f"pose time stamps are not strictly increasing at {interval_s} s", token
        )
    global_poses = ego_to_global(initial_state[: StateIndex.HEADING + 1], poses[:, : knot_times.shape[0] - 1])
    samples = np.clip(
        sample_times_us(initial_time_us, horizon_s, sample_interval_s), knot_times[0], knot_times[-1]
    )
    return _resample_knots(initial_state, global_poses, knot_times, samples)
