"""Object tracks in the road frame and their conversion to the scorer's global ``AgentTracks``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.geometry import Placement, ReferenceLine, curvature_at, line_poses
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    AgentIndex,
    AgentTracks,
    BoolArray,
    FloatArray,
    IntArray,
    str_array,
)

#: Object types that never move (nuPlan ``StaticObject``s).
STATIC_TYPES: frozenset[str] = frozenset({"TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT"})


@dataclass(frozen=True)
class RoadFrameTracks:
    """Objects over T frames in the road frame. ``s_m, d_m: [A, T]`` box centre; ``ds_dt_mps, dd_dt_mps: [A, T]``
    its rates; ``rel_heading_rad: [A, T]`` box heading relative to the reference line; ``size_m: [A, 3]`` (length,
    width, height); ``types, roles: [A] str``; ``valid: [A, T] bool``."""

    s_m: FloatArray
    d_m: FloatArray
    ds_dt_mps: FloatArray
    dd_dt_mps: FloatArray
    rel_heading_rad: FloatArray
    size_m: FloatArray
    types: np.ndarray
    roles: np.ndarray
    valid: BoolArray

    @property
    def num_agents(self) -> int:
        """A."""
        return int(self.s_m.shape[0])

    def lateral_half_extent_m(self) -> FloatArray:
        """Half extent across the road of each box: [A, T] [m]."""
        c, s = np.abs(np.cos(self.rel_heading_rad)), np.abs(np.sin(self.rel_heading_rad))
        return s * self.size_m[:, :1] / 2.0 + c * self.size_m[:, 1:2] / 2.0

    def longitudinal_half_extent_m(self) -> FloatArray:
        """Half extent along the road of each box: [A, T] [m]."""
        c, s = np.abs(np.cos(self.rel_heading_rad)), np.abs(np.sin(self.rel_heading_rad))
        return c * self.size_m[:, :1] / 2.0 + s * self.size_m[:, 1:2] / 2.0


def concat_tracks(a: RoadFrameTracks, b: RoadFrameTracks) -> RoadFrameTracks:
    """Objects of ``a`` then those of ``b`` (same frames)."""
    return RoadFrameTracks(
        *(
            np.concatenate([getattr(a, name), getattr(b, name)])
            for name in (
                "s_m", "d_m", "ds_dt_mps", "dd_dt_mps", "rel_heading_rad", "size_m", "types", "roles", "valid"
            )
        )
    )


def slice_frames(tracks: RoadFrameTracks, columns: np.ndarray) -> RoadFrameTracks:
    """``tracks`` at frame ``columns`` only (every per-frame array sliced along T)."""
    if tracks.num_agents and columns.shape[0] == tracks.s_m.shape[1] and np.array_equal(columns, np.arange(columns.shape[0])):
        return tracks
    per_frame = ("s_m", "d_m", "ds_dt_mps", "dd_dt_mps", "rel_heading_rad", "valid")
    return RoadFrameTracks(
        **{
            name: (getattr(tracks, name)[:, columns] if name in per_frame else getattr(tracks, name))
            for name in ("s_m", "d_m", "ds_dt_mps", "dd_dt_mps", "rel_heading_rad", "size_m", "types", "roles", "valid")
        }
    )


def to_agent_tracks(
    tracks: RoadFrameTracks, line: ReferenceLine, placement: Placement, tokens: list[str], time_us: IntArray
) -> AgentTracks:
    """Road-frame tracks -> global ``AgentTracks`` (box centre, heading, global velocity; zeros where invalid)."""
    a, t = tracks.s_m.shape
    states = np.zeros((a, t, AGENT_STATE_SIZE))
    if a:
        poses = line_poses(line, tracks.s_m)
        theta = poses[..., 2]
        tx, ty = np.cos(theta), np.sin(theta)
        d = tracks.d_m
        xy = np.stack([poses[..., 0] - d * ty, poses[..., 1] + d * tx], axis=-1)
        along = (1.0 - curvature_at(line, tracks.s_m) * d) * tracks.ds_dt_mps
        vel = np.stack([along * tx - tracks.dd_dt_mps * ty, along * ty + tracks.dd_dt_mps * tx], axis=-1)
        states[..., AgentIndex.X : AgentIndex.Y + 1] = placement.points(xy)
        states[..., AgentIndex.HEADING] = placement.headings(theta + tracks.rel_heading_rad)
        states[..., AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1] = placement.vectors(vel)
        states[..., AgentIndex.LENGTH : AgentIndex.HEIGHT + 1] = tracks.size_m[:, None, :]
        states[~tracks.valid] = 0.0
    return AgentTracks(
        str_array(tokens), str_array(tracks.types.tolist()), time_us, states, tracks.valid.copy()
    )


def past_agent_tracks(current: AgentTracks, past_offsets_s: FloatArray, time_us: int) -> AgentTracks:
    """Past detections at ``time_us + past_offsets_s * 1e6`` (offsets < 0): frame-0 boxes moved back along their
    velocity; static objects stay. Objects absent at frame 0 are absent in the past too."""
    offsets = np.asarray(past_offsets_s, dtype=np.float64)
    times = time_us + np.round(offsets * 1e6).astype(np.int64)
    now = current.states[:, 0, :]
    states = np.repeat(now[:, None, :], offsets.shape[0], axis=1)
    moving = ~np.isin(current.types, list(STATIC_TYPES))
    shift = now[:, None, AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1] * offsets[None, :, None]
    states[..., AgentIndex.X : AgentIndex.Y + 1] += np.where(moving[:, None, None], shift, 0.0)
    valid = np.repeat(current.valid[:, :1], offsets.shape[0], axis=1)
    states[~valid] = 0.0
    return AgentTracks(current.tokens.copy(), current.types.copy(), times, states, valid)
