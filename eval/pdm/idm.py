"""Intelligent Driver Model as NavSim's ``BatchIDMPolicy``: pure functions over a batch of ``K`` policies.

NavSim (``navsim/planning/simulation/planner/pdm_planner/proposal/batch_idm_policy.py``) integrates, per policy,

    s*      = g_min + v T + v (v - v_lead) / (2 sqrt(a_max b_max))
    s_alpha = max(x_lead - x - l_rear, g_min)
    a       = clip(a_max (1 - (v / v_target)^delta - (s* / s_alpha)^2), -b_max, a_max)
    x'      = x + dt v,  v' = v + dt a          (explicit Euler, the old v moves x)

with ``delta = 10`` and target speeds ``speed_limit_fraction * (speed limit or fallback)``. Nothing here imports any
other package of this project; every array argument broadcasts against the others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from eval.pdm.inputs import FloatArray


@dataclass(frozen=True)
class IDMConfig:
    """PDM-Closed's IDM parameters (NavSim ``pdm_closed_planner.yaml`` / ``BatchIDMPolicy``)."""

    #: ``min_gap_to_lead_agent`` [m].
    min_gap_m: float = 1.0
    #: ``headway_time`` [s].
    headway_s: float = 1.5
    #: ``accel_max`` [m/s^2].
    accel_max_mps2: float = 1.5
    #: ``decel_max`` (positive) [m/s^2].
    decel_max_mps2: float = 3.0
    #: ``acceleration_exponent`` (hard-coded 10 in ``BatchIDMPolicy.propagate``).
    acceleration_exponent: float = 10.0
    #: ``fallback_target_velocity`` used when the lane has no speed limit [m/s].
    fallback_target_velocity_mps: float = 15.0
    #: ``speed_limit_fraction`` of the five PDM-Closed policies.
    speed_limit_fractions: tuple[float, ...] = (0.2, 0.4, 0.6, 0.8, 1.0)


def target_velocities(
    speed_limit_mps: float | None, fractions: FloatArray, fallback_target_velocity_mps: FloatArray | float
) -> FloatArray:
    """``BatchIDMPolicy.update``: fractions ``[K]`` times the speed limit, or the fallback when None -> [K] [m/s]."""
    base = fallback_target_velocity_mps if speed_limit_mps is None else speed_limit_mps
    return np.asarray(fractions, dtype=np.float64) * base


def desired_gap_m(
    speed_mps: FloatArray,
    lead_speed_mps: FloatArray,
    min_gap_m: FloatArray | float,
    headway_s: FloatArray | float,
    accel_max_mps2: FloatArray | float,
    decel_max_mps2: FloatArray | float,
) -> FloatArray:
    """IDM desired gap ``s*`` [m] (no clamp of the dynamic term, as NavSim) -> broadcast shape."""
    v = np.asarray(speed_mps, dtype=np.float64)
    return min_gap_m + v * headway_s + v * (v - lead_speed_mps) / (2.0 * np.sqrt(np.multiply(accel_max_mps2, decel_max_mps2)))


