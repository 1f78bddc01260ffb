"""Gate: the simulator reproduces NavSim's simulated states on every record of the golden dev file.

Covers every proposal, the reference (``outputs.reference_simulated_states``), the human-filter run of
``human_future`` alone (``outputs.human_filter_reference.simulated_states``) and the previous plans of the
two-frame pairs (``two_frame_pairs[].previous_simulated_states``). Only the initial state and the poses are fed in.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from eval.pdm.golden import iter_records, proposal_poses, record_token, stored_states
from eval.pdm.inputs import TRAJECTORY_INTERVAL_S, StateIndex
from eval.pdm.simulate import simulate

GOLDEN = Path(__file__).resolve().parents[3].parent / "shared" / "golden" / "navsim_pdm_dev.jsonl.gz"

#: Tolerances per StateIndex column: x, y [m]; heading [rad]; everything else in its own unit.
TOLERANCE = np.full(len(StateIndex), 1e-5)
TOLERANCE[[StateIndex.X, StateIndex.Y]] = 1e-4
TOLERANCE[StateIndex.HEADING] = 1e-6


@pytest.fixture(scope="module")
def records() -> list[dict[str, Any]]:
    if not GOLDEN.exists():
        pytest.skip(f"golden file not found: {GOLDEN}")
    return list(iter_records(GOLDEN))


def _abs_diff(simulated: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """|simulated - expected| per field, heading difference wrapped: [..., 11]."""
    diff = np.abs(simulated - expected)
    heading = simulated[..., StateIndex.HEADING] - expected[..., StateIndex.HEADING]
    diff[..., StateIndex.HEADING] = np.abs(np.arctan2(np.sin(heading), np.cos(heading)))
    return diff


def _failures(token: str, labels: list[str], diff: np.ndarray) -> list[str]:
    """Messages for every (trajectory, field) whose max difference over time exceeds the tolerance."""
    worst = diff.max(axis=1)  # [B, 11]
    messages = []
    for b, f in zip(*np.nonzero(worst > TOLERANCE)):
        messages.append(
            f"{token} {labels[b]} {StateIndex(f).name}: max |diff| {worst[b, f]:.3g} > {TOLERANCE[f]:.0e}"
        )
    return messages


def test_proposals_reference_and_human_filter_match_navsim(records: list[dict[str, Any]]) -> None:
    failures: list[str] = []
    max_diff = np.zeros(len(StateIndex))
    for record in records:
        token = record_token(record)
        outputs = record["outputs"]
        poses = np.concatenate(
            [
                proposal_poses(record),
                np.asarray(record["reference"]["poses"], dtype=np.float64)[None],
                np.asarray(record["human_future"], dtype=np.float64)[None],
            ]
        )
        expected = np.concatenate(
            [
                stored_states(record),
                np.asarray(outputs["reference_simulated_states"], dtype=np.float64)[None],
                np.asarray(outputs["human_filter_reference"]["simulated_states"], dtype=np.float64)[None],
            ]
        )
        simulated = simulate(
            np.asarray(record["ego_initial_state"], dtype=np.float64),
            int(record["time_us"]),
            poses,
            TRAJECTORY_INTERVAL_S,
            token=token,
        )
        assert simulated.shape == expected.shape
        labels = [f"proposals[{k}]" for k in range(len(record["proposals"]))] + ["reference", "human_filter"]
        diff = _abs_diff(simulated, expected)
        max_diff = np.maximum(max_diff, diff.max(axis=(0, 1)))
        failures += _failures(token, labels, diff)
    assert not failures, f"{len(failures)} mismatches, e.g.\n" + "\n".join(failures[:20])
    assert (max_diff <= TOLERANCE).all()


def test_two_frame_previous_plans_match_navsim(records: list[dict[str, Any]]) -> None:
    failures: list[str] = []
    num_pairs = 0
    for record in records:
        token = record_token(record)
        for k, pair in enumerate(record["two_frame_pairs"]):
            previous = pair["previous_initial_state"]
            simulated = simulate(
                np.asarray(previous["state"], dtype=np.float64),
                int(previous["time_us"]),
                np.asarray(pair["previous_poses"], dtype=np.float64)[None],
                TRAJECTORY_INTERVAL_S,
                token=token,
            )
            expected = np.asarray(pair["previous_simulated_states"], dtype=np.float64)[None]
            failures += _failures(token, [f"two_frame_pairs[{k}]"], _abs_diff(simulated, expected))
            num_pairs += 1
    assert num_pairs > 0
    assert not failures, f"{len(failures)} mismatches, e.g.\n" + "\n".join(failures[:20])
