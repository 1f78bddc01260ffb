"""Test helper: the largest difference of two pose / state arrays, headings compared modulo 2 pi."""

from __future__ import annotations

import numpy as np


def max_pose_error(a: np.ndarray, b: np.ndarray, heading_column: int) -> float:
    """Largest |a - b| over ``[..., D]`` arrays, column ``heading_column`` compared modulo 2 pi (0 when empty)."""
    if a.size == 0:
        return 0.0
    error = np.abs(a - b)
    d = a[..., heading_column] - b[..., heading_column]
    error[..., heading_column] = np.abs(np.arctan2(np.sin(d), np.cos(d)))
    return float(error.max())
