"""Hand-built scorer scenes: a straight two-lane road along +x with at most three objects.

Layout (metres, local frame = global frame):
* ``rb_fwd`` ROADBLOCK + ``lane_fwd`` LANE: x in [-30, 120], y in [-1.75, 1.75] (on route, ego lane);
* ``rb_onc`` ROADBLOCK + ``lane_onc`` LANE: x in [-30, 120], y in [1.75, 5.25] (off route, "oncoming");
* optional ``conn_1`` LANE_CONNECTOR x in [30, 40], y in [-1.75, 1.75] (on route; red-light tests);
* optional INTERSECTION ``inter_1`` x in [60, 80], y in [-1.75, 5.25];
* centerline y = 0 from x = -30 to 120 at 1 m.
The ego (Pacifica: rear axle -> front bumper 4.049 m, -> rear bumper 1.127 m, half width 1.1485 m) starts with its
rear axle at the origin, heading +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    STATE_SIZE,
    AgentIndex,
    AgentTracks,
    EgoStates,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    StateIndex,
    TrafficLights,
    TrafficLightStatus,
    VehicleParameters,
    str_array,
)

T0_US = 1_600_000_000_000_000
NUM_FRAMES = 41
TIMES_S = np.arange(NUM_FRAMES) * 0.1


def _rect(x0: float, x1: float, y0: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


@dataclass(frozen=True)
class Obj:
    """An object: ``xy [41, 2]`` box centres, heading [rad], velocity ``[41, 2]``, size, ``present [41]``."""

    token: str
    type: str
    xy: np.ndarray
    velocity: np.ndarray
    heading: float = 0.0
    length: float = 4.0
    width: float = 2.0
    present: np.ndarray | None = None


def moving(
    token: str,
    type_: str,
    x0: float,
    y0: float,
    vx: float,
    vy: float = 0.0,
    heading: float = 0.0,
    length: float = 4.0,
    width: float = 2.0,
    present: np.ndarray | None = None,
) -> Obj:
    """Object at constant velocity from (x0, y0) [m] at t = 0 with (vx, vy) [m/s]."""
    xy = np.stack([x0 + vx * TIMES_S, y0 + vy * TIMES_S], axis=-1)
    vel = np.tile([vx, vy], (NUM_FRAMES, 1)).astype(float)
    return Obj(token, type_, xy, vel, heading, length, width, present)


def ego_states(
    x: np.ndarray,
    y: np.ndarray | None = None,
    heading: np.ndarray | None = None,
    vx: np.ndarray | None = None,
    ax: np.ndarray | None = None,
) -> np.ndarray:
    """Ego rear-axle states ``[41, 11]`` from position arrays; velocity defaults to dx/dt, heading to 0."""
    y = np.zeros(NUM_FRAMES) if y is None else y
    heading = np.zeros(NUM_FRAMES) if heading is None else heading
    vx = np.gradient(x, 0.1) if vx is None else vx
    ax = np.zeros(NUM_FRAMES) if ax is None else ax
    out = np.zeros((NUM_FRAMES, STATE_SIZE))
    out[:, StateIndex.X], out[:, StateIndex.Y], out[:, StateIndex.HEADING] = x, y, heading
    out[:, StateIndex.VELOCITY_X] = vx
    out[:, StateIndex.ACCELERATION_X] = ax
    return out


def constant_speed(v: float, y: float = 0.0) -> np.ndarray:
    """Ego driving along +x at ``v`` [m/s] from the origin at lateral position ``y``."""
    return ego_states(v * TIMES_S, np.full(NUM_FRAMES, y), vx=np.full(NUM_FRAMES, v))


def make_scene(
    objects: tuple[Obj, ...] = (),
    initial_speed: float = 10.0,
    red_light_frames: np.ndarray | None = None,
    intersection: bool = False,
    initial_y: float = 0.0,
) -> SceneInputs:
    """A ``SceneInputs`` of the straight road; ``red_light_frames [41] bool`` turns ``conn_1`` red in those frames."""
    polys, tokens, layers = (
        [_rect(-30, 120, -1.75, 1.75), _rect(-30, 120, 1.75, 5.25)],
        ["rb_fwd", "rb_onc"],
        ["ROADBLOCK", "ROADBLOCK"],
    )
    polys += [_rect(-30, 120, -1.75, 1.75), _rect(-30, 120, 1.75, 5.25)]
    tokens += ["lane_fwd", "lane_onc"]
    layers += ["LANE", "LANE"]
    route_lanes = ["lane_fwd"]
    if red_light_frames is not None:
        polys.append(_rect(30, 40, -1.75, 1.75))
        tokens.append("conn_1")
        layers.append("LANE_CONNECTOR")
        route_lanes.append("conn_1")
    if intersection:
        polys.append(_rect(60, 80, -1.75, 5.25))
        tokens.append("inter_1")
        layers.append("INTERSECTION")
    times = T0_US + 100_000 * np.arange(NUM_FRAMES, dtype=np.int64)
    init = np.zeros(STATE_SIZE)
    init[StateIndex.Y] = initial_y
    init[StateIndex.VELOCITY_X] = initial_speed
    past_t = np.array([-1_500_000, -1_000_000, -500_000, 0], dtype=np.int64)
    past = np.tile(init, (4, 1))
    past[:, StateIndex.X] = initial_speed * past_t * 1e-6
    a = len(objects)
    states = np.zeros((a, NUM_FRAMES, AGENT_STATE_SIZE))
    valid = np.zeros((a, NUM_FRAMES), dtype=bool)
    for i, o in enumerate(objects):
        present = np.ones(NUM_FRAMES, dtype=bool) if o.present is None else o.present
        valid[i] = present
        states[i, present, AgentIndex.X : AgentIndex.Y + 1] = o.xy[present]
        states[i, present, AgentIndex.HEADING] = o.heading
        states[i, present, AgentIndex.VELOCITY_X : AgentIndex.VELOCITY_Y + 1] = o.velocity[present]
        states[i, present, AgentIndex.LENGTH] = o.length
        states[i, present, AgentIndex.WIDTH] = o.width
        states[i, present, AgentIndex.HEIGHT] = 1.5
    if red_light_frames is None:
        lights = TrafficLights(str_array([]), times, np.zeros((0, NUM_FRAMES), dtype=np.int8))
    else:
        status = np.where(
            red_light_frames, int(TrafficLightStatus.RED), int(TrafficLightStatus.GREEN)
        ).astype(np.int8)
        lights = TrafficLights(str_array(["conn_1"]), times, status[None])
    reference = constant_speed(initial_speed)
    centerline = np.stack([np.arange(-30.0, 121.0), np.zeros(151), np.zeros(151)], axis=-1)
    inputs = SceneInputs(
        token="hand_built",
        initial=EgoStates(np.array([T0_US], dtype=np.int64), init[None]),
        past=EgoStates(T0_US + past_t, past),
        human_future=np.zeros((8, 3)),
        reference=EgoStates(times, reference),
        reference_kind="human",
        map=MapPolygons(str_array(tokens), str_array(layers), Polygons.from_exteriors(polys)),
        lanes=LaneGraph.empty(),
        route=Route(str_array(["rb_fwd"]), str_array(route_lanes), centerline),
        agents=AgentTracks(
            str_array([o.token for o in objects]), str_array([o.type for o in objects]), times, states, valid
        ),
        past_agents=AgentTracks.empty(T0_US + past_t[:3]),
        traffic_lights=lights,
        vehicle=VehicleParameters(),
    )
    inputs.validate()
    return inputs
