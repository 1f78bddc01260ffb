"""Traffic on the road's own lanes, all longitudinally IDM-driven (``traffic.py``): the one role ahead in the ego
lane, oncoming and adjacent-lane vehicles, a vehicle cutting in, a car pulling out of the curb and a follower behind
the ego. Each function takes the scene's shared inputs (``SpawnContext``) and makes a fixed number of draws for a
given layout; ``add`` places a track unless it overlaps an earlier one (returns whether it did)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig
from dreamerad_data.synthetic.geometry import curvature_at, s_at_lane_length
from dreamerad_data.synthetic.lane_motion import (
    lane_back_track,
    lane_q,
    lane_rollout,
    lerp,
    s_ahead,
    stopping_gap,
)
from dreamerad_data.synthetic.objects import ObjectTrack, draw_size, lane_track, static_track
from dreamerad_data.synthetic.spawn_context import SpawnContext
from dreamerad_data.synthetic.traffic import LaneGroup, SlowDown, StopLine, rollout, smoothstep
from eval.pdm.inputs import FRAME_INTERVAL_S, FloatArray

#: Places a track unless it overlaps an earlier one; returns whether it did.
AddTrack = Callable[[ObjectTrack], bool]
#: The junction's stop line on the lane at offset ``d`` [m] driven in ``direction`` (+1 forward), or None.
StopLineAt = Callable[[float, float], StopLine | None]


def static_size(rng: np.random.Generator, kind: str, config: AgentConfig) -> FloatArray:
    """Size of a static object of ``kind`` -> [3] (length, width, height) [m]."""
    ranges = {
        "TRAFFIC_CONE": config.cone_size_m,
        "BARRIER": config.barrier_size_m,
        "CZONE_SIGN": config.sign_size_m,
        "GENERIC_OBJECT": config.generic_size_m,
    }[kind]
    return draw_size(rng, ranges)


def ego_lane_objects(ctx: SpawnContext, stop_line: StopLine | None) -> list[ObjectTrack]:
    """The one role ahead in the ego lane (or none). Leads are IDM-driven: a constant lead at its desired speed, a
    braking lead that from its brake start aims at a lowered desired speed (a standstill on
    ``lead_brake_stop_probability`` of them) braking at its drawn deceleration, a queueing lead that closes up on a
    stopped vehicle."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    weights = np.asarray(config.ego_lane_role_weights, dtype=np.float64)
    role = config.ego_lane_roles[int(rng.choice(len(weights), p=weights / weights.sum()))]
    v = ego.speed_mps
    front, d = ctx.vehicle.front_length_m, ego.lane_offset_m
    if role in ("lead_const", "lead_braking"):
        size = draw_size(rng, config.vehicle_size_m)
        u0 = float(rng.uniform(*config.lead_speed_mps))
        slow = None
        if role == "lead_const":
            need = max(0.0, v * v - u0 * u0) / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m
        else:
            decel = float(rng.uniform(*config.lead_brake_decel_mps2))
            start = float(rng.uniform(*config.lead_brake_start_s))
            stop_u = float(rng.random())
            p = config.lead_brake_stop_probability
            target = 0.0 if stop_u < p else u0 * lerp(config.lead_brake_target_fraction, (stop_u - p) / (1.0 - p))
            slow = SlowDown(start, target, decel)
            # It travels at least as far as braking to a stop at ``decel`` from ``start`` would take it.
            need = stopping_gap(v, config) - (u0 * start + u0 * u0 / (2.0 * decel))
        gap = max(float(rng.uniform(*config.lead_gap_m)), need, config.placement_spare_gap_m)
        s0 = s_ahead(layout, ego, front, gap, size[0] / 2.0)
        group = LaneGroup(stop_line=stop_line)
        group.add(lane_q(layout, s0, d, 1.0), u0, u0, float(size[0]), slow_down=slow)
        s, ds_dt = lane_rollout(layout, d, 1.0, group, ctx.times_s, ctx.traffic)[0]
        return [lane_track(s, d, ds_dt, size, 0.0, role)]
    if role == "stopped_vehicle":
        size = draw_size(rng, config.vehicle_size_m)
        gap = max(float(rng.uniform(*config.stopped_gap_m)), stopping_gap(v, config))
        queue_u, lead_size = rng.random(2), draw_size(rng, config.vehicle_size_m)
        s_stop = s_ahead(layout, ego, front, gap, size[0] / 2.0)
        out = [static_track(s_stop, d, 0.0, size, "VEHICLE", role, ctx.num_frames)]
        # Sometimes a lead between the ego and the stopped vehicle closes up on it (and stops behind it).
        room = gap - lead_size[0] - ctx.traffic.idm_min_gap_m - stopping_gap(v, config)
        if queue_u[0] < config.lead_queue_probability and room > 0.0:
            lead_gap = stopping_gap(v, config) + 0.5 * room
            # It can stop behind the stopped vehicle at the placement deceleration.
            u0 = min(
                lerp(config.lead_speed_mps, float(queue_u[1])),
                math.sqrt(2.0 * config.placement_decel_mps2 * 0.5 * room),
            )
            s0 = s_ahead(layout, ego, front, lead_gap, lead_size[0] / 2.0)
            group = LaneGroup(stop_line=stop_line)
            group.add(lane_q(layout, s0, d, 1.0), u0, u0, float(lead_size[0]))
            group.obstacle_back_m.append(lane_q(layout, s_stop, d, 1.0) - size[0] / 2.0)
            s, ds_dt = lane_rollout(layout, d, 1.0, group, ctx.times_s, ctx.traffic)[0]
            out.append(lane_track(s, d, ds_dt, lead_size, 0.0, "lead_queueing"))
        return out
    if role == "static_in_lane":
        kind = config.static_types[int(rng.integers(len(config.static_types)))]
        count = (
            int(rng.integers(config.static_cone_count[0], config.static_cone_count[1] + 1))
            if kind == "TRAFFIC_CONE"
            else 1
        )
        gap = max(float(rng.uniform(*config.stopped_gap_m)), stopping_gap(v, config))
        lateral = float(rng.uniform(-1.0, 1.0)) * config.static_in_lane_lateral_fraction * layout.lane_width_m
        out = []
        for c in range(count):
            size = static_size(rng, kind, config)
            rel = float(rng.uniform(-math.pi, math.pi)) if kind == "TRAFFIC_CONE" else 0.0
            s = s_ahead(layout, ego, front, gap + c * config.static_cone_spacing_m, size[0] / 2.0)
            out.append(static_track(s, d + lateral, rel, size, kind, role, ctx.num_frames))
        return out
    return []


