"""Traffic-light phases of a junction and how the human reacts to them (a stop-line blocker for the follower)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import JunctionConfig
from dreamerad_data.synthetic.ego import EgoStart
from dreamerad_data.synthetic.junctions import JunctionMap, Junction, signal_phases
from dreamerad_data.synthetic.roads import RoadLayout
from dreamerad_data.synthetic.tracks import RoadFrameTracks
from eval.pdm.inputs import BoolArray, FloatArray, StrArray, TrafficLightStatus, VehicleParameters, str_array


@dataclass(frozen=True)
class Signals:
    """``pattern`` of the ego axis ('none' when unsignalised); ``lane_connector_ids: [K]`` with ``status: [K, T]
    int8``; ``ego_status: [T]`` the ego approach's codes; ``ego_green, cross_green: [T] bool`` frames each axis may
    enter the box."""

    pattern: str
    lane_connector_ids: StrArray
    status: np.ndarray
    ego_status: np.ndarray
    ego_green: BoolArray
    cross_green: BoolArray
    #: The human stops late, past the line (drawn up front: such an ego starts close to the line, rolling slowly).
    late_stop: bool = False


@dataclass(frozen=True)
class SignalPlan:
    """A junction's drawn signal programme, expandable at any times: ``pattern`` ('none' when unsignalised),
    ``draws`` its timing uniforms, ``late_stop`` the human's late-stop draw, the lit connectors and their axes."""

    pattern: str
    draws: tuple[float, float, float]
    late_stop: bool
    lit_lane_ids: StrArray
    lit_axis: np.ndarray
    #: Left-turn connectors ``[K] bool`` and whether they stay red (their arrow is off) all along.
    lit_left: np.ndarray
    left_red: bool = False

    def at(self, frame_times_s: FloatArray, config: JunctionConfig) -> Signals:
        """The signals at world times ``frame_times_s [T]`` (the world's t = 0 is its planning frame)."""
        t = frame_times_s.shape[0]
        green = int(TrafficLightStatus.GREEN)
        if self.pattern == "none":
            codes = np.full(t, green, dtype=np.int8)
            return Signals(
                "none", str_array([]), np.zeros((0, t), dtype=np.int8), codes, np.ones(t, bool), np.zeros(t, bool)
            )
        ego, cross = signal_phases(self.pattern, frame_times_s, self.draws, config)
        status = np.where(self.lit_axis[:, None] == 0, ego[None, :], cross[None, :]).astype(np.int8)
        if self.left_red:
            status[self.lit_left] = int(TrafficLightStatus.RED)
        ego_green = ego == green
        late = self.late_stop and not bool(ego_green.all())
        return Signals(self.pattern, self.lit_lane_ids.copy(), status, ego, ego_green, cross == green, late)


def sample_signals(rng: np.random.Generator, junction_map: JunctionMap, config: JunctionConfig) -> SignalPlan:
    """Draw a pattern (or none) for every connector of the junction (the cross axis complementary, left arrows
    sometimes off); fixed draws."""
    late = bool(rng.random() < config.late_stop_probability)
    signalised = rng.random() < config.signalised_probability
    weights = np.asarray(config.pattern_weights, dtype=np.float64)
    pattern = config.patterns[int(rng.choice(len(weights), p=weights / weights.sum()))]
    u = rng.random(4)
    draws = (float(u[0]), float(u[1]), float(u[2]))
    if not signalised:
        return SignalPlan(
            "none", draws, False, str_array([]), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
        )
    left_red = bool(u[3] < config.left_arrow_red_probability)
    return SignalPlan(
        pattern,
        draws,
        late,
        junction_map.lit_lane_ids.copy(),
        junction_map.lit_axis.copy(),
        junction_map.lit_left.copy(),
        left_red,
    )


