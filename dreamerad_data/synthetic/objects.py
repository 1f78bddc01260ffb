"""One traffic object's track in the road frame while the traffic is being drawn, and the stack of all of them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.tracks import RoadFrameTracks
from eval.pdm.inputs import FloatArray

#: A box over frames: (s_min, s_max, d_min, d_max) [m].
Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class ObjectTrack:
    """One object: ``s, d, ds_dt, dd_dt: [T]``, heading relative to the road (scalar or [T]), size (L, W, H),
    type, role."""

    s: FloatArray
    d: FloatArray
    ds_dt: FloatArray
    dd_dt: FloatArray
    rel_heading: float | FloatArray
    size: FloatArray
    type: str
    role: str

    def frame_boxes(self, frames: np.ndarray | slice = slice(None)) -> FloatArray:
        """Per-frame (s_min, s_max, d_min, d_max) over ``frames`` -> [T', 4] [m]."""
        rel = np.broadcast_to(np.asarray(self.rel_heading, dtype=np.float64), self.s.shape)[frames]
        c, s = np.abs(np.cos(rel)), np.abs(np.sin(rel))
        long_half = c * self.size[0] / 2.0 + s * self.size[1] / 2.0
        lat_half = s * self.size[0] / 2.0 + c * self.size[1] / 2.0
        centre_s, centre_d = self.s[frames], self.d[frames]
        return np.stack([centre_s - long_half, centre_s + long_half, centre_d - lat_half, centre_d + lat_half], axis=1)

    def swept_box(self, frames: np.ndarray | slice = slice(None)) -> Box:
        """(s_min, s_max, d_min, d_max) covered over ``frames`` (default all) [m]."""
        boxes = self.frame_boxes(frames)
        return (
            float(np.min(boxes[:, 0])),
            float(np.max(boxes[:, 1])),
            float(np.min(boxes[:, 2])),
            float(np.max(boxes[:, 3])),
        )


def draw_size(rng: np.random.Generator, ranges: tuple[tuple[float, float], ...]) -> FloatArray:
    """One uniform draw per (low, high) range -> [len(ranges)] [m]."""
    return np.array([rng.uniform(*r) for r in ranges])


def static_track(s: float, d: float, rel_heading: float, size: FloatArray, kind: str, role: str, t: int) -> ObjectTrack:
    """A motionless object at (s, d) over ``t`` frames."""
    zero = np.zeros(t)
    return ObjectTrack(np.full(t, s), np.full(t, d), zero, zero, rel_heading, size, kind, role)


def lane_track(
    s: FloatArray, d: float, ds_dt: FloatArray, size: FloatArray, rel_heading: float, role: str
) -> ObjectTrack:
    """A vehicle on the parallel at ``d`` at ``s, ds_dt: [T]`` (no lateral motion)."""
    t = s.shape[0]
    return ObjectTrack(s, np.full(t, d), ds_dt, np.zeros(t), rel_heading, size, "VEHICLE", role)


def stack_tracks(tracks: list[ObjectTrack], t: int) -> RoadFrameTracks:
    """List of tracks -> RoadFrameTracks (all frames valid)."""
    if not tracks:
        e2 = np.zeros((0, t))
        return RoadFrameTracks(
            e2,
            e2,
            e2,
            e2,
            e2,
            np.zeros((0, 3)),
            np.zeros(0, dtype="<U1"),
            np.zeros(0, dtype="<U1"),
            np.zeros((0, t), dtype=bool),
        )
    return RoadFrameTracks(
        s_m=np.stack([tr.s for tr in tracks]),
        d_m=np.stack([tr.d for tr in tracks]),
        ds_dt_mps=np.stack([tr.ds_dt for tr in tracks]),
        dd_dt_mps=np.stack([tr.dd_dt for tr in tracks]),
        rel_heading_rad=np.stack(
            [np.broadcast_to(np.asarray(tr.rel_heading, dtype=np.float64), (t,)) for tr in tracks]
        ),
        size_m=np.stack([tr.size for tr in tracks]),
        types=np.array([tr.type for tr in tracks]),
        roles=np.array([tr.role for tr in tracks]),
        valid=np.ones((len(tracks), t), dtype=bool),
    )
