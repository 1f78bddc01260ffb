"""Which frames two-frame extended comfort (EC) compares, as NavSim's one-stage scoring pairs them.

``run_pdm_score_one_stage.infer_start_adjacent_mapping``: of the scored frames of type ORIGINAL, group by log,
sort by start time (``TimePoint.time_s = time_us * 1e-6``) and map each frame to the one before it when the two
start at most 0.55 s apart. ``SceneAggregator._compute_two_frame_comfort`` then compares the two simulated plans
over their overlap, shifted by ``round(gap / 0.1)`` samples. A log's first frame, and a frame whose predecessor is
missing from the scored set (a gap of 1 s at 2 Hz), get no pair: their EC is NaN.

Where NavSim aborts the whole run, this module leaves the frame unpaired instead: two frames of one log with
the same start time (NavSim asserts ``0 < gap < 0.55`` after pairing them), a float gap of exactly 0.55 s (paired
by the mapping's ``<=``, refused by the same assertion; 550,000 us is 0.54999995 s in float seconds, so it pairs)
and a gap under half a sample (an empty overlap).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

#: Largest start-time gap of a pair [s] (``infer_start_adjacent_mapping``'s ``time_gap_threshold``).
MAX_GAP_S: float = 0.55
#: Sample interval of the simulated plans the overlap is counted in [s] (NavSim's proposal sampling).
PLAN_INTERVAL_S: float = 0.1


@dataclass(frozen=True)
class FramePair:
    """A frame and the frame before it in its log: tokens, the start-time gap [s] and the overlap shift [samples]."""

    current: str
    previous: str
    gap_s: float
    shift: int


def adjacent_frames(
    tokens: Sequence[str],
    log_names: Sequence[str],
    times_us: Sequence[int],
    max_gap_s: float = MAX_GAP_S,
    interval_s: float = PLAN_INTERVAL_S,
) -> dict[str, FramePair]:
    """Per token, its pair with the previous frame of the same log (NavSim's rule above); ``tokens``, ``log_names``
    and ``times_us`` are parallel, one entry per scored ORIGINAL frame. Frames without a pair are absent."""
    if not len(tokens) == len(log_names) == len(times_us):
        raise ValueError(f"{len(tokens)} tokens, {len(log_names)} log names, {len(times_us)} times")
    by_log: dict[str, list[tuple[float, int]]] = defaultdict(list)
    for index, (log_name, time_us) in enumerate(zip(log_names, times_us)):
        by_log[log_name].append((int(time_us) * 1e-6, index))
    pairs: dict[str, FramePair] = {}
    for frames in by_log.values():
        frames.sort()
        for (previous_s, previous), (current_s, current) in zip(frames, frames[1:]):
            gap_s = current_s - previous_s
            shift = round(gap_s / interval_s)
            if 0.0 < gap_s < max_gap_s and shift >= 1:
                pairs[tokens[current]] = FramePair(tokens[current], tokens[previous], gap_s, shift)
    return pairs
