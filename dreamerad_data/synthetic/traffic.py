"""IDM-driven traffic: vehicles that follow the vehicle ahead in their lane and stop at red lights.

Every vehicle drives ``eval.pdm.idm.idm_acceleration_scalar`` (NavSim's ``BatchIDMPolicy`` formula) along its own lane
coordinate ``q`` (arc length in its driving direction). Its leader is the nearest of: the vehicles of the same lane
group ahead of it, the group's standing obstacles, the group's given leader tracks (objects rolled out before, e.g.
the ego lane's lead for a vehicle cutting in), and the group's stop line while that is closed and the vehicle chose
to stop there (it stops if it can at ``stop_decel_mps2`` when the light closes, else it goes on, as a driver at a
yellow). A vehicle may lower its desired speed at a given time (a lead braking for something unseen), braking for
that at most at its own deceleration. The rollout starts at the world's t = 0 and runs forward on the 0.1 s grid;
before t = 0 a vehicle moves at its t = 0 speed. Rolled to any end time, the shared frames are identical (the
rollout is causal), so every frame of a world (previous, stage 2) sees the same traffic. Shapes: ``[N]`` vehicles,
``[G]`` grid frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dreamerad_data.synthetic.config import TrafficConfig
from eval.pdm.idm import IDMConfig, idm_acceleration_scalar
from eval.pdm.inputs import FRAME_INTERVAL_S, BoolArray, FloatArray


@dataclass(frozen=True)
class StopLine:
    """A stop line of a lane group: front bumpers stay behind ``q_m``; ``open: [G] bool`` per grid frame (the grid
    of :func:`rollout`)."""

    q_m: float
    open: BoolArray


@dataclass(frozen=True)
class SlowDown:
    """From ``at_s`` [s] on, a vehicle also aims at ``target_mps`` [m/s] (0: it stops and stays), braking for it at
    most ``decel_mps2`` [m/s^2]."""

    at_s: float
    target_mps: float
    decel_mps2: float


@dataclass
class LaneGroup:
    """The IDM vehicles of one lane (and direction), built up by the caller: centres ``q_m`` at t = 0, speeds,
    target speeds and lengths [N]; standing obstacles by their back ``obstacle_back_m``; an optional stop line."""

    q_m: list[float] = field(default_factory=list)
    speed_mps: list[float] = field(default_factory=list)
    target_mps: list[float] = field(default_factory=list)
    length_m: list[float] = field(default_factory=list)
    #: Time from which each vehicle may move [s] (a parked car pulling out stands before it).
    start_time_s: list[float] = field(default_factory=list)
    #: Each vehicle's slow-down (None: none): from ``at_s`` on it also aims at the lower target speed, braking for
    #: that at most at its own deceleration (its leaders it still follows with the full braking limit).
    slow_down: list[SlowDown | None] = field(default_factory=list)
    obstacle_back_m: list[float] = field(default_factory=list)
    #: Leaders rolled out before (not affected by this group): (back ``q`` [G] (inf: absent), speed [G]) each.
    lead_tracks: list[tuple[FloatArray, FloatArray]] = field(default_factory=list)
    stop_line: StopLine | None = None

    def add(
        self,
        q_m: float,
        speed_mps: float,
        target_mps: float,
        length_m: float,
        start_time_s: float = 0.0,
        slow_down: SlowDown | None = None,
    ) -> int:
        """Append a vehicle; returns its index in the group."""
        self.q_m.append(q_m)
        self.speed_mps.append(speed_mps)
        self.target_mps.append(target_mps)
        self.length_m.append(length_m)
        self.start_time_s.append(start_time_s)
        self.slow_down.append(slow_down)
        return len(self.q_m) - 1


def idm_parameters(config: TrafficConfig) -> IDMConfig:
    """The traffic's ``IDMConfig``."""
    return IDMConfig(
        min_gap_m=config.idm_min_gap_m,
        headway_s=config.idm_headway_s,
        accel_max_mps2=config.idm_accel_max_mps2,
        decel_max_mps2=config.idm_comfort_decel_mps2,
        acceleration_exponent=config.idm_exponent,
    )


