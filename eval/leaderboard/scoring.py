"""Score one token: eval.pdm.score on the submitted trajectory, plus what the leaderboard reports beside it.

``score_task`` is the unit a worker process runs: a scene's inputs, the submitted poses and (for EC) the previous
frame's initial state and submitted poses -> ``TokenScore`` (NavSim's CSV values, PDMS v1 parts, explanations,
the plan's end point and the start point for the two-stage weights).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eval.leaderboard.rows import SCORE_COLUMNS, TokenRow
from eval.pdm import PDMScoreResult, PreviousPlans, score
from eval.pdm.aggregate import normalise_progress_v1, pdms_v1
from eval.pdm.config import DEFAULT_CONFIG
from eval.pdm.human_filter import SUB_SCORES
from eval.pdm.inputs import (
    FRAME_INTERVAL_S,
    TRAJECTORY_INTERVAL_S,
    EgoStates,
    FloatArray,
    InputError,
    SceneInputs,
    StateIndex,
)

#: PDMS v1 parts reported per token (NavSim v1.1, no human filter).
PDMS_V1_FIELDS: tuple[str, ...] = ("no_at_fault_collisions", "drivable_area_compliance",
                                   "time_to_collision_within_bound", "comfort", "ego_progress", "pdms")


@dataclass(frozen=True)
class Explained:
    """Why one metric of one token is below 1: first failing 0.1 s step (-1 none), its time [s], the cause (obstacle
    token, ``red_light_<id>``, or failed comfort bound), and whether the human filter set the metric to 1."""

    metric: str
    value: float
    first_failing_step: int
    time_s: float
    cause: str
    filtered: bool


@dataclass(frozen=True)
class ScoreTask:
    """One token to score: the scene inputs and poses ``[N, 3]`` at ``interval_s`` (8 at 0.5 s or 40 at 0.1 s);
    ``previous_initial`` / ``previous_poses`` (at ``previous_interval_s``) and the start-time gap
    ``previous_gap_s`` [s] (None: 0.5 s) of the previous frame for EC."""

    token: str
    stage: int
    inputs: SceneInputs
    poses: FloatArray
    human_filter: bool
    previous_initial: EgoStates | None = None
    previous_poses: FloatArray | None = None
    previous_gap_s: float | None = None
    interval_s: float = TRAJECTORY_INTERVAL_S
    previous_interval_s: float = TRAJECTORY_INTERVAL_S


@dataclass(frozen=True)
class TokenScore:
    """The leaderboard's result of one token. ``row`` is NavSim's CSV row; ``pdms_v1`` the PDMS_V1_FIELDS values;
    ``endpoint_xy`` the plan's global end point, ``start_xy`` the initial rear axle (two-stage weights);
    ``failure`` why the token is failed ('' when valid)."""

    token: str
    stage: int
    row: TokenRow
    pdms_v1: tuple[float, ...]
    explanations: tuple[Explained, ...]
    endpoint_xy: tuple[float, float]
    start_xy: tuple[float, float]
    failure: str = ""

    @property
    def valid(self) -> bool:
        """Scored (not failed)."""
        return self.row.valid

    def value(self, column: str) -> float:
        """One CSV column's value."""
        return self.row.values[SCORE_COLUMNS.index(column)]

    @classmethod
    def failed(cls, token: str, stage: int, reason: str) -> TokenScore:
        """A failed token: NavSim's empty row (NaN metrics, valid False)."""
        nan = float("nan")
        return cls(token, stage, TokenRow.failed(token), tuple(nan for _ in PDMS_V1_FIELDS), (), (nan, nan),
                   (nan, nan), reason)


def plan_endpoint(initial_state: FloatArray, poses: FloatArray) -> tuple[float, float]:
    """Global x, y of the last ego-frame pose (``relative_to_absolute_poses`` from the rear axle)."""
    x0, y0, h0 = (float(initial_state[i]) for i in (StateIndex.X, StateIndex.Y, StateIndex.HEADING))
    px, py = float(poses[-1, 0]), float(poses[-1, 1])
    return x0 + np.cos(h0) * px - np.sin(h0) * py, y0 + np.sin(h0) * px + np.cos(h0) * py


def _explanations(result: PDMScoreResult, filter_changed: np.ndarray) -> tuple[Explained, ...]:
    out = []
    for name, explanation in result.unfiltered.explanations.items():
        value = float(getattr(result.unfiltered, name)[0, 0])
        if value >= 1.0:
            continue
        step = int(explanation.time_idx[0, 0])
        out.append(Explained(name, value, step, round(step * FRAME_INTERVAL_S, 6) if step >= 0 else float("nan"),
                             str(explanation.cause[0, 0]), bool(filter_changed[0, 0, SUB_SCORES.index(name)])))
    return tuple(out)


def _pdms_v1(result: PDMScoreResult) -> tuple[float, ...]:
    agent, reference = result.unfiltered, result.reference
    pair = lambda name: np.concatenate([getattr(reference, name)[:, 0], getattr(agent, name)[:, 0]])
    ep = normalise_progress_v1(pair("progress_raw_m"), pair("no_at_fault_collisions"),
                               pair("drivable_area_compliance"), DEFAULT_CONFIG.progress_distance_threshold_m)[1]
    nc = float(agent.no_at_fault_collisions[0, 0])
    dac = float(agent.drivable_area_compliance[0, 0])
    ttc = float(agent.time_to_collision_within_bound[0, 0])
    comfort = float(agent.comfort_v1[0, 0])
    return nc, dac, ttc, comfort, float(ep), float(pdms_v1(nc, dac, float(ep), ttc, comfort))


def score_task(task: ScoreTask) -> TokenScore:
    """Score one token (pairwise mode, 4 s); EC weighted in when the previous frame's plan is given."""
    previous = None
    if task.previous_initial is not None and task.previous_poses is not None:
        previous = PreviousPlans(task.previous_initial, task.previous_poses[None], interval_s=task.previous_interval_s,
                                 gap_s=task.previous_gap_s)
    try:
        result = score(task.inputs, task.poses[None], interval_s=task.interval_s, human_filter=task.human_filter,
                       previous=previous)
    except InputError as exc:  # NavSim's run_pdm_score: a token whose scoring fails gets the empty row
        return TokenScore.failed(task.token, task.stage, f"scoring failed: {exc}")
    values = (*(float(v) for v in result.sub_scores[0, 0]), float(result.two_frame_extended_comfort[0]),
              float(result.score[0, 0]))
    initial = task.inputs.initial_state
    return TokenScore(
        task.token,
        task.stage,
        TokenRow(task.token, True, values),
        _pdms_v1(result),
        _explanations(result, result.filter_changed),
        plan_endpoint(initial, task.poses),
        (float(initial[StateIndex.X]), float(initial[StateIndex.Y])),
    )


def score_batch(tasks: list[ScoreTask]) -> list[TokenScore]:
    """Score a batch of tasks in one worker call."""
    return [score_task(task) for task in tasks]
