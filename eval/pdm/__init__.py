"""NavSim's PDM / EPDMS scorer and its LQR + kinematic-bicycle simulator, reimplemented from scratch.

``eval.pdm.score(inputs, poses, ...)`` runs the full pipeline (see ``eval.pdm.pipeline``); the parts live in
``inputs`` (the scorer's arrays), ``simulate/``, ``metrics/``, ``aggregate``, ``human_filter``, ``two_stage``.
Nothing here imports any other package of this toolkit.
"""

from eval.pdm.pipeline import MODES, PDMScoreResult, PreviousPlans, RunRecord, score, validate_for_scoring

__all__ = ["MODES", "PDMScoreResult", "PreviousPlans", "RunRecord", "score", "validate_for_scoring"]
