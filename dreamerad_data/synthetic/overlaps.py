"""Keep/drop checks of the traffic draw: box overlaps (swept over all frames or frame by frame) and what a junction
scene allows where."""

from __future__ import annotations

import numpy as np

from dreamerad_data.synthetic.config import JunctionConfig
from dreamerad_data.synthetic.junctions import Junction
from dreamerad_data.synthetic.objects import Box, ObjectTrack
from eval.pdm.inputs import BoolArray, FloatArray

#: Roles that cross or enter the junction box by design (judged frame by frame or not at all).
JUNCTION_CROSSING_ROLES: frozenset[str] = frozenset(
    {"cross_traffic", "cross_waiting", "crossing_pedestrian", "turning", "oncoming_left_turn", "red_light_runner"}
)


def boxes_overlap(a: Box, b: Box, clearance_m: float) -> bool:
    """Whether two (s_min, s_max, d_min, d_max) boxes come closer than ``clearance_m`` on both axes."""
    return (
        a[0] < b[1] + clearance_m
        and b[0] < a[1] + clearance_m
        and a[2] < b[3] + clearance_m
        and b[2] < a[3] + clearance_m
    )


def overlap_in_some_frame(a: ObjectTrack, b: ObjectTrack, frames: np.ndarray | slice, clearance_m: float) -> bool:
    """Whether the boxes of ``a`` and ``b`` come closer than ``clearance_m`` on both axes in any of ``frames``."""
    p, q = a.frame_boxes(frames), b.frame_boxes(frames)
    return bool(
        np.any(
            (p[:, 0] < q[:, 1] + clearance_m)
            & (q[:, 0] < p[:, 1] + clearance_m)
            & (p[:, 2] < q[:, 3] + clearance_m)
            & (q[:, 2] < p[:, 3] + clearance_m)
        )
    )


def first_frame(times: FloatArray) -> np.ndarray:
    """Mask of the t = 0 frame of ``times [T]`` -> [T] bool."""
    return np.abs(times) == np.min(np.abs(times))


def junction_allows(
    track: ObjectTrack,
    box: Box,
    junction: Junction,
    ego_green: BoolArray | None,
    config: JunctionConfig | None,
    frames: np.ndarray | slice = slice(None),
) -> bool:
    """Whether an object fits a junction scene (see ``agents.sample_agents``), judged over ``frames``."""
    if track.role in JUNCTION_CROSSING_ROLES:
        return True
    if junction.ego_turn == "left" and track.role == "oncoming" and box[0] < junction.x1_m + 1.0:
        return False  # the left-turning ego would cut across it: no oncoming traffic in or before the box
    keep = config.keep_clear_m if config is not None else 10.0
    if track.role in ("parked", "static_on_shoulder", "sidewalk_pedestrian", "pulling_out"):
        return box[1] < junction.x0_m - keep or box[0] > junction.x1_m + keep
    if box[1] > junction.x0_m - 1.0 and box[0] < junction.x1_m + 1.0 and not np.any(track.ds_dt):
        return False  # nothing stands inside the box
    if np.any(track.ds_dt) and ego_green is not None and not bool(ego_green.all()):
        s = track.s[frames]
        return bool(s.max() + track.size[0] / 2.0 < junction.x0_m - 1.0 or s.min() > junction.x1_m)
    return True
