"""NavSim's ``PDMSimulator.simulate_proposals``: batch LQR tracking of resampled proposals with a kinematic bicycle.

The tracker's profiles are fitted once from the proposals' poses; then, for each 0.1 s step, the tracker turns the
current simulated states into commands and the bicycle model propagates them. Vectorised over proposals.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.inputs import STATE_SIZE, FloatArray, StateIndex, VehicleParameters
from eval.pdm.simulate.bicycle import propagate_columns
from eval.pdm.simulate.config import SimulatorConfig
from eval.pdm.simulate.interpolate import trajectory_to_states
from eval.pdm.simulate.lqr import (
    curvature_moments,
    lateral_coefficients,
    lateral_command,
    longitudinal_command,
    stopping_override,
    tracking_errors_columns,
)
from eval.pdm.simulate.profiles import fit_curvature_profile, fit_velocity_profile, reference_schedule
from eval.pdm.simulate.validate import check_initial_state, check_proposal_states, check_vehicle

_VX, _STEER = int(StateIndex.VELOCITY_X), int(StateIndex.STEERING_ANGLE)


def simulate_states(
    initial_state: FloatArray,
    proposal_states: FloatArray,
    vehicle: VehicleParameters | None = None,
    config: SimulatorConfig | None = None,
    token: str | None = None,
) -> FloatArray:
    """Track ``proposal_states: [P, >= T + 1, 11]`` (only x, y, heading are used) from ``initial_state: [11]``
    (shared) or ``[P, 11]`` (one per proposal: proposals of many scenes in one call, each row as if alone).

    Returns simulated states [P, T + 1, 11] float64, StateIndex order, ``T = config.num_poses``; row 0 is the
    initial state. ``vehicle`` defaults to ``VehicleParameters()`` (Pacifica), ``config`` to ``SimulatorConfig()``.
    Raises ``InputError`` naming the field (and ``token``) on bad input.
    """
    vehicle = VehicleParameters() if vehicle is None else vehicle
    config = SimulatorConfig() if config is None else config
    config.validate()
    num_states = config.num_poses + 1
    references = check_proposal_states(proposal_states, num_states, token)[:, :num_states]
    initial = check_initial_state(initial_state, token, references.shape[0])
    wheel_base_m = check_vehicle(vehicle, token).wheel_base_m

    poses = np.ascontiguousarray(references[:, :, : StateIndex.HEADING + 1])
    dt = config.interval_s
    velocity_profile = fit_velocity_profile(poses, dt, config.jerk_penalty)
    curvature_profile = fit_curvature_profile(
        poses, velocity_profile, dt, config.curvature_rate_penalty, config.initial_curvature_penalty
    )
    reference_velocity, curvature_window = reference_schedule(
        velocity_profile, curvature_profile, config.tracking_horizon_steps
    )
    moments = np.ascontiguousarray(np.moveaxis(curvature_moments(curvature_window), -1, 0))  # [5, T, P]
    reference = np.ascontiguousarray(np.moveaxis(poses, (1, 2), (0, 1)))  # [T + 1, 3, P]
    reference_sin, reference_cos = np.sin(reference[:, 2]), np.cos(reference[:, 2])  # [T + 1, P]
    coefficients = lateral_coefficients(config.tracking_horizon_steps, dt, wheel_base_m)

    # Field-major buffer [T + 1, 11, P]: every per-step field is a contiguous row.
    columns = np.zeros((num_states, STATE_SIZE, references.shape[0]), dtype=np.float64)
    columns[0] = initial.T if initial.ndim == 2 else initial[:, None]
    for step in range(config.num_poses):
        current = columns[step]
        velocity = current[_VX]
        lateral_error, heading_error = tracking_errors_columns(
            current, reference[step], reference_sin[step], reference_cos[step]
        )
        lqr_acceleration = longitudinal_command(velocity, reference_velocity[step], config)
        lqr_steering_rate = lateral_command(
            lateral_error,
            heading_error,
            current[_STEER],
            velocity,
            lqr_acceleration,
            moments[:, step],
            wheel_base_m,
            config,
            coefficients,
        )
        acceleration, steering_rate = stopping_override(
            velocity, reference_velocity[step], lqr_acceleration, lqr_steering_rate, config
        )
        propagate_columns(current, acceleration, steering_rate, wheel_base_m, config, columns[step + 1])
    simulated = np.ascontiguousarray(np.moveaxis(columns, (0, 1), (1, 2)))
    return simulated


def simulate(
    initial_state: FloatArray,
    initial_time_us: int,
    poses: FloatArray,
    interval_s: float = 0.5,
    vehicle: VehicleParameters | None = None,
    config: SimulatorConfig | None = None,
    token: str | None = None,
) -> FloatArray:
    """Ego-frame ``poses: [P, N, 3]`` at ``interval_s`` from ``initial_state: [11]`` at ``initial_time_us`` ->
    simulated states [P, 41, 11] float64 (StateIndex order, global rear axle, 0.1 s steps; row 0 = initial state).

    As NavSim's ``pdm_score``: ``transform_trajectory`` + ``get_trajectory_as_array`` + ``simulate_proposals``.
    ``vehicle`` / ``config`` default as in ``simulate_states``. Raises ``InputError`` naming the field (and
    ``token``) on NaN/inf, wrong shapes or an empty batch.
    """
    vehicle = VehicleParameters() if vehicle is None else vehicle
    config = SimulatorConfig() if config is None else config
    config.validate()
    check_vehicle(vehicle, token)
    states = trajectory_to_states(
        initial_state, initial_time_us, poses, interval_s, config.horizon_s, config.interval_s, token
    )
    return simulate_states(initial_state, states, vehicle, config, token)
