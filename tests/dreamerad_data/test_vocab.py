"""Vocabularies: k-means over training futures, GTRS loading, shape/finiteness checks, the k <= N/4 rule, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from dreamerad.cli import main
from dreamerad_data.commands.scenes import synth
from dreamerad_data.vocab import (
    KMeansConfig,
    VocabularyError,
    build_vocabulary,
    check_vocabulary,
    coverage,
    load_vocabulary,
    save_vocabulary,
    training_futures,
    vocabulary_hash,
)


def _futures(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    speed = rng.uniform(2, 15, size=(n, 1))
    curvature = rng.normal(0, 0.02, size=(n, 1))
    x = speed * t
    y = 0.5 * curvature * x**2
    return np.stack([x, y, curvature * x], axis=-1)


@pytest.fixture(scope="module")
def scenes_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("vocab") / "scenes"
    synth(40, 3, "train", out, shard_size=16, progress=False)
    return out


def test_kmeans_vocabulary_has_shape_k_8_3_and_is_seeded():
    futures = _futures(400)
    a = build_vocabulary(futures, KMeansConfig(k=20, seed=1))
    b = build_vocabulary(futures, KMeansConfig(k=20, seed=1))
    assert a.shape == (20, 8, 3) and np.isfinite(a).all()
    np.testing.assert_array_equal(a, b)
    assert vocabulary_hash(a) == vocabulary_hash(b)
    mini = build_vocabulary(futures, KMeansConfig(k=20, seed=1, minibatch=True, batch_size=128, max_iter=10))
    assert mini.shape == (20, 8, 3)


def test_k_above_a_quarter_of_the_trajectories_names_k_and_n():
    with pytest.raises(VocabularyError, match=r"--k 26 .*N = 100 training trajectories"):
        build_vocabulary(_futures(100), KMeansConfig(k=26, seed=0))
    assert build_vocabulary(_futures(100), KMeansConfig(k=25, seed=0)).shape == (25, 8, 3)


def test_gtrs_layout_takes_every_fifth_pose(tmp_path):
    dense = np.cumsum(np.ones((3, 40, 3)) * 0.1, axis=1)
    path = tmp_path / "gtrs.npy"
    np.save(path, dense.astype(np.float32))
    vocab = load_vocabulary(path)
    assert vocab.shape == (3, 8, 3) and vocab.dtype == np.float64
    np.testing.assert_allclose(vocab[0, :, 0], np.arange(1, 9) * 0.5, rtol=1e-6)


@pytest.mark.parametrize("shape", [(4, 8), (4, 7, 3), (4, 8, 2), (0, 8, 3)])
def test_wrong_shape_is_refused_with_the_shape(tmp_path, shape):
    path = tmp_path / "bad.npy"
    np.save(path, np.zeros(shape))
    with pytest.raises(VocabularyError, match=r"vocabulary shape"):
        load_vocabulary(path)


def test_non_finite_vocabulary_is_refused():
    bad = np.zeros((5, 8, 3))
    bad[3, 2, 1] = np.nan
    with pytest.raises(VocabularyError, match="row 3"):
        check_vocabulary(bad, "v.npy")


def test_save_load_round_trip(tmp_path):
    vocab = _futures(10)
    np.testing.assert_array_equal(load_vocabulary(save_vocabulary(tmp_path / "v.npy", vocab)), vocab)


def test_coverage_of_the_vocabulary_itself_is_exact():
    vocab = _futures(50)
    c = coverage(vocab, vocab, k=8)
    assert c.ade_m[2] == 0.0 and c.fde_m[2] == 0.0 and c.passing[0] >= 1 and c.scenes == 50


def test_cli_builds_and_reports(scenes_dir, tmp_path, capsys):
    out = tmp_path / "v.npy"
    main(["vocab", "build", "--scenes", str(scenes_dir), "--k", "10", "--out", str(out), "--seed", "2"])
    assert load_vocabulary(out).shape == (10, 8, 3)
    np.testing.assert_array_equal(
        load_vocabulary(out), build_vocabulary(training_futures(scenes_dir), KMeansConfig(k=10, seed=2))
    )
    main(["vocab", "info", "--vocab", str(out), "--scenes", str(scenes_dir), "--k", "4"])
    printed = capsys.readouterr().out
    assert "vocabulary: 10 trajectories" in printed and "scenes covered: 40" in printed


def test_cli_k_too_large_is_one_line_error(scenes_dir, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["vocab", "build", "--scenes", str(scenes_dir), "--k", "11", "--out", str(tmp_path / "v.npy")])
    assert exc.value.code == 2
    assert "--k 11" in capsys.readouterr().err
