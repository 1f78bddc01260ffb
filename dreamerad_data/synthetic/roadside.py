"""Objects along the road's edges on prescribed profiles: a cyclist along the forward curb, parked cars, crossing and
sidewalk pedestrians and a static object on the shoulder. Each function takes the scene's shared inputs
(``SpawnContext``) and makes a fixed number of draws for a given layout; ``add`` places a track unless it overlaps
an earlier one."""

from __future__ import annotations

import math

import numpy as np

from dreamerad_data.synthetic.lane_motion import lane_follow, s_ahead, stopping_gap
from dreamerad_data.synthetic.lane_traffic import AddTrack, static_size
from dreamerad_data.synthetic.objects import ObjectTrack, draw_size, static_track
from dreamerad_data.synthetic.spawn_context import SpawnContext


def cyclist(ctx: SpawnContext) -> ObjectTrack | None:
    """A bicycle at constant speed along the forward curb, or None."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    if rng.random() >= config.cyclist_probability:
        return None
    t, v = ctx.num_frames, ego.speed_mps
    size = draw_size(rng, config.cyclist_size_m)
    u = float(rng.uniform(*config.cyclist_speed_mps))
    d = layout.right_edge_m + config.cyclist_curb_offset_m + size[1] / 2.0
    gap = float(rng.uniform(*config.cyclist_ahead_m))
    if ego.lane_index == layout.num_forward_lanes - 1:
        gap = max(gap, max(0.0, v * v - u * u) / (2.0 * config.placement_decel_mps2) + config.placement_spare_gap_m)
    s0 = s_ahead(layout, ego, ctx.vehicle.front_length_m, gap, size[0] / 2.0)
    s, ds_dt = lane_follow(layout, s0, d, np.full(t, u), 1.0, ctx.times_s)
    return ObjectTrack(s, np.full(t, d), ds_dt, np.zeros(t), 0.0, size, "BICYCLE", "cyclist")


def parked_cars(ctx: SpawnContext, add: AddTrack) -> None:
    """A row of cars parked at the curb, reaching into the curb lane."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    count = int(rng.integers(config.parked_count[0], config.parked_count[1] + 1))
    gap = float(rng.uniform(*config.parked_ahead_m))
    if ego.lane_index == layout.num_forward_lanes - 1:
        gap = max(gap, stopping_gap(ego.speed_mps, config))
    for _ in range(count):
        size = draw_size(rng, config.vehicle_size_m)
        d = layout.right_edge_m + float(rng.uniform(*config.parked_intrusion_m)) - size[1] / 2.0
        s = s_ahead(layout, ego, ctx.vehicle.front_length_m, gap, size[0] / 2.0)
        add(static_track(s, d, 0.0, size, "VEHICLE", "parked", ctx.num_frames))
        gap += size[0] + float(rng.uniform(*config.parked_clearance_m))


def crossing_pedestrian(ctx: SpawnContext) -> ObjectTrack | None:
    """A pedestrian walking across the road beyond the ego's stopping distance, or None."""
    rng, layout, ego, config = ctx.rng, ctx.layout, ctx.ego, ctx.config
    if rng.random() >= config.crossing_pedestrian_probability:
        return None
    t = ctx.num_frames
    size = draw_size(rng, config.pedestrian_size_m)
    gap = max(float(rng.uniform(*config.crossing_ahead_m)), stopping_gap(ego.speed_mps, config))
    s0 = s_ahead(layout, ego, ctx.vehicle.front_length_m, gap, 0.0)
    u = float(rng.uniform(*config.pedestrian_speed_mps))
    from_right = rng.random() < 0.5
    offset = float(rng.uniform(*config.sidewalk_offset_m))
    d0 = layout.right_edge_m - offset if from_right else layout.left_edge_m + offset
    sign = 1.0 if from_right else -1.0
    return ObjectTrack(
        np.full(t, s0),
        d0 + sign * u * ctx.times_s,
        np.zeros(t),
        np.full(t, sign * u),
        sign * math.pi / 2.0,
        size,
        "PEDESTRIAN",
        "crossing_pedestrian",
    )


def sidewalk_pedestrian(ctx: SpawnContext) -> ObjectTrack | None:
    """A pedestrian walking along a sidewalk, or None."""
    rng, layout, config = ctx.rng, ctx.layout, ctx.config
    if rng.random() >= config.sidewalk_pedestrian_probability:
        return None
    t = ctx.num_frames
    size = draw_size(rng, config.pedestrian_size_m)
    right = rng.random() < 0.5
    offset = float(rng.uniform(*config.sidewalk_offset_m))
    d = layout.right_edge_m - offset if right else layout.left_edge_m + offset
    direction = 1.0 if rng.random() < 0.5 else -1.0
    s0 = ctx.ego.s_m + float(rng.uniform(*config.sidewalk_ahead_m))
    speed = np.full(t, float(rng.uniform(*config.pedestrian_speed_mps)))
    s, ds_dt = lane_follow(layout, s0, d, speed, direction, ctx.times_s)
    rel = 0.0 if direction > 0 else math.pi
    return ObjectTrack(s, np.full(t, d), ds_dt, np.zeros(t), rel, size, "PEDESTRIAN", "sidewalk_pedestrian")


def shoulder_object(ctx: SpawnContext) -> ObjectTrack | None:
    """A cone, barrier, sign or generic object on the forward shoulder, or None."""
    rng, config = ctx.rng, ctx.config
    if rng.random() >= config.shoulder_object_probability:
        return None
    kind = config.static_types[int(rng.integers(len(config.static_types)))]
    size = static_size(rng, kind, config)
    d = ctx.layout.right_edge_m - float(rng.uniform(*config.shoulder_offset_m)) - size[1] / 2.0
    s = ctx.ego.s_m + float(rng.uniform(*config.shoulder_ahead_m))
    return static_track(s, d, 0.0, size, kind, "static_on_shoulder", ctx.num_frames)
