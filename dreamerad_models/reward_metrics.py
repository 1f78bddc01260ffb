"""Reward-model evaluation metrics as small numpy functions: AUC, accuracy, expected calibration error.

Labels are soft (NC and DDC take 0.5, EP is continuous in [0, 1]). AUC and accuracy use binarised labels: a label
``>= positive_threshold`` (0.5) is a positive, so NC / DDC 0.5 count as passing, as they do not zero the PDM score
multiplier. ECE compares the mean predicted probability with the mean soft label per probability bin (for binary
labels this is the usual ECE of Guo et al., ICML 2017).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class RewardMetricsConfig:
    """Label binarisation and prediction thresholds, and the number of equal-width ECE bins over [0, 1]."""

    positive_threshold: float = 0.5  # label >= this is a positive
    decision_threshold: float = 0.5  # predicted probability >= this predicts a positive
    ece_bins: int = 10  # Guo et al. (ICML 2017) use 15; 10 is the common default elsewhere


@dataclass(frozen=True)
class RewardMetrics:
    """Per (dimension, horizon) ``[K, H]`` arrays: ``auc`` (NaN where one class only), ``accuracy``, ``ece``,
    ``positives`` (fraction of binarised positives), and ``count`` samples per cell."""

    auc: FloatArray
    accuracy: FloatArray
    ece: FloatArray
    positives: FloatArray
    count: int


def binarise(labels: npt.ArrayLike, threshold: float = 0.5) -> BoolArray:
    """Soft labels ``[...]`` -> positives ``[...]`` bool (``label >= threshold``)."""
    return np.asarray(labels, dtype=np.float64) >= threshold


def roc_auc(probabilities: npt.ArrayLike, positives: npt.ArrayLike) -> float:
    """ROC AUC of ``probabilities [N]`` against ``positives [N]`` bool (scikit-learn); NaN when one class only."""
    from sklearn.metrics import roc_auc_score

    y = np.asarray(positives, dtype=bool)
    if y.all() or not y.any():
        return float("nan")
    return float(roc_auc_score(y, np.asarray(probabilities, dtype=np.float64)))


def accuracy(probabilities: npt.ArrayLike, positives: npt.ArrayLike, threshold: float = 0.5) -> float:
    """Fraction of ``probabilities [N]`` whose ``>= threshold`` decision equals ``positives [N]``."""
    p = np.asarray(probabilities, dtype=np.float64)
    if p.size == 0:
        raise ValueError("accuracy of an empty set of predictions")
    return float(np.mean((p >= threshold) == np.asarray(positives, dtype=bool)))


def expected_calibration_error(probabilities: npt.ArrayLike, targets: npt.ArrayLike, bins: int = 10) -> float:
    """sum_b (n_b / N) |mean p_b - mean y_b| over ``bins`` equal-width bins of ``probabilities [N]`` in [0, 1]
    (the last bin includes 1); ``targets [N]`` in [0, 1] (soft or binary)."""
    p = np.asarray(probabilities, dtype=np.float64)
    y = np.asarray(targets, dtype=np.float64)
    if p.size == 0 or p.shape != y.shape:
        raise ValueError(f"ECE needs equal non-empty shapes, got probabilities {p.shape} and targets {y.shape}")
    if bins < 1:
        raise ValueError(f"ECE bins must be >= 1, got {bins}")
    which = np.minimum((p * bins).astype(np.int64), bins - 1)
    total = 0.0
    for b in np.unique(which):
        in_bin = which == b
        total += in_bin.sum() / p.size * abs(p[in_bin].mean() - y[in_bin].mean())
    return float(total)


def within_group_spearman(scores: npt.ArrayLike, targets: npt.ArrayLike, groups: npt.ArrayLike) -> tuple[float, int]:
    """Mean Spearman rank correlation of ``scores [N]`` with ``targets [N]`` inside each group of ``groups [N]``
    (one scene's candidates: GRPO's advantages only compare candidates of one scene). Groups with fewer than three
    members or constant targets are left out; constant scores in a group count as 0 (no ranking). Returns (mean,
    groups used); (NaN, 0) when no group qualifies."""
    from scipy.stats import spearmanr

    x, y, g = (np.asarray(a) for a in (scores, targets, groups))
    if not x.shape == y.shape == g.shape or x.ndim != 1:
        raise ValueError(f"within-group ranking needs equal [N] arrays, got {x.shape}, {y.shape}, {g.shape}")
    rhos = []
    for group in np.unique(g):
        member = g == group
        if member.sum() < 3 or np.ptp(y[member]) == 0:
            continue
        rhos.append(0.0 if np.ptp(x[member]) == 0 else float(spearmanr(x[member], y[member]).statistic))
    return (float(np.mean(rhos)), len(rhos)) if rhos else (float("nan"), 0)


def reward_metrics(
    probabilities: npt.ArrayLike, labels: npt.ArrayLike, config: RewardMetricsConfig = RewardMetricsConfig()
) -> RewardMetrics:
    """``probabilities [N, H, K]`` and soft ``labels [N, H, K]`` (horizon-major, like the model's logits) ->
    RewardMetrics with ``[K, H]`` arrays (dimension-major, like the printed table)."""
    p = np.asarray(probabilities, dtype=np.float64)
    y = np.asarray(labels, dtype=np.float64)
    if p.ndim != 3 or p.shape != y.shape or p.shape[0] == 0:
        raise ValueError(f"reward metrics need [N, H, K] probabilities and labels, got {p.shape} and {y.shape}")
    positives = binarise(y, config.positive_threshold)
    _, horizons, dims = p.shape
    out = {name: np.zeros((dims, horizons)) for name in ("auc", "accuracy", "ece", "positives")}
    for k in range(dims):
        for h in range(horizons):
            out["auc"][k, h] = roc_auc(p[:, h, k], positives[:, h, k])
            out["accuracy"][k, h] = accuracy(p[:, h, k], positives[:, h, k], config.decision_threshold)
            out["ece"][k, h] = expected_calibration_error(p[:, h, k], y[:, h, k], config.ece_bins)
            out["positives"][k, h] = positives[:, h, k].mean()
    return RewardMetrics(count=int(p.shape[0]), **out)
