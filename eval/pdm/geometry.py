"""Geometry primitives of the scorer, written to reproduce NavSim / nuPlan floating-point order.

Corner order everywhere is NavSim's ``BBCoordsIndex``: front-left, rear-left, rear-right, front-right, centre.
"""

from __future__ import annotations

import enum

import numpy as np
import numpy.typing as npt
import shapely

from eval.pdm.inputs import FloatArray, StateIndex, VehicleParameters

BoolArray = npt.NDArray[np.bool_]
ObjectArray = npt.NDArray[np.object_]


class BBCoordsIndex(enum.IntEnum):
    """Rows of a box coordinate array (NavSim ``BBCoordsIndex``)."""

    FRONT_LEFT = 0
    REAR_LEFT = 1
    REAR_RIGHT = 2
    FRONT_RIGHT = 3
    CENTER = 4


def translate_lon_lat(
    centers: FloatArray, headings: FloatArray, lon: float | FloatArray, lat: float | FloatArray
) -> FloatArray:
    """Shift ``centers [..., 2]`` by ``lon`` along and ``lat`` left of ``headings [...]`` [m] (nuPlan's formula)."""
    half_pi = np.pi / 2.0
    dx = (lat * np.cos(headings + half_pi)) + (lon * np.cos(headings))
    dy = (lat * np.sin(headings + half_pi)) + (lon * np.sin(headings))
    return centers + np.stack([dx, dy], axis=-1)


def ego_centers(states: FloatArray, vehicle: VehicleParameters) -> FloatArray:
    """Box centres of rear-axle states ``[..., 11]`` -> ``[..., 2]`` [m]."""
    headings = states[..., StateIndex.HEADING]
    r2c = vehicle.rear_axle_to_center_m
    shift = np.stack([r2c * np.cos(headings), r2c * np.sin(headings)], axis=-1)
    return states[..., StateIndex.X : StateIndex.Y + 1] + shift


def ego_coords(states: FloatArray, vehicle: VehicleParameters) -> FloatArray:
    """Ego corners and centre of rear-axle states ``[..., 11]`` -> ``[..., 5, 2]`` (BBCoordsIndex order) [m]."""
    headings = states[..., StateIndex.HEADING]
    centers = ego_centers(states, vehicle)
    half_length, half_width = vehicle.length_m / 2.0, vehicle.width_m / 2.0
    out = np.empty(states.shape[:-1] + (5, 2), dtype=np.float64)
    out[..., BBCoordsIndex.CENTER, :] = centers
    out[..., BBCoordsIndex.FRONT_LEFT, :] = translate_lon_lat(centers, headings, half_length, half_width)
    out[..., BBCoordsIndex.FRONT_RIGHT, :] = translate_lon_lat(centers, headings, half_length, -half_width)
    out[..., BBCoordsIndex.REAR_LEFT, :] = translate_lon_lat(centers, headings, -half_length, half_width)
    out[..., BBCoordsIndex.REAR_RIGHT, :] = translate_lon_lat(centers, headings, -half_length, -half_width)
    return out


def box_corners(
    centers: FloatArray, headings: FloatArray, lengths: FloatArray, widths: FloatArray
) -> FloatArray:
    """Oriented-box corners (FL, RL, RR, FR) of centres ``[..., 2]`` -> ``[..., 4, 2]`` (nuPlan ``OrientedBox``)."""
    hl, hw = lengths / 2.0, widths / 2.0
    return np.stack(
        [
            translate_lon_lat(centers, headings, hl, hw),
            translate_lon_lat(centers, headings, -hl, hw),
            translate_lon_lat(centers, headings, -hl, -hw),
            translate_lon_lat(centers, headings, hl, -hw),
        ],
        axis=-2,
    )


def closed_rings(corners: FloatArray) -> FloatArray:
    """``[..., 4 or 5, 2]`` box coordinates -> ``[..., 5, 2]`` closed ring FL, RL, RR, FR, FL (NavSim's exterior)."""
    ring = np.empty(corners.shape[:-2] + (5, 2), dtype=np.float64)
    ring[..., :4, :] = corners[..., :4, :]
    ring[..., 4, :] = corners[..., 0, :]
    return ring


def polygons_from_corners(corners: FloatArray) -> ObjectArray:
    """Shapely polygons of ``[N, 4 or 5, 2]`` box coordinates (ring FL, RL, RR, FR, FL) -> ``[N]``."""
    if corners.shape[0] == 0:
        return np.zeros(0, dtype=object)
    return shapely.polygons(closed_rings(corners))


def bounds_of_points(points: FloatArray) -> FloatArray:
    """Axis-aligned bounds of ``[..., K, 2]`` points -> ``[..., 4]`` (xmin, ymin, xmax, ymax)."""
    lo = points.min(axis=-2)
    hi = points.max(axis=-2)
    return np.concatenate([lo, hi], axis=-1)


def relative_angle(ego_xy: FloatArray, ego_heading: FloatArray, agent_xy: FloatArray) -> FloatArray:
    """Angle [rad] between ego heading and the ego->agent direction (nuPlan ``get_agent_relative_angle``)."""
    vx = agent_xy[..., 0] - ego_xy[..., 0]
    vy = agent_xy[..., 1] - ego_xy[..., 1]
    norm = np.sqrt(vx * vx + vy * vy)
    with np.errstate(invalid="ignore", divide="ignore"):
        dot = np.cos(ego_heading) * (vx / norm) + np.sin(ego_heading) * (vy / norm)
        return np.arccos(dot)
