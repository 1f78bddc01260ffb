"""PDM-Closed's forecast (NavSim ``PDMObjectManager`` / ``PDMObservation``) on hand-built objects.

``add_object``: dxy = |v| (cos psi, sin psi) with psi the box heading, flipped by pi when the velocity points
backwards (|heading - atan2(vy, vx)| >= pi / 2); static objects do not move. Occupancy maps at t = 0, 0.2, ... 5 s;
0.1 s step i reads map floor(i / 2). Objects beyond 100 m (centre distance) are dropped.
"""

import dataclasses

import numpy as np
import shapely

from eval.pdm.closed.config import ClosedConfig
from eval.pdm.closed.observation import build_observation, build_observations, forecast_velocity
from eval.pdm.inputs import AgentTracks, str_array
from eval.pdm.testing import random_scene_inputs


def test_forecast_moves_along_the_box_heading_with_the_speed():
    # heading 0, v = (3, 4): |v| = 5, angle 0.927 < pi/2 -> dxy = (5, 0), not (3, 4).
    dxy = forecast_velocity(np.array([0.0]), np.array([[3.0, 4.0]]))
    np.testing.assert_allclose(dxy, [[5.0, 0.0]], atol=1e-12)


def test_forecast_flips_for_backward_velocity():
    # heading pi/2, v = (0, -2): reversing -> psi = -pi/2 -> dxy = (0, -2).
    dxy = forecast_velocity(np.array([np.pi / 2]), np.array([[0.0, -2.0]]))
    np.testing.assert_allclose(dxy, [[0.0, -2.0]], atol=1e-12)


def _scene_with(objects):
    inputs = random_scene_inputs(np.random.default_rng(0))
    t = inputs.agents.time_us
    states = np.zeros((len(objects), t.shape[0], 8))
    for a, (_, x, y, h, vx, vy) in enumerate(objects):
        states[a, :, :5] = [x, y, h, vx, vy]
        states[a, :, 5:] = [4.0, 2.0, 1.5]
    agents = AgentTracks(str_array(f"obj{a}" for a in range(len(objects))), str_array(o[0] for o in objects), t,
                         states, np.ones((len(objects), t.shape[0]), dtype=bool))
    return dataclasses.replace(inputs, agents=agents)


def _ego_frame():
    """The ego of ``_scene_with``'s scene: its initial state, heading, unit heading vector and box centre."""
    ego = _scene_with([]).initial_state
    heading = ego[2]
    c = np.array([np.cos(heading), np.sin(heading)])
    return ego, heading, c, ego[:2] + 1.461 * c


def test_observation_orders_static_then_vehicles_nearest_first_and_drops_far_objects():
    _, heading, c, center = _ego_frame()
    objects = [
        ("VEHICLE", *(center + 40 * c), heading, *(5 * c)),
        ("VEHICLE", *(center + 20 * c), heading, 0.0, 0.0),
        ("TRAFFIC_CONE", *(center + 30 * c), 0.0, 0.0, 0.0),
        ("VEHICLE", *(center + 150 * c), heading, 0.0, 0.0),  # beyond 100 m
    ]
    obs = build_observation(_scene_with(objects), np.zeros(0, dtype="<U1"), np.zeros(0, dtype=object), ClosedConfig())
    assert obs.tokens.tolist() == ["obj2", "obj1", "obj0"]
    assert obs.map_index(3) == 1 and obs.map_index(50) == 25 and obs.polygons.shape == (26, 3)
    # obj0 moves 5 m/s along its heading: map 1 (t = 0.2 s) shifts its box by 1 m.
    shift = np.asarray(obs.polygons[1, 2].centroid.coords[0]) - np.asarray(obs.polygons[0, 2].centroid.coords[0])
    np.testing.assert_allclose(shift, 1.0 * c, atol=1e-9)
    # The cone and the stopped vehicle do not move: one polygon serves every map; obj0 gets one per map.
    assert all(obs.polygons[m, 0] is obs.polygons[0, 0] for m in range(26))
    assert all(obs.polygons[m, 1] is obs.polygons[0, 1] for m in range(26))
    assert len({id(p) for p in obs.polygons[:, 2]}) == 26
    # The stored centroids are GEOS's, bit for bit.
    assert np.array_equal(obs.centroids, shapely.get_coordinates(shapely.centroid(obs.polygons)).reshape(26, 3, 2))
    assert not obs.collided.any()


