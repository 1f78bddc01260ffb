"""The values nuPlan classes derive from their own state and cache, computed with nuPlan's arithmetic.

A pickled nuPlan object holds a cached value only if something evaluated it before pickling (a
``functools.cached_property`` lands in the instance ``__dict__``): NavSim's real metric caching pickles ego
footprints without ``rear_axle`` and many oriented boxes without ``geometry``. The allow-list unpickler derives an
absent value with these functions and checks a present one against them (``dreamerad_data.importers.unpickle``).
Each function repeats the numpy operations of the nuPlan source it names, in the same order, so a derived value
equals the one nuPlan would have cached bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

#: Agreement required of a cached value with the value derived from its object's state: |a - b| <= abs + rel |b|.
CACHED_ABS_TOL = 1e-6
CACHED_REL_TOL = 1e-12


def close(cached: float, derived: float) -> bool:
    """Whether a cached number agrees with its derivation (``CACHED_ABS_TOL`` + ``CACHED_REL_TOL``)."""
    return abs(float(cached) - float(derived)) <= CACHED_ABS_TOL + CACHED_REL_TOL * abs(float(derived))


def rear_axle_to_center_m(front_length_m: float, rear_length_m: float) -> float:
    """``VehicleParameters.rear_axle_to_center``: half the length (front + rear) minus the rear length [m]."""
    length = front_length_m + rear_length_m
    return float(length / 2.0 - rear_length_m)


def translate_longitudinally(x: float, y: float, heading: float, distance_m: float) -> tuple[float, float, float]:
    """nuPlan ``translate_longitudinally``: the pose moved ``distance_m`` along its heading (x, y [m], heading [rad])."""
    translation = np.array([distance_m * np.cos(heading), distance_m * np.sin(heading)])
    return x + translation[0], y + translation[1], heading


def rear_axle_pose(
    center: tuple[float, float, float], front_length_m: float, rear_length_m: float
) -> tuple[float, float, float]:
    """``CarFootprint.rear_axle``: the footprint centre moved back by the rear-axle-to-centre distance."""
    return translate_longitudinally(*center, -rear_axle_to_center_m(front_length_m, rear_length_m))


def box_corners(center: tuple[float, float, float], length_m: float, width_m: float) -> np.ndarray:
    """``OrientedBox.all_corners``: [4, 2] corners FL, RL, RR, FR (``translate_longitudinally_and_laterally``)."""
    x, y, heading = center
    half_pi = np.pi / 2.0
    half_length, half_width = length_m / 2.0, width_m / 2.0
    corners = []
    for lon, lat in ((half_length, half_width), (-half_length, half_width), (-half_length, -half_width),
                     (half_length, -half_width)):  # fmt: skip
        translation = np.array(
            [
                (lat * np.cos(heading + half_pi)) + (lon * np.cos(heading)),
                (lat * np.sin(heading + half_pi)) + (lon * np.sin(heading)),
            ]
        )
        corners.append((x + translation[0], y + translation[1]))
    return np.array(corners, dtype=np.float64)


def ring_is_box(ring: np.ndarray, center: tuple[float, float, float], length_m: float, width_m: float) -> bool:
    """Whether polygon coordinates ``ring`` ([5, 2] closed or [4, 2]) are the box's corners FL, RL, RR, FR within
    the cached-value tolerance (a quick scalar check; ``box_corners`` is the exact derivation)."""
    if ring.shape[0] == 5:
        ring = ring[:4]
    if ring.shape != (4, 2):
        return False
    x, y, heading = center
    cos, sin = math.cos(heading), math.sin(heading)
    half_length, half_width = length_m / 2.0, width_m / 2.0
    for (px, py), lon, lat in zip(ring.tolist(), (half_length, -half_length, -half_length, half_length),
                                  (half_width, half_width, -half_width, -half_width)):  # fmt: skip
        if not (close(px, x + lon * cos - lat * sin) and close(py, y + lon * sin + lat * cos)):
            return False
    return True


def velocity_shifted(
    displacement: tuple[float, float], velocity: tuple[float, float], angular_velocity: float
) -> tuple[float, float]:
    """nuPlan ``get_velocity_shifted``: a rigid body's velocity at ``displacement`` from the reference point."""
    shift = np.array([-displacement[1] * angular_velocity, displacement[0] * angular_velocity])
    moved = np.array(velocity, dtype=np.float64) + shift
    return moved[0], moved[1]


def acceleration_shifted(
    displacement: tuple[float, float],
    acceleration: tuple[float, float],
    angular_velocity: float,
    angular_acceleration: float,
) -> tuple[float, float]:
    """nuPlan ``get_acceleration_shifted``: a rigid body's acceleration at ``displacement``."""
    offset = np.array(displacement, dtype=np.float64)
    moved = np.array(acceleration, dtype=np.float64) + offset * angular_velocity**2 + offset * angular_acceleration
    return moved[0], moved[1]


def magnitude(x: float, y: float) -> float:
    """``StateVector2D.magnitude`` as ``DynamicCarState.speed`` / ``acceleration`` cache it."""
    return float(np.hypot(x, y))


def ranges_per_type(type_values: list[int], num_types: int) -> dict[int, tuple[int, int]]:
    """``TrackedObjects._ranges_per_type``: per type value, the [start, end) index range of its objects in the
    type-sorted list; types without objects get ``(len, len)``."""
    ranges: dict[int, tuple[int, int]] = {}
    end = len(type_values)
    if type_values:
        last, start = type_values[0], 0
        for index, value in enumerate(type_values):
            if value != last:
                ranges[last] = (start, index)
                start, last = index, value
        ranges[last] = (start, end)
        ranges.update({value: (end, end) for value in range(num_types) if value not in ranges})
    return ranges

