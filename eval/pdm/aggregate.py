"""Aggregation of PDM sub-scores: multiplicative product, weighted metrics, EPDMS and PDMS v1.

All functions are pure over metric arrays of any matching shape (``[P]``, ``[P, H]`` ...). Sources:
``PDMScorer._aggregate_pdm_scores`` (navsim v2 @ 0a380a9), ``compute_final_scores``
(navsim/planning/script/run_pdm_score.py) and ``PDMScorer._aggregate_scores`` of NavSim v1.1.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.inputs import FloatArray


def multiplicative_product(nc: FloatArray, dac: FloatArray, ddc: FloatArray, tlc: FloatArray) -> FloatArray:
    """NC x DAC x TLC x DDC (NavSim ``_multi_metrics.prod(axis=0)``, MultiMetricIndex order NC, DAC, TLC, DDC)."""
    return ((nc * dac) * tlc) * ddc


def weighted_metrics(
    ep: FloatArray, ttc: FloatArray, lk: FloatArray, hc: FloatArray, ec: FloatArray | None = None
) -> FloatArray:
    """Stack ``[..., 5]`` in ``WeightedMetricIndex`` order (EP, TTC, LK, HC, EC); EC 0 when not given (as the scorer)."""
    ec_values = np.zeros_like(ep) if ec is None else np.broadcast_to(ec, ep.shape)
    return np.stack([ep, ttc, lk, hc, ec_values], axis=-1)


def pdm_score_without_ec(
    product: FloatArray, weighted: FloatArray, config: ScorerConfig = DEFAULT_CONFIG
) -> FloatArray:
    """The ``pdm_score`` PDMScorer returns: product x (5 EP + 5 TTC + 2 LK + 2 HC) / 14 (EC excluded)."""
    w = np.asarray(config.weights[:4], dtype=np.float64)
    total = (weighted[..., :4] * w).sum(axis=-1)
    return product * (total / w.sum())


def epdms(
    product: FloatArray, weighted: FloatArray, ec: FloatArray, config: ScorerConfig = DEFAULT_CONFIG
) -> FloatArray:
    """EPDMS (``compute_final_scores``): product x (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16 with EC injected."""
    wm = np.array(weighted, dtype=np.float64, copy=True)
    wm[..., 4] = ec
    w = np.asarray(config.weights, dtype=np.float64)
    return product * ((wm * w).sum(axis=-1) / w.sum())


def pdms_v1(
    nc: FloatArray,
    dac: FloatArray,
    ep_v1: FloatArray,
    ttc: FloatArray,
    comfort: FloatArray,
    config: ScorerConfig = DEFAULT_CONFIG,
) -> FloatArray:
    """PDMS v1 = NC x DAC x (5 EP + 5 TTC + 2 C) / 12 (NavSim v1.1 ``_aggregate_scores``).

    Not covered by the golden files (they hold NavSim v2 outputs); checked by hand computation in the unit tests.
    """
    w = np.array([config.v1_progress_weight, config.v1_ttc_weight, config.v1_comfort_weight])
    weighted = (np.stack([ep_v1, ttc, comfort], axis=-1) * w).sum(axis=-1) / w.sum()
    return (nc * dac) * weighted


def normalise_progress_v1(raw: FloatArray, nc: FloatArray, dac: FloatArray, threshold_m: float) -> FloatArray:
    """NavSim v1.1 EP for one batch (axis 0): masked raw / max masked; when max <= 5 m, 1 (0 where NC x DAC = 0)."""
    product = nc * dac
    masked = raw * product
    norm = np.max(masked, axis=0)
    safe = np.where(norm > threshold_m, norm, 1.0)
    small = np.where(product == 0.0, 0.0, 1.0)
    return np.where(norm > threshold_m, masked / safe, small)
