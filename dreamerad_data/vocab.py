"""Trajectory vocabularies: k-means over human futures (8 poses, 0.5 s, rear-axle ego frame), load/save, coverage.

A vocabulary is ``[V, 8, 3]`` float64 (x [m], y [m], heading [rad]) at 0.5 s. The widely used GTRS files hold
``[V, 40, 3]`` at 0.1 s; ``load_vocabulary`` takes every fifth pose (t = 0.5, 1.0, ..., 4.0 s), label runs keep
all 40 (``check_vocabulary``). The paper's 8192-entry
vocabulary needs >= 100k training scenes (k <= N / 4 is enforced) or the GTRS file.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from eval.pdm.inputs import FloatArray

#: Poses per vocabulary trajectory and their spacing (NavSim's trajectory sampling).
NUM_POSES = 8
POSE_INTERVAL_S = 0.5
#: GTRS vocabulary layout: 40 poses at 0.1 s.
GTRS_NUM_POSES = 40
GTRS_STRIDE = 5
#: GTRS's ``TrajectorySampling(time_horizon=4, interval_length=0.1)``.
GTRS_POSE_INTERVAL_S = 0.1
#: Each cluster needs at least this many training trajectories on average.
MIN_TRAJECTORIES_PER_CLUSTER = 4


class VocabularyError(ValueError):
    """A vocabulary file or request is malformed (message names the file or the option)."""


@dataclass(frozen=True)
class KMeansConfig:
    """k-means settings (scikit-learn): ``k`` clusters, k-means++ init seeded by ``seed``; MiniBatchKMeans when
    ``minibatch`` (as GTRS does for large sets), else Lloyd's KMeans with ``n_init`` restarts."""

    k: int
    seed: int
    minibatch: bool = False
    n_init: int = 1
    max_iter: int = 300
    batch_size: int = 4096


def check_vocabulary(vocabulary: np.ndarray, source: str, *, subsample: bool = False) -> FloatArray:
    """``[V, 8, 3]`` at 0.5 s or GTRS ``[V, 40, 3]`` at 0.1 s, finite and numeric -> the same layout as float64 (so
    labels score a 0.1 s vocabulary's 40 poses as NavSim would); ``subsample`` takes every fifth pose of a
    ``[V, 40, 3]`` (t = 0.5 ... 4.0 s) for the consumers of ``[V, 8, 3]``. VocabularyError otherwise."""
    array = np.asarray(vocabulary)
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[1] not in (NUM_POSES, GTRS_NUM_POSES) or not len(array):
        raise VocabularyError(
            f"{source}: vocabulary shape {array.shape}, expected (V, {NUM_POSES}, 3) at {POSE_INTERVAL_S} s "
            f"or GTRS (V, {GTRS_NUM_POSES}, 3) at {GTRS_POSE_INTERVAL_S} s with V >= 1"
        )
    if not np.issubdtype(array.dtype, np.number):
        raise VocabularyError(f"{source}: vocabulary dtype {array.dtype} is not numeric")
    array = array.astype(np.float64)
    if subsample and array.shape[1] == GTRS_NUM_POSES:
        array = array[:, GTRS_STRIDE - 1 :: GTRS_STRIDE]
    bad = ~np.isfinite(array).all(axis=(1, 2))
    if bad.any():
        raise VocabularyError(f"{source}: {int(bad.sum())} trajectories hold NaN or inf (first: row {int(np.argmax(bad))})")
    return np.ascontiguousarray(array)


def load_vocabulary(path: str | Path, *, subsample: bool = True) -> FloatArray:
    """Read a ``.npy`` vocabulary (ours or GTRS) -> checked ``[V, 8, 3]`` float64; ``subsample=False`` keeps a GTRS
    file's ``[V, 40, 3]`` at 0.1 s (what ``dreamerad labels`` scores)."""
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise VocabularyError(f"{path}: cannot read vocabulary ({exc})") from None
    return check_vocabulary(array, str(path), subsample=subsample)


