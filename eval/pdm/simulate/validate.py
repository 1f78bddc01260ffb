"""Input checks of the simulator entry points; every failure is an ``InputError`` naming the field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from eval.pdm.inputs import STATE_SIZE, InputError, VehicleParameters


def _finite_float_array(value: Any, field_name: str, token: str | None) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError(field_name, f"not a numeric array ({error})", token) from None
    bad = ~np.isfinite(array)
    if bad.any():
        raise InputError(
            field_name, f"non-finite value at index {tuple(int(i) for i in np.argwhere(bad)[0])}", token
        )
    return array


def check_initial_state(initial_state: Any, token: str | None, num_proposals: int | None = None) -> np.ndarray:
    """``initial_state`` -> [11] float64, StateIndex order; finite. With ``num_proposals`` also ``[P, 11]``
    (one initial state per proposal) is accepted."""
    array = _finite_float_array(initial_state, "initial_state", token)
    if array.shape == (STATE_SIZE,) or (num_proposals is not None and array.shape == (num_proposals, STATE_SIZE)):
        return array
    expected = f"({STATE_SIZE},)" + ("" if num_proposals is None else f" or ({num_proposals}, {STATE_SIZE})")
    raise InputError("initial_state", f"expected shape {expected}, got {array.shape}", token)


def check_initial_time(initial_time_us: Any, token: str | None) -> int:
    """``initial_time_us`` -> int [us]."""
    if isinstance(initial_time_us, (bool, np.bool_)) or not isinstance(initial_time_us, (int, np.integer)):
        raise InputError(
            "initial_time_us", f"expected an integer, got {type(initial_time_us).__name__}", token
        )
    return int(initial_time_us)


def check_interval(interval_s: Any, field_name: str, token: str | None) -> float:
    """``interval_s`` -> positive finite float [s], at least 1 us."""
    if isinstance(interval_s, (bool, np.bool_)) or not isinstance(
        interval_s, (int, float, np.integer, np.floating)
    ):
        raise InputError(field_name, f"expected a number, got {type(interval_s).__name__}", token)
    value = float(interval_s)
    if not (math.isfinite(value) and value * 1e6 >= 1.0):
        raise InputError(field_name, f"must be finite and >= 1e-6 s, got {value}", token)
    return value


def check_poses(poses: Any, token: str | None) -> np.ndarray:
    """``poses`` -> [P, N, 3] float64 with P >= 1, N >= 1; finite."""
    array = _finite_float_array(poses, "poses", token)
    if array.ndim != 3 or array.shape[2] != 3:
        raise InputError("poses", f"expected shape [P, N, 3], got {array.shape}", token)
    if array.shape[0] == 0:
        raise InputError("poses", "zero-length batch (P = 0)", token)
    if array.shape[1] == 0:
        raise InputError("poses", "no poses (N = 0)", token)
    return array


def check_proposal_states(states: Any, num_states: int, token: str | None) -> np.ndarray:
    """``proposal_states`` -> [P, T, 11] float64 with P >= 1 and T >= ``num_states``; finite poses."""
    try:
        array = np.asarray(states, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise InputError("proposal_states", f"not a numeric array ({error})", token) from None
    if array.ndim != 3 or array.shape[2] != STATE_SIZE:
        raise InputError("proposal_states", f"expected shape [P, T, {STATE_SIZE}], got {array.shape}", token)
    if array.shape[0] == 0:
        raise InputError("proposal_states", "zero-length batch (P = 0)", token)
    if array.shape[1] < num_states:
        raise InputError(
            "proposal_states", f"expected at least {num_states} states, got {array.shape[1]}", token
        )
    _finite_float_array(array[:, :num_states, :3], "proposal_states", token)
    return array


def check_vehicle(vehicle: Any, token: str | None) -> VehicleParameters:
    """``vehicle`` -> VehicleParameters with positive, finite dimensions."""
    if not isinstance(vehicle, VehicleParameters):
        raise InputError("vehicle", f"expected VehicleParameters, got {type(vehicle).__name__}", token)
    vehicle.validate(token)
    return vehicle
