"""Unit tests of the simulator: frames and time stamps, resampling, fits, LQR, bicycle, batching and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from eval.pdm.frames import ego_to_global, global_to_ego, pose_times_us, sample_times_us, wrap_angle
from eval.pdm.inputs import STATE_SIZE, InputError, StateIndex, VehicleParameters
from eval.pdm.simulate import (
    SimulatorConfig,
    fit_curvature_profile,
    fit_velocity_profile,
    lqr_commands,
    propagate_state,
    simulate,
    simulate_states,
    trajectory_to_states,
)
from eval.pdm.simulate.interpolate import interpolate_states, knot_states, knot_times_us
from eval.pdm.simulate.lqr import curvature_moments, lateral_command, normalize_error_angle
from eval.pdm.simulate.profiles import reference_schedule

TIME_US = 1_628_489_289_665_109  # a real-looking nuPlan stamp (some 0.1 s samples truncate 1 us early)
CONFIG = SimulatorConfig()
WHEEL_BASE_M = VehicleParameters().wheel_base_m


def _initial_state(speed: float = 5.0, heading: float = 0.3) -> np.ndarray:
    state = np.zeros(STATE_SIZE)
    state[[StateIndex.X, StateIndex.Y, StateIndex.HEADING]] = [664_000.0, 3_997_000.0, heading]
    state[StateIndex.VELOCITY_X] = speed
    state[StateIndex.ACCELERATION_X] = 0.4
    return state


def _curve_poses(num: int = 8, dt: float = 0.5, speed: float = 5.0, curvature: float = 0.02) -> np.ndarray:
    """Ego-frame poses on a circle of the given curvature at constant speed: [num, 3]."""
    s = speed * dt * np.arange(1, num + 1)
    heading = curvature * s
    return np.stack([np.sin(heading) / curvature, (1.0 - np.cos(heading)) / curvature, heading], axis=-1)


def _batch(seed: int = 0, num: int = 6) -> np.ndarray:
    """A few varied ego-frame trajectories: [num, 8, 3]."""
    rng = np.random.default_rng(seed)
    poses = [
        _curve_poses(speed=float(rng.uniform(0.5, 15.0)), curvature=float(rng.uniform(-0.05, 0.05)))
        for _ in range(num)
    ]
    batch = np.stack(poses)
    batch[-1] = 0.0  # stationary proposal
    batch += rng.normal(scale=0.05, size=batch.shape) * (np.arange(num) != num - 1)[:, None, None]
    return batch


# --- frames and time stamps -------------------------------------------------------------------------------------


def test_pose_times_truncate_like_navsim() -> None:
    times = pose_times_us(TIME_US, 8, 0.5)
    exact = TIME_US + 500_000 * np.arange(1, 9)
    assert times.dtype == np.int64 and times.shape == (8,)
    assert set((times - exact).tolist()) <= {-1, 0}
    expected = [int(t * 1e6) for t in (np.arange(0.0, 4.0, 0.5) + 0.5 + TIME_US * 1e-6).tolist()]
    assert times.tolist() == expected


def test_sample_times_truncate_like_navsim() -> None:
    times = sample_times_us(TIME_US, 4.0, 0.1)
    exact = TIME_US + 100_000 * np.arange(41)
    assert times.shape == (41,)
    offsets = times - exact
    assert set(offsets.tolist()) <= {-1, 0} and (offsets == -1).any()


def test_pose_times_drop_the_extra_arange_stamp() -> None:
    # arange(0, 3 * 0.1, 0.1) has 4 entries; NavSim's zip keeps the first 3.
    assert np.arange(0.0, 3 * 0.1, 0.1).shape[0] == 4
    assert pose_times_us(TIME_US, 3, 0.1).shape == (3,)


def test_ego_to_global_composes_rotation_and_round_trips() -> None:
    origin = np.array([10.0, -4.0, 3.0])
    poses = np.array([[1.0, 2.0, 0.5], [-3.0, 0.5, 2.0], [0.0, 0.0, 0.0]])
    out = ego_to_global(origin, poses)
    assert np.allclose(out[2], [10.0, -4.0, 3.0])
    assert out[1, 2] == pytest.approx(math.atan2(math.sin(5.0), math.cos(5.0)))
    assert (np.abs(out[:, 2]) <= np.pi).all()
    assert np.allclose(global_to_ego(origin, out), poses)


def test_wrap_angle_is_principal_value() -> None:
    angles = np.array([-np.pi, np.pi, 3 * np.pi / 2, -7.0, 0.25])
    wrapped = wrap_angle(angles)
    assert ((wrapped >= -np.pi) & (wrapped < np.pi)).all()
    assert np.allclose(np.cos(wrapped), np.cos(angles)) and np.allclose(np.sin(wrapped), np.sin(angles))


def test_error_angle_normalisation_matches_atan2_round_trip() -> None:
    angles = np.concatenate([np.linspace(-10.0, 10.0, 2001), [np.pi, -np.pi, 0.0, 1e-300]])
    ours = normalize_error_angle(angles)
    reference = np.arctan2(np.sin(angles), np.cos(angles))
    assert np.abs(ours - reference).max() <= 4 * np.finfo(np.float64).eps * np.pi
    assert ours[-4] == np.pi and ours[-3] == -np.pi


# --- resampling ---------------------------------------------------------------------------------------------------


def test_trajectory_to_states_prepends_initial_state_and_zeroes_pose_dynamics() -> None:
    initial = _initial_state()
    initial[StateIndex.ANGULAR_VELOCITY] = 0.1
    poses = _curve_poses()[None]
    states = trajectory_to_states(initial, TIME_US, poses, 0.5)
    assert states.shape == (1, 41, STATE_SIZE)
    row0 = initial.copy()
    row0[[StateIndex.STEERING_RATE, StateIndex.ANGULAR_VELOCITY, StateIndex.ANGULAR_ACCELERATION]] = 0.0
    assert np.array_equal(np.delete(states[0, 0], StateIndex.HEADING), np.delete(row0, StateIndex.HEADING))
    assert states[0, 0, StateIndex.HEADING] == pytest.approx(
        row0[StateIndex.HEADING], abs=1e-15
    )  # principal_value
    # Velocity ramps linearly from the initial value to 0 at the first pose (t = 0.5 s).
    assert np.allclose(states[0, :6, StateIndex.VELOCITY_X], 5.0 * (1.0 - np.arange(6) / 5.0), atol=1e-4)
    assert np.all(states[0, 5:, StateIndex.VELOCITY_X : StateIndex.STEERING_ANGLE + 1] == 0.0)
    # Poses are hit at their (possibly 1 us early) stamps: within a micro-second of motion.
    global_poses = ego_to_global(initial[:3], poses[0])
    assert np.allclose(states[0, 5::5, :3], global_poses, atol=1e-4)


def test_fast_resampling_equals_general_knot_interpolation() -> None:
    initial = _initial_state()
    initial[[StateIndex.VELOCITY_Y, StateIndex.ACCELERATION_Y, StateIndex.STEERING_ANGLE]] = [0.1, 0.2, 0.05]
    poses = _batch()
    fast = trajectory_to_states(initial, TIME_US, poses, 0.5)
    knot_times = knot_times_us(TIME_US, 8, 0.5)
    samples = np.clip(sample_times_us(TIME_US, 4.0, 0.1), knot_times[0], knot_times[-1])
    general = interpolate_states(knot_times, knot_states(initial, poses), samples)
    assert np.array_equal(fast, general)


def test_short_trajectories_hold_their_last_pose() -> None:
    initial = _initial_state()
    poses = _curve_poses(num=4)[None]  # 2 s only
    states = trajectory_to_states(initial, TIME_US, poses, 0.5)
    last = states[0, -1]
    assert np.allclose(states[0, 21:], last)
    assert np.allclose(last[:3], ego_to_global(initial[:3], poses[0, -1]))


def test_headings_interpolate_across_the_wrap() -> None:
    initial = _initial_state(heading=np.pi - 0.01)
    poses = np.array([[[2.5, 0.0, 0.02 * k] for k in range(1, 9)]])
    states = trajectory_to_states(initial, TIME_US, poses, 0.5)
    step = np.diff(np.unwrap(states[0, :, StateIndex.HEADING]))
    assert np.all(np.abs(step) < 0.01)
    assert ((states[0, :, StateIndex.HEADING] >= -np.pi) & (states[0, :, StateIndex.HEADING] < np.pi)).all()


def test_any_pose_sampling_gives_the_same_simulation() -> None:
    initial = _initial_state()
    coarse = _batch()
    resampled = trajectory_to_states(initial, TIME_US, coarse, 0.5)[:, 1:, :3]
    fine = global_to_ego(initial[:3], resampled)  # 40 poses at 0.1 s on the same path
    a = simulate(initial, TIME_US, coarse, 0.5)
    b = simulate(initial, TIME_US, fine, 0.1)
    assert np.abs(a - b)[..., :3].max() < 1e-4


# --- reference fits -------------------------------------------------------------------------------------------


def _navsim_style_velocity_fit(poses: np.ndarray, dt: float, penalty: float) -> np.ndarray:
    """The fit as NavSim states it: least squares in (v_0, a) with its banded regulariser (overwritten diagonal)."""
    num = poses.shape[1] - 1
    out = []
    for trajectory in poses:
        d = np.diff(trajectory[:, :2], axis=0).reshape(-1)
        design = np.zeros((2 * num, num))
        for i in range(num):
            direction = np.array([np.cos(trajectory[i, 2]), np.sin(trajectory[i, 2])])
            design[2 * i : 2 * i + 2, 0] = direction * dt
            design[2 * i : 2 * i + 2, 1 : i + 1] = direction[:, None] * dt**2
        band = np.zeros((num - 2, num - 1))
        band[:, 1:] = np.eye(num - 2)
        band[:, :-1] = -np.eye(num - 2)  # overwrites the +1 diagonal, as NavSim's helper does
        reg = np.hstack([np.zeros((num - 2, 1)), band])
        x = np.linalg.pinv(design.T @ design + penalty * reg.T @ reg) @ design.T @ d
        out.append(x[0] + np.concatenate([[0.0], np.cumsum(x[1:] * dt)]))
    return np.array(out)


def _navsim_style_curvature_fit(
    poses: np.ndarray, velocity: np.ndarray, dt: float, rate_penalty: float
) -> np.ndarray:
    out = []
    for trajectory, v in zip(poses, velocity):
        dh = np.diff(trajectory[:, 2])
        dh = np.arctan2(np.sin(dh), np.cos(dh))
        num = dh.shape[0]
        design = np.tri(num) * (v[:, None] * dt**2)
        design[:, 0] = v * dt
        reg = rate_penalty * np.eye(num)
        reg[0, 0] = 1e-10
        x = np.linalg.pinv(design.T @ design + reg) @ design.T @ dh
        out.append(x[0] + np.concatenate([[0.0], np.cumsum(x[1:] * dt)]))
    return np.array(out)


def test_velocity_fit_equals_navsim_least_squares() -> None:
    states = trajectory_to_states(_initial_state(), TIME_US, _batch(), 0.5)
    poses = states[..., :3]
    ours = fit_velocity_profile(poses, 0.1, CONFIG.jerk_penalty)
    theirs = _navsim_style_velocity_fit(poses, 0.1, CONFIG.jerk_penalty)
    assert ours.shape == (poses.shape[0], 40)
    assert np.abs(ours - theirs).max() < 1e-8


def test_curvature_fit_equals_navsim_least_squares() -> None:
    states = trajectory_to_states(_initial_state(), TIME_US, _batch(), 0.5)
    poses = states[..., :3]
    velocity = fit_velocity_profile(poses, 0.1, CONFIG.jerk_penalty)
    ours = fit_curvature_profile(
        poses, velocity, 0.1, CONFIG.curvature_rate_penalty, CONFIG.initial_curvature_penalty
    )
    theirs = _navsim_style_curvature_fit(poses, velocity, 0.1, CONFIG.curvature_rate_penalty)
    assert np.abs(ours - theirs).max() < 1e-8


def test_reference_schedule_pads_with_the_last_reference() -> None:
    velocity = np.arange(40, dtype=np.float64)[None]
    curvature = 100.0 + np.arange(40, dtype=np.float64)[None]
    ref_velocity, window = reference_schedule(velocity, curvature, 10)
    assert ref_velocity[:, 0].tolist()[:3] == [10.0, 11.0, 12.0] and ref_velocity[-1, 0] == 39.0
    assert window[35, 0].tolist() == [135.0, 136.0, 137.0, 138.0, 139.0] + [139.0] * 5


# --- LQR and bicycle --------------------------------------------------------------------------------------------


def _navsim_style_lateral(
    errors: np.ndarray, velocity: np.ndarray, accel: np.ndarray, curvature: np.ndarray
) -> np.ndarray:
    """Lateral LQR by multiplying the per-step matrices, as NavSim does: steering rate [P]."""
    dt, horizon = CONFIG.interval_s, CONFIG.tracking_horizon_steps
    q = np.diag([CONFIG.q_lateral_error, CONFIG.q_heading_error, CONFIG.q_steering_angle])
    out = []
    for e, v0, a, kappa in zip(errors, velocity, accel, curvature):
        speeds = v0 + np.concatenate([[0.0], np.cumsum(np.full(horizon - 1, a * dt))])
        big_a, big_b, g = np.eye(3), np.zeros((3, 1)), np.zeros(3)
        for v, k in zip(speeds, kappa):
            m = np.eye(3)
            m[0, 1] = v * dt
            m[1, 2] = v * dt / WHEEL_BASE_M
            big_a, big_b = m @ big_a, m @ big_b + np.array([[0.0], [0.0], [dt]])
            g = m @ g + np.array([0.0, -v * k * dt, 0.0])
        x = big_a @ e + g
        x[1:] = np.arctan2(np.sin(x[1:]), np.cos(x[1:]))
        out.append(-(big_b.T @ q @ x)[0] / ((big_b.T @ q @ big_b)[0, 0] + CONFIG.r_lateral_steering_rate))
    return np.array(out)


def test_closed_form_lateral_lqr_equals_matrix_recursion() -> None:
    rng = np.random.default_rng(3)
    num = 50
    errors = np.stack([rng.normal(0, 1.0, num), rng.normal(0, 0.3, num), rng.normal(0, 0.2, num)], axis=1)
    velocity = rng.uniform(0.0, 20.0, num)
    accel = rng.normal(0.0, 2.0, num)
    curvature = rng.normal(0.0, 0.05, (num, CONFIG.tracking_horizon_steps))
    moments = np.moveaxis(curvature_moments(curvature), -1, 0)
    ours = lateral_command(
        errors[:, 0], errors[:, 1], errors[:, 2], velocity, accel, moments, WHEEL_BASE_M, CONFIG
    )
    theirs = _navsim_style_lateral(errors, velocity, accel, curvature)
    assert np.allclose(ours, theirs, rtol=1e-10, atol=1e-12)


def test_stopping_controller_below_stopping_velocity() -> None:
    states = np.zeros((2, STATE_SIZE))
    states[:, StateIndex.VELOCITY_X] = [0.1, 0.1]
    reference = np.zeros((2, 3))
    ref_velocity = np.array([0.15, 0.5])  # first stops (both <= 0.2 m/s), second tracks with LQR
    accel, rate = lqr_commands(states, reference, ref_velocity, np.zeros((2, 10)), WHEEL_BASE_M, CONFIG)
    assert accel[0] == pytest.approx(-0.5 * (0.1 - 0.15)) and rate[0] == 0.0
    assert accel[1] == pytest.approx(-1.0 / (1.0 * 10.0 * 1.0 + 1.0) * 1.0 * 10.0 * (0.1 - 0.5))


def test_bicycle_straight_line_and_lags() -> None:
    states = np.zeros((1, STATE_SIZE))
    states[0, StateIndex.VELOCITY_X] = 10.0
    out = propagate_state(states, np.array([2.0]), np.array([0.0]), WHEEL_BASE_M, CONFIG)
    dt = CONFIG.motion_step_s
    assert out[0, StateIndex.X] == pytest.approx(10.0 * dt)
    assert out[0, StateIndex.Y] == 0.0 and out[0, StateIndex.HEADING] == 0.0
    lagged = dt / (dt + 0.2) * 2.0
    assert out[0, StateIndex.ACCELERATION_X] == pytest.approx(lagged)
    assert out[0, StateIndex.VELOCITY_X] == pytest.approx(10.0 + lagged * dt)
    assert out[0, StateIndex.VELOCITY_Y] == 0.0 and out[0, StateIndex.ACCELERATION_Y] == 0.0


def test_bicycle_clips_steering_and_wraps_heading() -> None:
    states = np.zeros((1, STATE_SIZE))
    states[0, StateIndex.HEADING] = np.pi - 1e-3
    states[0, StateIndex.VELOCITY_X] = 10.0
    states[0, StateIndex.STEERING_ANGLE] = 1.0
    out = propagate_state(states, np.array([0.0]), np.array([50.0]), WHEEL_BASE_M, CONFIG)
    assert out[0, StateIndex.STEERING_ANGLE] == pytest.approx(np.pi / 3)
    assert -np.pi <= out[0, StateIndex.HEADING] < 0.0
    assert out[0, StateIndex.ANGULAR_VELOCITY] == pytest.approx(
        out[0, StateIndex.VELOCITY_X] * np.tan(np.pi / 3) / WHEEL_BASE_M
    )


def test_ego_at_rest_with_stationary_plan_stays_put() -> None:
    initial = _initial_state(speed=0.0)
    initial[StateIndex.ACCELERATION_X] = 0.0
    out = simulate(initial, TIME_US, np.zeros((1, 8, 3)), 0.5)
    assert np.array_equal(out[0, :, :2], np.broadcast_to(initial[:2], (41, 2)))
    assert np.allclose(out[0, :, StateIndex.HEADING], initial[StateIndex.HEADING], rtol=0.0, atol=1e-15)
    assert np.all(out[0, 1:, 3:] == 0.0)


def test_batch_equals_one_by_one_and_row0_is_initial() -> None:
    initial = _initial_state()
    initial[StateIndex.ANGULAR_VELOCITY] = 0.05
    poses = _batch()
    batch = simulate(initial, TIME_US, poses, 0.5)
    assert batch.shape == (poses.shape[0], 41, STATE_SIZE)
    assert np.array_equal(batch[:, 0], np.broadcast_to(initial, (poses.shape[0], STATE_SIZE)))
    for k in range(poses.shape[0]):
        alone = simulate(initial, TIME_US, poses[k : k + 1], 0.5)
        assert np.allclose(alone[0], batch[k], rtol=0.0, atol=1e-9)


def test_simulate_tracks_a_curve() -> None:
    initial = _initial_state(speed=5.0, heading=0.0)
    initial[StateIndex.ACCELERATION_X] = 0.0
    poses = _curve_poses(speed=5.0, curvature=0.02)[None]
    out = simulate(initial, TIME_US, poses, 0.5)
    target = ego_to_global(initial[:3], poses[0, -1])
    assert np.hypot(*(out[0, -1, :2] - target[:2])) < 1.0
    assert out[0, -1, StateIndex.HEADING] == pytest.approx(target[2], abs=0.05)


def test_simulate_states_accepts_longer_references() -> None:
    initial = _initial_state()
    states = trajectory_to_states(initial, TIME_US, _batch(), 0.5)
    longer = np.concatenate([states, states[:, -1:]], axis=1)
    assert np.array_equal(simulate_states(initial, longer), simulate_states(initial, states))


def test_config_is_frozen_and_validated() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        CONFIG.jerk_penalty = 1.0  # type: ignore[misc]
    with pytest.raises(InputError, match="simulator_config.tracking_horizon_steps"):
        simulate(_initial_state(), TIME_US, _batch(), 0.5, config=SimulatorConfig(tracking_horizon_steps=1))


# --- bad input ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("poses", "field", "problem"),
    [
        (np.full((2, 8, 3), np.nan), "poses", "non-finite"),
        (
            np.where(np.arange(48).reshape(2, 8, 3) == 7, np.inf, 0.0),
            "poses",
            "non-finite value at index (0, 2, 1)",
        ),
        (np.zeros((8, 3)), "poses", "expected shape"),
        (np.zeros((2, 8, 2)), "poses", "expected shape"),
        (np.zeros((0, 8, 3)), "poses", "zero-length batch"),
        (np.zeros((2, 0, 3)), "poses", "no poses"),
        ([["a", "b", "c"]], "poses", "not a numeric array"),
    ],
)
def test_bad_poses_raise_input_error(poses: object, field: str, problem: str) -> None:
    with pytest.raises(InputError, match="scene tok-1: poses") as info:
        simulate(_initial_state(), TIME_US, poses, 0.5, token="tok-1")  # type: ignore[arg-type]
    assert info.value.field_name == field and info.value.token == "tok-1"
    assert problem in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("initial", "problem"),
    [
        (np.full(STATE_SIZE, np.nan), "non-finite"),
        (np.where(np.arange(STATE_SIZE) == 3, np.inf, 0.0), "non-finite value at index (3,)"),
        (np.zeros(10), "expected shape (11,)"),
        (np.zeros((1, STATE_SIZE)), "expected shape (11,)"),
    ],
)
def test_bad_initial_state_raises_input_error(initial: np.ndarray, problem: str) -> None:
    with pytest.raises(InputError, match="scene s7: initial_state") as info:
        simulate(initial, TIME_US, _batch(), 0.5, token="s7")
    assert problem in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"initial_time_us": 1.5}, "initial_time_us"),
        ({"interval_s": 0.0}, "interval_s"),
        ({"interval_s": float("nan")}, "interval_s"),
        ({"vehicle": VehicleParameters(wheel_base_m=-1.0)}, "vehicle.wheel_base_m"),
    ],
)
def test_bad_scalars_raise_input_error(kwargs: dict, field: str) -> None:
    args = {
        "initial_state": _initial_state(),
        "initial_time_us": TIME_US,
        "poses": _batch(),
        "interval_s": 0.5,
    }
    args.update(kwargs)
    with pytest.raises(InputError) as info:
        simulate(**args)
    assert info.value.field_name == field


def test_input_error_without_token_names_the_field_only() -> None:
    with pytest.raises(InputError, match=r"^poses: zero-length batch"):
        simulate(_initial_state(), TIME_US, np.zeros((0, 8, 3)), 0.5)


@pytest.mark.parametrize(
    ("states", "problem"),
    [
        (np.zeros((0, 41, STATE_SIZE)), "zero-length batch"),
        (np.zeros((2, 41, 3)), "expected shape"),
        (np.zeros((2, 30, STATE_SIZE)), "at least 41 states"),
        (np.full((2, 41, STATE_SIZE), np.nan), "non-finite"),
    ],
)
def test_bad_proposal_states_raise_input_error(states: np.ndarray, problem: str) -> None:
    with pytest.raises(InputError, match="proposal_states") as info:
        simulate_states(_initial_state(), states, token="x")
    assert problem in str(info.value)
