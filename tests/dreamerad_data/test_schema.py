"""Scene <-> Arrow <-> Parquet round trips, schema declaration and version checks."""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dreamerad_data.scene import Provenance, Scene, SceneIdentity
from dreamerad_data.schema import SCENE_SCHEMA, SCENE_SCHEMA_VERSION, SchemaError, scenes_to_table, table_to_scenes
from eval.pdm.inputs import InputError
from scene_factory import assert_same, random_scene


def _parquet_round_trip(table: pa.Table) -> pa.Table:
    sink = io.BytesIO()
    pq.write_table(table, sink, compression="zstd")
    return pq.read_table(io.BytesIO(sink.getvalue()))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    agents=st.integers(0, 6),
    polygons=st.integers(0, 8),
    lanes=st.integers(0, 5),
    lights=st.integers(0, 3),
    holes=st.booleans(),
    previous=st.booleans(),
)
def test_scene_round_trips_losslessly_through_parquet(seed, agents, polygons, lanes, lights, holes, previous):
    rng = np.random.default_rng(seed)
    scenes = [
        random_scene(rng, agents=agents, polygons=polygons, lanes=lanes, lights=lights, with_holes=holes, previous=previous),
        random_scene(rng, agents=(agents + 2) % 5, polygons=polygons, lanes=lanes, lights=0),
    ]
    back = table_to_scenes(_parquet_round_trip(scenes_to_table(scenes)))
    assert len(back) == len(scenes)
    for a, b in zip(scenes, back):
        assert_same(a, b)
        b.validate()


def test_global_coordinates_keep_float64_precision():
    scene = random_scene(np.random.default_rng(3))
    x = scene.inputs.initial.states[0, 0]
    assert x > 6e5
    back = table_to_scenes(_parquet_round_trip(scenes_to_table([scene])))[0]
    # a float32 detour would move a UTM x by up to 0.03 m; bit equality proves float64 end to end
    assert back.inputs.initial.states[0, 0] == x
    assert back.inputs.initial.states.dtype == np.float64


def test_every_golden_record_round_trips_through_scene_and_parquet(golden_dev_path):
    from eval.pdm.golden import iter_records, record_to_inputs

    scenes = []
    for record in iter_records(golden_dev_path):
        inputs = record_to_inputs(record)
        identity = SceneIdentity(inputs.token, "golden", inputs.time_us, "dev", record["category"])
        scenes.append(Scene(identity, inputs, Provenance("golden", "eval.pdm.golden")))
    assert len(scenes) == 160
    back = table_to_scenes(_parquet_round_trip(scenes_to_table(scenes)))
    for a, b in zip(scenes, back):
        assert_same(a, b)


def test_schema_is_declared_once_with_its_version():
    assert SCENE_SCHEMA.metadata[b"schema_version"] == str(SCENE_SCHEMA_VERSION).encode()
    table = scenes_to_table([random_scene(np.random.default_rng(0))])
    assert table.schema.equals(SCENE_SCHEMA, check_metadata=True)


def test_schema_version_mismatch_is_refused_naming_the_source():
    table = scenes_to_table([random_scene(np.random.default_rng(0))])
    old = table.replace_schema_metadata({b"schema_version": b"0"})
    with pytest.raises(SchemaError, match=r"part-7\.parquet: scene schema version 0"):
        table_to_scenes(old, "part-7.parquet")


def test_missing_column_is_named():
    table = scenes_to_table([random_scene(np.random.default_rng(0))]).drop_columns(["agent_valid"])
    with pytest.raises(SchemaError, match="missing column 'agent_valid'"):
        table_to_scenes(table, "x.parquet")


def test_validate_names_token_and_field():
    import dataclasses

    scene = random_scene(np.random.default_rng(5))
    states = scene.inputs.initial.states.copy()
    states[0, 2] = np.nan
    bad = dataclasses.replace(scene, inputs=dataclasses.replace(scene.inputs, initial=dataclasses.replace(scene.inputs.initial, states=states)))
    with pytest.raises(InputError, match=rf"scene {scene.token}: initial.states: non-finite value at index \(0, 2\)"):
        bad.validate()
    layers = scene.inputs.map.layers.copy()
    layers[0] = "ROAD"
    bad_map = dataclasses.replace(scene.inputs.map, layers=layers)
    with pytest.raises(InputError, match=rf"scene {scene.token}: map.layers: unknown nuPlan SemanticMapLayer 'ROAD'"):
        dataclasses.replace(scene, inputs=dataclasses.replace(scene.inputs, map=bad_map)).validate()
    with pytest.raises(InputError, match="identity.split"):
        dataclasses.replace(scene, identity=dataclasses.replace(scene.identity, split="training")).validate()


def test_red_light_lanes_of_the_uncorrected_route_round_trip_and_none_stays_none():
    import dataclasses

    rng = np.random.default_rng(3)
    plain = random_scene(rng, lanes=3)
    route = dataclasses.replace(plain.inputs.route, red_light_lane_ids=np.array(["lane_a", "lane_b"]))
    with_lanes = dataclasses.replace(plain, inputs=dataclasses.replace(plain.inputs, route=route))
    back = table_to_scenes(_parquet_round_trip(scenes_to_table([plain, with_lanes])))
    assert back[0].inputs.route.red_light_lane_ids is None
    assert list(back[1].inputs.route.red_light_lane_ids) == ["lane_a", "lane_b"]
    assert_same(back[1], with_lanes)
