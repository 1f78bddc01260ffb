"""Lateral manoeuvres of the human on top of lane following: a lane change to a free neighbour lane, or a brief
overtake of a standing obstacle through the oncoming lane (rule-bending the human-penalty filter must forgive).

A manoeuvre is a lateral offset over the ego lane position ``ell`` (smoothstep ramps), absolute in the world, so
the previous frame and the frame itself drive the same one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import ManoeuvreConfig
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.geometry import lane_length
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from eval.pdm.inputs import FloatArray, VehicleParameters


@dataclass(frozen=True)
class LateralManoeuvre:
    """Offset ``amplitude_m`` (left +) ramped in over ``[start_ell_m, start_ell_m + ramp_m]``, held, and ramped out
    from ``end_ell_m`` (inf = kept); ``ignored_tracks`` the objects the human passes instead of following."""

    kind: str
    start_ell_m: float
    ramp_m: float
    end_ell_m: float
    amplitude_m: float
    ignored_tracks: tuple[int, ...] = ()

    def offset(self, ell: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(offset [N] [m], slope d offset / d ell [N]) at lane positions ``ell [N]``."""
        up = np.clip((ell - self.start_ell_m) / self.ramp_m, 0.0, 1.0)
        down = np.clip((ell - self.end_ell_m) / self.ramp_m, 0.0, 1.0) if math.isfinite(self.end_ell_m) else 0.0 * ell
        shape = (3 * up**2 - 2 * up**3) - (3 * down**2 - 2 * down**3)
        slope = (6 * up - 6 * up**2 - (6 * down - 6 * down**2)) / self.ramp_m
        return self.amplitude_m * shape, self.amplitude_m * slope


def _lane_is_free(tracks: RoadFrameTracks, d_low: float, d_high: float, s_low: float, s_high: float) -> bool:
    """No object's box reaches into the band ``[d_low, d_high] x [s_low, s_high]`` in any frame."""
    if not tracks.num_agents:
        return True
    lat = tracks.lateral_half_extent_m()
    lon = tracks.longitudinal_half_extent_m()
    inside = (
        (tracks.d_m + lat > d_low)
        & (tracks.d_m - lat < d_high)
        & (tracks.s_m + lon > s_low)
        & (tracks.s_m - lon < s_high)
        & tracks.valid
    )
    return not bool(inside.any())


def plan_manoeuvre(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    tracks: RoadFrameTracks,
    config: ManoeuvreConfig,
    vehicle: VehicleParameters,
    no_go_s_m: tuple[float, float] | None = None,
) -> LateralManoeuvre | None:
    """Maybe a manoeuvre for the world's ego (fixed number of draws); None when not drawn or not safe.

    ``no_go_s_m``: an s-range (a junction box) no manoeuvre may overlap."""
    u_kind, u_side, u_start = float(rng.random()), float(rng.random()), float(rng.uniform(*config.start_delay_s))
    v = ego.speed_mps
    if v < config.min_speed_mps:
        return None
    w, half = layout.lane_width_m, vehicle.width_m / 2.0
    ell0 = ego.lane_position_m(layout)
    reach = v * 4.0 + vehicle.front_length_m
    roles = tracks.roles.tolist()
    ahead = [i for i, r in enumerate(roles) if r in ("stopped_vehicle", "static_in_lane")]
    overtakable = ahead and layout.num_oncoming_lanes and layout.median_m == 0.0 and ego.lane_index == 0
    if overtakable and u_kind < config.overtake_probability:
        lat = tracks.lateral_half_extent_m()[:, 0]
        lon = tracks.longitudinal_half_extent_m()[:, 0]
        d = ego.lane_offset_m
        back = float(lane_length(layout.line, np.float64(min(float(tracks.s_m[i, 0] - lon[i]) for i in ahead)), d))
        front = float(lane_length(layout.line, np.float64(max(float(tracks.s_m[i, 0] + lon[i]) for i in ahead)), d))
        left = max(float(tracks.d_m[i, 0] + lat[i]) for i in ahead)
        amplitude = max(0.6 * w, left + half + config.overtake_clearance_m - ego.lane_offset_m)
        ramp = max(config.min_ramp_m, v * config.overtake_ramp_s)
        start = back - vehicle.front_length_m - ramp - config.overtake_clearance_m
        if (
            ego.lane_offset_m + amplitude + half > layout.left_edge_m - config.overtake_edge_margin_m
            or start < ell0 + v * 0.3
            or start > ell0 + reach
        ):
            return None
        end = front + vehicle.rear_length_m + config.overtake_clearance_m
        others = [i for i in range(tracks.num_agents) if i not in ahead]
        sub = _subset(tracks, others)
        if not _lane_is_free(sub, 0.0, layout.left_edge_m, ego.s_m - 10.0, end + ramp + config.oncoming_free_m):
            return None
        if no_go_s_m is not None and end + ramp > no_go_s_m[0] - 5.0 and start < no_go_s_m[1]:
            return None
        return LateralManoeuvre("overtake", start, ramp, end, amplitude, tuple(ahead))
    if layout.num_forward_lanes > 1 and u_kind < config.overtake_probability + config.lane_change_probability:
        # Only into lanes with drivable road beyond them (not the curb lane, nor lane 0 without oncoming lanes):
        # the tracked ego overshoots the target lane by a few decimetres.
        options = [
            i
            for i in (ego.lane_index - 1, ego.lane_index + 1)
            if 0 <= i < layout.num_forward_lanes - 1 and (i > 0 or layout.num_oncoming_lanes > 0)
        ]
        if not options:
            return None
        target = options[int(u_side * len(options))]
        amplitude = layout.forward_lane_offset_m(target) - ego.lane_offset_m
        ramp = max(config.min_ramp_m, v * config.lane_change_s)
        start = ell0 + v * u_start
        d_mid = ego.lane_offset_m + amplitude
        band = (d_mid - w / 2.0, d_mid + w / 2.0)
        if not _lane_is_free(tracks, band[0], band[1], ego.s_m - 15.0 - v, ego.s_m + reach + 25.0):
            return None
        if not _lane_is_free(tracks, ego.lane_offset_m - w / 2.0, ego.lane_offset_m + w / 2.0, ego.s_m, start + ramp + 10.0):
            return None
        if no_go_s_m is not None and start + ramp > no_go_s_m[0] - 10.0 and start < no_go_s_m[1]:
            return None
        return LateralManoeuvre("lane_change", start, ramp, math.inf, amplitude)
    return None


def _subset(tracks: RoadFrameTracks, keep: list[int]) -> RoadFrameTracks:
    """Objects ``keep`` of ``tracks``."""
    idx = np.asarray(keep, dtype=np.int64)
    return RoadFrameTracks(
        tracks.s_m[idx],
        tracks.d_m[idx],
        tracks.ds_dt_mps[idx],
        tracks.dd_dt_mps[idx],
        tracks.rel_heading_rad[idx],
        tracks.size_m[idx],
        tracks.types[idx],
        tracks.roles[idx],
        tracks.valid[idx],
    )


def without_tracks(tracks: RoadFrameTracks, indices: tuple[int, ...]) -> RoadFrameTracks:
    """``tracks`` less the objects ``indices``."""
    if not indices:
        return tracks
    return _subset(tracks, [i for i in range(tracks.num_agents) if i not in indices])
