"""NavSim's route correction and route dictionaries on a ``LaneMap``.

Sources: ``pdm_planner/utils/route_utils.py`` (``get_current_roadblock_candidates``, ``route_roadblock_correction``,
``remove_route_loops``) and ``abstract_pdm_planner.py`` (``_load_route_dicts``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.graph_search import bfs_roadblocks
from eval.pdm.closed.lane_map import LaneMap, box_intersects
from eval.pdm.frames import normalize_angle
from eval.pdm.inputs import FloatArray, InputError, IntArray


@dataclass(frozen=True)
class RouteBlocks:
    """The planner's route: ``blocks: [R]`` roadblock indices (deduplicated, in order) and ``lanes: [L]`` their
    interior lanes in order (``_route_roadblock_dict`` / ``_route_lane_dict``)."""

    blocks: IntArray
    lanes: IntArray


def load_route(lane_map: LaneMap, block_ids: list[str]) -> RouteBlocks:
    """``_load_route_dicts``: ids -> blocks (first occurrence kept) and their interior lanes; unknown ids raise."""
    blocks: list[int] = []
    for block_id in dict.fromkeys(block_ids):
        b = lane_map.block_index(block_id)
        if b is None:
            raise InputError("route.roadblock_ids", f"roadblock {block_id!r} is not in the map", lane_map.token)
        if b not in blocks:
            blocks.append(b)
    lanes: list[int] = []
    for b in blocks:
        for lane in lane_map.block_lanes[b]:
            if int(lane) not in lanes:
                lanes.append(int(lane))
    return RouteBlocks(np.array(blocks, dtype=np.int64), np.array(lanes, dtype=np.int64))


def roadblock_candidates(
    lane_map: LaneMap, rear_axle: FloatArray, route_blocks: IntArray, config: ClosedConfig
) -> tuple[int, list[int]]:
    """``get_current_roadblock_candidates`` at ``rear_axle: [3]`` -> (chosen block, candidate blocks)."""
    blocks = box_intersects(lane_map.block_polygons, rear_axle, config.roadblock_search_radius_m).tolist()
    if not blocks:
        for kind in ("ROADBLOCK", "ROADBLOCK_CONNECTOR"):
            sel = np.flatnonzero(lane_map.block_kinds == kind)
            if sel.size:
                d = shapely.distance(lane_map.block_polygons[sel], shapely.points(rear_axle[:2]))
                d = np.where(np.isnan(d), np.inf, d)
                if np.isfinite(d).any():
                    blocks.append(int(sel[np.argmin(d)]))
    on_route = set(route_blocks.tolist())
    on_route_cands: list[int] = []
    on_route_err: list[float] = []
    cands: list[int] = []
    cand_err: list[float] = []
    block_err: list[float] = []
    for b in blocks:
        best_disp = np.inf
        for lane in lane_map.block_lanes[b]:
            base = lane_map.baseline(int(lane))
            dist = ((base[:, :2] - rear_axle[None, :2]) ** 2.0).sum(axis=-1) ** 0.5
            k = int(np.argmin(dist))
            heading_err = abs(float(normalize_angle(base[k, 2] - rear_axle[2])))
            disp = float(dist[k])
            best_disp = min(best_disp, disp)
            if heading_err < config.roadblock_heading_error_rad and disp < config.roadblock_displacement_error_m:
                if b in on_route:
                    on_route_cands.append(b)
                    on_route_err.append(disp)
                else:
                    cands.append(b)
                    cand_err.append(disp)
        block_err.append(best_disp)
    if on_route_cands:
        return on_route_cands[int(np.argmin(on_route_err))], on_route_cands
    if cands:
        return cands[int(np.argmin(cand_err))], cands
    if not blocks:
        raise InputError("lanes.roadblock_table_ids", "the map has no roadblock", lane_map.token)
    return blocks[int(np.argmin(block_err))], blocks


def remove_route_loops(lane_map: LaneMap, route: list[int], area_m2: float) -> list[int]:
    """``remove_route_loops``: cut the route at the first connector overlapping an earlier one by > area_m2."""
    seen: list[int] = []
    for idx, b in enumerate(route):
        if lane_map.block_kinds[b] != "ROADBLOCK_CONNECTOR":
            continue
        if not seen:
            seen.append(b)
            continue
        poly = lane_map.block_polygons[b]
        earlier = lane_map.block_polygons[seen]
        near = shapely.intersects(shapely.envelope(earlier), shapely.envelope(poly))
        if near.any() and (shapely.area(shapely.intersection(earlier[near], poly)) > area_m2).any():
            return route[:idx]
        seen.append(b)
    return route


def correct_route(lane_map: LaneMap, rear_axle: FloatArray, route: RouteBlocks, config: ClosedConfig) -> list[str]:
    """``route_roadblock_correction`` -> corrected roadblock ids (prepend missing blocks, link gaps, cut loops)."""
    blocks = route.blocks.tolist()
    start, start_cands = roadblock_candidates(lane_map, rear_axle, route.blocks, config)
    # Fix 1: ego starts off-route.
    if start not in blocks and blocks:
        back = bfs_roadblocks(blocks[0], lane_map.block_incoming, start_cands, config.search_depth_backward, False)
        if back.found:
            blocks[:0] = list(back.path[:-1])
        else:
            fwd = bfs_roadblocks(start, lane_map.block_outgoing, blocks[:3], config.search_depth_forward, True)
            if fwd.found:
                end_idx = blocks.index(fwd.path[-1])
                blocks = list(fwd.path) + blocks[end_idx + 1 :]
    # Fix 2: link consecutive blocks that are not connected.
    inserts: list[tuple[int, list[int]]] = []
    for i in range(len(blocks) - 1):
        if blocks[i] in lane_map.block_incoming[blocks[i + 1]].tolist():
            continue
        link = bfs_roadblocks(blocks[i], lane_map.block_outgoing, [blocks[i + 1]], config.search_depth_forward, True)
        if link.found and len(link.path) >= 3:
            inserts.append((i, list(link.path[1:-1])))
    offset = 1
    for i, path in inserts:
        blocks[i + offset : i + offset] = path
        offset += len(path)
    # Fix 3: cut loops through overlapping connectors.
    blocks = remove_route_loops(lane_map, blocks, config.route_loop_area_m2)
    return [str(lane_map.block_ids[b]) for b in blocks]