def oncoming_vehicle(ctx: SpawnContext, stop_line_at: StopLineAt) -> ObjectTrack | None:
    """An IDM vehicle in an oncoming lane (stopping at its own stop line), or None."""
    rng, layout, config = ctx.rng, ctx.layout, ctx.config
    if not layout.num_oncoming_lanes or rng.random() >= config.oncoming_probability:
        return None
    lane = int(rng.integers(layout.num_oncoming_lanes))
    size = draw_size(rng, config.vehicle_size_m)
    s0 = ctx.ego.s_m + float(rng.uniform(*config.oncoming_ahead_m))
    d = layout.oncoming_lane_offset_m(lane)
    u = float(rng.uniform(*config.oncoming_speed_mps))
    group = LaneGroup(stop_line=stop_line_at(d, -1.0))
    group.add(lane_q(layout, s0, d, -1.0), u, u, float(size[0]))
    s, ds_dt = lane_rollout(layout, d, -1.0, group, ctx.times_s, ctx.traffic)[0]
    return lane_track(s, d, ds_dt, size, math.pi, "oncoming")


def adjacent_vehicles(ctx: SpawnContext, stop_line_at: StopLineAt, add: AddTrack) -> None:
    """An IDM vehicle in another forward lane, sometimes behind a slower one it closes up on (placed first)."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    if layout.num_forward_lanes <= 1 or rng.random() >= config.adjacent_lane_probability:
        return
    v = ego.speed_mps
    others = [i for i in range(layout.num_forward_lanes) if i != ego.lane_index]
    lane = others[int(rng.integers(len(others)))]
    size = draw_size(rng, config.vehicle_size_m)
    s0 = ego.s_m + float(rng.uniform(*config.adjacent_offset_m))
    u = max(v, config.adjacent_min_speed_mps) * float(rng.uniform(*config.adjacent_speed_factor))
    d = layout.forward_lane_offset_m(lane)
    queue_u = rng.random(3)
    head_size = draw_size(rng, config.vehicle_size_m)
    line = stop_line_at(d, 1.0)
    group = LaneGroup(stop_line=line)
    group.add(lane_q(layout, s0, d, 1.0), u, u, float(size[0]))
    if queue_u[0] < config.adjacent_queue_probability:
        # A slower vehicle ahead in the same lane: the adjacent vehicle closes up and follows it, from a gap that
        # leaves room to brake comfortably.
        head_u = max(
            u * lerp(config.adjacent_queue_speed_factor, float(queue_u[2])), config.adjacent_min_speed_mps / 2.0
        )
        need = (u * u - head_u * head_u) / (2.0 * config.placement_decel_mps2) + ctx.traffic.idm_min_gap_m
        gap = max(lerp(config.adjacent_queue_gap_m, float(queue_u[1])), need) + (size[0] + head_size[0]) / 2.0
        group.add(lane_q(layout, s0, d, 1.0) + gap, head_u, head_u, float(head_size[0]))
        s_h, ds_h = lane_rollout(layout, d, 1.0, group, ctx.times_s, ctx.traffic)[1]
        if not add(lane_track(s_h, d, ds_h, head_size, 0.0, "adjacent_queue")):
            group = LaneGroup(stop_line=line)  # the head did not fit: the adjacent vehicle drives alone
            group.add(lane_q(layout, s0, d, 1.0), u, u, float(size[0]))
    s_a, ds_a = lane_rollout(layout, d, 1.0, group, ctx.times_s, ctx.traffic)[0]
    add(lane_track(s_a, d, ds_a, size, 0.0, "adjacent_lane"))


def cut_in_vehicle(
    ctx: SpawnContext, stop_line: StopLine | None, leaders: list[ObjectTrack]
) -> ObjectTrack | None:
    """A vehicle ahead in a neighbour lane that moves into the ego lane over ``cut_in_duration_s`` (a smoothstep in
    time), longitudinally by IDM along the ego lane behind ``leaders`` (the ego lane's objects) and its stop line."""
    rng, layout, ego, config, times = ctx.rng, ctx.layout, ctx.ego, ctx.config, ctx.times_s
    if layout.num_forward_lanes <= 1 or rng.random() >= config.cut_in_probability:
        return None
    v = ego.speed_mps
    others = [i for i in (ego.lane_index - 1, ego.lane_index + 1) if 0 <= i < layout.num_forward_lanes]
    lane = others[int(rng.integers(len(others)))]
    size = draw_size(rng, config.vehicle_size_m)
    u = max(v, config.adjacent_min_speed_mps) * float(rng.uniform(*config.cut_in_speed_factor))
    gap = max(float(rng.uniform(*config.cut_in_gap_m)), config.placement_spare_gap_m + max(0.0, v - u) * 3.0)
    s0 = s_ahead(layout, ego, ctx.vehicle.front_length_m, gap, size[0] / 2.0)
    d_from, d_to = layout.forward_lane_offset_m(lane), ego.lane_offset_m
    start = float(rng.uniform(*config.cut_in_start_s))
    shape, slope = smoothstep((times - start) / config.cut_in_duration_s)
    d = d_from + (d_to - d_from) * shape
    dd = (d_to - d_from) * slope / config.cut_in_duration_s
    group = LaneGroup(stop_line=stop_line, lead_tracks=[lane_back_track(layout, tr, d_to) for tr in leaders])
    group.add(lane_q(layout, s0, d_to, 1.0), u, u, float(size[0]))
    q, speed = rollout(group, times, ctx.traffic)
    if not braked_in_time(q[0], speed[0], config):
        return None  # it would cut in too close behind the ego lane's objects to stop for them
    s = s_at_lane_length(layout.line, q[0], d_to)
    ds_dt = speed[0] / (1.0 - curvature_at(layout.line, s) * d_to)
    return ObjectTrack(s, d, ds_dt, dd, 0.0, size, "VEHICLE", "cut_in")


def braked_in_time(q: FloatArray, speed: FloatArray, config: AgentConfig) -> bool:
    """Whether a rollout ``q, speed: [G]`` moved as its speeds say everywhere (no emergency hold at the hard gap)."""
    moved = np.diff(q)
    expected = 0.5 * (speed[1:] + speed[:-1]) * FRAME_INTERVAL_S
    return bool(np.all(np.abs(moved - expected) <= config.kinematic_tolerance_m))


def pulling_out_vehicle(ctx: SpawnContext, stop_line_at: StopLineAt) -> ObjectTrack | None:
    """A car parked at the curb that starts by IDM and pulls into the curb lane over ``pull_out_merge_m`` of road,
    its heading following its path; five draws, or None."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    pull_u = rng.random(5)
    if pull_u[0] >= config.pull_out_probability:
        return None
    size = draw_size(rng, config.vehicle_size_m)
    curb = layout.num_forward_lanes - 1
    d_lane = layout.forward_lane_offset_m(curb)
    d_park = layout.right_edge_m + config.parked_intrusion_m[0] - size[1] / 2.0
    gap = lerp(config.pull_out_ahead_m, float(pull_u[1]))
    if ego.lane_index == curb:
        gap = max(gap, stopping_gap(ego.speed_mps, config) + size[0])
    s0 = s_ahead(layout, ego, ctx.vehicle.front_length_m, gap, size[0] / 2.0)
    start = lerp(config.pull_out_start_s, float(pull_u[2]))
    merge = lerp(config.pull_out_merge_m, float(pull_u[4]))
    group = LaneGroup(stop_line=stop_line_at(d_lane, 1.0))
    q0 = lane_q(layout, s0, d_lane, 1.0)
    group.add(q0, 0.0, lerp(config.pull_out_target_speed_mps, float(pull_u[3])), float(size[0]), start)
    q, speed = rollout(group, ctx.times_s, ctx.traffic)
    shape, slope = smoothstep((q[0] - q0) / merge)
    d = d_park + (d_lane - d_park) * shape
    lateral_slope = (d_lane - d_park) * slope / merge
    s = s_at_lane_length(layout.line, q[0], d_lane)
    ds_dt = speed[0] / (1.0 - curvature_at(layout.line, s) * d_lane)
    return ObjectTrack(s, d, ds_dt, lateral_slope * speed[0], np.arctan(lateral_slope), size, "VEHICLE", "pulling_out")


def follower_vehicle(
    ctx: SpawnContext, stop_line: StopLine | None, decide: np.ndarray | slice
) -> ObjectTrack | None:
    """An IDM vehicle behind the ego in its lane, or None; four draws. Traffic does not react to the ego's future,
    so the follower treats the ego's t = 0 box (less ``follower_spare_m``) as standing: the human never reverses,
    so it is never rear-ended. It drives no faster than the ego from at least its IDM desired gap plus
    ``follower_free_s`` of driving behind that box, and is dropped if it would brake harder than
    ``follower_max_decel_mps2`` on the ``decide`` frames (a follower closing up behind a slow or standing ego, as in
    a queue, stays; one that would have to stop behind a moving ego's start does not)."""
    layout, ego, config, traffic = ctx.layout, ctx.ego, ctx.config, ctx.traffic
    u = ctx.rng.random(3)
    size = draw_size(ctx.rng, config.vehicle_size_m)
    if u[0] >= config.follower_probability:
        return None
    d = ego.lane_offset_m
    ego_back = ego.lane_position_m(layout) - ctx.vehicle.rear_length_m - config.follower_spare_m
    speed = ego.speed_mps * lerp(config.follower_speed_factor, float(u[2]))
    desired_gap = traffic.idm_min_gap_m + traffic.idm_headway_s * speed
    gap = max(lerp(config.follower_gap_m, float(u[1])), speed * config.follower_free_s + desired_gap)
    group = LaneGroup(stop_line=stop_line, obstacle_back_m=[ego_back])
    group.add(ego_back - gap - size[0] / 2.0, speed, max(speed, config.adjacent_min_speed_mps), float(size[0]))
    q, v = rollout(group, ctx.times_s, traffic)
    q_seen, v_seen = q[0][decide], v[0][decide]
    if not braked_in_time(q_seen, v_seen, config):
        return None
    if np.min(np.diff(v_seen)) < -config.follower_max_decel_mps2 * FRAME_INTERVAL_S:
        return None
    s = s_at_lane_length(layout.line, q[0], d)
    ds_dt = v[0] / (1.0 - curvature_at(layout.line, s) * d)
    return lane_track(s, d, ds_dt, size, 0.0, "follower")
