"""``dreamerad labels``: shards, manifest, determinism across backends, kill and resume, DuckDB, reader, errors."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import REPO_ROOT
from shard_files import json_of_manifest_bytes, manifest_bytes_with_json, manifest_json

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig, filter_vocabulary
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig, LabelError, label_scene
from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.labels.schema import METRIC_COLUMNS, label_schema
from dreamerad_data.scene_shards import read_scenes, scene_writer
from dreamerad_data.shards import ShardError, read_manifest
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, save_vocabulary, training_futures
from eval.pdm import score
from eval.pdm.inputs import EgoStates
from eval.pdm.metrics.scorer import ALL_HORIZONS_S

K = 8
CONFIG = LabelConfig(filter=FilterConfig(k=K))
N_SCENES = 12


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A 60-scene training set for the vocabulary (k = 15) and its first 12 scenes to label."""
    root = tmp_path_factory.mktemp("labels")
    synth(60, 11, "train", root / "train", shard_size=30, progress=False)
    synth(N_SCENES, 11, "train", root / "scenes", shard_size=5, progress=False)
    vocabulary = build_vocabulary(training_futures(root / "train"), KMeansConfig(k=15, seed=0))
    vocab_path = save_vocabulary(root / "vocab.npy", vocabulary)
    reference = run_labels(root / "scenes", vocabulary, root / "reference", config=CONFIG, workers=0, shard_size=4,
                           row_group_scenes=2)
    return root, vocabulary, vocab_path, reference


def _shard_hashes(directory) -> list[tuple[str, int, str]]:
    return [(s.file, s.rows, s.sha256) for s in read_manifest(directory).shards]


def test_one_row_per_scene_in_the_declared_schema(world):
    _root, _vocabulary, _, reference = world
    manifest = open_label_shards(reference.out)
    assert manifest.total_rows == N_SCENES and reference.scenes_total == N_SCENES and len(manifest.shards) == 3
    table = pq.read_table(Path(reference.out) / manifest.shards[0].file)
    assert table.schema.equals(label_schema(K, ALL_HORIZONS_S), check_metadata=False)
    assert table.schema.metadata[b"schema_version"] == b"2"
    assert table.schema.field("nc").type == pa.list_(pa.list_(pa.float32(), len(ALL_HORIZONS_S)), K)
    assert json.loads(table.schema.metadata[b"horizons_s"]) == list(ALL_HORIZONS_S)
    assert json.loads(table.schema.metadata[b"metrics"]) == list(METRIC_COLUMNS)
    assert pq.ParquetFile(Path(reference.out) / manifest.shards[0].file).metadata.num_row_groups == 2
    row = table.slice(0, 1).to_pylist()[0]
    assert len(row["candidate_index"]) == K and all(len(h) == len(ALL_HORIZONS_S) for h in row["nc"])
    assert len(row["human_score"]) == len(ALL_HORIZONS_S)


def test_manifest_records_vocabulary_scorer_config_and_versions(world):
    _root, vocabulary, _, reference = world
    manifest = open_label_shards(reference.out)
    config = manifest.config
    from dreamerad_data.vocab import vocabulary_hash

    assert config["vocabulary"] == {"hash": vocabulary_hash(vocabulary), "size": 15, "poses": 8}
    assert config["labels"]["mode"] == "pairwise" and config["labels"]["human_filter"] is False
    assert config["labels"]["filter"] == {"max_dx_m": 10.0, "max_dy_m": 5.0, "max_dheading_deg": 20.0, "k": K}
    assert len(config["labels"]["scorer_config_hash"]) == 16 and config["scenes"]["rows"] == N_SCENES
    assert {"numpy", "pyarrow", "shapely"} <= set(manifest.library_versions) and manifest.toolkit_version


