"""Signalised 4-way and T junctions: the ego road (straight along local +x) crossed by a perpendicular road.

Local frame: ego road lanes as in ``roads`` (forward lanes at ``y < 0`` driving +x, oncoming at ``y > 0``); the cross
road's centre divider is the line ``x = cross_x_m``, its "up" lanes (driving +y) at ``x > cross_x_m``, its "down"
lanes (driving -y) at ``x < cross_x_m``. The square-ish ``INTERSECTION`` box ``[x0, x1] x [y0, y1]`` covers both
roads plus a setback; every roadblock connector (straight, left and right turns: straight piece, quarter circle,
straight piece) lies inside it, as in nuPlan maps. The T junction keeps only the bottom arm (``y < y0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import JunctionConfig, RoadConfig
from dreamerad_data.synthetic.geometry import Placement, polyline_headings, reference_line, road_point_pairs
from dreamerad_data.synthetic.roads import RoadLayout, RoadMap, unique_ids
from eval.pdm.inputs import FloatArray, LaneGraph, MapPolygons, Polygons, Route, TrafficLightStatus, str_array


@dataclass(frozen=True)
class Junction:
    """Junction geometry (local frame, metres): the box, the cross road and which arms exist."""

    x0_m: float
    x1_m: float
    y0_m: float
    y1_m: float
    cross_x_m: float
    cross_lane_width_m: float
    num_up_lanes: int
    num_down_lanes: int
    has_top_arm: bool
    arm_length_m: float
    #: The ego's route through the box: 'straight', 'left' or 'right'.
    ego_turn: str = "straight"
    #: Road s where the (possibly curved) approach's last straight piece starts [m] (0 when all straight).
    straight_from_s_m: float = 0.0

    def up_lane_x_m(self, j: int) -> float:
        """Centre x of up lane ``j`` (0 = innermost)."""
        return self.cross_x_m + (j + 0.5) * self.cross_lane_width_m

    def down_lane_x_m(self, j: int) -> float:
        """Centre x of down lane ``j`` (0 = innermost)."""
        return self.cross_x_m - (j + 0.5) * self.cross_lane_width_m


def sample_junction(
    rng: np.random.Generator, road: RoadConfig, config: JunctionConfig, kind: str
) -> tuple[RoadLayout, Junction]:
    """Ego road layout (two roadblocks either side of the box) and the junction of a ``junction4`` / ``junction3``;
    the approach may be curved (an arc ending before the stop line), and the ego's route turns left or right.
    Fixed number of draws."""
    width = float(rng.uniform(*road.lane_width_m))
    num_forward = int(rng.integers(road.forward_lanes[0], road.forward_lanes[1] + 1))
    num_oncoming = int(rng.integers(config.oncoming_lanes[0], config.oncoming_lanes[1] + 1))
    cross_width = float(rng.uniform(*road.lane_width_m))
    num_up = int(rng.integers(config.cross_lanes[0], config.cross_lanes[1] + 1))
    num_down = int(rng.integers(config.cross_lanes[0], config.cross_lanes[1] + 1))
    setback = float(rng.uniform(*config.setback_m))
    x0 = float(rng.uniform(*config.stop_line_s_m))
    cross_x = x0 + setback + num_down * cross_width
    x1 = cross_x + num_up * cross_width + setback
    y0 = -num_forward * width - setback
    y1 = num_oncoming * width + setback
    length = x1 + float(rng.uniform(*config.exit_length_m))
    missing = rng.random() < road.road_speed_limit_missing_probability
    limits = config.speed_limits_mps
    limit = math.nan if missing else float(limits[int(rng.integers(len(limits)))])
    curved_u, end_u, radius_u, angle_u, side_u, turn_u = rng.random(6)
    line, radius, straight_from = reference_line([length], [0.0]), math.nan, 0.0
    if curved_u < config.curved_approach_probability:
        side = 1.0 if side_u < 0.5 else -1.0
        inner = (num_oncoming if side > 0 else num_forward) * width + road.min_edge_radius_m
        low = max(config.curved_approach_radius_m[0], inner)
        radius = low + radius_u * (config.curved_approach_radius_m[1] - low)
        straight_from = x0 - _lerp(config.curved_approach_end_m, float(end_u))
        arc = min(_lerp(config.curved_approach_angle_rad, float(angle_u)) * radius, straight_from)
        line = reference_line(
            [straight_from - arc, arc, length - straight_from], [0.0, side / radius, 0.0]
        )
    turns = list(config.ego_turns)
    weights = np.array(
        [w if (t != "left" or kind == "junction4") else 0.0 for t, w in zip(turns, config.ego_turn_weights)]
    )
    cumulative = np.cumsum(weights / weights.sum())
    ego_turn = turns[min(int(np.searchsorted(cumulative, turn_u, side="right")), len(turns) - 1)]
    layout = RoadLayout(
        kind,
        line,
        width,
        num_forward,
        num_oncoming,
        np.array([[0.0, x0], [x1, length]]),
        limit,
        radius,
    )
    arm = float(rng.uniform(*config.arm_length_m))
    junction = Junction(
        x0, x1, y0, y1, cross_x, cross_width, num_up, num_down, kind == "junction4", arm, ego_turn, straight_from
    )
    return layout, junction


@dataclass
class _Lane:
    """A lane being built: local baseline ``[n, 2]`` and polygon ring ``[m, 2]``."""

    key: str
    baseline: FloatArray
    ring: FloatArray


def _straight(start: tuple[float, float], end: tuple[float, float], width: float, spacing: float) -> tuple[FloatArray, FloatArray]:
    """Baseline (~``spacing``) and rectangle ring of a straight lane from ``start`` to ``end``."""
    a, b = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    length = float(np.hypot(*(b - a)))
    n = max(2, int(math.ceil(length / spacing)) + 1)
    base = a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]
    direction = (b - a) / length
    normal = np.array([-direction[1], direction[0]]) * width / 2.0
    ring = np.stack([a - normal, b - normal, b + normal, a + normal])
    return base, ring


def _turn_points(u: FloatArray, straight_m: float, radius_m: float, side: float, d: FloatArray) -> FloatArray:
    """Points at arc length ``u [S]`` and left offsets ``d [D]`` along straight / quarter circle / straight (start
    frame, turning left for ``side`` = +1) -> [D, S, 2]."""
    phi = np.clip((u - straight_m) / radius_m, 0.0, math.pi / 2.0)
    after = np.maximum(u - straight_m - radius_m * math.pi / 2.0, 0.0)
    x = np.minimum(u, straight_m) + radius_m * np.sin(phi)
    y = side * (radius_m * (1.0 - np.cos(phi)) + after)
    heading = side * phi
    nx, ny = -np.sin(heading), np.cos(heading)
    return np.stack([x[None, :] + d[:, None] * nx, y[None, :] + d[:, None] * ny], axis=-1)


@dataclass(frozen=True)
class TurnGeometry:
    """A 90-degree turn: ``straight_m`` before the quarter circle of ``radius_m``, ``exit_m`` after it; ``side``
    +1 left, -1 right."""

    straight_m: float
    radius_m: float
    exit_m: float
    side: float

    @property
    def length_m(self) -> float:
        """Baseline length [m]."""
        return self.straight_m + self.radius_m * math.pi / 2.0 + self.exit_m


def turn_geometry(start: tuple[float, float], heading: float, end: tuple[float, float]) -> TurnGeometry:
    """The turn from ``start`` heading ``heading`` to ``end`` (whose heading is ``heading +- pi/2``)."""
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = end[0] - start[0], end[1] - start[1]
    ex, ey = c * dx + s * dy, -s * dx + c * dy  # end in the start frame
    radius = min(ex, abs(ey))
    return TurnGeometry(ex - radius, radius, abs(ey) - radius, 1.0 if ey > 0 else -1.0)


def ego_turn_geometry(layout: RoadLayout, junction: Junction) -> tuple[int, TurnGeometry] | None:
    """The ego's lane and its connector's turn (junction frame), or None when it goes straight."""
    j = junction
    if j.ego_turn == "left":
        lane = 0
        end = (j.up_lane_x_m(0), j.y1_m)
    elif j.ego_turn == "right":
        lane = layout.num_forward_lanes - 1
        end = (j.down_lane_x_m(j.num_down_lanes - 1), j.y0_m)
    else:
        return None
    return lane, turn_geometry((j.x0_m, layout.forward_lane_offset_m(lane)), 0.0, end)


def _turn(
    start: tuple[float, float], heading: float, end: tuple[float, float], width: float, spacing: float, poly_spacing: float
) -> tuple[FloatArray, FloatArray]:
    """A 90-degree turn (straight, quarter circle, straight) from ``start`` heading ``heading`` to ``end`` (whose
    heading is ``heading +- pi/2``): baseline and ring, local frame."""
    c, s = math.cos(heading), math.sin(heading)
    geometry = turn_geometry(start, heading, end)
    side, radius, straight = geometry.side, geometry.radius_m, geometry.straight_m
    length = geometry.length_m
    n = max(2, int(math.ceil(length / spacing)) + 1)
    m = max(2, int(math.ceil(length / poly_spacing)) + 1)
    base_local = _turn_points(np.linspace(0.0, length, n), straight, radius, side, np.zeros(1))[0]
    edges = _turn_points(np.linspace(0.0, length, m), straight, radius, side, np.array([-width / 2.0, width / 2.0]))
    ring_local = np.concatenate([edges[0], edges[1][::-1]])

    def to_local(p: FloatArray) -> FloatArray:
        return np.stack([start[0] + c * p[:, 0] - s * p[:, 1], start[1] + s * p[:, 0] + c * p[:, 1]], axis=1)

    base = to_local(base_local)
    base[0], base[-1] = start, end
    return base, to_local(ring_local)


def _connector_track(
    start: tuple[float, float], heading: float, end: tuple[float, float], arc_m: FloatArray, speed_mps: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """A vehicle along a turn connector from ``start`` (heading ``heading``) to ``end``, with straight approach and
    exit, at arc lengths ``arc_m [T]`` from ``start`` (< 0 before it) and speeds ``speed_mps [T]`` -> (x, y, vx,
    vy, heading) [T] in the junction frame."""
    base, _ = _turn(start, heading, end, 1.0, 0.5, 2.0)
    direction_in = np.array([math.cos(heading), math.sin(heading)])
    direction_out = (base[-1] - base[-2]) / np.hypot(*(base[-1] - base[-2]))
    approach, leave = np.asarray(start) - 200.0 * direction_in, base[-1] + 200.0 * direction_out
    path = np.concatenate([approach[None], base, leave[None]])
    seg = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)]) - 200.0
    headings = np.unwrap(np.arctan2(np.diff(path[:, 1]), np.diff(path[:, 0])))
    x, y = np.interp(arc_m, arc, path[:, 0]), np.interp(arc_m, arc, path[:, 1])
    # the tangent heading, interpolated between vertices (each vertex the mean of its two segments)
    vertex = np.concatenate([headings[:1], 0.5 * (headings[1:] + headings[:-1]), headings[-1:]])
    h = np.interp(arc_m, arc, vertex)
    return x, y, speed_mps * np.cos(h), speed_mps * np.sin(h), h


def turning_track(
    junction: Junction, layout: RoadLayout, arc_m: FloatArray, speed_mps: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """A vehicle turning right from the cross road's bottom arm (outer up lane) onto the ego road's curb lane beyond
    the box, at arc lengths ``arc_m [T]`` from the bottom stop line (< 0 before it) and speeds ``speed_mps [T]``
    -> (x, y, vx, vy, heading) [T] in the junction frame."""
    j = junction
    start = (j.up_lane_x_m(j.num_up_lanes - 1), j.y0_m)
    end = (j.x1_m, layout.forward_lane_offset_m(layout.num_forward_lanes - 1))
    return _connector_track(start, math.pi / 2.0, end, arc_m, speed_mps)


def oncoming_left_track(
    junction: Junction, layout: RoadLayout, arc_m: FloatArray, speed_mps: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """An oncoming vehicle turning left (innermost oncoming lane -> the bottom arm's inner down lane) across the
    ego's lanes, at arc lengths ``arc_m [T]`` from the oncoming stop line and speeds ``speed_mps [T]`` -> (x, y,
    vx, vy, heading) [T] in the junction frame."""
    j = junction
    start = (j.x1_m, layout.oncoming_lane_offset_m(0))
    end = (j.down_lane_x_m(0), j.y0_m)
    return _connector_track(start, math.pi, end, arc_m, speed_mps)


@dataclass(frozen=True)
class JunctionMap:
    """The junction's map (a ``RoadMap`` with the ego's forward chain) and its signals: ``lit_lane_ids: [K]`` lane
    connector ids, ``lit_axis: [K] int`` 0 = ego road's axis, 1 = cross road's."""

    road_map: RoadMap
    lit_lane_ids: np.ndarray
    lit_axis: np.ndarray
    #: Which lit connectors are left turns (``ego_left``, ``onc_left``, ...): [K] bool.
    lit_left: np.ndarray
    #: Lane-graph index of every lane and connector lane by key (``"ego_in:0"``, ``"ego_left:0"``, ...).
    lane_index: dict[str, int]
    #: Map id of every roadblock and roadblock connector by name (``"ego_in"``, ``"ego_left"``, ...).
    element_ids: dict[str, str]


def build_junction_map(
    layout: RoadLayout, junction: Junction, placement: Placement, rng: np.random.Generator, road: RoadConfig
) -> JunctionMap:
    """Map polygons (ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION, ROADBLOCK_CONNECTOR), lane graph and signals."""
    w, wc, j = layout.lane_width_m, junction.cross_lane_width_m, junction
    nf, no, nu, nd = layout.num_forward_lanes, layout.num_oncoming_lanes, j.num_up_lanes, j.num_down_lanes
    length = float(layout.line.length_m)
    sp, psp = road.baseline_spacing_m, road.polygon_spacing_m
    fy = [-(i + 0.5) * w for i in range(nf)]
    oy = [(i + 0.5) * w for i in range(no)]
    ybot, ytop = j.y0_m - j.arm_length_m, j.y1_m + j.arm_length_m

    # Roadblocks: name -> (ring, lanes); connectors: name -> (from, to, lanes, [(from lane, to lane)], axis).
    blocks: dict[str, tuple[FloatArray, list[_Lane]]] = {}

    def block(name: str, lanes: list[tuple[tuple[float, float], tuple[float, float], float]], ring: FloatArray) -> None:
        built = []
        curvature = layout.line.curvature_1pm
        for k, (a, b, width) in enumerate(lanes):
            # On a curved approach a baseline's s-step stretches by (1 - k d) along its parallel (lanes along the
            # ego road only: the cross road's lanes lie beyond the approach's curve, where the road is straight).
            along_road = a[1] == b[1]
            stretch = max(1.0, float(np.max(1.0 - curvature * a[1]))) if along_road else 1.0
            base, lane_ring = _straight(a, b, width, sp / stretch)
            built.append(_Lane(f"{name}:{k}", base, lane_ring))
        blocks[name] = (ring, built)

    def rect(xa: float, xb: float, ya: float, yb: float) -> FloatArray:
        return np.array([[xa, ya], [xb, ya], [xb, yb], [xa, yb]], dtype=np.float64)

    block("ego_in", [((0.0, y), (j.x0_m, y), w) for y in fy], rect(0.0, j.x0_m, -nf * w, 0.0))
    block("ego_out", [((j.x1_m, y), (length, y), w) for y in fy], rect(j.x1_m, length, -nf * w, 0.0))
    if no:
        block("onc_in", [((length, y), (j.x1_m, y), w) for y in oy], rect(j.x1_m, length, 0.0, no * w))
        block("onc_out", [((j.x0_m, y), (0.0, y), w) for y in oy], rect(0.0, j.x0_m, 0.0, no * w))
    ux = [j.up_lane_x_m(k) for k in range(nu)]
    dx = [j.down_lane_x_m(k) for k in range(nd)]
    cx = j.cross_x_m
    block("bot_in", [((x, ybot), (x, j.y0_m), wc) for x in ux], rect(cx, cx + nu * wc, ybot, j.y0_m))
    block("bot_out", [((x, j.y0_m), (x, ybot), wc) for x in dx], rect(cx - nd * wc, cx, ybot, j.y0_m))
    if j.has_top_arm:
        block("top_out", [((x, j.y1_m), (x, ytop), wc) for x in ux], rect(cx, cx + nu * wc, j.y1_m, ytop))
        block("top_in", [((x, ytop), (x, j.y1_m), wc) for x in dx], rect(cx - nd * wc, cx, j.y1_m, ytop))

    connectors: list[tuple[str, str, str, list[tuple[int, int]], int]] = [("ego_straight", "ego_in", "ego_out", [(i, i) for i in range(nf)], 0)]
    if no:
        connectors.append(("onc_straight", "onc_in", "onc_out", [(i, i) for i in range(no)], 0))
        connectors.append(("onc_left", "onc_in", "bot_out", [(0, 0)], 0))
        connectors.append(("bot_left", "bot_in", "onc_out", [(0, 0)], 1))
    connectors.append(("ego_right", "ego_in", "bot_out", [(nf - 1, nd - 1)], 0))
    connectors.append(("bot_right", "bot_in", "ego_out", [(nu - 1, nf - 1)], 1))
    if j.has_top_arm:
        connectors.append(("ego_left", "ego_in", "top_out", [(0, 0)], 0))
        connectors.append(("cross_up", "bot_in", "top_out", [(k, k) for k in range(nu)], 1))
        connectors.append(("cross_down", "top_in", "bot_out", [(k, k) for k in range(nd)], 1))
        if no:
            connectors.append(("top_right", "top_in", "onc_out", [(nd - 1, no - 1)], 1))

    conn_lanes: dict[str, list[_Lane]] = {}
    conn_rings: dict[str, FloatArray] = {}
    for name, src, dst, pairs, _ in connectors:
        built = []
        for a, b in pairs:
            start, end = blocks[src][1][a].baseline[-1], blocks[dst][1][b].baseline[0]
            d_start = blocks[src][1][a].baseline[-1] - blocks[src][1][a].baseline[-2]
            heading = math.atan2(d_start[1], d_start[0])
            width = w if src.startswith(("ego", "onc")) else wc
            d_end = blocks[dst][1][b].baseline[1] - blocks[dst][1][b].baseline[0]
            if abs(math.sin(math.atan2(d_end[1], d_end[0]) - heading)) < 0.5:
                base, ring = _straight(tuple(start), tuple(end), width, sp)
            else:
                base, ring = _turn(tuple(start), heading, tuple(end), width, sp, psp)
            base[0], base[-1] = start, end
            built.append(_Lane(f"{name}:{a}", base, ring))
        conn_lanes[name] = built
        if len(pairs) == 1:
            conn_rings[name] = built[0].ring
        else:
            firsts = [lane.ring for lane in built]
            # straight multi-lane connector: the rectangle spanning its lanes
            pts = np.concatenate(firsts)
            conn_rings[name] = _span_rect(pts, built[0].baseline)

    # Ids in a fixed order: blocks, their lanes, connectors, their lanes, the intersection.
    names = list(blocks) + [c[0] for c in connectors]
    lane_keys = [lane.key for b in blocks.values() for lane in b[1]] + [
        lane.key for c in connectors for lane in conn_lanes[c[0]]
    ]
    ids = iter(unique_ids(rng, len(names) + len(lane_keys) + 1, road.map_id_range))
    element_id = {n: next(ids) for n in names}
    lane_id = {k: next(ids) for k in lane_keys}
    intersection_id = next(ids)

    margin = road.intersection_margin_m
    box = rect(j.x0_m - margin, j.x1_m + margin, j.y0_m - margin, j.y1_m + margin)
    curved = bool(np.any(layout.line.curvature_1pm))

    def to_road(points: FloatArray, ring: bool) -> FloatArray:
        """Junction-frame (s, d) points -> local points along the (possibly curved) ego road."""
        if not curved:
            return points
        if ring and points[:, 0].min() < j.straight_from_s_m:
            points = _densify_ring(points, psp)
        return road_point_pairs(layout.line, points[:, 0], points[:, 1])

    tokens, layers, rings = [], [], []
    for n, (ring, _) in blocks.items():
        tokens.append(element_id[n]), layers.append("ROADBLOCK"), rings.append(ring)
    graph: list[tuple[str, _Lane, str]] = []
    for n, (_, lanes) in blocks.items():
        for lane in lanes:
            graph.append((n, lane, "LANE"))
    for c in connectors:
        for lane in conn_lanes[c[0]]:
            graph.append((c[0], lane, "LANE_CONNECTOR"))
    for n, lane, layer in graph:
        tokens.append(lane_id[lane.key]), layers.append(layer), rings.append(lane.ring)
    tokens.append(intersection_id), layers.append("INTERSECTION"), rings.append(box)
    for c in connectors:
        tokens.append(element_id[c[0]]), layers.append("ROADBLOCK_CONNECTOR"), rings.append(conn_rings[c[0]])
    local = Polygons.from_exteriors([to_road(r, True) for r in rings])
    polygons = Polygons(placement.points(local.vertices), local.ring_offsets, local.polygon_offsets)

    index = {lane.key: k for k, (_, lane, _) in enumerate(graph)}
    successors = []
    for name, src, dst, pairs, _ in connectors:
        for a, b in pairs:
            key = f"{name}:{a}"
            successors.append((index[f"{src}:{a}"], index[key]))
            successors.append((index[key], index[f"{dst}:{b}"]))
    lengths = np.array([lane.baseline.shape[0] for _, lane, _ in graph])
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    xy = placement.points(to_road(np.concatenate([lane.baseline for _, lane, _ in graph]), False))
    heading = polyline_headings(xy, offsets)
    limit = layout.speed_limit_mps
    lanes = LaneGraph(
        lane_ids=str_array(lane_id[lane.key] for _, lane, _ in graph),
        kinds=str_array(layer for *_, layer in graph),
        roadblock_ids=str_array(element_id[n] for n, _, _ in graph),
        speed_limit_mps=np.full(len(graph), limit, dtype=np.float64),
        baseline_vertices=np.concatenate([xy, heading[:, None]], axis=1),
        baseline_offsets=offsets,
        successors=np.array(successors, dtype=np.int64).reshape(-1, 2),
        has_traffic_light=np.zeros(len(graph), dtype=bool),
        roadblock_table_ids=str_array(element_id[n] for n in names),
        roadblock_kinds=str_array(["ROADBLOCK"] * len(blocks) + ["ROADBLOCK_CONNECTOR"] * len(connectors)),
    )
    forward = ["ego_in", "ego_straight", "ego_out"]
    table = np.array(
        [[index[f"{n}:{i}"] for i in range(nf)] for n in forward], dtype=np.int64
    )
    road_map = RoadMap(
        MapPolygons(str_array(tokens), str_array(layers), polygons),
        lanes,
        str_array(element_id[n] for n in forward),
        table,
    )
    lit = [(lane_id[lane.key], axis, name) for name, _, _, _, axis in connectors for lane in conn_lanes[name]]
    return JunctionMap(
        road_map,
        str_array(k for k, _, _ in lit),
        np.array([a for _, a, _ in lit], dtype=np.int64),
        np.array([name.endswith("_left") for _, _, name in lit], dtype=bool),
        index,
        element_id,
    )


def _densify_ring(ring: FloatArray, spacing_m: float) -> FloatArray:
    """``ring [n, 2]`` with points inserted along every edge (about ``spacing_m`` apart), so that it bends with a
    curved road; the original vertices are kept exactly."""
    closed = np.concatenate([ring, ring[:1]])
    parts = []
    for a, b in zip(closed[:-1], closed[1:]):
        n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing_m)))
        frac = np.arange(n)[:, None] / n
        part = a + (b - a) * frac
        part[0] = a
        parts.append(part)
    return np.concatenate(parts)


def junction_route(junction_map: JunctionMap, layout: RoadLayout, junction: Junction, lane_index: int) -> Route:
    """The ego's route through the junction: roadblocks in, connector, out; all their lanes; the centerline of the
    ego lane, its connector lane and the exit lane (joint points duplicated, as NavSim metric caches)."""
    if junction.ego_turn == "straight":
        chain = [("ego_in", lane_index), ("ego_straight", lane_index), ("ego_out", lane_index)]
    elif junction.ego_turn == "left":
        chain = [("ego_in", 0), ("ego_left", 0), ("top_out", 0)]
    else:
        chain = [("ego_in", lane_index), ("ego_right", lane_index), ("bot_out", junction.num_down_lanes - 1)]
    lanes, ids = junction_map.road_map.lanes, junction_map.element_ids
    blocks = [ids[name] for name, _ in chain]
    on_route = np.isin(lanes.roadblock_ids, blocks)
    order = np.argsort(
        np.array([blocks.index(b) if b in blocks else len(blocks) for b in lanes.roadblock_ids.tolist()]),
        kind="stable",
    )
    lane_order = order[on_route[order]]
    centerline = np.concatenate([lanes.baseline(junction_map.lane_index[f"{n}:{k}"]) for n, k in chain])
    return Route(roadblock_ids=str_array(blocks), lane_ids=lanes.lane_ids[lane_order], centerline=centerline)


def _span_rect(points: FloatArray, baseline: FloatArray) -> FloatArray:
    """The rectangle aligned with ``baseline``'s direction spanning ``points`` (axis-aligned straight connectors)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]], dtype=np.float64)


