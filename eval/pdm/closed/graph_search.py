"""NavSim's two graph searches, on index arrays: roadblock BFS (route correction) and lane Dijkstra (centreline).

Sources: ``pdm_planner/utils/graph_search/bfs_roadblock.py`` (``BreadthFirstSearchRoadBlock``) and
``utils/graph_search/dijkstra.py`` (``Dijkstra``). Both keep NavSim's quirks: the BFS has no visited set and
tracks depth with a ``None`` marker; Dijkstra tests the goal when a lane is popped, breaks cost ties towards the
earliest queued lane, and without success returns the path to the cheapest lane at the deepest expanded depth.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from eval.pdm.inputs import FloatArray, IntArray


@dataclass(frozen=True)
class SearchResult:
    """A path of node indices (start first for forward searches) and whether the target was reached."""

    path: tuple[int, ...]
    found: bool


def bfs_roadblocks(
    start: int, neighbours: Sequence[IntArray], targets: Sequence[int], max_depth: int, forward: bool = True
) -> SearchResult:
    """``BreadthFirstSearchRoadBlock.search`` from block ``start`` over ``neighbours`` (outgoing when forward,
    incoming when backward) to any of ``targets`` within ``max_depth`` levels.

    The path runs start -> found when ``forward``, found -> start otherwise (NavSim reverses forward paths only).
    Without success it ends at the last node queued, as NavSim's.
    """
    target_set = {int(t) for t in targets}
    queue: deque[int | None] = deque([start, None])
    parent: dict[tuple[int, int], int | None] = {(start, 1): None}
    end, end_depth, depth, found = start, 1, 1, False
    while queue:
        current = queue.popleft()
        if depth > max_depth:
            break
        if current is None:
            depth += 1
            queue.append(None)
            if queue[0] is None:
                break
            continue
        if current in target_set and depth <= max_depth:
            end, end_depth, found = current, depth, True
            break
        for nxt in neighbours[current]:
            nxt = int(nxt)
            queue.append(nxt)
            parent[(nxt, depth + 1)] = current
            end, end_depth = nxt, depth + 1
    path = [end]
    node, d = end, end_depth
    while parent[(node, d)] is not None:
        node = parent[(node, d)]  # type: ignore[assignment]
        path.append(node)
        d -= 1
    if forward:
        path.reverse()
    return SearchResult(tuple(path), found)


def dijkstra_lanes(
    start: int,
    outgoing: Sequence[IntArray],
    edge_cost_m: FloatArray,
    candidates: np.ndarray,
    lane_block: IntArray,
    target_block: int,
) -> SearchResult:
    """NavSim ``Dijkstra.search``: lanes from ``start`` over ``outgoing`` restricted to ``candidates: [N] bool``,
    cost = successor baseline length (start cost 1), goal = a lane of ``target_block``. Path start -> end."""
    queue, dist, depth_q = [start], [1.0], [1]
    parent: dict[int, int | None] = {start: None}
    expanded: list[int] = []
    expanded_set: set[int] = set()
    expanded_dist: list[float] = []
    expanded_depth: list[int] = []
    end, found = start, False
    while queue:
        best = min(range(len(dist)), key=lambda k: (dist[k], k))
        current, cost, depth = queue[best], dist[best], depth_q[best]
        del queue[best], dist[best], depth_q[best]
        if int(lane_block[current]) == target_block:
            end, found = current, True
            break
        expanded.append(current)
        expanded_set.add(current)
        expanded_dist.append(cost)
        expanded_depth.append(depth)
        for nxt in outgoing[current]:
            nxt = int(nxt)
            if not candidates[nxt]:
                continue
            alt = cost + float(edge_cost_m[nxt])
            if nxt not in expanded_set and nxt not in queue:
                parent[nxt] = current
                queue.append(nxt)
                dist.append(alt)
                depth_q.append(depth + 1)
            elif nxt in queue:
                k = queue.index(nxt)
                if alt < dist[k]:
                    parent[nxt] = current
                    dist[k] = alt
                    depth_q[k] = depth + 1
    if not found:
        deepest = max(expanded_depth)
        at_depth = [k for k, d in enumerate(expanded_depth) if d == deepest]
        k_best = min(at_depth, key=lambda k: (expanded_dist[k], at_depth.index(k)))
        end = expanded[k_best]
    path = [end]
    while parent[path[-1]] is not None:
        path.append(parent[path[-1]])  # type: ignore[arg-type]
    path.reverse()
    return SearchResult(tuple(path), found)
