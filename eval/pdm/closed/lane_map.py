"""The nuPlan map-API surface PDM-Closed touches, as index arrays over one ``SceneInputs``.

Lanes follow ``inputs.lanes`` order (lane ``i``); roadblocks follow ``inputs.lanes.roadblock_table_ids`` (block
``b``), the record order nuPlan's layers have. Edges keep nuPlan's order: a lane's outgoing connectors and a
block's incoming / outgoing connectors in table order; a connector's successor is its entry lane / to-block.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely

from eval.pdm.closed.path import polyline_lengths
from eval.pdm.inputs import FloatArray, InputError, IntArray, SceneInputs, StrArray

ObjectArray = np.ndarray


@dataclass(frozen=True)
class LaneMap:
    """Lanes ``[N]`` and roadblocks ``[B]`` of one scene with their polygons, baselines and graph edges.

    ``lane_outgoing[i]`` / ``block_outgoing[b]`` / ``block_incoming[b]``: index arrays; ``block_lanes[b]`` interior
    lanes in order; ``lane_block: [N]`` owning block; ``lane_length_m: [N]`` baseline length (Dijkstra's edge cost).
    ``area_tokens`` / ``area_layers`` / ``area_polygons``: INTERSECTION and CARPARK_AREA polygons in map order;
    ``*_map_rows``: the rows of ``inputs.map`` holding each polygon (-1 where the map has none).
    """

    token: str
    lane_ids: StrArray
    lane_kinds: StrArray
    lane_block: IntArray
    lane_speed_limit_mps: FloatArray
    lane_polygons: ObjectArray
    lane_length_m: FloatArray
    lane_outgoing: tuple[IntArray, ...]
    baseline_vertices: FloatArray
    baseline_offsets: IntArray
    block_ids: StrArray
    block_kinds: StrArray
    block_polygons: ObjectArray
    block_lanes: tuple[IntArray, ...]
    block_outgoing: tuple[IntArray, ...]
    block_incoming: tuple[IntArray, ...]
    lane_map_rows: IntArray
    block_map_rows: IntArray
    area_map_rows: IntArray
    area_tokens: StrArray
    area_layers: StrArray
    area_polygons: ObjectArray

    def baseline(self, lane: int) -> FloatArray:
        """Baseline of ``lane``: [n, 3] (x, y, heading)."""
        return self.baseline_vertices[self.baseline_offsets[lane] : self.baseline_offsets[lane + 1]]

    def lane_polygon(self, lane: int, use: str) -> object:
        """Polygon of ``lane``; InputError naming the lane and ``use`` when the map has none."""
        poly = self.lane_polygons[lane]
        if poly is None:
            raise InputError("map.tokens", f"no polygon for lane {self.lane_ids[lane]!r} ({use})", self.token)
        return poly

    @cached_property
    def _block_positions(self) -> dict[str, int]:
        """Roadblock / connector id -> its first index (built on first use)."""
        positions: dict[str, int] = {}
        for k, block_id in enumerate(self.block_ids.tolist()):
            positions.setdefault(block_id, k)
        return positions

    def block_index(self, block_id: str) -> int | None:
        """Index of a roadblock / connector id, None when the map has none (nuPlan ``get_map_object`` -> None)."""
        return self._block_positions.get(str(block_id))


def _rows_by_layer(inputs: SceneInputs, layer: str, ids: StrArray) -> IntArray:
    """Rows of ``inputs.map`` holding the ``layer`` polygon of each of ``ids`` -> [len(ids)], -1 where the map has
    none (e.g. a prepared scene keeps only the drivable map within the radius)."""
    rows = np.flatnonzero(inputs.map.layers == layer)
    lookup = {str(t): int(r) for t, r in zip(inputs.map.tokens[rows].tolist(), rows)}
    return np.array([lookup.get(i, -1) for i in ids.tolist()], dtype=np.int64)


def _take(polygons: ObjectArray, rows: IntArray) -> ObjectArray:
    """``polygons[rows]`` with None for row -1."""
    out = np.full(rows.shape[0], None, dtype=object)
    out[rows >= 0] = polygons[rows[rows >= 0]]
    return out


def _groups(keys: IntArray, values: IntArray, count: int) -> tuple[IntArray, ...]:
    """``values`` split by ``keys`` (sorted ascending) -> ``count`` arrays, the ``k``-th = ``values[keys == k]``."""
    values = values.astype(np.int64)
    cuts = [0, *np.searchsorted(keys, np.arange(1, count)).tolist(), values.shape[0]]
    return tuple(values[a:b] for a, b in zip(cuts[:-1], cuts[1:]))


def build_lane_map(inputs: SceneInputs) -> LaneMap:
    """Index the lane graph, roadblock table and map polygons of ``inputs`` (InputError when parts are missing)."""
    lanes = inputs.lanes
    token = inputs.token
    if lanes.lane_ids.shape[0] == 0:
        raise InputError("lanes.lane_ids", "PDM-Closed needs a lane graph; this scene has none", token)
    n = lanes.lane_ids.shape[0]
    block_ids = lanes.roadblock_table_ids
    block_pos = {str(b): k for k, b in enumerate(block_ids.tolist())}
    lane_block = np.array([block_pos[str(r)] for r in lanes.roadblock_ids.tolist()], dtype=np.int64)
    all_polys = inputs.map.polygons.to_shapely()
    lane_rows = np.full(n, -1, dtype=np.int64)
    for kind in ("LANE", "LANE_CONNECTOR"):
        sel = np.flatnonzero(lanes.kinds == kind)
        lane_rows[sel] = _rows_by_layer(inputs, kind, lanes.lane_ids[sel])
    block_rows = np.full(block_ids.shape[0], -1, dtype=np.int64)
    for kind in ("ROADBLOCK", "ROADBLOCK_CONNECTOR"):
        sel = np.flatnonzero(lanes.roadblock_kinds == kind)
        block_rows[sel] = _rows_by_layer(inputs, kind, block_ids[sel])
    lane_polygons, block_polygons = _take(all_polys, lane_rows), _take(all_polys, block_rows)
    succ = lanes.successors
    order = np.lexsort((succ[:, 1], succ[:, 0])) if succ.size else np.zeros(0, dtype=np.int64)
    succ = succ[order]
    lane_outgoing = _groups(succ[:, 0], succ[:, 1], n)
    # Block edges from the lane edges (nuPlan: connectors whose from / to block is this one, in table order).
    nb = block_ids.shape[0]
    edge_keys = np.unique(lane_block[succ[:, 0]] * nb + lane_block[succ[:, 1]])  # (from, to) rows, sorted
    block_edges = np.stack([edge_keys // nb, edge_keys % nb], axis=1).astype(np.int64)
    block_edges = block_edges[block_edges[:, 0] != block_edges[:, 1]]
    block_outgoing = _groups(block_edges[:, 0], block_edges[:, 1], nb)  # unique rows: sorted by (from, to)
    by_target = np.lexsort((block_edges[:, 0], block_edges[:, 1]))
    block_incoming = _groups(block_edges[by_target, 1], block_edges[by_target, 0], nb)
    by_block = np.argsort(lane_block, kind="stable")
    block_lanes = _groups(lane_block[by_block], by_block, nb)
    lengths = polyline_lengths(lanes.baseline_vertices[:, :2], lanes.baseline_offsets)
    area_mask = (inputs.map.layers == "INTERSECTION") | (inputs.map.layers == "CARPARK_AREA")
    return LaneMap(
        token=token,
        lane_ids=lanes.lane_ids,
        lane_kinds=lanes.kinds,
        lane_block=lane_block,
        lane_speed_limit_mps=lanes.speed_limit_mps,
        lane_polygons=lane_polygons,
        lane_length_m=lengths,
        lane_outgoing=lane_outgoing,
        baseline_vertices=lanes.baseline_vertices,
        baseline_offsets=lanes.baseline_offsets,
        block_ids=block_ids,
        block_kinds=lanes.roadblock_kinds,
        block_polygons=block_polygons,
        block_lanes=block_lanes,
        block_outgoing=block_outgoing,
        block_incoming=block_incoming,
        lane_map_rows=lane_rows,
        block_map_rows=block_rows,
        area_map_rows=np.flatnonzero(area_mask),
        area_tokens=inputs.map.tokens[area_mask],
        area_layers=inputs.map.layers[area_mask],
        area_polygons=all_polys[area_mask] if area_mask.any() else np.zeros(0, dtype=object),
    )


def box_intersects(polygons: ObjectArray, point: FloatArray, half_size_m: float) -> IntArray:
    """Indices of ``polygons`` meeting the axis-aligned square ``point -/+ half_size_m`` (nuPlan
    ``get_proximal_map_objects``), in input order; missing (None) polygons never meet it."""
    if polygons.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    x, y = float(point[0]), float(point[1])
    square = shapely.box(x - half_size_m, y - half_size_m, x + half_size_m, y + half_size_m)
    return np.flatnonzero(shapely.intersects(polygons, square))
