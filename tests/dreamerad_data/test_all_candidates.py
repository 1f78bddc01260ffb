"""``dreamerad labels --all-candidates``: every vocabulary row, K = V, in vocabulary order; 0.1 s vocabularies scored
on their 40 poses as NavSim scores them (expectations from the 10 Hz golden file, NavSim's own values)."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import SHARED_DIR

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels import pipeline
from dreamerad_data.labels.filter import FilterConfig, all_candidates_config, filter_vocabulary
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig, label_scene
from dreamerad_data.labels.reader import LabelReader, open_label_shards
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import check_vocabulary, load_vocabulary, vocabulary_hash
from eval.pdm.golden import iter_records
from eval.pdm.human_filter import SUB_SCORES

FIXTURES = SHARED_DIR / "fixtures" / "navsim"
GOLDEN_10HZ = SHARED_DIR / "golden" / "navsim_pdm_dev_10hz.jsonl.gz"


def arcs(times_s: np.ndarray, speeds=(3.0, 8.0, 13.0), curvatures=(-0.03, -0.01, 0.0, 0.01, 0.03)) -> np.ndarray:
    """Constant-speed, constant-curvature arcs ``[S * C, len(times_s), 3]`` (ego frame)."""
    speed, kappa = (a.reshape(-1, 1) for a in np.meshgrid(speeds, curvatures))
    s = speed * times_s
    heading = kappa * s
    safe = np.where(kappa == 0.0, 1.0, kappa)
    x = np.where(kappa == 0.0, s, np.sin(heading) / safe)
    y = np.where(kappa == 0.0, 0.0, (1.0 - np.cos(heading)) / safe)
    return np.stack([x, y, heading], axis=-1)


VOCAB = arcs(np.arange(1, 9) * 0.5)  # [15, 8, 3] at 0.5 s
V = VOCAB.shape[0]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("all_candidates")
    synth(3, 7, "train", root / "scenes", shard_size=3, progress=False)
    config = LabelConfig(filter=all_candidates_config(V))
    result = run_labels(root / "scenes", VOCAB, root / "labels", config=config, workers=0, shard_size=2)
    return root, list(read_scenes(root / "scenes")), result


def test_run_labels_writes_k_equal_to_v_every_row_in_vocabulary_order(world):
    root, scenes, result = world
    manifest = open_label_shards(result.out)
    assert manifest.config["k"] == V and manifest.config["vocabulary"] == {"hash": vocabulary_hash(VOCAB), "size": V, "poses": 8}
    assert manifest.config["labels"]["filter"] == {"all_candidates": True, "k": V}
    schema = pq.read_schema(Path(result.out) / manifest.shards[0].file)
    assert json.loads(schema.metadata[b"k"]) == V
    table = pq.read_table(Path(result.out) / manifest.shards[0].file)
    assert table.column("num_passing").to_pylist() == [V, V] and table.column("num_candidates").to_pylist() == [V, V]
    rows = list(LabelReader(result.out, shuffle=False))
    assert [r["token"] for r in rows] == [s.token for s in scenes]
    for row in rows:
        np.testing.assert_array_equal(row["candidate_index"], np.arange(V))
        assert row["valid"].all() and row["sub_scores"].shape == (V, 8, 8)


def test_whole_vocabulary_labels_equal_the_filtered_labels_of_the_same_rows(world):
    _root, scenes, result = world
    rows = {r["token"]: r for r in LabelReader(result.out, shuffle=False)}
    for scene in scenes:
        filtered = label_scene(scene, VOCAB, LabelConfig(filter=FilterConfig(k=4)))
        index = filtered.candidate_index[filtered.candidate_valid]
        assert index.size
        whole = rows[scene.token]
        np.testing.assert_array_equal(whole["sub_scores"][index],
                                      filtered.sub_scores[filtered.candidate_valid].astype(np.float32))
        np.testing.assert_array_equal(whole["score"][index], filtered.score[filtered.candidate_valid].astype(np.float32))
        np.testing.assert_array_equal(whole["human_score"], filtered.human_score.astype(np.float32))
        np.testing.assert_allclose(whole["end_delta"][index], filtered.end_delta[filtered.candidate_valid], atol=1e-6)


def test_chunked_scoring_changes_no_value(world, monkeypatch):
    _root, scenes, _result = world
    config = LabelConfig(filter=all_candidates_config(V), human_filter=True)
    one_call = label_scene(scenes[0], VOCAB, config)
    monkeypatch.setattr(pipeline, "SCORE_CHUNK_ROWS", 4)  # 15 rows: four calls
    chunked = label_scene(scenes[0], VOCAB, config)
    for field in ("sub_scores", "score", "human_sub_scores", "human_score", "end_delta"):
        np.testing.assert_array_equal(getattr(chunked, field), getattr(one_call, field), err_msg=field)


def test_all_candidates_needs_k_equal_to_v():
    with pytest.raises(ValueError, match=r"k = 16, V = 15"):
        filter_vocabulary(VOCAB, VOCAB[0], dataclasses.replace(all_candidates_config(V), k=16))
    with pytest.raises(ValueError, match="all_candidates must be True or False"):
        FilterConfig(all_candidates="yes").validate()  # type: ignore[arg-type]
    FilterConfig(k=V, all_candidates=True).validate(V)


def test_cli_all_candidates_and_its_refusals(world, tmp_path, capsys):
    root, _scenes, result = world
    vocab = tmp_path / "vocab.npy"
    np.save(vocab, VOCAB)
    out = tmp_path / "labels"
    main(["labels", "--scenes", str(root / "scenes"), "--vocab", str(vocab), "--out", str(out), "--all-candidates",
          "--workers", "0"])
    assert open_label_shards(out).config["k"] == V
    assert [r["sub_scores"].tobytes() for r in LabelReader(out, shuffle=False)] == [
        r["sub_scores"].tobytes() for r in LabelReader(result.out, shuffle=False)]
    capsys.readouterr()
    for extra, flag in ((["--k", "4"], "--k 4"), (["--max-dy-m", "2"], "--max-dy-m"),
                        (["--candidates", str(tmp_path / "c.npz")], "--candidates")):
        if flag == "--candidates":
            np.savez(tmp_path / "c.npz", **{"x": np.arange(3)})
        with pytest.raises(SystemExit) as exit_info:
            main(["labels", "--scenes", str(root / "scenes"), "--vocab", str(vocab), "--out", str(tmp_path / "x"),
                  "--all-candidates", "--workers", "0", *extra])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert flag in err and "--all-candidates" in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "x").exists()


def test_a_10hz_vocabulary_keeps_its_40_poses_for_labels_and_is_subsampled_elsewhere(tmp_path):
    dense = arcs(np.arange(1, 41) * 0.1)
    path = tmp_path / "gtrs.npy"
    np.save(path, dense.astype(np.float32))
    assert check_vocabulary(dense, "v").shape == (V, 40, 3)
    assert load_vocabulary(path, subsample=False).shape == (V, 40, 3)
    np.testing.assert_allclose(load_vocabulary(path), dense[:, 4::5], atol=1e-5)  # 0.5 s consumers: every fifth


@pytest.fixture(scope="module")
def fixture_scenes(navsim_fixture_scenes) -> Path:
    if not GOLDEN_10HZ.is_file():
        pytest.skip("the 10 Hz golden file not found under ../shared")
    return navsim_fixture_scenes


def test_labels_of_a_10hz_vocabulary_are_navsims_40_pose_scores(fixture_scenes, tmp_path):
    with open(FIXTURES / "scenes.csv", newline="", encoding="utf-8") as handle:
        tokens = {row["scene_id"]: row["token"] for row in csv.DictReader(handle)}
    records = {tokens[r["scene_id"]]: r for r in iter_records(GOLDEN_10HZ) if r["scene_id"] in tokens}
    assert len(records) == 4
    scenes = {s.token: s for s in read_scenes(fixture_scenes)}
    differs = 0
    for token, record in records.items():
        vocabulary = np.array([p["poses"] for p in record["proposals"]], dtype=np.float64)  # [V, 40, 3] at 0.1 s
        config = LabelConfig(filter=all_candidates_config(len(vocabulary)))
        labels = label_scene(scenes[token], vocabulary, config)
        four_s = list(config.horizons_s).index(4.0)
        navsim = np.array([[p["results"]["pipeline"][m] for m in SUB_SCORES] for p in record["proposals"]])
        every_fifth = np.array([[p["results"]["subsampled_8"][m] for m in SUB_SCORES] for p in record["proposals"]])
        np.testing.assert_allclose(labels.sub_scores[:, four_s], navsim, atol=1e-9, rtol=0, err_msg=token)
        np.testing.assert_allclose(labels.score[:, four_s], [p["results"]["pipeline"]["pdm_score"]
                                                             for p in record["proposals"]], atol=1e-9, rtol=0)
        differs += int((np.abs(navsim - every_fifth) > 1e-6).any(axis=1).sum())
    assert differs >= 10  # the 40 poses matter: scoring every fifth would fail these candidates
    # end to end: run_labels keeps the 40 poses (recorded as "poses"; the hash is the 8-pose form's, which is what
    # latents, GRPO and render compare), the filter reads 4 s
    token, record = next(iter(records.items()))
    vocabulary = np.array([p["poses"] for p in record["proposals"]], dtype=np.float64)
    result = run_labels(fixture_scenes, vocabulary, tmp_path / "labels", workers=0,
                        config=LabelConfig(filter=all_candidates_config(len(vocabulary)), horizons_s=(4.0,)))
    recorded = open_label_shards(result.out).config["vocabulary"]
    assert recorded["poses"] == 40 and recorded["hash"] == vocabulary_hash(check_vocabulary(vocabulary, "v", subsample=True))
    row = next(r for r in LabelReader(result.out, shuffle=False) if r["token"] == token)
    navsim = np.array([[p["results"]["pipeline"][m] for m in SUB_SCORES] for p in record["proposals"]])
    np.testing.assert_allclose(row["sub_scores"][:, 0], navsim, atol=1e-6, rtol=0)
    chosen = filter_vocabulary(vocabulary, scenes[token].inputs.human_future, FilterConfig(k=4))
    np.testing.assert_allclose(chosen.end_delta[chosen.valid, 0],
                               vocabulary[chosen.indices[chosen.valid], -1, 0] - scenes[token].inputs.human_future[-1, 0])
