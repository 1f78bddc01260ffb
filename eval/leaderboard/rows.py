"""One token's row of NavSim's score CSV, without pandas (worker processes import only this)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from eval.pdm.human_filter import SUB_SCORES

#: Metric columns of the one-stage CSV, in NavSim's order.
SCORE_COLUMNS: tuple[str, ...] = (*SUB_SCORES, "two_frame_extended_comfort", "score")
AVERAGE_TOKEN = "average_all_frames"


@dataclass(frozen=True)
class TokenRow:
    """One CSV row: ``token``, ``valid`` and the SCORE_COLUMNS values (NaN where NavSim writes an empty field)."""

    token: str
    valid: bool
    values: tuple[float, ...]

    @classmethod
    def failed(cls, token: str) -> TokenRow:
        """NavSim's row of a failed token: every metric NaN, ``valid`` False."""
        return cls(token, False, tuple(math.nan for _ in SCORE_COLUMNS))
