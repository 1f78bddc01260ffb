"""The road network of a synthetic scene: layout sampling, map polygons in ``PDMDrivableMap`` order, the lane graph
and the ego route.

Layout (local frame): the reference line is the road's centre divider; forward lanes lie to its right (``d < 0``,
lane index 0 innermost), oncoming lanes to its left (``d > 0``) in separate off-route roadblocks. The road is split
along ``s`` into roadblocks joined by roadblock connectors (one lane connector per lane, never lane -> lane), each
connector zone covered by an INTERSECTION polygon across the whole road, as nuPlan's pass-through intersections.
Curbs are the outer roadblock edges (``d = right_edge_m`` and ``d = left_edge_m``); nothing lies beyond them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dreamerad_data.synthetic.config import RoadConfig
from dreamerad_data.synthetic.geometry import (
    Placement,
    ReferenceLine,
    curvature_at,
    lane_length,
    polyline_headings,
    reference_line,
    road_point_pairs,
    road_points,
    s_at_lane_length,
)
from eval.pdm.inputs import FloatArray, IntArray, LaneGraph, MapPolygons, Polygons, Route, str_array


@dataclass(frozen=True)
class RoadLayout:
    """One road in the local frame. ``block_bounds_s_m: [NB, 2]`` roadblock s-ranges in forward order (the gaps
    between them are the connector zones); ``speed_limit_mps`` NaN when missing; ``curve_radius_m`` NaN if straight."""

    kind: str
    line: ReferenceLine
    lane_width_m: float
    num_forward_lanes: int
    num_oncoming_lanes: int
    block_bounds_s_m: FloatArray
    speed_limit_mps: float
    curve_radius_m: float
    #: Non-drivable gap between the forward and the oncoming roadblocks [m].
    median_m: float = 0.0

    @property
    def connector_bounds_s_m(self) -> FloatArray:
        """[NB-1, 2] s-ranges of the connector zones."""
        return np.stack([self.block_bounds_s_m[:-1, 1], self.block_bounds_s_m[1:, 0]], axis=-1)

    @property
    def right_edge_m(self) -> float:
        """Offset of the forward curb [m] (negative)."""
        return -self.num_forward_lanes * self.lane_width_m

    @property
    def left_edge_m(self) -> float:
        """Offset of the far curb [m] (0 without oncoming lanes)."""
        if not self.num_oncoming_lanes:
            return 0.0
        return self.median_m + self.num_oncoming_lanes * self.lane_width_m

    def forward_lane_offset_m(self, lane_index: int) -> float:
        """Centre offset of forward lane ``lane_index`` (0 = innermost) [m]."""
        return -(lane_index + 0.5) * self.lane_width_m

    def oncoming_lane_offset_m(self, lane_index: int) -> float:
        """Centre offset of oncoming lane ``lane_index`` (0 = innermost) [m]."""
        return self.median_m + (lane_index + 0.5) * self.lane_width_m

    def lane_curvature_1pm(self, s: FloatArray, d: float) -> FloatArray:
        """Curvature of the parallel at offset ``d`` at ``s [...]`` -> [...] [1/m] (``k / (1 - k d)``)."""
        k = curvature_at(self.line, s)
        return k / (1.0 - k * d)


def sample_road_layout(rng: np.random.Generator, config: RoadConfig, kind: str) -> RoadLayout:
    """Draw lane counts, width, length, roadblock splits and (for ``curve``) an arc with straight lead-in/out."""
    width = float(rng.uniform(*config.lane_width_m))
    num_forward = int(rng.integers(config.forward_lanes[0], config.forward_lanes[1] + 1))
    num_oncoming = int(rng.integers(config.oncoming_lanes[0], config.oncoming_lanes[1] + 1))
    length = float(rng.uniform(*config.length_m))
    if kind == "straight":
        line, radius = reference_line([length], [0.0]), math.nan
    elif kind == "curve":
        direction = 1.0 if rng.random() < 0.5 else -1.0
        inner_extent = (num_oncoming if direction > 0 else num_forward) * width
        radius = float(
            rng.uniform(
                max(config.curve_radius_m[0], inner_extent + config.min_edge_radius_m),
                config.curve_radius_m[1],
            )
        )
        lead_in = float(rng.uniform(*config.curve_lead_in_m))
        arc = min(float(rng.uniform(*config.curve_angle_rad)) * radius, length - lead_in)
        line = reference_line([lead_in, arc, length - lead_in - arc], [0.0, direction / radius, 0.0])
    elif kind == "s_curve":
        direction = 1.0 if rng.random() < 0.5 else -1.0
        inner_extent = max(num_oncoming, num_forward) * width
        radius = float(
            rng.uniform(
                max(config.s_curve_radius_m[0], inner_extent + config.min_edge_radius_m),
                config.s_curve_radius_m[1],
            )
        )
        lead_in = float(rng.uniform(*config.curve_lead_in_m))
        arc = min(float(rng.uniform(*config.s_curve_angle_rad)) * radius, (length - lead_in) / 2.0)
        line = reference_line(
            [lead_in, arc, arc, length - lead_in - 2.0 * arc], [0.0, direction / radius, -direction / radius, 0.0]
        )
    else:
        raise ValueError(f"unknown road kind {kind!r}")
    num_blocks = int(rng.integers(config.roadblocks[0], config.roadblocks[1] + 1))
    connectors = rng.uniform(*config.connector_length_m, size=num_blocks - 1)
    free = length - connectors.sum() - num_blocks * config.min_roadblock_length_m
    shares = rng.dirichlet(np.ones(num_blocks)) * free + config.min_roadblock_length_m
    block_start = np.concatenate([[0.0], np.cumsum(shares[:-1] + connectors)])
    bounds = np.stack([block_start, block_start + shares], axis=-1)
    bounds[-1, 1] = length
    missing = rng.random() < config.road_speed_limit_missing_probability
    limit = (
        math.nan
        if missing
        else float(config.speed_limits_mps[int(rng.integers(len(config.speed_limits_mps)))])
    )
    median_draw, median_width = rng.random(), float(rng.uniform(*config.median_m))
    median = median_width if num_oncoming and median_draw < config.median_probability else 0.0
    return RoadLayout(kind, line, width, num_forward, num_oncoming, bounds, limit, radius, median)


@dataclass(frozen=True)
class RoadMap:
    """The road's map objects. ``forward_element_ids: [R] str`` forward roadblocks and connectors in driving order;
    ``forward_lanes: [R, F] int64`` lane-graph index of forward lane ``f`` in element ``r``."""

    map: MapPolygons
    lanes: LaneGraph
    forward_element_ids: np.ndarray
    forward_lanes: IntArray


def unique_ids(rng: np.random.Generator, count: int, id_range: tuple[int, int]) -> list[str]:
    """``count`` distinct decimal ids drawn uniformly from ``[low, high)``, in draw order."""
    draw = count
    while True:
        values = rng.integers(id_range[0], id_range[1], size=draw)
        _, first = np.unique(values, return_index=True)
        if first.shape[0] >= count:
            return [str(v) for v in values[np.sort(first)[:count]]]
        draw *= 2


def _ranges(starts: FloatArray, ends: FloatArray, counts: IntArray) -> tuple[FloatArray, IntArray]:
    """Concatenated ``linspace(starts[k], ends[k], counts[k])`` (counts >= 2, both ends exact) -> (values, first
    index of each range [K])."""
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    which = np.repeat(np.arange(counts.shape[0]), counts)
    frac = (np.arange(which.shape[0]) - first[which]) / (counts[which] - 1)
    values = starts[which] + (ends[which] - starts[which]) * frac
    values[first + counts - 1] = ends
    return values, first


def build_road_map(
    layout: RoadLayout, placement: Placement, rng: np.random.Generator, config: RoadConfig
) -> RoadMap:
    """Map polygons (ROADBLOCK, LANE, LANE_CONNECTOR, INTERSECTION, then ROADBLOCK_CONNECTOR), lane graph, ids.

    Elements ``e = 0 .. 2 NB - 2`` run in increasing s: roadblock 0, connector 0, roadblock 1, ...; forward lanes
    drive them in that order, oncoming lanes in reverse.
    """
    line = layout.line
    nb, nf, no = layout.block_bounds_s_m.shape[0], layout.num_forward_lanes, layout.num_oncoming_lanes
    w = layout.lane_width_m
    num_elements = 2 * nb - 1
    element_bounds = np.empty((num_elements, 2))
    element_bounds[0::2], element_bounds[1::2] = layout.block_bounds_s_m, layout.connector_bounds_s_m
    sides = [("forward", nf)] + ([("oncoming", no)] if no else [])
    driving_order = {"forward": list(range(num_elements)), "oncoming": list(range(num_elements - 1, -1, -1))}

    # Ids, drawn side by side in driving order: element id, then its lane ids; then intersections.
    ids = iter(unique_ids(rng, sum(num_elements * (1 + n) for _, n in sides) + nb - 1, config.map_id_range))
    element_id: dict[tuple[str, int], str] = {}
    lane_id: dict[tuple[str, int, int], str] = {}
    for side, n in sides:
        for e in driving_order[side]:
            element_id[side, e] = next(ids)
            for i in range(n):
                lane_id[side, e, i] = next(ids)
    intersection_ids = [next(ids) for _ in range(nb - 1)]
    limits = {}
    for side, _ in sides:
        for e in driving_order[side]:
            missing = rng.random() < config.element_speed_limit_missing_probability
            limits[side, e] = math.nan if missing else layout.speed_limit_mps

    # 1. Polygon edges of every element and intersection at every lane-edge offset, in one evaluation.
    #    Edge index j + nf is the parallel at d = j * w, j = -nf ... no; shared edges are bit-identical.
    #    Intersections reuse their connector's samples, extended by the margin at both ends.
    margin = config.intersection_margin_m
    if np.any(line.curvature_1pm):
        counts = np.maximum(2, np.ceil(np.diff(element_bounds, axis=1)[:, 0] / config.polygon_spacing_m) + 1)
        counts = counts.astype(np.int64)
    else:
        counts = np.full(num_elements, 2, dtype=np.int64)
    conn_bounds = layout.connector_bounds_s_m
    extra = np.concatenate([conn_bounds[:, :1] - margin, conn_bounds[:, 1:] + margin], axis=1).ravel()
    s_elements, first = _ranges(element_bounds[:, 0], element_bounds[:, 1], counts)
    s = np.concatenate([s_elements, extra])
    # Edge offsets: forward edges k = -nf .. 0 at k w, oncoming edges k = 1 .. no at median + k w, and last the
    # oncoming roadblock's inner edge at the median (index -1; the same as k = 0 without a median).
    median = layout.median_m
    offsets = w * np.arange(-nf, no + 1, dtype=np.float64)
    offsets[nf + 1 :] += median
    edges = road_points(line, s, np.append(offsets, median))

    def ring(e: int, inner: int, outer: int) -> FloatArray:
        sl = slice(first[e], first[e] + counts[e])
        return np.concatenate([edges[inner, sl], edges[outer, sl][::-1]])

    def intersection_ring(j: int) -> FloatArray:
        e, before, after = 2 * j + 1, s_elements.shape[0] + 2 * j, s_elements.shape[0] + 2 * j + 1
        sl = slice(first[e], first[e] + counts[e])
        right = np.concatenate([edges[0, before : before + 1], edges[0, sl], edges[0, after : after + 1]])
        top = nf + no
        left = np.concatenate([edges[top, before : before + 1], edges[top, sl], edges[top, after : after + 1]])
        return np.concatenate([right, left[::-1]])

    def lane_edges(side: str, i: int) -> tuple[int, int]:
        return (nf - i, nf - i - 1) if side == "forward" else (nf + i if i else -1, nf + i + 1)

    def block_edges(side: str) -> tuple[int, int]:
        return (nf, 0) if side == "forward" else (-1, nf + no)

    # 2. Baselines of every lane track over all elements, in one evaluation (~spacing along each parallel).
    track_d = np.array([-(i + 0.5) * w for i in range(nf)] + [median + (j + 0.5) * w for j in range(no)])
    ell_edges = lane_length(
        line, np.concatenate([element_bounds[:, 0], element_bounds[-1:, 1]])[None, :], track_d[:, None]
    )
    track_counts = np.maximum(1, np.ceil(np.abs(np.diff(ell_edges, axis=1)) / config.baseline_spacing_m)) + 1
    track_counts = track_counts.astype(np.int64)
    ell, track_first = _ranges(ell_edges[:, :-1].ravel(), ell_edges[:, 1:].ravel(), track_counts.ravel())
    sample_d = np.repeat(track_d, track_counts.sum(axis=1))
    xy = road_point_pairs(line, s_at_lane_length(line, ell, sample_d), sample_d)
    track_first = track_first.reshape(track_counts.shape)
    track_last = track_first + track_counts - 1
    xy[track_first[:, 1:]] = xy[track_last[:, :-1]]  # consecutive elements share their joint vertex exactly
    xy = placement.points(xy)

    def baseline_index(side: str, e: int, i: int) -> IntArray:
        track = i if side == "forward" else nf + i
        idx = np.arange(track_first[track, e], track_last[track, e] + 1)
        return idx if side == "forward" else idx[::-1]

    # 3. Map polygons in PDMDrivableMap order, lane graph in the same lane order.
    groups = {
        kind: [
            (side, e)
            for side, _ in sides
            for e in driving_order[side]
            if (e % 2 == 0) == (kind == "ROADBLOCK")
        ]
        for kind in ("ROADBLOCK", "ROADBLOCK_CONNECTOR")
    }
    n_lanes = dict(sides)
    tokens, layers, rings = [], [], []
    for side, e in groups["ROADBLOCK"]:
        (
            tokens.append(element_id[side, e]),
            layers.append("ROADBLOCK"),
            rings.append(ring(e, *block_edges(side))),
        )
    graph_lanes = []
    for kind, layer in (("ROADBLOCK", "LANE"), ("ROADBLOCK_CONNECTOR", "LANE_CONNECTOR")):
        for side, e in groups[kind]:
            for i in range(n_lanes[side]):
                (
                    tokens.append(lane_id[side, e, i]),
                    layers.append(layer),
                    rings.append(ring(e, *lane_edges(side, i))),
                )
                graph_lanes.append((side, e, i, layer))
    for j in range(nb - 1):
        tokens.append(intersection_ids[j]), layers.append("INTERSECTION")
        rings.append(intersection_ring(j))
    for side, e in groups["ROADBLOCK_CONNECTOR"]:
        (
            tokens.append(element_id[side, e]),
            layers.append("ROADBLOCK_CONNECTOR"),
            rings.append(ring(e, *block_edges(side))),
        )
    local = Polygons.from_exteriors(rings)
    polygons = Polygons(placement.points(local.vertices), local.ring_offsets, local.polygon_offsets)

    index = {(side, e, i): k for k, (side, e, i, _) in enumerate(graph_lanes)}
    successors = [
        (index[side, order[q], i], index[side, order[q + 1], i])
        for side, n in sides
        for order in [driving_order[side]]
        for q in range(num_elements - 1)
        for i in range(n)
    ]
    gather = np.concatenate([baseline_index(side, e, i) for side, e, i, _ in graph_lanes])
    lengths = np.array([track_counts[i if side == "forward" else nf + i, e] for side, e, i, _ in graph_lanes])
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    baseline_xy = xy[gather]
    heading = polyline_headings(baseline_xy, offsets)
    lanes = LaneGraph(
        lane_ids=str_array(lane_id[side, e, i] for side, e, i, _ in graph_lanes),
        kinds=str_array("LANE" if layer == "LANE" else "LANE_CONNECTOR" for *_, layer in graph_lanes),
        roadblock_ids=str_array(element_id[side, e] for side, e, _, _ in graph_lanes),
        speed_limit_mps=np.array([limits[side, e] for side, e, _, _ in graph_lanes], dtype=np.float64),
        baseline_vertices=np.concatenate([baseline_xy, heading[:, None]], axis=1),
        baseline_offsets=offsets,
        successors=np.array(successors, dtype=np.int64).reshape(-1, 2),
        has_traffic_light=np.zeros(len(graph_lanes), dtype=bool),
        roadblock_table_ids=str_array(
            [element_id[k] for k in groups["ROADBLOCK"] + groups["ROADBLOCK_CONNECTOR"]]
        ),
        roadblock_kinds=str_array(
            ["ROADBLOCK"] * len(groups["ROADBLOCK"])
            + ["ROADBLOCK_CONNECTOR"] * len(groups["ROADBLOCK_CONNECTOR"])
        ),
    )
    table = np.array(
        [[index["forward", e, i] for i in range(nf)] for e in driving_order["forward"]], dtype=np.int64
    )
    return RoadMap(
        MapPolygons(str_array(tokens), str_array(layers), polygons),
        lanes,
        str_array(element_id["forward", e] for e in driving_order["forward"]),
        table,
    )


def route_for_lane(road_map: RoadMap, lane_index: int) -> Route:
    """On-route roadblocks = all forward elements; lanes = all their lanes; centerline = forward lane ``lane_index``'s
    baselines concatenated (joint points duplicated, as in NavSim metric caches)."""
    lanes = road_map.lanes
    centerline = np.concatenate([lanes.baseline(int(i)) for i in road_map.forward_lanes[:, lane_index]])
    return Route(
        roadblock_ids=road_map.forward_element_ids.copy(),
        lane_ids=lanes.lane_ids[road_map.forward_lanes.reshape(-1)],
        centerline=centerline,
    )


def sample_carpark(rng: np.random.Generator, layout: RoadLayout, config: RoadConfig) -> FloatArray | None:
    """Maybe a car park beside the forward curb (straight roads): touching the curb, or behind a non-drivable curb
    strip with a driveway across it -> local ring [n, 2], or None. Fixed number of draws."""
    u, gap_u, a_u, len_u, depth_u, drive_u = rng.random(6)
    if layout.kind != "straight" or u >= config.carpark_probability:
        return None
    e = layout.right_edge_m
    gap = 0.0 if gap_u < config.carpark_touching_probability else config.carpark_gap_m[0] + gap_u * (
        config.carpark_gap_m[1] - config.carpark_gap_m[0]
    )
    a = config.carpark_start_s_m[0] + a_u * (config.carpark_start_s_m[1] - config.carpark_start_s_m[0])
    b = a + config.carpark_length_m[0] + len_u * (config.carpark_length_m[1] - config.carpark_length_m[0])
    depth = config.carpark_depth_m[0] + depth_u * (config.carpark_depth_m[1] - config.carpark_depth_m[0])
    far, near = e - gap - depth, e - gap
    if gap == 0.0:
        sd = [(a, far), (b, far), (b, near), (a, near)]
    else:
        width = config.driveway_width_m
        c = a + drive_u * (b - a - width)
        sd = [(a, far), (b, far), (b, near), (c + width, near), (c + width, e), (c, e), (c, near), (a, near)]
    pts = np.asarray(sd, dtype=np.float64)
    return road_point_pairs(layout.line, pts[:, 0], pts[:, 1])


def add_carpark(
    road_map: RoadMap, ring: FloatArray, placement: Placement, rng: np.random.Generator, config: RoadConfig
) -> RoadMap:
    """``road_map`` with a CARPARK_AREA (local ``ring``) after the INTERSECTIONs, before the roadblock connectors."""
    m = road_map.map
    taken = set(m.tokens.tolist())
    token = next(t for t in iter(lambda: str(int(rng.integers(*config.map_id_range))), None) if t not in taken)
    at = int(np.flatnonzero(m.layers == "ROADBLOCK_CONNECTOR")[0]) if np.any(m.layers == "ROADBLOCK_CONNECTOR") else m.tokens.shape[0]
    rings = [m.polygons.exterior(k) for k in range(m.tokens.shape[0])]
    rings.insert(at, placement.points(ring))
    tokens = m.tokens.tolist()
    tokens.insert(at, token)
    layers = m.layers.tolist()
    layers.insert(at, "CARPARK_AREA")
    return RoadMap(
        MapPolygons(str_array(tokens), str_array(layers), Polygons.from_exteriors(rings)),
        road_map.lanes,
        road_map.forward_element_ids,
        road_map.forward_lanes,
    )
