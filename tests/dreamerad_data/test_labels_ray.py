"""``--backend ray``: the same shard tasks on Ray, the same shards, each written by its worker to an fsspec URL."""

from __future__ import annotations


import fsspec
import numpy as np
import pytest

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.shards import ShardError, read_manifest, sha256_file
from shard_files import json_of_manifest_bytes
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, training_futures

ray = pytest.importorskip("ray")

CONFIG = LabelConfig(filter=FilterConfig(k=6))


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, object_store_memory=int(2e8), include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_workers_write_the_same_shards_to_an_fsspec_url(ray_session, tmp_path):
    synth(24, 5, "train", tmp_path / "train", shard_size=12, progress=False)
    synth(6, 5, "train", tmp_path / "scenes", shard_size=3, progress=False)
    vocabulary = build_vocabulary(training_futures(tmp_path / "train"), KMeansConfig(k=6, seed=0))
    local = run_labels(tmp_path / "scenes", vocabulary, tmp_path / "local", config=CONFIG, workers=0, shard_size=2)
    # fsspec's "local://" protocol: the URL code path (workers upload, the driver moves and lists), on a file
    # system every Ray worker process reaches
    url = f"local://{tmp_path}/remote"
    remote = run_labels(tmp_path / "scenes", vocabulary, url, config=CONFIG, backend="ray", workers=2, shard_size=2)
    assert remote.scenes_total == local.scenes_total == 6
    fs = fsspec.filesystem("file")
    out = tmp_path / "remote"
    manifest = json_of_manifest_bytes(fs.cat_file(str(out / "_manifest.parquet")))
    expected = read_manifest(tmp_path / "local")
    assert manifest["complete"] and manifest["config"] == expected.config
    assert [(s["file"], s["sha256"]) for s in manifest["shards"]] == [(s.file, s.sha256) for s in expected.shards]
    assert sorted(p.name for p in out.iterdir()) == ["_manifest.parquet"] + [s.file for s in expected.shards]
    for s in expected.shards:
        assert (out / s.file).read_bytes() == (tmp_path / "local" / s.file).read_bytes()
        assert sha256_file(tmp_path / "local" / s.file) == s.sha256
    # resume of a complete remote run labels nothing and keeps every shard
    again = run_labels(tmp_path / "scenes", vocabulary, url, config=CONFIG, backend="ray", workers=2, shard_size=2,
                       resume=True)
    assert again.scenes_written == 0 and again.scenes_total == 6


def test_memory_urls_are_refused_when_workers_write_the_shards(tmp_path):
    synth(2, 5, "train", tmp_path / "scenes", shard_size=3, progress=False)
    vocabulary = np.stack([s.inputs.human_future for s in read_scenes(tmp_path / "scenes")])
    with pytest.raises(ShardError, match="memory:// is private to this process"):
        run_labels(tmp_path / "scenes", vocabulary, "memory://labels-private/out", config=CONFIG, workers=2)
    assert not fsspec.filesystem("memory").exists("/labels-private")


def test_scenes_and_labels_at_urls_give_the_local_bytes(tmp_path):
    """Scenes read from an fsspec URL by the pool workers themselves, labels written to one."""
    synth(6, 5, "train", tmp_path / "scenes", shard_size=3, progress=False)
    vocabulary = np.stack([s.inputs.human_future for s in read_scenes(tmp_path / "scenes")])
    local = run_labels(tmp_path / "scenes", vocabulary, tmp_path / "local", config=CONFIG, workers=0, shard_size=2)
    url = run_labels(f"local://{tmp_path}/scenes", vocabulary, f"local://{tmp_path}/remote", config=CONFIG,
                     workers=2, shard_size=2)
    assert url.scenes_total == local.scenes_total == 6
    expected = read_manifest(tmp_path / "local")
    got = read_manifest(tmp_path / "remote")
    assert got.complete and [(s.file, s.sha256) for s in got.shards] == [(s.file, s.sha256) for s in expected.shards]
    assert got.config == expected.config
