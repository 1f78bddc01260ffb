"""NavSim's human-penalty filter as a pure function over sub-score arrays.

The human trajectory is scored alone; every sub-score on which the human gets exactly 0 is set to 1 for the
agent (NavSim v2.2 ``pdm_score``). After NavSim's fix of its issue #151 the multiplicative product and the
weighted metrics are recomputed from the filtered sub-scores, but the ``pdm_score`` column is left stale; before
the fix (``pre_151``) nothing was recomputed and the ``pdm_score`` column itself was subject to the filter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.pdm import aggregate
from eval.pdm.inputs import BoolArray, FloatArray
from eval.pdm.metrics.scorer import METRIC_NAMES

#: Sub-scores the filter looks at, in NavSim's ``PDMResults`` order (the columns it does not skip).
SUB_SCORES: tuple[str, ...] = METRIC_NAMES[:8]
FILTER_VARIANTS: tuple[str, ...] = ("post_151", "pre_151")


@dataclass(frozen=True)
class FilteredScores:
    """Filter output. ``sub_scores: [..., 8]`` (SUB_SCORES order), ``changed: [..., 8]`` which were set to 1,
    ``product: [...]``, ``weighted: [..., 5]`` (WeightedMetricIndex order), ``pdm_score_column: [...]`` NavSim's
    ``pdm_score`` column after the filter (stale post-#151)."""

    sub_scores: FloatArray
    changed: BoolArray
    product: FloatArray
    weighted: FloatArray
    pdm_score_column: FloatArray


def human_penalty_filter(
    agent: FloatArray,
    product: FloatArray,
    weighted: FloatArray,
    pdm_score_column: FloatArray,
    human: FloatArray,
    human_pdm_score: FloatArray,
    variant: str = "post_151",
) -> FilteredScores:
    """Apply the filter. ``agent: [..., 8]`` sub-scores with their ``product [...]``, ``weighted [..., 5]`` and
    ``pdm_score_column [...]``; ``human: [..., 8]`` and ``human_pdm_score [...]`` the human scored alone
    (broadcast against the agent's leading axes)."""
    if variant not in FILTER_VARIANTS:
        raise ValueError(f"human filter variant must be one of {FILTER_VARIANTS}, got {variant!r}")
    human = np.broadcast_to(human, agent.shape)
    changed = human == 0.0
    sub = np.where(changed, 1.0, agent)
    if variant == "pre_151":
        score_column = np.where(np.broadcast_to(human_pdm_score, product.shape) == 0.0, 1.0, pdm_score_column)
        return FilteredScores(sub, changed, product, weighted, score_column)
    nc, dac, ddc, tlc, ep, ttc, lk, hc = np.moveaxis(sub, -1, 0)
    new_weighted = np.array(weighted, dtype=np.float64, copy=True)
    new_weighted[..., :4] = np.stack([ep, ttc, lk, hc], axis=-1)
    new_product = aggregate.multiplicative_product(nc, dac, ddc, tlc)
    return FilteredScores(sub, changed, new_product, new_weighted, pdm_score_column)
