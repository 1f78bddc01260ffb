"""Junction traffic off the ego road, longitudinally IDM-driven (``traffic.py``) along its own lane or connector:
cross-road vehicles crossing the box or waiting at their stop line (and starting when their light turns green),
right-turners from the cross road, and the two crossers of the ego's path (an oncoming left-turner on a permissive
green and a cross-road red-light runner). Tracks are in the junction frame (``s`` = x, ``d`` = y)."""

from __future__ import annotations

import math

import numpy as np

from dreamerad_data.synthetic.config import AgentConfig, JunctionConfig, TrafficConfig
from dreamerad_data.synthetic.junctions import Junction, oncoming_left_track, turning_track
from dreamerad_data.synthetic.lane_motion import lerp
from dreamerad_data.synthetic.objects import ObjectTrack, draw_size
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.spawn_context import SpawnContext
from dreamerad_data.synthetic.traffic import LaneGroup, StopLine, rollout
from eval.pdm.inputs import BoolArray, FloatArray


def _single(
    q0_m: float,
    speed_mps: float,
    target_mps: float,
    length_m: float,
    times: FloatArray,
    traffic: TrafficConfig,
    stop_line: StopLine | None = None,
    start_time_s: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """One IDM vehicle alone on its lane coordinate -> (q [T], speed [T])."""
    group = LaneGroup(stop_line=stop_line)
    group.add(q0_m, speed_mps, target_mps, length_m, start_time_s)
    q, v = rollout(group, times, traffic)
    return q[0], v[0]


def _turns_green_at_s(times: FloatArray, open_frames: BoolArray | None) -> float:
    """When a light closed at t = 0 first opens, over ``times [T]`` (inf: it is open at t = 0, never opens on
    ``times`` or there is no light) [s]; the same on every grid that holds that moment (the rollout is causal)."""
    if open_frames is None:
        return math.inf
    i0 = int(np.argmin(np.abs(times)))
    if bool(open_frames[i0]):
        return math.inf
    opens = np.flatnonzero(open_frames[i0:])
    return float(times[i0 + opens[0]]) if opens.size else math.inf


def cross_vehicles(
    rng: np.random.Generator,
    layout: RoadLayout,
    junction: Junction,
    cross_green: BoolArray,
    cross_open: BoolArray | None,
    config: AgentConfig,
    junction_config: JunctionConfig,
    times: FloatArray,
    traffic: TrafficConfig,
) -> list[ObjectTrack]:
    """Vehicles on the cross road: crossing the box while their light is green over the world's frames
    (``cross_green``), else waiting at their stop line; a share of them on a green turn right onto the ego road.
    ``cross_open: [T]`` (None: unsignalised, never closes) is when their stop lines are open over ``times``;
    waiting vehicles start ``cross_start_delay_s`` after their light turns green (at an unsignalised junction they
    wait, yielding to the ego road)."""
    out = []
    c = junction_config
    t = times.shape[0]
    open_frames = np.ones(t, dtype=bool) if cross_open is None else cross_open
    count = int(rng.integers(c.cross_vehicle_count[0], c.cross_vehicle_count[1] + 1))
    for _ in range(count):
        size = draw_size(rng, config.vehicle_size_m)
        length = float(size[0])
        up = (not junction.has_top_arm) or rng.random() < 0.5
        lanes = junction.num_up_lanes if up else junction.num_down_lanes
        k = int(rng.integers(lanes))
        x = junction.up_lane_x_m(k) if up else junction.down_lane_x_m(k)
        sign = 1.0 if up else -1.0
        heading = sign * math.pi / 2.0
        # Lane coordinate q = sign * y; front bumpers wait ``cross_stop_gap_m`` before the box.
        line_q = sign * (junction.y0_m if up else junction.y1_m) - c.cross_stop_gap_m
        line = StopLine(line_q, open_frames)
        stop_q = line_q - length / 2.0
        turn = rng.random() < c.turning_probability
        if turn and up and bool(cross_green.all()) and layout is not None:
            u = float(rng.uniform(*c.turning_speed_mps))
            u0 = -float(rng.uniform(*c.turning_start_m))
            # Arc coordinate along the connector from the bottom stop line.
            arc, speed = _single(u0, u, u, length, times, traffic, StopLine(-c.cross_stop_gap_m, open_frames))
            x_t, y_t, vx, vy, h = turning_track(junction, layout, arc, speed)
            out.append(ObjectTrack(x_t, y_t, vx, vy, h, size, "VEHICLE", "turning"))
            continue
        u = float(rng.uniform(*c.cross_speed_mps))
        if bool(cross_green[0]) and bool(cross_green[-1]):
            q, speed = _single(stop_q - float(rng.uniform(-5.0, 25.0)), u, u, length, times, traffic, line)
            role = "cross_traffic"
        else:
            start = _turns_green_at_s(times, cross_open) + c.cross_start_delay_s
            q, speed = _single(stop_q - float(rng.uniform(0.0, 12.0)), 0.0, u, length, times, traffic, line, start)
            role = "cross_waiting"
        out.append(ObjectTrack(np.full(t, x), sign * q, np.zeros(t), sign * speed, heading, size, "VEHICLE", role))
    return out


def path_crossers(
    ctx: SpawnContext,
    junction: Junction,
    ego_green: BoolArray | None,
    cross_green: BoolArray,
    junction_config: JunctionConfig,
    left_turn_open: bool,
    signalised: bool,
) -> list[ObjectTrack]:
    """Vehicles that cross the ego's path in the box while the ego has green: an oncoming left-turner (on a
    permissive green at t = 0, already at or past its stop line, while the ego goes straight or turns right into
    another lane) and a cross-road red-light runner; only where the ego can still stop before the box
    (``crossing_yield_*``). Both are committed: IDM at their speed with no stop line. Fixed number of draws."""
    c, layout, ego, times, traffic = junction_config, ctx.layout, ctx.ego, ctx.times_s, ctx.traffic
    u = ctx.rng.random(8)
    vehicle_size = ctx.config.vehicle_size_m
    size_left, size_run = draw_size(ctx.rng, vehicle_size), draw_size(ctx.rng, vehicle_size)
    out: list[ObjectTrack] = []
    room = junction.x0_m - (ego.s_m + ctx.vehicle.front_length_m)
    can_yield = room >= ego.speed_mps**2 / (2.0 * c.crossing_yield_decel_mps2) + c.crossing_yield_spare_m
    green_now = ego_green is not None and bool(ego_green[0])
    apart = junction.ego_turn == "straight" or (junction.ego_turn == "right" and junction.num_down_lanes > 1)
    if (
        u[0] < c.oncoming_left_turn_probability
        and can_yield
        and green_now
        and left_turn_open
        and layout.num_oncoming_lanes
        and apart
    ):
        speed = lerp(c.oncoming_left_turn_speed_mps, float(u[1]))
        arc0 = lerp(c.oncoming_left_turn_start_m, float(u[2]))
        arc, v = _single(arc0, speed, speed, float(size_left[0]), times, traffic)
        x, y, vx, vy, h = oncoming_left_track(junction, layout, arc, v)
        out.append(ObjectTrack(x, y, vx, vy, h, size_left, "VEHICLE", "oncoming_left_turn"))
    cross_red = not bool(cross_green.any())
    if u[3] < c.red_light_runner_probability and can_yield and signalised and green_now and cross_red:
        up = (not junction.has_top_arm) or u[4] < 0.5
        lanes = junction.num_up_lanes if up else junction.num_down_lanes
        k = min(int(u[5] * lanes), lanes - 1)
        x = junction.up_lane_x_m(k) if up else junction.down_lane_x_m(k)
        sign = 1.0 if up else -1.0
        speed = lerp(c.red_light_runner_speed_mps, float(u[6]))
        edge = junction.y0_m if up else junction.y1_m
        d0 = edge - sign * (lerp(c.red_light_runner_start_m, float(u[7])) + size_run[0] / 2.0)
        q, v = _single(sign * d0, speed, speed, float(size_run[0]), times, traffic)
        t = times.shape[0]
        out.append(
            ObjectTrack(
                np.full(t, x), sign * q, np.zeros(t), sign * v, sign * math.pi / 2.0, size_run, "VEHICLE",
                "red_light_runner",
            )
        )
    return out