def test_labels_equal_eval_pdm_score_of_the_filtered_candidates(world):
    root, vocabulary, _, reference = world
    scene = next(iter(read_scenes(root / "scenes")))
    chosen = filter_vocabulary(vocabulary, scene.inputs.human_future, CONFIG.filter)
    poses = vocabulary[chosen.indices[chosen.valid]]
    direct = score(scene.inputs, poses, mode="pairwise", horizons_s=ALL_HORIZONS_S, human_filter=False)
    human = score(scene.inputs, scene.inputs.human_future[None], horizons_s=ALL_HORIZONS_S, human_filter=False)
    sample = next(s for s in LabelReader(reference.out, shuffle=False) if s["token"] == scene.token)
    m = chosen.num_valid
    np.testing.assert_array_equal(sample["candidate_index"][:m], chosen.indices[:m])
    np.testing.assert_allclose(sample["sub_scores"][:m], direct.sub_scores, atol=1e-6)
    np.testing.assert_allclose(sample["score"][:m], direct.score, atol=1e-6)
    np.testing.assert_allclose(sample["human_sub_scores"], human.sub_scores[0], atol=1e-6)
    np.testing.assert_allclose(sample["human_score"], human.score[0], atol=1e-6)
    assert (sample["sub_scores"][m:] == 0).all() and not sample["valid"][m:].any()


def test_process_pool_gives_identical_shards(world, tmp_path):
    root, vocabulary, _, reference = world
    run_labels(root / "scenes", vocabulary, tmp_path / "pool", config=CONFIG, workers=2, shard_size=4,
               row_group_scenes=2)
    assert _shard_hashes(tmp_path / "pool") == _shard_hashes(reference.out)


def test_cli_runs_with_the_documented_flags(world, tmp_path, capsys):
    root, _, vocab_path, reference = world
    main(["labels", "--scenes", str(root / "scenes"), "--vocab", str(vocab_path), "--out", str(tmp_path / "cli"),
          "--workers", "0", "--k", str(K), "--shard-size", "4"])
    assert "labels: wrote 12 scenes" in capsys.readouterr().out
    ours = LabelReader(tmp_path / "cli", shuffle=False)
    theirs = LabelReader(reference.out, shuffle=False)
    for a, b in zip(ours, theirs):
        np.testing.assert_array_equal(a["sub_scores"], b["sub_scores"])


