"""No at-fault collisions (NavSim ``PDMScorer._calculate_no_at_fault_collision`` + ``get_collision_type``).

NavSim walks frames in order, skips red-light polygons and tracks already in the proposal's collided list, and
appends a track to that list on its first *not-at-fault* collision. Hence only the **first** collision of each
(proposal, track) pair decides: at fault -> score 0 (agent) / 0.5 (other object) from that frame on; not at fault
-> the track is ignored afterwards. Collision types: stopped ego (speed <= 0.05 m/s, not at fault), stopped track
(first-occurrence speed <= 0.05 m/s or a static object, at fault), rear (track centroid > 150 deg off the ego
heading, not at fault), front (front bumper segment FL-FR touches the track, at fault), lateral (at fault only
when the ego is in multiple lanes or off the drivable area).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.geometry import BBCoordsIndex, BoolArray, relative_angle
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.prepared import Obstacles


@dataclass(frozen=True)
class EventTable:
    """Sparse (proposal, frame, obstacle) events: ``proposal, frame, obstacle: [K] int64``."""

    proposal: IntArray
    frame: IntArray
    obstacle: IntArray

    def subset(self, mask: BoolArray | IntArray) -> EventTable:
        """Events at ``mask``."""
        return EventTable(self.proposal[mask], self.frame[mask], self.obstacle[mask])


@dataclass(frozen=True)
class MetricTrace:
    """A metric over horizons with its cause: ``score: [P, H] float64``, ``time_idx: [P, H] int64`` (first failing
    0.1 s frame, -1 if none), ``obstacle: [P, H] int64`` (obstacle index that caused it, -1 if none/not applicable)."""

    score: FloatArray
    time_idx: IntArray
    obstacle: IntArray


def first_event_per_pair(events: EventTable, order_key: IntArray) -> IntArray:
    """Indices of the first event (smallest ``order_key``) of every (proposal, obstacle) pair."""
    if events.proposal.size == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((order_key, events.obstacle, events.proposal))
    p, o = events.proposal[order], events.obstacle[order]
    start = np.ones(order.size, dtype=bool)
    start[1:] = (p[1:] != p[:-1]) | (o[1:] != o[:-1])
    return order[start]


def collision_at_fault(
    ego_stopped: BoolArray,
    track_stopped: BoolArray,
    track_behind: BoolArray,
    front_hit: BoolArray,
    lateral_at_fault: BoolArray,
) -> BoolArray:
    """Kernel of ``get_collision_type`` + the at-fault rule, per event ``[K]`` -> at fault ``[K]``."""
    stopped_track = ~ego_stopped & track_stopped
    active = ~ego_stopped & ~track_stopped & ~track_behind
    front = active & front_hit
    lateral = active & ~front_hit
    return stopped_track | front | (lateral & lateral_at_fault)


def failures_over_horizons(
    num_proposals: int,
    proposal: IntArray,
    frame: IntArray,
    obstacle: IntArray,
    penalty: FloatArray,
    horizon_frames: IntArray,
) -> MetricTrace:
    """Score ``min(1, penalty)`` over failing events with ``frame <= N_h``; first frame and its obstacle per horizon."""
    h = horizon_frames.shape[0]
    score = np.ones((num_proposals, h), dtype=np.float64)
    time_idx = np.full((num_proposals, h), -1, dtype=np.int64)
    cause = np.full((num_proposals, h), -1, dtype=np.int64)
    if proposal.size == 0:
        return MetricTrace(score, time_idx, cause)
    order = np.lexsort((obstacle, penalty, frame, proposal))  # first frame, then lowest penalty, then index
    proposal, frame, obstacle, penalty = proposal[order], frame[order], obstacle[order], penalty[order]
    first = np.ones(proposal.size, dtype=bool)
    first[1:] = proposal[1:] != proposal[:-1]
    for j, n in enumerate(horizon_frames):
        ok = frame <= n
        np.minimum.at(score[:, j], proposal[ok], penalty[ok])
        sel = ok & first
        time_idx[proposal[sel], j] = frame[sel]
        cause[proposal[sel], j] = obstacle[sel]
    return MetricTrace(score, time_idx, cause)


def no_at_fault_collisions(
    obstacles: Obstacles,
    events: EventTable,
    states_xy: FloatArray,
    states_heading: FloatArray,
    speeds: FloatArray,
    coords: FloatArray,
    lateral_at_fault: BoolArray,
    horizon_frames: IntArray,
    stopped_speed_mps: float,
    behind_angle_deg: float,
    agent_score: float,
    object_score: float,
) -> MetricTrace:
    """NC ``[P, H]`` from the ego-box x obstacle event table (``states_xy [P, T, 2]`` rear axle, ``coords [P, T, 5, 2]``)."""
    num_p = speeds.shape[0]
    keep = ~obstacles.is_red_light[events.obstacle]
    ev = events.subset(keep)
    ev = ev.subset(first_event_per_pair(ev, ev.frame))
    p, t, o = ev.proposal, ev.frame, ev.obstacle
    ego_stopped = speeds[p, t] <= stopped_speed_mps
    track_stopped = obstacles.is_stopped[o]
    angle = relative_angle(states_xy[p, t], states_heading[p, t], obstacles.centroids[o, t])
    behind = angle > np.deg2rad(behind_angle_deg)
    need_front = ~ego_stopped & ~track_stopped & ~behind
    front_hit = np.zeros(p.size, dtype=bool)
    if need_front.any():
        fl = coords[p[need_front], t[need_front], BBCoordsIndex.FRONT_LEFT]
        fr = coords[p[need_front], t[need_front], BBCoordsIndex.FRONT_RIGHT]
        bumpers = shapely.linestrings(np.stack([fl, fr], axis=1))
        front_hit[need_front] = shapely.intersects(obstacles.polygons[o[need_front], t[need_front]], bumpers)
    at_fault = collision_at_fault(ego_stopped, track_stopped, behind, front_hit, lateral_at_fault[p, t])
    penalty = np.where(obstacles.is_agent_type[o], agent_score, object_score)
    return failures_over_horizons(
        num_p, p[at_fault], t[at_fault], o[at_fault], penalty[at_fault], horizon_frames
    )
