"""Reward labels of one scene: filter the vocabulary, score the candidates pairwise with the reference, pack a row.

Each candidate and the human future are simulated once over 4 s and scored by ``eval.pdm.score`` in ``pairwise``
mode (each paired with the scene's reference, EP normalised per pair) at every horizon of ``horizons_s``; horizon
h is the scorer on the first 10 h + 1 states. ``score`` = product x (5 EP + 5 TTC + 2 LK + 2 HC) / 14 per horizon
(no two-frame EC: that needs the previous frame's plans, so it is no per-trajectory label).

A vocabulary at 0.1 s (GTRS's ``[V, 40, 3]``) is scored on its 40 poses, as NavSim scores a
``TrajectorySampling(num_poses=40, interval_length=0.1)`` trajectory; the human future keeps its own 0.5 s.
Candidates are scored ``SCORE_CHUNK_ROWS`` at a time, so a whole 8192-entry vocabulary (``all_candidates``) needs
no more memory than a chunk; pairwise rows are independent, so the chunking changes no value.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dreamerad_data.labels.filter import (
    PAD_INDEX,
    FilterConfig,
    FilteredVocabulary,
    end_deltas,
    filter_vocabulary,
)
from dreamerad_data.labels.schema import SceneLabels
from dreamerad_data.scene import Scene
from dreamerad_data.vocab import GTRS_NUM_POSES, GTRS_POSE_INTERVAL_S, NUM_POSES, POSE_INTERVAL_S
from eval.pdm import score, validate_for_scoring
from eval.pdm.config import DEFAULT_CONFIG
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import FloatArray, IntArray
from eval.pdm.metrics.scorer import ALL_HORIZONS_S
from eval.pdm.pipeline import config_hash
from eval.pdm.prepared import PreparedScene, prepare_scene
from eval.pdm.simulate import SimulatorConfig

#: The scorer mode of every label (NavSim's leaderboard mode).
LABEL_MODE = "pairwise"
#: Candidates per ``eval.pdm.score`` call: bounds a worker's memory whatever K (the scorer's tables grow with the
#: rows of a call); below this, one call scores the candidates and the human future together, as before.
SCORE_CHUNK_ROWS = 1024


class LabelError(ValueError):
    """A scene cannot be labelled (message names the scene token and the field)."""


@dataclass(frozen=True)
class LabelConfig:
    """What a label run computes: the filter (thresholds, K, or every vocabulary row with ``all_candidates``), the
    horizons [s], the human-penalty filter (off by default: labels describe the candidate, not the human; recorded
    in the manifest) and its variant."""

    filter: FilterConfig = field(default_factory=FilterConfig)
    horizons_s: tuple[float, ...] = ALL_HORIZONS_S
    human_filter: bool = False
    filter_variant: str = "post_151"

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict including the scorer mode and the scorer/simulator config hash. The filter entry is its
        thresholds and K, or ``{"all_candidates": true, "k": V}`` for whole-vocabulary labels."""
        fields = dataclasses.asdict(self.filter)
        flag = fields.pop("all_candidates")
        return {
            "filter": {"all_candidates": True, "k": self.filter.k} if flag else fields,
            "horizons_s": [float(h) for h in self.horizons_s],
            "mode": LABEL_MODE,
            "human_filter": self.human_filter,
            "filter_variant": self.filter_variant,
            "scorer_config_hash": config_hash(DEFAULT_CONFIG, SimulatorConfig()),
        }


#: The paper's labels: default filter (10 m, 5 m, 20 deg, K = 256), horizons 0.5 ... 4.0 s, no human filter.
DEFAULT_LABEL_CONFIG = LabelConfig()


@dataclass(frozen=True)
class StageSeconds:
    """Wall time of one scene's stages [s]: filter, per-scene preparation (validation + map structures), and
    simulation + scoring (one ``eval.pdm.score`` call)."""

    filter_s: float = 0.0
    prepare_s: float = 0.0
    score_s: float = 0.0

    def __add__(self, other: StageSeconds) -> StageSeconds:
        return StageSeconds(self.filter_s + other.filter_s, self.prepare_s + other.prepare_s,
                            self.score_s + other.score_s)


def check_labellable(scene: Scene) -> None:
    """A human future of 8 finite poses and a reference of >= 2 states; LabelError naming token and field."""
    inputs, token = scene.inputs, scene.token
    future = np.asarray(inputs.human_future)
    if future.shape != (NUM_POSES, 3) or not np.isfinite(future).all():
        raise LabelError(f"scene {token}: human_future: need {NUM_POSES} finite ego-frame poses [8, 3], got shape "
                         f"{future.shape}")
    if inputs.reference.states.shape[0] < 2:
        raise LabelError(f"scene {token}: reference_states: no reference trajectory ({inputs.reference.states.shape[0]}"
                         f" states; labels are scored pairwise with the reference)")


def pose_interval_s(vocabulary: FloatArray) -> float:
    """Pose interval [s] of a checked vocabulary ``[V, N, 3]``: 0.1 s for GTRS's 40 poses, else 0.5 s (both end at
    4.0 s)."""
    return GTRS_POSE_INTERVAL_S if vocabulary.shape[1] == GTRS_NUM_POSES else POSE_INTERVAL_S