@pytest.mark.parametrize("workers", ["0", "2"])
def test_kill_and_resume_lose_and_duplicate_nothing(world, tmp_path, workers):
    """Killed after its first shard (with workers: while they write theirs) and resumed: the reference bytes."""
    root, _, vocab_path, reference = world
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "dreamerad", "labels", "--scenes", str(root / "scenes"), "--vocab",
            str(vocab_path), "--out", str(out), "--workers", workers, "--k", str(K), "--shard-size", "4",
            "--row-group-scenes", "2"]
    proc = subprocess.Popen(args, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if manifest_json(out)["shards"]:
                break
        except ShardError:
            pass
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = read_manifest(out)
    assert killed and not partial.complete and 0 < partial.total_rows < N_SCENES
    with pytest.raises(ShardError, match="incomplete"):
        open_label_shards(out)
    subprocess.run(args + ["--resume"], cwd=REPO_ROOT, check=True, capture_output=True)
    assert _shard_hashes(out) == _shard_hashes(reference.out)
    tokens = [s["token"] for s in LabelReader(out, shuffle=False)]
    assert len(tokens) == len(set(tokens)) == N_SCENES


def test_resume_with_another_configuration_is_refused(world):
    root, vocabulary, _, reference = world
    with pytest.raises(ShardError, match="different configuration"):
        run_labels(root / "scenes", vocabulary, reference.out, config=LabelConfig(filter=FilterConfig(k=K + 1)),
                   workers=0, resume=True, shard_size=4, row_group_scenes=2)


def test_duckdb_mean_nc_at_2s_for_large_lateral_offsets_per_kind(world):
    _root, _, _, reference = world
    query = f"""
        SELECT kind, avg(nc[{ALL_HORIZONS_S.index(2.0) + 1}]) AS mean_nc_2s, count(*) AS candidates
        FROM (SELECT kind, unnest(nc) AS nc, unnest(end_dy_m) AS dy, unnest(candidate_valid) AS valid
              FROM read_parquet('{reference.out}/part-*.parquet'))
        WHERE valid AND abs(dy) > 3
        GROUP BY kind ORDER BY kind
    """
    rows = duckdb.sql(query).fetchall()
    expected: dict[str, list[float]] = {}
    j = ALL_HORIZONS_S.index(2.0)
    for s in LabelReader(reference.out, shuffle=False):
        keep = s["valid"] & (np.abs(s["end_delta"][:, 1]) > 3)
        expected.setdefault(s["kind"], []).extend(s["sub_scores"][keep, j, 0].tolist())
    expected = {k: v for k, v in expected.items() if v}
    assert [r[0] for r in rows] == sorted(expected)
    for kind, mean, count in rows:
        assert count == len(expected[kind]) and mean == pytest.approx(np.mean(expected[kind]))


def test_reader_shuffles_row_groups_reproducibly_and_splits_workers(world):
    _, vocabulary, _, reference = world
    plain = [s["token"] for s in LabelReader(reference.out, shuffle=False)]
    a = [s["token"] for s in LabelReader(reference.out, seed=3)]
    b = [s["token"] for s in LabelReader(reference.out, seed=3)]
    other = [s["token"] for s in LabelReader(reference.out, seed=3).iter_epoch(1)]
    assert a == b and sorted(a) == sorted(plain) and (a != plain or other != plain)
    halves = [[s["token"] for s in LabelReader(reference.out, seed=3, worker_index=w, num_workers=2)] for w in (0, 1)]
    assert sorted(halves[0] + halves[1]) == sorted(plain) and not set(halves[0]) & set(halves[1])
    sample = next(iter(LabelReader(reference.out, vocabulary=vocabulary)))
    assert sample["poses"].shape == (K, 8, 3) and sample["sub_scores"].dtype == np.float32
    valid = sample["valid"]
    np.testing.assert_allclose(sample["poses"][valid], vocabulary[sample["candidate_index"][valid]], rtol=1e-6)


# ---------------------------------------------------------------- bad inputs


def test_scene_without_human_future_or_reference_is_a_clear_error(world, tmp_path):
    root, vocabulary, _, _ = world
    scene = next(iter(read_scenes(root / "scenes")))
    no_future = dataclasses.replace(scene, inputs=dataclasses.replace(scene.inputs, human_future=np.zeros((0, 3))))
    with pytest.raises(LabelError, match=rf"scene {scene.token}: human_future"):
        label_scene(no_future, vocabulary, CONFIG)
    empty = EgoStates(np.zeros(0, dtype=np.int64), np.zeros((0, 11)))
    no_ref = dataclasses.replace(scene, inputs=dataclasses.replace(scene.inputs, reference=empty))
    with pytest.raises(LabelError, match=rf"scene {scene.token}: reference_states"):
        label_scene(no_ref, vocabulary, CONFIG)
    with scene_writer(tmp_path / "bad", {"test": "no human future"}, 4) as writer:
        writer.write(no_future)
    with pytest.raises(LabelError, match="human_future"):
        run_labels(tmp_path / "bad", vocabulary, tmp_path / "out", config=CONFIG, workers=0)


def test_vocabulary_of_wrong_shape_is_refused_by_the_cli(world, tmp_path, capsys):
    root, _, _, _ = world
    np.save(tmp_path / "bad.npy", np.zeros((10, 6, 3)))
    with pytest.raises(SystemExit) as exc:
        main(["labels", "--scenes", str(root / "scenes"), "--vocab", str(tmp_path / "bad.npy"), "--out",
              str(tmp_path / "o"), "--workers", "0"])
    assert exc.value.code == 2 and "vocabulary shape (10, 6, 3)" in capsys.readouterr().err


@pytest.mark.parametrize("resume", [False, True])
def test_output_directory_with_a_foreign_manifest_is_refused(world, resume):
    root, vocabulary, _, _ = world
    with pytest.raises(ShardError, match="holds 'scenes' shards, not 'labels'"):
        run_labels(root / "scenes", vocabulary, root / "train", config=CONFIG, workers=0, resume=resume)
    assert read_manifest(root / "train").kind == "scenes"


def test_existing_label_output_needs_resume_or_overwrite(world):
    root, vocabulary, _, reference = world
    with pytest.raises(ShardError, match="not empty"):
        run_labels(root / "scenes", vocabulary, reference.out, config=CONFIG, workers=0)


def test_label_columns_cover_the_eight_sub_scores():
    assert METRIC_COLUMNS == ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc")


def test_given_candidate_sets_bypass_the_filter(world, tmp_path, capsys):
    root, vocabulary, vocab_path, _ = world
    tokens = [s.token for s in read_scenes(root / "scenes")]
    sets = {t: np.array([i % 15, (i + 3) % 15, 14]) for i, t in enumerate(tokens)}
    np.savez(tmp_path / "sets.npz", **sets)
    main(["labels", "--scenes", str(root / "scenes"), "--vocab", str(vocab_path), "--out", str(tmp_path / "given"),
          "--workers", "0", "--candidates", str(tmp_path / "sets.npz")])
    capsys.readouterr()
    samples = {s["token"]: s for s in LabelReader(tmp_path / "given", shuffle=False)}
    for token, rows in sets.items():
        np.testing.assert_array_equal(samples[token]["candidate_index"], rows)
        assert samples[token]["valid"].all()
    assert open_label_shards(tmp_path / "given").config["candidates"].startswith("given:")
    del sets[tokens[-1]]
    with pytest.raises(ValueError, match=f"scene {tokens[-1]}: no candidate set"):
        run_labels(root / "scenes", vocabulary, tmp_path / "missing", candidates=sets, workers=0)


def test_fsspec_output_resumes_from_its_remote_manifest(world):
    import fsspec

    root, vocabulary, _, reference = world
    url, fs = "memory://labels-resume/out", fsspec.filesystem("memory")
    run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4, row_group_scenes=2)
    raw = fs.cat_file("/labels-resume/out/_manifest.parquet")
    manifest = json_of_manifest_bytes(raw)
    for shard in manifest["shards"][1:]:  # as if killed after the first shard
        fs.rm(f"/labels-resume/out/{shard['file']}")
    manifest.update(shards=manifest["shards"][:1], total_rows=manifest["shards"][0]["rows"], complete=False)
    fs.pipe_file("/labels-resume/out/_manifest.parquet", manifest_bytes_with_json(raw, manifest))
    with pytest.raises(ShardError, match="not empty"):
        run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4, row_group_scenes=2)
    resumed = run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4,
                         row_group_scenes=2, resume=True)
    assert resumed.scenes_written == N_SCENES - 4
    final = json_of_manifest_bytes(fs.cat_file("/labels-resume/out/_manifest.parquet"))
    assert final["complete"] and [(s["file"], s["rows"], s["sha256"]) for s in final["shards"]] == _shard_hashes(
        reference.out
    )
    fs.rm("/labels-resume", recursive=True)


