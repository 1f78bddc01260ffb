"""Shard writer/reader: manifests, atomic shards, corrupt-file errors, resume without loss or duplication."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from shard_files import manifest_json, write_manifest_json

from dreamerad_data.schema import SCENE_SCHEMA_VERSION
from dreamerad_data.scene_shards import find_scene, open_scene_shards, read_scenes, scene_writer
from dreamerad_data.shards import ShardError, prepare_output_directory, sha256_file
from scene_factory import assert_same, random_scene


def _scenes(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return [random_scene(rng, agents=int(rng.integers(0, 4))) for _ in range(n)]


def _write(directory, scenes, shard_size=3, resume=False, config=None, overwrite=False):
    with scene_writer(directory, config or {"test": 1}, shard_size, resume=resume, overwrite=overwrite) as writer:
        for scene in scenes[writer.rows_done :]:
            writer.write(scene)
    return writer


def test_writer_rolls_shards_and_manifest_records_everything(tmp_path):
    scenes = _scenes(7)
    _write(tmp_path / "s", scenes)
    manifest = manifest_json(tmp_path / "s")
    assert [s["rows"] for s in manifest["shards"]] == [3, 3, 1]
    assert manifest["total_rows"] == 7 and manifest["complete"] is True
    assert manifest["schema_version"] == SCENE_SCHEMA_VERSION and manifest["kind"] == "scenes"
    assert manifest["config"] == {"test": 1}
    assert set(manifest["library_versions"]) >= {"numpy", "shapely", "pyarrow", "scipy"}
    assert manifest["toolkit_version"]
    for entry in manifest["shards"]:
        assert sha256_file(tmp_path / "s" / entry["file"]) == entry["sha256"]
        assert pq.ParquetFile(tmp_path / "s" / entry["file"]).metadata.row_group(0).column(0).compression == "ZSTD"
    back = list(read_scenes(tmp_path / "s"))
    assert [s.token for s in back] == [s.token for s in scenes]
    for a, b in zip(scenes, back):
        assert_same(a, b)
    assert_same(find_scene(tmp_path / "s", scenes[4].token), scenes[4])
    with pytest.raises(ShardError, match="no scene with token 'nope'"):
        find_scene(tmp_path / "s", "nope")


def test_interrupted_write_leaves_only_complete_shards_and_resume_completes_exactly(tmp_path):
    scenes = _scenes(10, seed=1)
    out = tmp_path / "s"
    with pytest.raises(RuntimeError):
        with scene_writer(out, {"test": 1}, 4) as writer:
            for i, scene in enumerate(scenes):
                if i == 6:
                    raise RuntimeError("killed")
                writer.write(scene)
    manifest = manifest_json(out)
    assert manifest["complete"] is False and manifest["total_rows"] == 4  # the half-filled shard never landed
    (out / "part-00001.parquet.tmp").write_bytes(b"half a shard")  # what a kill during a write leaves
    with pytest.raises(ShardError, match="incomplete"):
        open_scene_shards(out)
    writer = _write(out, scenes, shard_size=4, resume=True)
    assert writer.rows_done == 10
    tokens = [s.token for s in read_scenes(out)]
    assert tokens == [s.token for s in scenes]
    assert not list(out.glob("*.tmp"))


def test_resume_with_a_different_config_is_refused(tmp_path):
    _write(tmp_path / "s", _scenes(2))
    with pytest.raises(ShardError, match="different configuration"):
        _write(tmp_path / "s", _scenes(2), resume=True, config={"test": 2})


def test_existing_output_directory_is_refused_without_flags(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(2))
    with pytest.raises(ShardError, match="exists and is not empty"):
        prepare_output_directory(out, kind="scenes", resume=False, overwrite=False)
    with pytest.raises(ShardError, match="exists and is not empty"):
        _write(out, _scenes(1))
    _write(out, _scenes(1), overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["_manifest.parquet", "part-00000.parquet"]
    assert len(list(read_scenes(out))) == 1


def test_truncated_shard_is_named(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(4))
    shard = out / "part-00001.parquet"
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 2])
    with pytest.raises(ShardError, match=r"part-00001\.parquet: sha256 differs"):
        list(read_scenes(out))


def test_corrupt_shard_with_matching_manifest_hash_is_named(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(4))
    shard = out / "part-00000.parquet"
    shard.write_bytes(b"PAR1 this is not parquet PAR1")
    manifest = manifest_json(out)
    manifest["shards"][0]["sha256"] = sha256_file(shard)
    write_manifest_json(out, manifest)
    with pytest.raises(ShardError, match=r"part-00000\.parquet: not a readable Parquet file"):
        list(read_scenes(out))


def test_manifest_disagreeing_with_files_is_named(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(4))
    manifest = manifest_json(out)
    manifest["shards"][0]["rows"] = 2
    manifest["total_rows"] = 3
    write_manifest_json(out, manifest)
    with pytest.raises(ShardError, match=r"part-00000\.parquet: 3 rows, the manifest says 2"):
        list(read_scenes(out))
    manifest["shards"][0]["rows"] = 3
    manifest["total_rows"] = 4
    write_manifest_json(out, manifest)
    (out / "part-00001.parquet").unlink()
    with pytest.raises(ShardError, match="listed in the manifest but missing"):
        list(read_scenes(out))


def test_schema_version_mismatch_in_manifest_is_named(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(1))
    manifest = manifest_json(out)
    manifest["schema_version"] = 99
    write_manifest_json(out, manifest)
    with pytest.raises(ShardError, match=f"_manifest.parquet: schema version 99, this toolkit reads version {SCENE_SCHEMA_VERSION}"):
        list(read_scenes(out))


def test_malformed_manifest_is_named(tmp_path):
    out = tmp_path / "s"
    _write(out, _scenes(1))
    (out / "_manifest.parquet").write_bytes(b"{not parquet")
    with pytest.raises(ShardError, match="_manifest.parquet: unreadable manifest"):
        list(read_scenes(out))
    with pytest.raises(ShardError, match="manifest not found"):
        list(read_scenes(tmp_path))
