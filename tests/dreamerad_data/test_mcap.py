"""`dreamerad export mcap` / `import mcap`: every Foxglove message type decoded with the published schemas, the
timeline, the label channel, the lossless scene -> MCAP -> scene round trip (identical scores), clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("foxglove_schemas_protobuf")
pytest.importorskip("mcap_protobuf")

from dreamerad_data.commands.export import export, export_mcap
from dreamerad_data.commands.importers import import_group, import_mcap
from dreamerad_data.commands.scenes import synth
from dreamerad_data.mcap_io import layout
from dreamerad_data.mcap_io.reader import McapLayoutError
from dreamerad_data.scene_shards import read_scenes, scene_writer
from dreamerad_data.shards import ShardError
from eval.pdm import score
from eval.pdm.frames import ego_to_global


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "scenes"
    synth(2, 11, "train", out, shard_size=1, progress=False)
    return out


@pytest.fixture(scope="module")
def scenes(scene_dir):
    return list(read_scenes(scene_dir))


@pytest.fixture(scope="module")
def vocabulary(scenes, tmp_path_factory):
    futures = np.stack([s.inputs.human_future for s in scenes])
    path = tmp_path_factory.mktemp("vocab") / "vocab.npy"
    np.save(path, np.concatenate([futures, futures * np.array([0.6, 0.6, 1.0])]))
    return path


@pytest.fixture(scope="module")
def exported(scene_dir, vocabulary, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "scenes.mcap"
    return export_mcap(scene_dir, out, candidates=str(vocabulary), progress=False)


def _decoded(path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        by_topic: dict[str, list] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            decode = factory.decoder_for(channel.message_encoding, schema)
            decoded = decode(message.data) if decode is not None else None
            by_topic.setdefault(channel.topic, []).append((schema.name if schema else "", message, decoded))
    return by_topic


def test_every_channel_decodes_with_the_published_foxglove_schemas(exported, scenes):
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    topics = _decoded(exported.out)
    want = {layout.TOPIC_MAP: SceneUpdate, layout.TOPIC_AGENTS: SceneUpdate, layout.TOPIC_EGO: SceneUpdate,
            layout.TOPIC_TRAFFIC_LIGHTS: SceneUpdate, layout.TOPIC_CANDIDATES: SceneUpdate,
            layout.TOPIC_TF: FrameTransform, layout.TOPIC_HUMAN: PosesInFrame,
            layout.TOPIC_CANDIDATE_POSES: PosesInFrame}
    for topic, cls in want.items():
        assert topic in topics, topic
        decoded_all = []
        for schema_name, message, from_file_schema in topics[topic]:
            assert schema_name == cls.DESCRIPTOR.full_name
            decoded = cls.FromString(message.data)
            assert decoded.SerializeToString() == from_file_schema.SerializeToString()
            decoded_all.append(decoded)
        topics[topic] = [(name, message, d) for (name, message, _), d in zip(topics[topic], decoded_all)]
    n = len(scenes)
    assert len(topics[layout.TOPIC_TF]) == 41 * n and len(topics[layout.TOPIC_AGENTS]) == 41 * n
    assert len(topics[layout.TOPIC_MAP]) == n and len(topics[layout.TOPIC_CANDIDATE_POSES]) == 4 * n

    first = scenes[0].inputs
    tf = topics[layout.TOPIC_TF][0][2]
    assert (tf.parent_frame_id, tf.child_frame_id) == (layout.FRAME_MAP, layout.FRAME_EGO)
    assert tf.translation.x == pytest.approx(first.initial_state[0]) and tf.translation.y == pytest.approx(
        first.initial_state[1])
    assert 2 * np.arctan2(tf.rotation.z, tf.rotation.w) == pytest.approx(first.initial_state[2])

    map_update = topics[layout.TOPIC_MAP][0][2]
    assert map_update.deletions[0].type == map_update.deletions[0].Type.ALL
    ids = {e.id for e in map_update.entities}
    assert {f"map/{layer}" for layer in set(first.map.layers.tolist())} <= ids and "route" in ids
    fill = next(e for e in map_update.entities if e.id == "drivable_area").triangles[0]
    assert len(fill.points) > 0 and len(fill.points) % 3 == 0
    lane_entity = next(e for e in map_update.entities if e.id == "map/LANE")
    assert len(lane_entity.lines) == int((first.map.layers == "LANE").sum())
    assert lane_entity.lines[0].type == lane_entity.lines[0].Type.LINE_LOOP and lane_entity.frame_id == "map"

    agents = topics[layout.TOPIC_AGENTS][0][2]
    valid = np.flatnonzero(first.agents.valid[:, 0])
    assert len(agents.entities) == valid.size
    cube = agents.entities[0].cubes[0]
    assert cube.size.x == pytest.approx(first.agents.states[valid[0], 0, 5])
    assert cube.pose.position.x == pytest.approx(first.agents.states[valid[0], 0, 0])
    assert {kv.key for kv in agents.entities[0].metadata} == {"type", "speed_mps"}
    for entity in agents.entities:
        speed = float({kv.key: kv.value for kv in entity.metadata}["speed_mps"])
        assert len(entity.arrows) == (speed > 0.3)

    ego = topics[layout.TOPIC_EGO][0][2].entities[0]
    assert ego.frame_id == layout.FRAME_EGO and ego.frame_locked
    assert ego.cubes[0].size.x == pytest.approx(first.vehicle.length_m)

    candidates = topics[layout.TOPIC_CANDIDATES][0][2]
    assert len(candidates.entities) == 4
    meta = {kv.key: kv.value for kv in candidates.entities[0].metadata}
    for key in ("epdms@4s", "nc@4s", "dac@1s", "ep@2s", "fail_frame@4s", "source"):
        assert key in meta
    assert len(candidates.entities[0].lines[0].points) == 9

    human = topics[layout.TOPIC_HUMAN][0][2]
    expected = ego_to_global(first.initial_state[:3], first.human_future)
    assert len(human.poses) == 9 and human.frame_id == layout.FRAME_MAP
    assert human.poses[-1].position.x == pytest.approx(expected[-1, 0])


def test_timeline_steps_by_a_tenth_of_a_second_and_label_curves_have_their_own_channel(exported, scenes):
    topics = _decoded(exported.out)
    times = np.array([m.log_time for _, m, _ in topics[layout.TOPIC_TF]])
    first_scene = times[:41]
    assert (np.diff(first_scene) == layout.FRAME_STEP_NS).all()
    assert times[41] - times[0] == layout.SCENE_SPACING_NS
    assert first_scene[0] == scenes[0].identity.timestamp_us * 1000
    labels = topics[layout.TOPIC_LABELS]
    assert len(labels) == 4 * len(scenes)
    curves = [json.loads(m.data) for _, m, _ in labels[:4]]
    assert [c["horizon_s"] for c in curves] == [1.0, 2.0, 3.0, 4.0]
    assert all(0.0 <= c["best_epdms"] <= 1.0 and c["candidates"] == 4 for c in curves)
    assert labels[3][1].log_time - labels[0][1].log_time == 30 * layout.FRAME_STEP_NS


def test_scene_mcap_scene_round_trip_rescores_identically(exported, scenes, tmp_path):
    from click.testing import CliRunner

    out = tmp_path / "back"
    done = CliRunner().invoke(import_group, ["mcap", "--file", str(exported.out), "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert f"imported {len(scenes)} scenes" in done.output
    back = list(read_scenes(out))
    assert [s.token for s in back] == [s.token for s in scenes]
    for original, returned in zip(scenes, back):
        assert returned.identity == original.identity and returned.provenance == original.provenance
        poses = np.stack([original.inputs.human_future, original.inputs.human_future * 0.5])
        a, b = score(original.inputs, poses), score(returned.inputs, poses)
        for name in ("sub_scores", "score", "simulated_states", "reference_states", "multiplicative_metrics_prod"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_export_command_selects_tokens_and_errors_are_clear(scene_dir, scenes, vocabulary, tmp_path):
    from click.testing import CliRunner

    out = tmp_path / "one.mcap"
    done = CliRunner().invoke(export, ["mcap", "--scenes", str(scene_dir), "--tokens", scenes[1].token,
                                       "--out", str(out)])
    assert done.exit_code == 0, done.output
    assert "exported 1 scenes" in done.output
    assert [s.token for s in _import_tokens(out, tmp_path / "b")] == [scenes[1].token]
    with pytest.raises(ShardError, match="no scene with token 'nope'"):
        export_mcap(scene_dir, tmp_path / "x.mcap", tokens=("nope",), progress=False)
    with pytest.raises(ValueError, match="--out"):
        export_mcap(scene_dir, tmp_path / "x.bag", progress=False)
    with pytest.raises(ValueError, match="--labels needs --candidates"):
        export_mcap(scene_dir, tmp_path / "x.mcap", labels=tmp_path / "nolabels", progress=False)
    with pytest.raises(ValueError, match="--labels .*no such directory"):
        export_mcap(scene_dir, tmp_path / "x.mcap", labels=tmp_path / "nolabels", candidates=str(vocabulary),
                    progress=False)
    assert not (tmp_path / "x.mcap").exists()
    empty = tmp_path / "empty"
    with scene_writer(empty, {"generator": "test"}, 2):
        pass
    with pytest.raises(ValueError, match="empty"):
        export_mcap(empty, tmp_path / "x.mcap", progress=False)


def _import_tokens(path, out):
    import_mcap(path, out, progress=False)
    return list(read_scenes(out))


def test_import_refuses_files_without_the_scene_channel(tmp_path):
    from mcap.writer import Writer

    bare = tmp_path / "bare.mcap"
    with open(bare, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        channel = writer.register_channel(topic="/other", message_encoding="json", schema_id=0)
        writer.add_message(channel_id=channel, log_time=0, publish_time=0, data=b"{}")
        writer.finish()
    with pytest.raises(McapLayoutError, match="no scene messages"):
        import_mcap(bare, tmp_path / "a", progress=False)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(McapLayoutError, match="not a readable MCAP"):
        import_mcap(junk, tmp_path / "b", progress=False)
    with pytest.raises(McapLayoutError, match="no such file"):
        import_mcap(tmp_path / "missing.mcap", tmp_path / "c", progress=False)