def test_object_overlapping_the_ego_is_collided():
    scene = _scene_with([])
    ego = scene.initial_state
    objects = [("VEHICLE", ego[0], ego[1], ego[2], 0.0, 0.0)]
    obs = build_observation(_scene_with(objects), np.zeros(0, dtype="<U1"), np.zeros(0, dtype=object), ClosedConfig())
    assert obs.collided_tokens.tolist() == ["obj0"]


def test_observations_built_together_equal_scene_by_scene():
    ego, heading, c, center = _ego_frame()
    first = _scene_with([("VEHICLE", *(center + 40 * c), heading, *(5 * c)), ("TRAFFIC_CONE", *(center + 9 * c), 0.0,
                                                                              0.0, 0.0)])
    empty = _scene_with([])
    overlapping = _scene_with([("VEHICLE", ego[0], ego[1], ego[2], 1.0, 0.0)])
    small = dataclasses.replace(first, vehicle=dataclasses.replace(first.vehicle, width_m=1.2, front_length_m=2.0))
    none = (np.zeros(0, dtype="<U1"), np.zeros(0, dtype=object))
    scenes = [(first, *none), (empty, *none), (overlapping, *none), (small, *none)]
    together = build_observations(scenes, ClosedConfig())
    for got, (inputs, ids, polys) in zip(together, scenes):
        want = build_observation(inputs, ids, polys, ClosedConfig())
        for name in ("agent_rows", "tokens", "is_dynamic", "is_agent_class", "corners0", "dxy", "speed_mps",
                     "headings", "centroids", "collided", "map_times_s"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert got.polygons.shape == want.polygons.shape
        assert shapely.equals_exact(got.polygons, want.polygons, 0.0).all()
    assert together[2].collided_tokens.tolist() == ["obj0"] and not together[0].collided.any()
    assert build_observations([], ClosedConfig()) == []


def test_corridor_pairs_test_constant_columns_once_and_equal_every_map():
    # Standing and static objects and red lights have the same polygon in every map: tested once, their hits are
    # repeated per map. The pair set must be the one of querying every map's polygons.
    from eval.pdm.closed.proposals import _corridor_pairs

    _, heading, c, center = _ego_frame()
    normal = np.array([-c[1], c[0]])
    objects = [
        ("VEHICLE", *(center + 20 * c), heading, *(6 * c)),  # moves along the corridor
        ("VEHICLE", *(center + 15 * c + 8 * normal), heading - np.pi / 2, *(-3 * normal)),  # moves into it
        ("VEHICLE", *(center + 30 * c), heading, 0.0, 0.0),  # standing in it
        ("TRAFFIC_CONE", *(center + 10 * c + 1.0 * normal), 0.0, 0.0, 0.0),  # static at its edge
        ("VEHICLE", *(center + 25 * c + 9 * normal), heading, 0.0, 0.0),  # standing beside it
    ]
    red = shapely.buffer(shapely.points(*(center + 45 * c)), 2.0)
    obs = build_observation(_scene_with(objects), str_array(["connector"]), np.array([red], dtype=object),
                            ClosedConfig())
    line = shapely.linestrings([center - 5 * c, center + 60 * c])
    corridors = [shapely.buffer(line, 1.1, cap_style="square"),
                 shapely.buffer(shapely.offset_curve(line, 3.0), 1.1, cap_style="square")]
    got = _corridor_pairs(obs, corridors, 10)
    tree = shapely.STRtree(obs.polygons.reshape(-1), node_capacity=10)
    want = np.asarray(tree.query(np.asarray(corridors, dtype=object), predicate="intersects"))
    assert {tuple(p) for p in got.T.tolist()} == {tuple(p) for p in want.T.tolist()}
    assert got.shape == want.shape
    num_cols = obs.polygons.shape[1]
    met = {obs.tokens[k] for k in (got[1] % num_cols).tolist()}
    assert met == {"obj0", "obj1", "obj2", "obj3", "red_light_connector"}  # obj4 stands beside, never in
    first_map_of_obj1 = (got[1][got[1] % num_cols == obs.tokens.tolist().index("obj1")] // num_cols).min()
    assert first_map_of_obj1 > 0  # it reaches the corridors only after a few maps
