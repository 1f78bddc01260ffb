"""The paper's per-scene filtered vocabulary: end-state neighbourhood of the human future, K samples spread by |dy|.

A vocabulary trajectory is kept when its end state (x, y, heading) lies within ``max_dx_m`` / ``max_dy_m`` of the
human future's end state and its heading within ``max_dheading_deg`` (wrapped: min(|a - b|, 2 pi - |a - b|)). The
kept candidates are sorted by |dy| (stable, ties by vocabulary index) and K equally spaced ones are taken. With
fewer than K passing, all are kept and the rest is padding (index -1, mask False); K never changes.

``all_candidates`` (Hydra-MDP / GTRS-style training) skips the filter: every vocabulary row is a candidate, in
vocabulary order, and K must be the vocabulary size V.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.pdm.inputs import BoolArray, FloatArray, IntArray

#: Padding index of a candidate slot with no vocabulary trajectory behind it.
PAD_INDEX = -1


@dataclass(frozen=True)
class FilterConfig:
    """Thresholds and sample count of the filter (DreamerAD, "Reward Annotation and Labeling": 10 m, 5 m, 20 deg,
    K = 256)."""

    max_dx_m: float = 10.0
    max_dy_m: float = 5.0
    max_dheading_deg: float = 20.0
    k: int = 256
    #: Every vocabulary row, in vocabulary order, no thresholds (``k`` = the vocabulary size V).
    all_candidates: bool = False

    def validate(self, vocabulary_size: int | None = None) -> None:
        """Positive thresholds and K >= 1; with ``all_candidates``, K = ``vocabulary_size`` when that is given
        (ValueError naming the option otherwise)."""
        for name in ("max_dx_m", "max_dy_m", "max_dheading_deg"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"filter {name} must be a finite value >= 0, got {value}")
        if self.k < 1:
            raise ValueError(f"filter k must be >= 1, got {self.k}")
        if not isinstance(self.all_candidates, bool):
            raise ValueError(f"filter all_candidates must be True or False, got {self.all_candidates!r}")
        if self.all_candidates and vocabulary_size is not None and self.k != vocabulary_size:
            raise ValueError(f"filter k must equal the vocabulary size with all_candidates (--all-candidates): "
                             f"k = {self.k}, V = {vocabulary_size}")


def all_candidates_config(vocabulary_size: int) -> FilterConfig:
    """The filter config of whole-vocabulary labels: every one of ``vocabulary_size`` rows, K = V."""
    config = FilterConfig(k=int(vocabulary_size), all_candidates=True)
    config.validate(vocabulary_size)
    return config


@dataclass(frozen=True)
class FilteredVocabulary:
    """One scene's candidates: ``indices [K]`` int32 vocabulary rows (PAD_INDEX where padded), ``valid [K]``,
    ``end_delta [K, 3]`` (dx [m], dy [m], wrapped |dheading| [rad]) candidate end minus human end (0 where padded),
    ``num_passing`` how many vocabulary trajectories passed the thresholds (may exceed K)."""

    indices: IntArray
    valid: BoolArray
    end_delta: FloatArray
    num_passing: int

    @property
    def num_valid(self) -> int:
        """Candidates actually present (min(K, num_passing))."""
        return int(self.valid.sum())


def wrapped_angle_difference(a: FloatArray, b: FloatArray | float) -> FloatArray:
    """min(|a - b|, 2 pi - |a - b|) [rad] with |a - b| first reduced modulo 2 pi."""
    d = np.abs(np.asarray(a, dtype=np.float64) - b) % (2.0 * np.pi)
    return np.minimum(d, 2.0 * np.pi - d)


def end_deltas(vocabulary: FloatArray, human_future: FloatArray) -> FloatArray:
    """``vocabulary [V, N, 3]``, ``human_future [N', 3]`` (ego frame) -> ``[V, 3]`` dx, dy, wrapped |dheading|."""
    end = vocabulary[:, -1, :]
    human_end = np.asarray(human_future, dtype=np.float64)[-1]
    return np.stack(
        [end[:, 0] - human_end[0], end[:, 1] - human_end[1], wrapped_angle_difference(end[:, 2], human_end[2])],
        axis=-1,
    )


def spread_indices(n: int, k: int) -> IntArray:
    """``min(n, k)`` strictly increasing positions in ``range(n)``, equally spaced from 0 to n - 1 (exact integers)."""
    if n <= k:
        return np.arange(n, dtype=np.int64)
    if k == 1:
        return np.zeros(1, dtype=np.int64)
    i = np.arange(k, dtype=np.int64)
    return (2 * i * (n - 1) + (k - 1)) // (2 * (k - 1))  # floor(i (n - 1) / (k - 1) + 1/2)


def filter_vocabulary(
    vocabulary: FloatArray, human_future: FloatArray, config: FilterConfig = FilterConfig()
) -> FilteredVocabulary:
    """The paper's filter of ``vocabulary [V, N, 3]`` (N = 8 at 0.5 s or 40 at 0.1 s, the last pose at 4 s)
    around ``human_future [8, 3]`` -> K candidates (padded); with ``all_candidates`` all V rows in order."""
    delta = end_deltas(vocabulary, human_future)
    if config.all_candidates:
        v = vocabulary.shape[0]
        config.validate(v)
        return FilteredVocabulary(indices=np.arange(v, dtype=np.int32), valid=np.ones(v, dtype=bool),
                                  end_delta=delta, num_passing=v)
    passing = (
        (np.abs(delta[:, 0]) <= config.max_dx_m)
        & (np.abs(delta[:, 1]) <= config.max_dy_m)
        & (delta[:, 2] <= np.deg2rad(config.max_dheading_deg))
    )
    kept = np.flatnonzero(passing)
    kept = kept[np.argsort(np.abs(delta[kept, 1]), kind="stable")]
    chosen = kept[spread_indices(kept.shape[0], config.k)]
    k = config.k
    indices = np.full(k, PAD_INDEX, dtype=np.int32)
    valid = np.zeros(k, dtype=bool)
    deltas = np.zeros((k, 3), dtype=np.float64)
    m = chosen.shape[0]
    indices[:m] = chosen
    valid[:m] = True
    deltas[:m] = delta[chosen]
    return FilteredVocabulary(indices=indices, valid=valid, end_delta=deltas, num_passing=int(kept.shape[0]))
