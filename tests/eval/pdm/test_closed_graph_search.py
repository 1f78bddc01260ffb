"""Graph searches of PDM-Closed (NavSim ``BreadthFirstSearchRoadBlock`` and ``Dijkstra``) on tiny hand-built graphs."""

import numpy as np

from eval.pdm.closed.graph_search import bfs_roadblocks, dijkstra_lanes


def _arrays(lists):
    return tuple(np.array(x, dtype=np.int64) for x in lists)


def test_forward_bfs_finds_the_shortest_block_chain_start_first():
    # 0 -> 1 -> 2 and 0 -> 3 -> 4 -> 2: BFS reaches 2 at depth 3 through 1 first.
    outgoing = _arrays([[1, 3], [2], [], [4], [2]])
    result = bfs_roadblocks(0, outgoing, [2], max_depth=30, forward=True)
    assert result.found and result.path == (0, 1, 2)


def test_backward_bfs_returns_found_block_first():
    # Incoming edges of 0 -> 1 -> 2: searching backwards from 2 for 0 gives (0, 1, 2) found-first (not reversed).
    incoming = _arrays([[], [0], [1]])
    result = bfs_roadblocks(2, incoming, [0], max_depth=15, forward=False)
    assert result.found and result.path == (0, 1, 2)


def test_bfs_beyond_max_depth_fails():
    # 0 -> 1 -> 2 -> 3: block 3 is at depth 4, so max_depth 3 cannot reach it.
    outgoing = _arrays([[1], [2], [3], []])
    assert not bfs_roadblocks(0, outgoing, [3], max_depth=3).found
    assert bfs_roadblocks(0, outgoing, [3], max_depth=4).found


def test_dijkstra_prefers_the_cheaper_successor():
    # Lanes 0 -> 1 (10 m) -> 3 and 0 -> 2 (2 m) -> 3; lane 3 lies in target block 9.
    # Costs: start 1; via 1: 1 + 10 = 11, via 2: 1 + 2 = 3, so lane 3 is queued first from lane 2 (3 + 5 = 8)
    # and the path is 0, 2, 3.
    outgoing = _arrays([[1, 2], [3], [3], []])
    cost = np.array([4.0, 10.0, 2.0, 5.0])
    blocks = np.array([0, 1, 2, 9])
    result = dijkstra_lanes(0, outgoing, cost, np.ones(4, dtype=bool), blocks, target_block=9)
    assert result.found and result.path == (0, 2, 3)


def test_dijkstra_skips_lanes_off_the_route():
    outgoing = _arrays([[1, 2], [3], [3], []])
    cost = np.array([4.0, 10.0, 2.0, 5.0])
    candidates = np.array([True, True, False, True])
    result = dijkstra_lanes(0, outgoing, cost, candidates, np.array([0, 1, 2, 9]), target_block=9)
    assert result.path == (0, 1, 3)


def test_dijkstra_without_target_returns_the_cheapest_deepest_lane():
    # 0 -> 1 (3 m) -> 3 (1 m) and 0 -> 2 (1 m) -> 4 (1 m); no lane in block 9.
    # Depth-3 lanes: 3 with cost 1 + 3 + 1 = 5, 4 with 1 + 1 + 1 = 3 -> path 0, 2, 4, found = False.
    outgoing = _arrays([[1, 2], [3], [4], [], []])
    cost = np.array([1.0, 3.0, 1.0, 1.0, 1.0])
    result = dijkstra_lanes(0, outgoing, cost, np.ones(5, dtype=bool), np.arange(5), target_block=9)
    assert not result.found and result.path == (0, 2, 4)


def test_dijkstra_start_lane_in_target_block_is_the_whole_path():
    result = dijkstra_lanes(0, _arrays([[1], []]), np.ones(2), np.ones(2, dtype=bool), np.array([9, 9]), 9)
    assert result.found and result.path == (0,)


def test_lane_lengths_equal_geos_linestring_lengths():
    # Dijkstra's edge costs: each baseline's length as GEOS sums it (segment by segment, in order), bit for bit,
    # at map-scale coordinates; baselines with fewer than two vertices have length 0.
    import shapely

    from eval.pdm.closed.path import polyline_lengths

    rng = np.random.default_rng(5)
    counts = rng.integers(0, 40, 300)
    counts[:3] = [0, 1, 2]
    offsets = np.concatenate([[0], np.cumsum(counts)])
    vertices = np.cumsum(rng.normal(0, 3.0, (offsets[-1], 2)), axis=0) + np.array([664_123.4, 3_997_456.7])
    vertices[10] = vertices[9]  # a repeated vertex (zero-length segment)
    got = polyline_lengths(vertices, offsets)
    want = [shapely.length(shapely.linestrings(vertices[a:b])) if b - a > 1 else 0.0
            for a, b in zip(offsets[:-1], offsets[1:])]
    np.testing.assert_array_equal(got, np.array(want))
    assert polyline_lengths(np.zeros((0, 2)), np.zeros(1, dtype=np.int64)).shape == (0,)
