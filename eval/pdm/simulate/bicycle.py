"""NavSim's ``BatchKinematicBicycleModel``: first-order command lags, then one explicit Euler step at the rear axle."""

from __future__ import annotations

import numpy as np

from eval.pdm.frames import wrap_angle
from eval.pdm.inputs import FloatArray, StateIndex
from eval.pdm.simulate.config import SimulatorConfig

_X, _Y, _HEADING = int(StateIndex.X), int(StateIndex.Y), int(StateIndex.HEADING)
_VX, _VY = int(StateIndex.VELOCITY_X), int(StateIndex.VELOCITY_Y)
_AX, _AY = int(StateIndex.ACCELERATION_X), int(StateIndex.ACCELERATION_Y)
_STEER, _STEER_RATE = int(StateIndex.STEERING_ANGLE), int(StateIndex.STEERING_RATE)
_YAW_RATE, _YAW_ACCEL = int(StateIndex.ANGULAR_VELOCITY), int(StateIndex.ANGULAR_ACCELERATION)


def propagate_state(
    states: FloatArray,
    acceleration_cmd: FloatArray,
    steering_rate_cmd: FloatArray,
    wheel_base_m: float,
    config: SimulatorConfig,
    out: FloatArray | None = None,
) -> FloatArray:
    """``states: [P, 11]`` + commands ``[P]`` (m/s^2, rad/s) -> states one step later [P, 11], StateIndex order.

    ``out`` (``[P, 11]``, not ``states``) receives the result when given.
    """
    if out is None:
        out = np.empty_like(states)
    propagate_columns(states.T, acceleration_cmd, steering_rate_cmd, wheel_base_m, config, out.T)
    return out


def propagate_columns(
    columns: FloatArray,
    acceleration_cmd: FloatArray,
    steering_rate_cmd: FloatArray,
    wheel_base_m: float,
    config: SimulatorConfig,
    out: FloatArray,
) -> None:
    """Field-major ``propagate_state``: ``columns: [11, P]`` (StateIndex rows) -> writes ``out: [11, P]``.

    1. Low-pass the commands: ``a' = a + dt / (dt + tau_a) (a_cmd - a)``; the steering target
       ``delta + dt * rate_cmd`` is lagged with ``tau_delta`` and turned back into a rate.
    2. Euler step of x, y, heading (with the *current* steering angle) and speed (with ``a'``); heading wrapped to
       [-pi, pi), steering angle clipped to the maximum, lateral velocity and acceleration zero.
    3. Angular velocity from the new speed and steering; angular acceleration as its difference quotient.
    """
    dt = config.motion_step_s
    acceleration = columns[_AX]
    steering = columns[_STEER]
    speed = columns[_VX]
    heading = columns[_HEADING]

    # 1. First-order lags on the commands.
    accel_gain = dt / (dt + config.accel_time_constant_s)
    steering_gain = dt / (dt + config.steering_angle_time_constant_s)
    lagged_acceleration = (acceleration_cmd - acceleration) * accel_gain + acceleration
    steering_target = steering_rate_cmd * dt + steering
    lagged_steering = (steering_target - steering) * steering_gain + steering
    steering_rate = (lagged_steering - steering) / dt

    # 2. Explicit Euler step of the rear-axle kinematics.
    out[_X] = columns[_X] + (speed * np.cos(heading)) * dt
    out[_Y] = columns[_Y] + (speed * np.sin(heading)) * dt
    yaw_rate = (speed * np.tan(steering)) / wheel_base_m
    out[_HEADING] = wrap_angle(heading + yaw_rate * dt)
    new_speed = speed + lagged_acceleration * dt
    max_steering = config.max_steering_angle_rad
    new_steering = np.minimum(np.maximum(steering + steering_rate * dt, -max_steering), max_steering)
    out[_VX] = new_speed
    out[_VY] = 0.0
    out[_STEER] = new_steering

    # 3. Derived rates.
    angular_velocity = (new_speed * np.tan(new_steering)) / wheel_base_m
    out[_AX] = lagged_acceleration
    out[_AY] = 0.0
    out[_STEER_RATE] = steering_rate
    out[_YAW_RATE] = angular_velocity
    out[_YAW_ACCEL] = (angular_velocity - columns[_YAW_RATE]) / dt
