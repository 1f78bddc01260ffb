"""A nuPlan map's lanes and lane connectors as the scorer's ``LaneGraph`` (the structure PDM-Closed reads)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dreamerad_data.maps.nuplan_map import NuPlanMap
from eval.pdm.inputs import LaneGraph, str_array


def lane_graph(nuplan_map: NuPlanMap, lane_ids: Sequence[str] | None = None) -> LaneGraph:
    """Lanes, then lane connectors, in table order (all, or those in ``lane_ids``).

    Baselines, speed limits, traffic-light flags and successor edges (lane -> leaving connector -> entered
    lane) inside the set; the roadblock table lists the owners (roadblocks, then roadblock connectors).
    """
    lanes, connectors = nuplan_map.lanes, nuplan_map.lane_connectors
    wanted = None if lane_ids is None else {str(i) for i in lane_ids}
    unknown = sorted((wanted or set()) - set(lanes.ids.tolist()) - set(connectors.ids.tolist()))
    if unknown:
        raise ValueError(f"map {nuplan_map.location}: no lane or lane connector with id {unknown[0]!r}")
    lane_rows = np.flatnonzero([wanted is None or i in wanted for i in lanes.ids.tolist()]).astype(np.int64)
    conn_rows = np.flatnonzero([wanted is None or i in wanted for i in connectors.ids.tolist()]).astype(
        np.int64
    )
    ids = np.concatenate([lanes.ids[lane_rows], connectors.ids[conn_rows]]).astype(np.str_)
    position = {k: i for i, k in enumerate(ids.tolist())}
    n_lanes = lane_rows.shape[0]
    edges = []
    for k, row in enumerate(conn_rows.tolist()):
        before = position.get(str(connectors.incoming_lane_ids[row]))
        after = position.get(str(connectors.outgoing_lane_ids[row]))
        if before is not None:
            edges.append((before, n_lanes + k))
        if after is not None:
            edges.append((n_lanes + k, after))
    successors = np.array(edges, dtype=np.int64).reshape(-1, 2)
    if successors.size:
        successors = successors[np.lexsort((successors[:, 1], successors[:, 0]))]
    paths = [nuplan_map.baseline_path(i) for i in ids.tolist()]
    owners = np.concatenate(
        [lanes.roadblock_ids[lane_rows], connectors.roadblock_connector_ids[conn_rows]]
    ).astype(np.str_)
    blocks = nuplan_map.roadblocks.ids[np.isin(nuplan_map.roadblocks.ids, owners)]
    block_connectors = nuplan_map.roadblock_connectors.ids[
        np.isin(nuplan_map.roadblock_connectors.ids, owners)
    ]
    return LaneGraph(
        lane_ids=ids,
        kinds=str_array(["LANE"] * n_lanes + ["LANE_CONNECTOR"] * conn_rows.shape[0]),
        roadblock_ids=owners,
        speed_limit_mps=np.concatenate(
            [lanes.speed_limit_mps[lane_rows], connectors.speed_limit_mps[conn_rows]]
        ).astype(np.float64),
        baseline_vertices=np.concatenate([np.zeros((0, 3)), *paths]).astype(np.float64),
        baseline_offsets=np.concatenate([[0], np.cumsum([p.shape[0] for p in paths])]).astype(np.int64),
        successors=successors,
        has_traffic_light=np.concatenate(
            [np.zeros(n_lanes, dtype=bool), connectors.has_traffic_lights[conn_rows]]
        ),
        roadblock_table_ids=np.concatenate([blocks, block_connectors]).astype(np.str_),
        roadblock_kinds=str_array(
            ["ROADBLOCK"] * blocks.shape[0] + ["ROADBLOCK_CONNECTOR"] * block_connectors.shape[0]
        ),
    )