#: Signal patterns of the ego road's axis; the cross axis gets the complementary phases.
SIGNAL_PATTERNS: tuple[str, ...] = ("green", "red", "green_to_red", "yellow_to_red", "red_to_green", "all_red")


def signal_phases(
    pattern: str, frame_times_s: FloatArray, draws: tuple[float, float, float], config: JunctionConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Status codes ``[T] int8`` of the ego axis and of the cross axis for ``pattern`` at world times
    ``frame_times_s [T]``; ``draws`` (uniforms in [0, 1)) place the yellow onset, its length and the change to green."""
    t = frame_times_s
    green, yellow, red = int(TrafficLightStatus.GREEN), int(TrafficLightStatus.YELLOW), int(TrafficLightStatus.RED)
    ego = np.full(t.shape, green, dtype=np.int8)
    cross = np.full(t.shape, red, dtype=np.int8)
    all_red = config.all_red_s
    if pattern == "red":
        ego[:] = red
        cross[:] = green
    elif pattern in ("green_to_red", "yellow_to_red"):
        start = 0.0 if pattern == "yellow_to_red" else _lerp(config.yellow_at_s, draws[0])
        end = start + _lerp(config.yellow_s, draws[1])
        ego[(t >= start) & (t < end)] = yellow
        ego[t >= end] = red
        cross[t >= end + all_red] = green
    elif pattern == "red_to_green":
        change = _lerp(config.change_at_s, draws[2]) + all_red
        ego[t < change] = red
        cross[:] = red
        cross[t < change - all_red - config.yellow_s[0]] = green
        cross[(t >= change - all_red - config.yellow_s[0]) & (t < change - all_red)] = yellow
    elif pattern == "all_red":
        ego[:] = red
        cross[:] = red
    return ego, cross


def _lerp(bounds: tuple[float, float], u: float) -> float:
    """``low + u (high - low)``."""
    return bounds[0] + u * (bounds[1] - bounds[0])
