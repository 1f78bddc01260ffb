"""Hand-built and random scenes for tests (numpy RNG driven, so hypothesis can pick seeds and sizes)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from eval.pdm.inputs import (
    AGENT_STATE_SIZE,
    STATE_SIZE,
    TRACKED_OBJECT_TYPES,
    AgentTracks,
    EgoStates,
    LaneGraph,
    MapPolygons,
    Polygons,
    Route,
    SceneInputs,
    TrafficLights,
    VehicleParameters,
    str_array,
)

_LAYERS = ("ROADBLOCK", "LANE", "LANE_CONNECTOR", "INTERSECTION", "CARPARK_AREA", "ROADBLOCK_CONNECTOR", "CROSSWALK")


def _ids(rng: np.random.Generator, n: int, prefix: str = "") -> np.ndarray:
    return str_array(f"{prefix}{rng.integers(0, 2**62):016x}{i}" for i in range(n))


def random_scene(
    rng: np.random.Generator,
    *,
    agents: int = 3,
    polygons: int = 4,
    lanes: int = 3,
    lights: int = 1,
    with_holes: bool = True,
    previous: bool = True,
) -> Scene:
    """A structurally valid scene with random values at UTM-like coordinates (not a plausible road)."""
    t0 = int(1_620_000_000_000_000 + rng.integers(0, 10**12))
    token = f"{rng.integers(0, 2**62):016x}"
    base = np.array([664000.0, 3997000.0]) + rng.uniform(-3000, 3000, 2)

    def states(n: int) -> np.ndarray:
        out = rng.normal(size=(n, STATE_SIZE))
        out[:, :2] += base
        return out

    rings, layers = [], []
    for m in range(polygons):
        ring = base + rng.uniform(-50, 50, size=(int(rng.integers(3, 9)), 2))
        rings.append([ring] + ([base + rng.uniform(-5, 5, size=(3, 2))] if with_holes and m % 2 else []))
        layers.append(_LAYERS[m % len(_LAYERS)])
    vertices = [r for poly in rings for r in poly]
    ring_lengths = [len(r) for r in vertices]
    polys = Polygons(
        vertices=np.concatenate(vertices) if vertices else np.zeros((0, 2)),
        ring_offsets=np.concatenate([[0], np.cumsum(ring_lengths)]).astype(np.int64),
        polygon_offsets=np.concatenate([[0], np.cumsum([len(p) for p in rings])]).astype(np.int64),
    )
    lane_ids = _ids(rng, lanes, "lane")
    roadblocks = _ids(rng, max(1, lanes // 2), "rb")
    baseline_lengths = rng.integers(2, 6, size=lanes)
    times = t0 + 100_000 * np.arange(41, dtype=np.int64)
    agent_valid = rng.random((agents, 41)) > 0.2
    agent_states = np.where(agent_valid[..., None], np.abs(rng.normal(size=(agents, 41, AGENT_STATE_SIZE))) + 0.5, 0.0)
    past_times = t0 + np.array([-1_500_000, -1_000_000, -500_000], dtype=np.int64)
    past_valid = rng.random((agents, 3)) > 0.5
    inputs = SceneInputs(
        token=token,
        initial=EgoStates(np.array([t0], dtype=np.int64), states(1)),
        past=EgoStates(t0 + np.array([-1_500_000, -1_000_000, -500_000, 0], dtype=np.int64), states(4)),
        human_future=rng.normal(size=(8, 3)),
        reference=EgoStates(t0 + 500_000 * np.arange(9, dtype=np.int64), states(9)),
        reference_kind="human",
        map=MapPolygons(_ids(rng, polygons, "poly"), str_array(layers), polys),
        lanes=LaneGraph(
            lane_ids=lane_ids,
            kinds=str_array("LANE" if i % 2 == 0 else "LANE_CONNECTOR" for i in range(lanes)),
            roadblock_ids=str_array(roadblocks[i % len(roadblocks)] for i in range(lanes)),
            speed_limit_mps=np.where(rng.random(lanes) > 0.3, rng.uniform(5, 30, lanes), np.nan),
            baseline_vertices=rng.normal(size=(int(baseline_lengths.sum()), 3)) + np.r_[base, 0.0],
            baseline_offsets=np.concatenate([[0], np.cumsum(baseline_lengths)]).astype(np.int64),
            successors=np.stack([np.arange(lanes - 1), np.arange(1, lanes)], axis=1).astype(np.int64).reshape(-1, 2),
            has_traffic_light=rng.random(lanes) > 0.5,
            roadblock_table_ids=roadblocks,
            roadblock_kinds=str_array("ROADBLOCK" if i % 2 == 0 else "ROADBLOCK_CONNECTOR" for i in range(len(roadblocks))),
        ),
        route=Route(roadblocks[:1], lane_ids[:2], rng.normal(size=(5, 3)) + np.r_[base, 0.0]),
        agents=AgentTracks(
            _ids(rng, agents, "ag"),
            str_array(TRACKED_OBJECT_TYPES[i % 7] for i in range(agents)),
            times,
            agent_states,
            agent_valid,
        ),
        past_agents=AgentTracks(
            _ids(rng, agents, "pa"),
            str_array(TRACKED_OBJECT_TYPES[i % 7] for i in range(agents)),
            past_times,
            np.where(past_valid[..., None], np.abs(rng.normal(size=(agents, 3, AGENT_STATE_SIZE))) + 0.5, 0.0),
            past_valid,
        ),
        traffic_lights=TrafficLights(
            lane_ids[:lights], times, rng.integers(0, 4, size=(min(lights, lanes), 41)).astype(np.int8)
        ),
        vehicle=VehicleParameters(),
    )
    identity = SceneIdentity(
        token=token,
        log_name="2021.05.18.12.12.34_veh-22_00444_00706",
        timestamp_us=t0,
        split="train",
        kind="random",
        previous_token=f"{rng.integers(0, 2**62):016x}" if previous else None,
        stage=2 if previous else None,
        parent_token="parent" if previous else None,
    )
    provenance = Provenance("test", "tests.scene_factory", seed=int(rng.integers(0, 2**31)), tags=("a", "b"), description="ünïcode ok")
    scene = Scene(identity, inputs, provenance)
    scene.validate()
    return scene


def assert_same(a: Any, b: Any, path: str = "scene") -> None:
    """Deep equality of dataclasses of arrays: same dtype kind, shape and values (NaN == NaN)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), path
        assert a.dtype.kind == b.dtype.kind, (path, a.dtype, b.dtype)
        assert a.shape == b.shape, (path, a.shape, b.shape)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path
    else:
        assert a == b, (path, a, b)