def save_vocabulary(path: str | Path, vocabulary: FloatArray) -> Path:
    """Write a checked ``[V, 8, 3]`` vocabulary as float64 ``.npy``; returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, check_vocabulary(vocabulary, str(path), subsample=True), allow_pickle=False)
    return out


def vocabulary_hash(vocabulary: FloatArray) -> str:
    """sha256 (16 hex digits) of the ``[V, 8, 3]`` float64 bytes: identifies a vocabulary in label manifests."""
    array = np.ascontiguousarray(vocabulary, dtype=np.float64)
    digest = hashlib.sha256(str(array.shape).encode())
    digest.update(array.tobytes())
    return digest.hexdigest()[:16]


def build_vocabulary(futures: FloatArray, config: KMeansConfig) -> FloatArray:
    """k-means (k-means++ init, seeded) over ``futures [N, 8, 3]`` -> cluster centres ``[k, 8, 3]``, sorted by
    (end x, end y) so the order does not depend on the solver's labelling."""
    from sklearn.cluster import KMeans, MiniBatchKMeans

    futures = check_vocabulary(futures, "training futures", subsample=True)
    n = futures.shape[0]
    if config.k < 1 or config.k * MIN_TRAJECTORIES_PER_CLUSTER > n:
        raise VocabularyError(
            f"--k {config.k} needs 1 <= k <= N/{MIN_TRAJECTORIES_PER_CLUSTER} with N = {n} training trajectories "
            f"(8192 needs >= 100k scenes, or load the GTRS vocabulary)"
        )
    flat = futures.reshape(n, -1)
    if config.minibatch:
        model = MiniBatchKMeans(
            n_clusters=config.k, init="k-means++", random_state=config.seed, n_init=config.n_init,
            max_iter=config.max_iter, batch_size=config.batch_size,
        )
    else:
        model = KMeans(
            n_clusters=config.k, init="k-means++", random_state=config.seed, n_init=config.n_init,
            max_iter=config.max_iter, algorithm="lloyd",
        )
    centres = model.fit(flat).cluster_centers_.reshape(config.k, NUM_POSES, 3).astype(np.float64)
    order = np.lexsort((centres[:, -1, 1], centres[:, -1, 0]))
    return np.ascontiguousarray(centres[order])


def training_futures(scenes: str | Path, split: str = "train") -> FloatArray:
    """Human futures ``[N, 8, 3]`` of the ``split`` scenes of a scene shard directory (reads two columns)."""
    from dreamerad_data.scene_shards import iter_scene_tables

    chunks: list[np.ndarray] = []
    for table in iter_scene_tables(scenes, columns=["split", "human_future"]):
        keep = np.asarray(table.column("split").to_pylist()) == split
        for row, future in zip(keep, table.column("human_future").to_pylist()):
            if row and len(future) == NUM_POSES:
                chunks.append(np.asarray(future, dtype=np.float64))
    if not chunks:
        raise VocabularyError(f"{scenes}: no {split!r} scene with an {NUM_POSES}-pose human future")
    return np.stack(chunks)


@dataclass(frozen=True)
class Coverage:
    """How well a vocabulary covers human futures: ``ade_m`` / ``fde_m`` quantiles (p50, p90, max) of the
    nearest entry's average / final displacement, ``passing`` quantiles (min, p10, p50, max) of filter survivors
    per scene and ``share_full`` the share of scenes with >= K survivors; ``end_x_m`` / ``end_y_m`` ranges of the
    vocabulary's end points."""

    vocabulary_size: int
    scenes: int
    ade_m: tuple[float, float, float]
    fde_m: tuple[float, float, float]
    passing: tuple[int, int, int, int]
    share_full: float
    k: int
    end_x_m: tuple[float, float]
    end_y_m: tuple[float, float]


def coverage(vocabulary: FloatArray, futures: FloatArray, k: int = 256) -> Coverage:
    """Coverage of ``futures [N, 8, 3]`` by ``vocabulary [V, 8, 3]`` under the default filter with K = ``k``."""
    from dreamerad_data.labels.filter import FilterConfig, filter_vocabulary

    ade = np.empty(futures.shape[0])
    fde = np.empty(futures.shape[0])
    passing = np.empty(futures.shape[0], dtype=np.int64)
    config = FilterConfig(k=k)
    for i, future in enumerate(futures):
        dist = np.linalg.norm(vocabulary[:, :, :2] - future[None, :, :2], axis=-1)
        ade[i] = dist.mean(axis=1).min()
        fde[i] = dist[:, -1].min()
        passing[i] = filter_vocabulary(vocabulary, future, config).num_passing

    def q(values: np.ndarray, qs: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(float(np.quantile(values, x)) for x in qs) if values.size else tuple(float("nan") for _ in qs)

    ends = vocabulary[:, -1]
    return Coverage(
        vocabulary_size=int(vocabulary.shape[0]),
        scenes=int(futures.shape[0]),
        ade_m=q(ade, (0.5, 0.9, 1.0)),  # type: ignore[arg-type]
        fde_m=q(fde, (0.5, 0.9, 1.0)),  # type: ignore[arg-type]
        passing=tuple(int(v) for v in q(passing, (0.0, 0.1, 0.5, 1.0))) if passing.size else (0, 0, 0, 0),  # type: ignore[arg-type]
        share_full=float((passing >= k).mean()) if passing.size else 0.0,
        k=k,
        end_x_m=(float(ends[:, 0].min()), float(ends[:, 0].max())),
        end_y_m=(float(ends[:, 1].min()), float(ends[:, 1].max())),
    )
