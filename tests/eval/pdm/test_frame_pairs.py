"""EC frame pairing as NavSim's ``infer_start_adjacent_mapping`` + ``SceneAggregator`` do it."""

from __future__ import annotations

import numpy as np
import pytest

from eval.pdm.frame_pairs import adjacent_frames
from eval.pdm.metrics.comfort import two_frame_extended_comfort

T0 = 1_623_000_000_000_000  # a 2021 start time [us]: seconds as float lose sub-microsecond precision, as in NavSim


def _pairs(frames: list[tuple[str, str, int]]) -> dict[str, str]:
    tokens, logs, times = zip(*frames)
    return {k: p.previous for k, p in adjacent_frames(list(tokens), list(logs), list(times)).items()}


def test_consecutive_frames_of_one_log_pair_and_the_first_frame_does_not():
    frames = [(f"t{i}", "log", T0 + 500_000 * i) for i in range(4)]
    assert _pairs(frames) == {"t1": "t0", "t2": "t1", "t3": "t2"}
    pair = adjacent_frames(["a", "b"], ["log", "log"], [T0, T0 + 500_000])["b"]
    assert pair.shift == 5 and pair.gap_s == pytest.approx(0.5, abs=1e-6)


def test_pairs_follow_start_time_not_input_order_and_never_cross_logs():
    frames = [("b1", "B", T0 + 500_000), ("a2", "A", T0 + 1_000_000), ("a0", "A", T0), ("b0", "B", T0),
              ("a1", "A", T0 + 500_000)]  # fmt: skip
    assert _pairs(frames) == {"a1": "a0", "a2": "a1", "b1": "b0"}


def test_a_missing_frame_leaves_its_successor_unpaired():
    """NavSim pairs only frames it scored: with frame 1 absent, frame 2 is 1 s after frame 0."""
    frames = [("t0", "log", T0), ("t2", "log", T0 + 1_000_000), ("t3", "log", T0 + 1_500_000)]
    assert _pairs(frames) == {"t3": "t2"}


@pytest.mark.parametrize(
    ("gap_us", "paired", "shift"),
    [(100_000, True, 1), (250_000, True, 2), (540_000, True, 5), (550_000, True, 5), (551_000, False, None),
     (600_000, False, None), (0, False, None), (40_000, False, None)],
)  # fmt: skip
def test_gap_limits(gap_us, paired, shift):
    """Paired when 0 < gap < 0.55 s (in float seconds: 550,000 us is 0.54999995 s after a 2021 start, so NavSim
    pairs it, and so do we) and the overlap shift round(gap / 0.1) is at least one sample; NavSim aborts the run at
    the excluded edges (equal start times, an empty overlap)."""
    pairs = adjacent_frames(["a", "b"], ["log", "log"], [T0, T0 + gap_us])
    assert ("b" in pairs) is paired
    if paired:
        assert pairs["b"].previous == "a" and pairs["b"].shift == shift


def test_the_overlap_shift_follows_the_gap():
    """One drive with a strongly varying acceleration, planned from two frames 0.2 s apart: the overlaps agree
    (EC 1) only when shifted by the 2 samples of that gap, not by the 5 of NavSim's usual 0.5 s."""
    t = 0.1 * np.arange(60)
    acceleration = 3.0 * np.sin(2.0 * t)
    drive = np.zeros((60, 11))
    drive[:, 5] = acceleration  # StateIndex.ACCELERATION_X
    drive[:, 3] = 8.0 + np.cumsum(acceleration) * 0.1
    drive[:, 0] = np.cumsum(drive[:, 3]) * 0.1
    previous, current = drive[None, 0:41], drive[None, 2:43]
    assert two_frame_extended_comfort(current, previous, gap_s=0.2)[0] == 1.0
    assert two_frame_extended_comfort(current, previous, gap_s=None)[0] == 0.0
    assert two_frame_extended_comfort(drive[None, 5:46], previous)[0] == 1.0
    with pytest.raises(ValueError, match="no shifted overlap"):
        two_frame_extended_comfort(current, previous, gap_s=0.01)


def test_parallel_inputs_must_have_one_length():
    with pytest.raises(ValueError, match="2 tokens, 1 log names"):
        adjacent_frames(["a", "b"], ["log"], [T0, T0])