def idm_acceleration(
    progress_m: FloatArray,
    speed_mps: FloatArray,
    lead_progress_m: FloatArray,
    lead_speed_mps: FloatArray,
    lead_rear_length_m: FloatArray,
    target_speed_mps: FloatArray,
    config: IDMConfig = IDMConfig(),
    min_gap_m: FloatArray | float | None = None,
    headway_s: FloatArray | float | None = None,
    accel_max_mps2: FloatArray | float | None = None,
    decel_max_mps2: FloatArray | float | None = None,
    brake_limit_mps2: FloatArray | float | None = None,
) -> FloatArray:
    """Clipped IDM acceleration [m/s^2] of each policy; per-policy parameters override ``config`` when given.

    ``brake_limit_mps2`` (default: the decel in ``s*``, as NavSim) is the lower clip, for drivers whose comfortable
    deceleration in ``s*`` is below what they brake in an emergency.

    ``lead_progress_m`` is the leader's position along the path and ``lead_rear_length_m`` is subtracted from it
    (NavSim passes the distance to the leader's polygon with ``l_rear`` = 0, or the path length and half the ego
    length when nothing leads).
    """
    g = config.min_gap_m if min_gap_m is None else min_gap_m
    t_h = config.headway_s if headway_s is None else headway_s
    a_max = config.accel_max_mps2 if accel_max_mps2 is None else accel_max_mps2
    b_max = config.decel_max_mps2 if decel_max_mps2 is None else decel_max_mps2
    v = np.asarray(speed_mps, dtype=np.float64)
    s_star = desired_gap_m(v, lead_speed_mps, g, t_h, a_max, b_max)
    s_alpha = np.maximum(np.asarray(lead_progress_m) - progress_m - lead_rear_length_m, g)
    free = (v / np.asarray(target_speed_mps, dtype=np.float64)) ** config.acceleration_exponent
    accel = np.multiply(a_max, 1.0 - free - (s_star / s_alpha) ** 2)
    limit = b_max if brake_limit_mps2 is None else brake_limit_mps2
    return np.clip(accel, -np.asarray(limit), a_max)


def idm_step(
    progress_m: FloatArray,
    speed_mps: FloatArray,
    lead_progress_m: FloatArray,
    lead_speed_mps: FloatArray,
    lead_rear_length_m: FloatArray,
    target_speed_mps: FloatArray,
    interval_s: float,
    config: IDMConfig = IDMConfig(),
) -> tuple[FloatArray, FloatArray]:
    """One ``BatchIDMPolicy.propagate`` step -> (progress [m], speed [m/s]) of each policy (speed may go < 0)."""
    accel = idm_acceleration(
        progress_m, speed_mps, lead_progress_m, lead_speed_mps, lead_rear_length_m, target_speed_mps, config
    )
    return progress_m + interval_s * np.asarray(speed_mps), speed_mps + interval_s * accel


def idm_rollout(
    progress_m: FloatArray,
    speed_mps: FloatArray,
    lead_progress_m: FloatArray,
    lead_speed_mps: FloatArray,
    lead_rear_length_m: FloatArray,
    target_speed_mps: FloatArray,
    interval_s: float,
    config: IDMConfig = IDMConfig(),
) -> tuple[FloatArray, FloatArray]:
    """Unroll ``S`` steps with leaders given per step: ``progress_m, speed_mps, target_speed_mps: [K]``,
    ``lead_*: [S, K]`` -> (progress [S+1, K], speed [S+1, K]), row 0 the start."""
    lead_x = np.asarray(lead_progress_m, dtype=np.float64)
    steps = lead_x.shape[0]
    x = np.empty((steps + 1,) + np.shape(progress_m))
    v = np.empty_like(x)
    x[0], v[0] = progress_m, speed_mps
    for i in range(steps):
        x[i + 1], v[i + 1] = idm_step(
            x[i], v[i], lead_x[i], lead_speed_mps[i], lead_rear_length_m[i], target_speed_mps, interval_s, config
        )
    return x, v


def idm_acceleration_scalar(
    progress_m: float,
    speed_mps: float,
    lead_progress_m: float,
    lead_speed_mps: float,
    target_speed_mps: float,
    config: IDMConfig = IDMConfig(),
    brake_limit_mps2: float | None = None,
) -> float:
    """:func:`idm_acceleration` of one policy on Python floats (same formula, ``lead_rear_length_m`` = 0), for
    per-step loops over a few vehicles; ``lead_progress_m`` may be ``math.inf`` (nothing ahead)."""
    g, a_max, b_max = config.min_gap_m, config.accel_max_mps2, config.decel_max_mps2
    v = speed_mps
    s_star = g + v * config.headway_s + v * (v - lead_speed_mps) / (2.0 * math.sqrt(a_max * b_max))
    s_alpha = max(lead_progress_m - progress_m, g)
    free = (v / target_speed_mps) ** config.acceleration_exponent
    accel = a_max * (1.0 - free - (s_star / s_alpha) ** 2)
    limit = b_max if brake_limit_mps2 is None else brake_limit_mps2
    return min(max(accel, -limit), a_max)
