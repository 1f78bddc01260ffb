"""Candidate trajectories of a scene with the label that colours them and the step where each one fails.

Values come from label shards when given, else from scoring the candidates with ``eval.pdm.score`` (pairwise,
no human filter, as the labels are made). The failing step always comes from the scorer's explanations: the
first 0.1 s frame at which the chosen metric (for ``epdms``: any metric) fails within the horizon.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dreamerad_data.labels.schema import METRIC_COLUMNS, SceneLabels
from dreamerad_data.render.geometry import to_ego_xy
from dreamerad_data.scene import Scene
from eval.pdm import score
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import FloatArray, IntArray, SceneInputs

#: Metrics a render can colour by: the final score and the short sub-score names.
METRICS: tuple[str, ...] = ("epdms",) + METRIC_COLUMNS
#: Horizons scored when no labels are given [s].
SCORED_HORIZONS_S: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)
#: Display names of the metrics.
METRIC_TITLES: dict[str, str] = {
    "epdms": "EPDMS (no EC)", "nc": "NC", "dac": "DAC", "ddc": "DDC", "tlc": "TLC", "ep": "EP", "ttc": "TTC",
    "lk": "LK", "hc": "HC",
}


@dataclass(frozen=True)
class CandidateScores:
    """Candidates ``poses: [P, 8, 3]`` ego frame; ``sub_scores: [P, H, 8]`` (SUB_SCORES order) and
    ``score: [P, H]`` at ``horizons_s: [H]``; ``fail_frame: [P, H, 7]`` first failing frame per explained metric
    (explanation order of ``EXPLAINED``, -1 none); ``states_xy: [P, 41, 2]`` simulated rear axle, global;
    ``source`` 'labels' or 'scored'."""

    poses: FloatArray
    sub_scores: FloatArray
    score: FloatArray
    horizons_s: FloatArray
    fail_frame: IntArray
    states_xy: FloatArray
    source: str


#: Metrics with a failing-step explanation (eval.pdm ScoreResult.explanations keys), in that order.
EXPLAINED: tuple[str, ...] = (
    "no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
    "traffic_light_compliance", "time_to_collision_within_bound", "lane_keeping", "history_comfort",
)


def score_candidates(inputs: SceneInputs, poses: FloatArray, horizons_s: tuple[float, ...]) -> CandidateScores:
    """Score ego-frame ``poses: [P, 8, 3]`` pairwise with the reference (no human filter) at ``horizons_s``."""
    result = score(inputs, poses, horizons_s=horizons_s, human_filter=False)
    fail = np.stack([result.unfiltered.explanations[name].time_idx for name in EXPLAINED], axis=-1)
    return CandidateScores(
        poses=np.asarray(poses, dtype=np.float64), sub_scores=result.sub_scores, score=result.score,
        horizons_s=np.asarray(horizons_s, dtype=np.float64), fail_frame=fail.astype(np.int64),
        states_xy=result.simulated_states[:, :, :2], source="scored",
    )


def with_labels(scored: CandidateScores, labels: SceneLabels, horizons_s: tuple[float, ...]) -> CandidateScores:
    """Replace the scored values by the label shard's (valid candidates, same order); horizons must match."""
    if labels.sub_scores.shape[1] != len(horizons_s):
        raise ValueError(f"labels of scene {labels.token}: {labels.sub_scores.shape[1]} horizons, expected "
                         f"{len(horizons_s)}")
    valid = labels.candidate_valid
    return CandidateScores(
        poses=scored.poses, sub_scores=labels.sub_scores[valid], score=labels.score[valid],
        horizons_s=np.asarray(horizons_s, dtype=np.float64), fail_frame=scored.fail_frame,
        states_xy=scored.states_xy, source="labels",
    )


def horizon_index(horizons_s: FloatArray, horizon_s: float) -> int:
    """Index of ``horizon_s`` in ``horizons_s``; ValueError naming --horizon otherwise."""
    match = np.flatnonzero(np.isclose(horizons_s, horizon_s))
    if match.size == 0:
        raise ValueError(f"--horizon {horizon_s} is not one of the horizons {[float(h) for h in horizons_s]}")
    return int(match[0])


def metric_values(scores: CandidateScores, metric: str, horizon_s: float) -> FloatArray:
    """The chosen label of every candidate: [P]."""
    if metric not in METRICS:
        raise ValueError(f"--metric must be one of {', '.join(METRICS)}, got {metric!r}")
    h = horizon_index(scores.horizons_s, horizon_s)
    if metric == "epdms":
        return scores.score[:, h]
    return scores.sub_scores[:, h, METRIC_COLUMNS.index(metric)]


def failing_frames(scores: CandidateScores, metric: str, horizon_s: float) -> IntArray:
    """First failing 0.1 s frame of every candidate for ``metric`` (``epdms``: the earliest of any metric): [P]."""
    h = horizon_index(scores.horizons_s, horizon_s)
    frames = scores.fail_frame[:, h]
    if metric != "epdms":
        name = SUB_SCORES[METRIC_COLUMNS.index(metric)]
        if name not in EXPLAINED:
            return np.full(frames.shape[0], -1, dtype=np.int64)
        return frames[:, EXPLAINED.index(name)]
    masked = np.where(frames >= 0, frames, np.iinfo(np.int64).max)
    first = masked.min(axis=1)
    return np.where(first == np.iinfo(np.int64).max, -1, first)


