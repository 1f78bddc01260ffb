"""NavSim's ``BatchLQRTracker.track_trajectory``: one-step LQR commands for the current simulation step.

Per step, decoupled longitudinal and lateral one-step LQR problems over a look-ahead of ``H`` steps, or a
proportional stopping controller where both the current and the reference velocity are at most the stopping
velocity. The reference profiles come from ``eval.pdm.simulate.profiles``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.pdm.frames import normalize_angle
from eval.pdm.inputs import FloatArray, StateIndex
from eval.pdm.simulate.config import SimulatorConfig

_X, _Y, _HEADING = int(StateIndex.X), int(StateIndex.Y), int(StateIndex.HEADING)


def normalize_error_angle(angle: FloatArray) -> FloatArray:
    """NavSim's ``normalize_angle`` (``atan2(sin, cos)``) for mostly small angles: [P] -> [P], in [-pi, pi].

    Angles already in [-pi, pi] are returned as they are (``atan2(sin x, cos x)`` equals them to within one ulp,
    and exactly at +-pi); only the others go through the trigonometric round trip.
    """
    outside = np.abs(angle) > np.pi
    if not outside.any():
        return angle
    return np.where(outside, normalize_angle(angle), angle)


# Lateral one-step LQR in closed form.
#
# NavSim multiplies H per-step matrices M_k = I + v_k dt E[lat, head] + v_k dt / L E[head, steer] (affine term
# -v_k k_k dt on the heading error, input dt on the steering angle) to get x_H = A x_0 + B u + g. The look-ahead
# speeds are v_k = v + k alpha (alpha = acceleration command * dt), so every entry of B and of A x_0 + g is a
# polynomial in (v, alpha) whose coefficients are sums over k (and over pairs j < k) that only depend on H, plus five
# weighted sums of the curvature look-ahead ("moments"). Identical maths; summation order differs at rounding level.


@dataclass(frozen=True)
class LookaheadSums:
    """Sums over look-ahead steps k < H and over step pairs j < k < H used by the closed form (dimensionless)."""

    k0: float  # sum_k 1
    k1: float  # sum_k k
    k2: float  # sum_k k^2
    pairs: float  # sum_{j<k} 1
    pairs_j: float  # sum_{j<k} j
    pairs_k_plus_j: float  # sum_{j<k} (k + j)
    pairs_kj: float  # sum_{j<k} k j
    pairs_kj_plus_jj: float  # sum_{j<k} (k j + j^2)
    pairs_kjj: float  # sum_{j<k} k j^2


def lookahead_sums(horizon_steps: int) -> LookaheadSums:
    """``LookaheadSums`` of a look-ahead of ``horizon_steps`` steps."""
    k = np.arange(horizon_steps, dtype=np.float64)
    earlier, later = np.triu_indices(horizon_steps, 1)
    j, kk = k[earlier], k[later]
    return LookaheadSums(
        k0=float(horizon_steps),
        k1=float(k.sum()),
        k2=float((k**2).sum()),
        pairs=float(j.size),
        pairs_j=float(j.sum()),
        pairs_k_plus_j=float((kk + j).sum()),
        pairs_kj=float((kk * j).sum()),
        pairs_kj_plus_jj=float((kk * j + j**2).sum()),
        pairs_kjj=float((kk * j**2).sum()),
    )


def curvature_moment_weights(horizon_steps: int) -> FloatArray:
    """Weights of the five curvature moments over look-ahead steps j: [H, 5] float64.

    Columns: ``1``, ``j``, ``n_j``, ``s_j + j n_j``, ``j s_j`` with ``n_j = H - 1 - j`` (later steps) and
    ``s_j = sum_{k = j+1}^{H-1} k``.
    """
    j = np.arange(horizon_steps, dtype=np.float64)
    later = horizon_steps - 1 - j
    later_sum = np.array(
        [np.arange(i + 1, horizon_steps).sum() for i in range(horizon_steps)], dtype=np.float64
    )
    return np.stack([np.ones_like(j), j, later, later_sum + j * later, j * later_sum], axis=1)


def curvature_moments(curvature_window: FloatArray) -> FloatArray:
    """Curvature look-ahead ``[..., H]`` -> its five moments ``[..., 5]`` (see ``curvature_moment_weights``)."""
    return curvature_window @ curvature_moment_weights(curvature_window.shape[-1])


def tracking_errors(
    states: FloatArray,
    reference_poses: FloatArray,
    reference_sin: FloatArray | None = None,
    reference_cos: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``states: [P, 11]`` vs ``reference_poses: [P, 3]`` -> lateral error [m] and heading error [rad], each [P].

    ``reference_sin`` / ``reference_cos`` ([P]) may pass precomputed sin / cos of the reference headings.
    """
    return tracking_errors_columns(states.T, reference_poses.T, reference_sin, reference_cos)