def for_connector(signals: Signals, lane_connector_id: str) -> Signals:
    """``signals`` with the ego approach's codes taken from the connector the ego drives (its own light)."""
    rows = np.flatnonzero(signals.lane_connector_ids == lane_connector_id)
    if not rows.size:
        return signals
    codes = signals.status[int(rows[0])].copy()
    ego_green = codes == int(TrafficLightStatus.GREEN)
    return dataclasses.replace(
        signals, ego_status=codes, ego_green=ego_green, late_stop=signals.late_stop and not bool(ego_green.all())
    )


def cap_for_stop_line(ego: EgoStart, rear_axle_stop_s_m: float, signals: Signals, config: JunctionConfig) -> EgoStart:
    """Slow the ego at t = 0 so that it can stop before a light that is not green all along [m/s]."""
    if signals.ego_green.all() or signals.late_stop:
        return ego
    room = max(rear_axle_stop_s_m - ego.s_m - config.approach_spare_m, 0.0)
    cap = math.sqrt(2.0 * config.approach_decel_mps2 * room)
    if ego.speed_mps <= cap:
        return ego
    accel = min(max(ego.acceleration_mps2, -cap), cap / 1.5)
    return dataclasses.replace(ego, speed_mps=cap, acceleration_mps2=accel, desired_speed_mps=max(ego.desired_speed_mps, 3.0))


def stop_line_blocker(
    rng: np.random.Generator,
    layout: RoadLayout,
    ego: EgoStart,
    junction: Junction,
    signals: Signals,
    vehicle: VehicleParameters,
    config: JunctionConfig,
    frame_times_s: FloatArray,
) -> tuple[RoadFrameTracks, str | None]:
    """A thin object across the ego lane at the stop line, present in the frames the human means to wait there.

    At a yellow onset the human stops if it can at ``stop_decel_mps2`` (else it goes on); red always stops it. A
    share of stops ends past the line (``late_stop_*``) and a share of stoppable yellows is run
    (``yellow_run_probability``). Returns the blocker (no rows when none) and the violation ('late_stop',
    'yellow_run' or None)."""
    t = frame_times_s.shape[0]
    status = signals.ego_status
    red, yellow = int(TrafficLightStatus.RED), int(TrafficLightStatus.YELLOW)
    not_green = ~signals.ego_green
    late, violation = False, None
    run_draw = float(rng.random())
    overshoot = float(rng.uniform(*config.late_stop_overshoot_m))
    active = np.zeros(t, dtype=bool)
    if not_green.any():
        k0 = int(np.argmax(not_green))
        distance = junction.x0_m - (ego.s_m + vehicle.front_length_m) - ego.speed_mps * max(frame_times_s[k0] - frame_times_s[0], 0.0)
        need = ego.speed_mps**2 / (2.0 * config.stop_decel_mps2)
        runs_yellow = run_draw < config.yellow_run_probability
        stoppable = status[k0] == red or (status[k0] == yellow and distance >= need)
        if stoppable and runs_yellow and status[k0] == yellow:
            violation = "yellow_run"
        elif stoppable and distance > -0.5:
            active = not_green.copy()
            late = signals.late_stop
            violation = "late_stop" if late else None
    if not active.any():
        e2 = np.zeros((0, t))
        empty = RoadFrameTracks(
            e2, e2, e2, e2, e2, np.zeros((0, 3)), str_array([]), str_array([]), np.zeros((0, t), dtype=bool)
        )
        return empty, violation
    line = junction.x0_m + (overshoot if late else 0.0)
    size = np.array([[0.1, layout.lane_width_m, 1.0]])
    blocker = RoadFrameTracks(
        s_m=np.full((1, t), line + 0.05),
        d_m=np.full((1, t), ego.lane_offset_m),
        ds_dt_mps=np.zeros((1, t)),
        dd_dt_mps=np.zeros((1, t)),
        rel_heading_rad=np.zeros((1, t)),
        size_m=size,
        types=str_array(["GENERIC_OBJECT"]),
        roles=str_array(["stop_line"]),
        valid=active[None, :],
    )
    return blocker, violation