def test_remote_shard_uploaded_but_not_yet_listed_is_the_writers_own(world):
    """A crash after a shard's upload, before the manifest listing it: it is listed as pending with its hash, so
    --resume and --overwrite still own the URL; an unlisted object is refused."""
    import fsspec

    root, vocabulary, _, reference = world
    url, fs, base = "memory://labels-pending/out", fsspec.filesystem("memory"), "/labels-pending/out"
    run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4, row_group_scenes=2)
    raw = fs.cat_file(f"{base}/_manifest.parquet")
    for flag in ("resume", "overwrite"):
        manifest = json_of_manifest_bytes(raw)
        last = manifest["shards"].pop()
        manifest.update(pending=[last], total_rows=manifest["total_rows"] - last["rows"], complete=False)
        fs.pipe_file(f"{base}/_manifest.parquet", manifest_bytes_with_json(raw, manifest))
        run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4, row_group_scenes=2,
                   **{flag: True})
        final = json_of_manifest_bytes(fs.cat_file(f"{base}/_manifest.parquet"))
        assert final["complete"] and not final["pending"], flag
        assert [(s["file"], s["rows"], s["sha256"]) for s in final["shards"]] == _shard_hashes(reference.out)
    fs.pipe_file(f"{base}/notes.txt", b"x")
    with pytest.raises(ShardError, match="notes.txt: not listed"):
        run_labels(root / "scenes", vocabulary, url, config=CONFIG, workers=0, shard_size=4, row_group_scenes=2,
                   overwrite=True)
    assert fs.exists(f"{base}/notes.txt") and fs.exists(f"{base}/_manifest.parquet")
    fs.rm("/labels-pending", recursive=True)
