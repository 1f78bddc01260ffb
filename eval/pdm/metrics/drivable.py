"""Drivable area compliance (NavSim ``_calculate_drivable_area_compliance``): 0 if any frame is non-drivable."""

from __future__ import annotations

from eval.pdm.geometry import BoolArray
from eval.pdm.inputs import IntArray
from eval.pdm.metrics.collision import MetricTrace
from eval.pdm.metrics.common import first_true, trace_from_first


def drivable_area_compliance(non_drivable: BoolArray, horizon_frames: IntArray) -> MetricTrace:
    """DAC ``[P, H]`` from the non-drivable flag ``[P, T]`` (a corner outside every drivable-area polygon)."""
    return trace_from_first(first_true(non_drivable), horizon_frames)