def tracking_errors_columns(
    columns: FloatArray,
    reference: FloatArray,
    reference_sin: FloatArray | None = None,
    reference_cos: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Field-major ``tracking_errors``: ``columns: [11, P]``, ``reference: [3, P]`` -> ([P], [P])."""
    reference_heading = reference[2]
    if reference_sin is None or reference_cos is None:
        reference_sin, reference_cos = np.sin(reference_heading), np.cos(reference_heading)
    x_error = columns[_X] - reference[0]
    y_error = columns[_Y] - reference[1]
    lateral_error = y_error * reference_cos - x_error * reference_sin
    heading_error = normalize_error_angle(columns[_HEADING] - reference_heading)
    return lateral_error, heading_error


def longitudinal_command(
    velocity: FloatArray, reference_velocity: FloatArray, config: SimulatorConfig
) -> FloatArray:
    """One-step LQR on ``v_H = v_0 + (H dt) a`` towards the reference velocity: acceleration [m/s^2], [P]."""
    gain_b = config.tracking_horizon_steps * config.interval_s
    q_v, r_a = config.q_longitudinal_velocity, config.r_longitudinal_acceleration
    return (-1.0 / (gain_b * q_v * gain_b + r_a)) * gain_b * q_v * (velocity - reference_velocity)


def lateral_coefficients(horizon_steps: int, dt_s: float, wheel_base_m: float) -> FloatArray:
    """Linear map from the monomials ``(v, alpha, v^2, v alpha, alpha^2)`` to five look-ahead terms: [5, 5].

    Rows: ``dt / L sum_k v_k``, ``dt sum_k v_k``, ``dt^2 / L sum_{j<k} v_k v_j`` (zero-input state), then the input
    column's lateral ``B_lat`` and heading ``B_head`` entries, with ``v_k = v + k alpha`` and wheel base ``L``.
    """
    sums = lookahead_sums(horizon_steps)
    dt_l = dt_s / wheel_base_m
    speed_sum = [sums.k0, sums.k1, 0.0, 0.0, 0.0]
    pair_speeds = [0.0, 0.0, sums.pairs, sums.pairs_k_plus_j, sums.pairs_kj]
    b_lateral = [0.0, 0.0, sums.pairs_j, sums.pairs_kj_plus_jj, sums.pairs_kjj]
    b_heading = [sums.k1, sums.k2, 0.0, 0.0, 0.0]
    scale = [dt_l, dt_s, dt_s * dt_l, dt_s**2 * dt_l, dt_s * dt_l]
    rows = np.array([speed_sum, speed_sum, pair_speeds, b_lateral, b_heading], dtype=np.float64)
    return rows * np.array(scale)[:, None]


def lateral_command(
    lateral_error: FloatArray,
    heading_error: FloatArray,
    steering_angle: FloatArray,
    velocity: FloatArray,
    acceleration: FloatArray,
    moments: FloatArray,
    wheel_base_m: float,
    config: SimulatorConfig,
    coefficients: FloatArray | None = None,
) -> FloatArray:
    """One-step LQR on the linearised lateral dynamics over the look-ahead: steering rate [rad/s], [P].

    Errors, steering angle [rad], velocity [m/s] and the longitudinal command [m/s^2] are [P]; ``moments: [5, P]``
    are the curvature moments of the look-ahead (``curvature_moments``, moved to the front axis);
    ``coefficients`` defaults to ``lateral_coefficients(H, dt, wheel_base_m)``.
    """
    dt = config.interval_s
    if coefficients is None:
        coefficients = lateral_coefficients(config.tracking_horizon_steps, dt, wheel_base_m)
    q_lat, q_head, q_steer = config.q_lateral_error, config.q_heading_error, config.q_steering_angle
    b_steering = config.tracking_horizon_steps * dt

    monomials = np.empty((5, velocity.shape[0]), dtype=np.float64)
    monomials[0] = velocity
    alpha = np.multiply(acceleration, dt, out=monomials[1])  # look-ahead speed step
    np.multiply(velocity, velocity, out=monomials[2])
    np.multiply(velocity, alpha, out=monomials[3])
    np.multiply(alpha, alpha, out=monomials[4])
    speed_dt_l, speed_dt, pair_speeds, b_lateral, b_heading = coefficients @ monomials

    # Zero-input state A x_0 + g; the moments turn sum_k v_k k_k and sum_{j<k} v_k v_j k_j into dot products.
    weighted = monomials * moments
    curvature_drift = weighted[0] + weighted[1]
    pair_drift = weighted[2] + weighted[3] + weighted[4]
    error_heading = normalize_error_angle(heading_error + steering_angle * speed_dt_l - curvature_drift * dt)
    error_lateral = (
        lateral_error + heading_error * speed_dt + steering_angle * pair_speeds - pair_drift * dt**2
    )

    denominator = (b_lateral * b_lateral) * q_lat + (b_heading * b_heading) * q_head
    denominator += q_steer * b_steering**2 + config.r_lateral_steering_rate
    tail = (b_lateral * error_lateral) * q_lat + (b_heading * error_heading) * q_head
    if q_steer != 0.0:  # NavSim's default weight on the steering angle is 0
        tail += normalize_error_angle(steering_angle) * (q_steer * b_steering)
    return tail / -denominator


def lqr_commands(
    states: FloatArray,
    reference_poses: FloatArray,
    reference_velocity: FloatArray,
    curvature_window: FloatArray,
    wheel_base_m: float,
    config: SimulatorConfig,
) -> tuple[FloatArray, FloatArray]:
    """One tracker step. ``states: [P, 11]``, ``reference_poses: [P, 3]`` (the reference at the current step),
    ``reference_velocity: [P]``, ``curvature_window: [P, H]`` -> (acceleration [m/s^2], steering rate [rad/s]), each [P].

    The stopping P controller replaces the LQR where both the current and the reference velocity are at most the
    stopping velocity (zero steering rate there).
    """
    lateral_error, heading_error = tracking_errors(states, reference_poses)
    velocity = states[:, StateIndex.VELOCITY_X]
    moments = np.moveaxis(curvature_moments(curvature_window), -1, 0)
    lqr_acceleration = longitudinal_command(velocity, reference_velocity, config)
    lqr_steering_rate = lateral_command(
        lateral_error,
        heading_error,
        states[:, StateIndex.STEERING_ANGLE],
        velocity,
        lqr_acceleration,
        moments,
        wheel_base_m,
        config,
    )
    return stopping_override(velocity, reference_velocity, lqr_acceleration, lqr_steering_rate, config)


def stopping_override(
    velocity: FloatArray,
    reference_velocity: FloatArray,
    lqr_acceleration: FloatArray,
    lqr_steering_rate: FloatArray,
    config: SimulatorConfig,
) -> tuple[FloatArray, FloatArray]:
    """Swap in the stopping P controller where current and reference velocity are <= the stopping velocity: [P] x 2."""
    stop = (reference_velocity <= config.stopping_velocity_m_s) & (velocity <= config.stopping_velocity_m_s)
    if not stop.any():
        return lqr_acceleration, lqr_steering_rate
    stop_acceleration = -config.stopping_proportional_gain_1_s * (velocity - reference_velocity)
    return np.where(stop, stop_acceleration, lqr_acceleration), np.where(stop, 0.0, lqr_steering_rate)