def rollout(group: LaneGroup, grid_times_s: FloatArray, config: TrafficConfig) -> tuple[FloatArray, FloatArray]:
    """Centre positions and speeds ``[N, G]`` of ``group``'s vehicles on ``grid_times_s`` (consecutive frames of
    the 0.1 s grid, t = 0 included). Runs on Python floats: a group holds one to three vehicles."""
    n, g = len(group.q_m), grid_times_s.shape[0]
    if not n:
        return np.zeros((0, g)), np.zeros((0, g))
    dt = FRAME_INTERVAL_S  # fixed, not a difference of grid times: every grid gives bit-identical steps
    times = grid_times_s.tolist()
    i0 = int(np.argmin(np.abs(grid_times_s)))
    params = idm_parameters(config)
    half = [0.5 * length for length in group.length_m]
    targets = [max(t, 1e-3) for t in group.target_mps]
    leads = [(back.tolist(), speed.tolist()) for back, speed in group.lead_tracks]
    line = group.stop_line
    line_open = None if line is None else line.open.tolist()
    # Before t = 0: the t = 0 speed (standing vehicles stand).
    q = [[x + v * t for t in times[: i0 + 1]] for x, v in zip(group.q_m, group.speed_mps)]
    speeds = [[v] * (i0 + 1) for v in group.speed_mps]
    x, speed = list(group.q_m), list(group.speed_mps)
    stopping = [False] * n
    for i in range(i0, g - 1):
        closed = line is not None and not line_open[i]
        x_next, v_next = [0.0] * n, [0.0] * n
        for k in range(n):
            front = x[k] + half[k]
            lead_x, lead_v = math.inf, 0.0
            for j in range(n):
                back = x[j] - half[j]
                if j != k and front - config.overlap_tolerance_m < back < lead_x:
                    lead_x, lead_v = back, speed[j]
            for back in group.obstacle_back_m:
                if front - config.overlap_tolerance_m < back < lead_x:
                    lead_x, lead_v = back, 0.0
            for backs, lead_speeds in leads:
                if front - config.overlap_tolerance_m < backs[i] < lead_x:
                    lead_x, lead_v = backs[i], lead_speeds[i]
            if line is not None:
                if not closed:
                    stopping[k] = False
                elif not stopping[k]:
                    # Decide at the closing (or on arrival while closed): stop if it can at the stop deceleration.
                    room = line.q_m - front
                    stopping[k] = room > 0.0 and speed[k] * speed[k] <= 2.0 * config.stop_decel_mps2 * room
                if closed and stopping[k] and line.q_m < lead_x:
                    lead_x, lead_v = line.q_m, 0.0
            v = speed[k]
            accel = 0.0
            if times[i] >= group.start_time_s[k]:
                accel = idm_acceleration_scalar(
                    front, v, lead_x, lead_v, targets[k], params, brake_limit_mps2=config.idm_max_decel_mps2
                )
                slow = group.slow_down[k]
                if slow is not None and times[i] >= slow.at_s:
                    free = idm_acceleration_scalar(
                        front, v, math.inf, v, max(slow.target_mps, 1e-3), params, brake_limit_mps2=slow.decel_mps2
                    )
                    if slow.target_mps <= 0.0:
                        free = min(free, 0.0)  # a standstill target: once stopped it stays
                    accel = min(accel, free)
            vn = v + accel * dt
            if vn < 0.0:
                xn, vn = x[k] + v * v / (-2.0 * accel), 0.0
            else:
                xn = x[k] + 0.5 * (v + vn) * dt
            # Never closer than the hard gap to the leader's back (a standing or slower box); the leader tracks
            # are checked where they are at the next frame.
            for backs, lead_speeds in leads:
                if front - config.overlap_tolerance_m < backs[i] and backs[i + 1] < lead_x:
                    lead_x, lead_v = backs[i + 1], lead_speeds[i + 1]
            limit = lead_x - config.hard_min_gap_m - half[k]
            if xn > limit:
                xn, vn = max(x[k], limit), min(vn, max(lead_v, 0.0))
            x_next[k], v_next[k] = xn, vn
        x, speed = x_next, v_next
        for k in range(n):
            q[k].append(x[k])
            speeds[k].append(speed[k])
    return np.array(q), np.array(speeds)


def smoothstep(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``3 x^2 - 2 x^3`` on [0, 1] (clipped) and its derivative: ([...], [...])."""
    c = np.clip(x, 0.0, 1.0)
    return 3.0 * c * c - 2.0 * c * c * c, np.where((x > 0.0) & (x < 1.0), 6.0 * c - 6.0 * c * c, 0.0)

