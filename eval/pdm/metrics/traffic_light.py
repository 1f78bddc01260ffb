"""Traffic light compliance (NavSim ``_calculate_traffic_light_compliance``).

0 as soon as the ego box intersects a red on-route lane connector in any frame 0 ... N, t = 0 included.
"""

from __future__ import annotations

import numpy as np

from eval.pdm.inputs import IntArray
from eval.pdm.metrics.collision import EventTable, MetricTrace, failures_over_horizons
from eval.pdm.prepared import Obstacles


def traffic_light_compliance(
    obstacles: Obstacles, events: EventTable, num_proposals: int, horizon_frames: IntArray
) -> MetricTrace:
    """TLC ``[P, H]`` from the ego-box x obstacle event table (red-light rows only); cause = the connector."""
    ev = events.subset(obstacles.is_red_light[events.obstacle])
    return failures_over_horizons(
        num_proposals, ev.proposal, ev.frame, ev.obstacle, np.zeros(ev.proposal.size), horizon_frames
    )