def fail_points(scores: CandidateScores, frames: IntArray, ego_pose: FloatArray) -> FloatArray:
    """Ego-frame (of ``ego_pose: [3]``) position of each candidate's simulated rear axle at ``frames: [P]``
    (NaN where -1): [P, 2]."""
    out = np.full((frames.shape[0], 2), np.nan)
    hit = frames >= 0
    if hit.any():
        xy = scores.states_xy[np.flatnonzero(hit), np.minimum(frames[hit], scores.states_xy.shape[1] - 1)]
        out[hit] = to_ego_xy(np.asarray(ego_pose, dtype=np.float64), xy)
    return out


def load_candidate_poses(spec: str) -> FloatArray:
    """A ``.npy`` vocabulary path -> checked [V, 8, 3] ego-frame poses; ValueError naming --candidates."""
    from dreamerad_data.vocab import load_vocabulary

    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--candidates: expected 'human' or a vocabulary .npy file, got {spec!r} (no such file)")
    return load_vocabulary(path)


@dataclass(frozen=True)
class LabelSet:
    """One scene's label row with what it needs from its manifest: ``horizons_s`` and the vocabulary hash/size."""

    labels: SceneLabels
    horizons_s: tuple[float, ...]
    vocabulary_hash: str
    vocabulary_size: int


def find_labels(directory: str | Path, token: str) -> LabelSet:
    """The label row of scene ``token`` in a label shard directory; ValueError when it labels other scenes."""
    import pyarrow.compute as pc

    from dreamerad_data.labels.reader import open_label_shards
    from dreamerad_data.labels.schema import table_to_labels
    from dreamerad_data.shards import iter_tables, read_shard

    manifest = open_label_shards(directory)
    config = manifest.config
    horizons = tuple(float(h) for h in config.get("labels", {}).get("horizons_s", ()))
    vocab = config.get("vocabulary", {})
    for path, tokens in iter_tables(directory, manifest, columns=["token"]):
        if pc.any(pc.equal(tokens.column("token"), token)).as_py():
            shard = read_shard(path)
            row = table_to_labels(shard.filter(pc.equal(shard.column("token"), token)))[0]
            return LabelSet(row, horizons, str(vocab.get("hash", "")), int(vocab.get("size", -1)))
    raise ValueError(f"--labels {directory}: no labels for scene {token!r} (they label other scenes)")


def label_poses(label_set: LabelSet, vocabulary: FloatArray) -> FloatArray:
    """The valid candidates' ego-frame poses ``[K', 8, 3]`` from the vocabulary the labels index."""
    from dreamerad_data.vocab import vocabulary_hash

    if label_set.vocabulary_size != vocabulary.shape[0] or (
        label_set.vocabulary_hash and label_set.vocabulary_hash != vocabulary_hash(vocabulary)
    ):
        raise ValueError(f"--candidates: the labels index a {label_set.vocabulary_size}-entry vocabulary "
                         f"(hash {label_set.vocabulary_hash}), not this {vocabulary.shape[0]}-entry one")
    labels = label_set.labels
    return vocabulary[labels.candidate_index[labels.candidate_valid]]


@dataclass(frozen=True)
class CandidateSource:
    """Where candidates come from, checked once: ``vocabulary [V, 8, 3]`` (None = the human future) and the label
    shard directory colouring them (None = score on the fly)."""

    vocabulary: FloatArray | None = None
    labels: Path | None = None


def candidate_source(candidates: str = "human", labels: str | Path | None = None) -> CandidateSource:
    """Check the ``--candidates`` / ``--labels`` pair (before any work) -> CandidateSource; ValueError naming the
    flag otherwise."""
    from dreamerad_data.labels.reader import open_label_shards

    if labels is not None:
        if candidates == "human":
            raise ValueError("--labels needs --candidates VOCAB.npy: the vocabulary the labels index")
        if not Path(labels).is_dir():
            raise ValueError(f"--labels {labels}: no such directory")
        open_label_shards(labels)
    vocabulary = None if candidates == "human" else load_candidate_poses(candidates)
    return CandidateSource(vocabulary, None if labels is None else Path(labels))


def candidates_for_scene(scene: Scene, source: CandidateSource = CandidateSource()) -> CandidateScores:
    """Candidates of a scene with their scores: from label shards (their valid candidates, poses from the
    vocabulary) or, without labels, the human future or every vocabulary row scored by ``eval.pdm``."""
    if source.labels is not None and source.vocabulary is not None:
        label_set = find_labels(source.labels, scene.token)
        poses = label_poses(label_set, source.vocabulary)
        if poses.shape[0] == 0:
            raise ValueError(f"--labels {source.labels}: scene {scene.token} has no valid candidate")
        scored = score_candidates(scene.inputs, poses, label_set.horizons_s)
        return with_labels(scored, label_set.labels, label_set.horizons_s)
    poses = scene.inputs.human_future[None] if source.vocabulary is None else source.vocabulary
    return score_candidates(scene.inputs, poses, SCORED_HORIZONS_S)