def _score_rows(
    scene: Scene, prepared: PreparedScene, poses: FloatArray, interval_s: float, config: LabelConfig
) -> tuple[FloatArray, FloatArray]:
    """``poses [P, N, 3]`` at ``interval_s`` and then the human future (its own 0.5 s) scored pairwise ->
    ``sub_scores [P + 1, H, 8]``, ``score [P + 1, H]``, the human last; ``SCORE_CHUNK_ROWS`` candidates per call."""
    inputs = scene.inputs
    human = np.asarray(inputs.human_future, dtype=np.float64)[None]
    together = np.isclose(interval_s, POSE_INTERVAL_S)  # the human joins the last chunk, as one call did before
    starts = list(range(0, poses.shape[0], SCORE_CHUNK_ROWS)) or [0]
    calls = [(poses[a : a + SCORE_CHUNK_ROWS], interval_s) for a in starts]
    if together:
        calls[-1] = (np.concatenate([calls[-1][0], human]), interval_s)
    else:
        calls.append((human, POSE_INTERVAL_S))
    sub, final = [], []
    for rows, interval in calls:
        if not rows.shape[0]:
            continue
        result = score(
            inputs, rows, interval_s=interval, mode=LABEL_MODE, horizons_s=tuple(config.horizons_s),
            human_filter=config.human_filter, filter_variant=config.filter_variant, prepared=prepared,
        )
        sub.append(result.sub_scores)
        final.append(result.score)
    return np.concatenate(sub), np.concatenate(final)


def given_candidates(vocabulary: FloatArray, human_future: FloatArray, indices: IntArray) -> FilteredVocabulary:
    """A caller-chosen candidate set (vocabulary rows ``indices``), bypassing the filter: all valid, no padding."""
    indices = np.asarray(indices, dtype=np.int64)
    if indices.ndim != 1 or not indices.size or indices.min() < 0 or indices.max() >= vocabulary.shape[0]:
        raise LabelError(f"candidate indices must be a non-empty [K] array within [0, {vocabulary.shape[0]}), "
                         f"got shape {indices.shape}")
    return FilteredVocabulary(
        indices=indices.astype(np.int32),
        valid=np.ones(indices.shape[0], dtype=bool),
        end_delta=end_deltas(vocabulary[indices], human_future),
        num_passing=int(indices.shape[0]),
    )


def label_scene_timed(
    scene: Scene, vocabulary: FloatArray, config: LabelConfig = DEFAULT_LABEL_CONFIG, candidates: IntArray | None = None
) -> tuple[SceneLabels, StageSeconds]:
    """``label_scene`` plus the wall time of its stages."""
    check_labellable(scene)
    inputs = scene.inputs
    t0 = time.perf_counter()
    if candidates is None:
        chosen = filter_vocabulary(vocabulary, inputs.human_future, config.filter)
    else:
        chosen = given_candidates(vocabulary, inputs.human_future, candidates)
    t1 = time.perf_counter()
    validate_for_scoring(inputs)
    prepared = prepare_scene(inputs, DEFAULT_CONFIG)
    t2 = time.perf_counter()
    valid_rows = chosen.indices[chosen.valid].astype(np.int64)
    scored_sub, scored = _score_rows(scene, prepared, vocabulary[valid_rows], pose_interval_s(vocabulary), config)
    t3 = time.perf_counter()
    k, h = chosen.indices.shape[0], len(config.horizons_s)
    sub = np.zeros((k, h, len(SUB_SCORES)), dtype=np.float64)
    final = np.zeros((k, h), dtype=np.float64)
    m = valid_rows.shape[0]
    sub[chosen.valid] = scored_sub[:m]
    final[chosen.valid] = scored[:m]
    labels = SceneLabels(
        token=scene.token,
        log_name=scene.identity.log_name,
        split=scene.identity.split,
        kind=scene.identity.kind,
        reference_kind=inputs.reference_kind,
        num_passing=chosen.num_passing,
        candidate_index=np.where(chosen.valid, chosen.indices, PAD_INDEX).astype(np.int32),
        candidate_valid=chosen.valid,
        end_delta=chosen.end_delta,
        sub_scores=sub,
        score=final,
        human_sub_scores=scored_sub[m],
        human_score=scored[m],
    )
    return labels, StageSeconds(t1 - t0, t2 - t1, t3 - t2)


def label_scene(
    scene: Scene, vocabulary: FloatArray, config: LabelConfig = DEFAULT_LABEL_CONFIG, candidates: IntArray | None = None
) -> SceneLabels:
    """Labels of one scene: ``vocabulary [V, 8, 3]`` at 0.5 s or ``[V, 40, 3]`` at 0.1 s filtered around the human
    future (or the vocabulary rows ``candidates [K]`` when given), each candidate and the human scored pairwise with
    the reference."""
    return label_scene_timed(scene, vocabulary, config, candidates)[0]
