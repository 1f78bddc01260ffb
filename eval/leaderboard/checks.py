"""Submission checks before scoring: every problem listed with its token.

The submission is read leniently (``raw.read_raw``: poses as stored, any shape, NaN kept; pickles still go through
the allow-list unpickler, so nothing in them runs) and compared with the scene set: missing and extra tokens, wrong
shapes, non-finite values, implausible jumps between consecutive poses, and a sampling other than the two NavSim
scores over its 4 s horizon as they are: 8 poses at 0.5 s (its default) or 40 at 0.1 s (the simulator's own
sampling, as GTRS-style planners submit: ``TrajectorySampling(num_poses=40, interval_length=0.1)``). A trajectory
without a declared sampling (tables, bare arrays) has NavSim's default ``Trajectory`` sampling, 8 poses at 0.5 s.
Extra tokens (trajectories for no scene of the set) are ignored, as NavSim ignores them, unless the check is
strict.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from eval.leaderboard.raw import RawPrediction, RawSubmission, read_raw
from eval.pdm.inputs import NUM_TRAJECTORY_POSES, TRAJECTORY_INTERVAL_S

__all__ = ["EXTRA_TOKEN", "CheckConfig", "CheckReport", "Problem", "RawPrediction", "RawSubmission", "check_submission",
           "pose_interval_s", "read_raw", "scorable_poses", "trajectory_problems"]

#: Problem kinds, in the order a report lists them.
PROBLEM_KINDS: tuple[str, ...] = ("missing", "extra_token", "duplicate", "shape", "non_finite", "sampling", "jump")
#: A trajectory for a token the scene set does not have: NavSim scores only the scene set's tokens and ignores
#: the rest (``run_pdm_score_one_stage`` looks each scene token up in the submission); refused when strict.
EXTRA_TOKEN = "extra_token"
#: Kinds that make a token unscorable (it is failed under ``allow_missing``); extra tokens are ignored.
UNSCORABLE_KINDS: frozenset[str] = frozenset({"missing", "duplicate", "shape", "non_finite", "sampling", "jump"})


#: 40 poses at 0.1 s: NavSim's simulator sampling over 4 s, scored pose for pose (``eval.pdm.score(interval_s=0.1)``).
DENSE_NUM_POSES = 40
DENSE_INTERVAL_S = 0.1


@dataclass(frozen=True)
class CheckConfig:
    """Plausibility limits of a trajectory (ego frame, per 0.5 s step; a 0.1 s trajectory is judged on its 0.5 s
    knots, every fifth pose)."""

    #: Largest distance between consecutive poses (and from the origin to the first): 50 m/s for 0.5 s.
    max_step_m: float = 25.0
    #: Largest heading change between consecutive poses [rad] (about 3.1 rad/s).
    max_heading_step_rad: float = 1.57
    #: NavSim's proposal sampling (``TrajectorySampling(num_poses=8, interval_length=0.5)``), the step the limits
    #: above are given for.
    num_poses: int = NUM_TRAJECTORY_POSES
    interval_s: float = TRAJECTORY_INTERVAL_S
    #: The samplings accepted, ``(num_poses, interval_s)``: NavSim's default and the 0.1 s one.
    samplings: tuple[tuple[int, float], ...] = (
        (NUM_TRAJECTORY_POSES, TRAJECTORY_INTERVAL_S), (DENSE_NUM_POSES, DENSE_INTERVAL_S),
    )

    def sampling_text(self) -> str:
        """``8 poses at 0.5 s or 40 at 0.1 s``."""
        return " or ".join(f"{n} poses at {i} s" if k == 0 else f"{n} at {i} s"
                           for k, (n, i) in enumerate(self.samplings))


DEFAULT_CHECK = CheckConfig()


@dataclass(frozen=True)
class Problem:
    """One problem: ``kind`` (PROBLEM_KINDS), the ``token`` (None for the whole file), ``stage`` and a sentence."""

    kind: str
    token: str | None
    stage: int
    detail: str

    def line(self) -> str:
        """``kind  token (stage s): detail``, the form the CLI prints."""
        return f"{self.kind:<11} {self.token or '-'} (stage {self.stage}): {self.detail}"


@dataclass(frozen=True)
class CheckReport:
    """Problems found; ``ok`` when there are none."""

    problems: tuple[Problem, ...]
    tokens_checked: int

    @property
    def ok(self) -> bool:
        """No problem at all."""
        return not self.problems

    def unscorable(self, stage: int) -> frozenset[str]:
        """Tokens of ``stage`` that cannot be scored (missing or with a bad trajectory)."""
        return frozenset(p.token for p in self.problems if p.stage == stage and p.kind in UNSCORABLE_KINDS and p.token)

    def count(self, kind: str) -> int:
        """Number of problems of ``kind``."""
        return sum(p.kind == kind for p in self.problems)

    @property
    def extra_tokens(self) -> tuple[Problem, ...]:
        """Trajectories for tokens the scene set does not have (ignored unless strict), in report order."""
        return tuple(p for p in self.problems if p.kind == EXTRA_TOKEN)

    def refusing(self, strict: bool = False) -> tuple[Problem, ...]:
        """Problems that refuse the submission (without ``allow_missing``): all but extra tokens, those too if
        ``strict``."""
        return tuple(p for p in self.problems if strict or p.kind != EXTRA_TOKEN)


def pose_interval_s(poses: np.ndarray, config: CheckConfig = DEFAULT_CHECK) -> float:
    """Pose interval [s] of a trajectory that passed the checks: that of the accepted sampling with its pose count."""
    return dict(config.samplings)[int(poses.shape[0])]


def _accepted(num_poses: int, interval_s: float, config: CheckConfig) -> bool:
    return any(num_poses == n and np.isclose(interval_s, i) for n, i in config.samplings)


def trajectory_problems(token: str, stage: int, raw: RawPrediction, config: CheckConfig = DEFAULT_CHECK) -> list[Problem]:
    """Problems of one stored trajectory: shape, non-finite values, sampling, implausible jumps."""
    poses = raw.poses
    out: list[Problem] = []
    declared = raw.num_poses is not None and raw.interval_s is not None
    if declared and not _accepted(raw.num_poses, raw.interval_s, config):  # type: ignore[arg-type]
        out.append(Problem("sampling", token, stage, f"declared {raw.num_poses} poses at {raw.interval_s} s, "
                           f"expected {config.sampling_text()}"))
    counts = [n for n, _ in config.samplings]
    wanted = raw.num_poses if declared and raw.num_poses in counts else config.num_poses  # undeclared: the default
    if poses.ndim != 2 or poses.shape[-1] != 3 or poses.shape[0] != wanted:
        detail = f"poses have shape {poses.shape}, expected ({wanted}, 3)"
        if poses.ndim == 2 and poses.shape[-1] == 3 and poses.shape[0] > 0:
            n = poses.shape[0]
            interval = None if declared else dict(config.samplings).get(n)
            detail += (f" (a {n}-pose trajectory: declare TrajectorySampling(num_poses={n}, interval_length={interval}))"
                       if interval else f" (a {n}-pose trajectory: wrong sampling?)")
        out.append(Problem("shape", token, stage, detail))
        return out
    bad = ~np.isfinite(poses)
    if bad.any():
        steps = sorted({int(i) for i in np.nonzero(bad.any(axis=1))[0]})
        out.append(Problem("non_finite", token, stage, f"NaN/inf at pose(s) {', '.join(str(s + 1) for s in steps)}"))
        return out
    if out:  # a declared sampling that is not scored: no step to judge the jumps by
        return out
    # a 0.1 s plan is judged on its 0.5 s knots (every fifth pose): the same steps and limits whatever the sampling
    stride = max(1, round(config.interval_s / pose_interval_s(poses, config)))
    knots = poses[stride - 1 :: stride]
    xy = np.vstack([np.zeros((1, 2)), knots[:, :2]])
    step_m = np.hypot(*np.diff(xy, axis=0).T)
    heading = np.concatenate([[0.0], knots[:, 2]])
    turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)

    def before(i: int) -> str:
        return "the one before" if stride == 1 else ("the start" if i == 0 else f"pose {i * stride}")

    for i in np.nonzero(step_m > config.max_step_m)[0]:
        out.append(Problem("jump", token, stage, f"pose {(i + 1) * stride} is {step_m[i]:.1f} m from {before(i)} "
                           f"(limit {config.max_step_m} m per {config.interval_s} s)"))
    for i in np.nonzero(turn > config.max_heading_step_rad)[0]:
        out.append(Problem("jump", token, stage, f"heading turns {turn[i]:.2f} rad at pose {(i + 1) * stride} "
                           f"(limit {config.max_heading_step_rad} rad per {config.interval_s} s)"))
    return out


def check_submission(
    raw: RawSubmission, expected: Mapping[int, frozenset[str]], config: CheckConfig = DEFAULT_CHECK
) -> CheckReport:
    """Compare ``raw`` with the ``expected`` tokens per stage (stage -> tokens the scene set wants scored)."""
    problems: list[Problem] = []
    checked = 0
    for stage in sorted(set(expected) | set(raw.entries)):
        wanted = expected.get(stage, frozenset())
        entries = raw.entries.get(stage, ())
        seen: set[str] = set()
        for token, prediction in entries:
            checked += 1
            if token in seen:
                problems.append(Problem("duplicate", token, stage, "token listed more than once"))
                continue
            seen.add(token)
            if token not in wanted:
                problems.append(Problem(EXTRA_TOKEN, token, stage, "not in the scene set (ignored unless --strict)"))
                continue
            problems.extend(trajectory_problems(token, stage, prediction, config))
        for token in sorted(wanted - seen):
            problems.append(Problem("missing", token, stage, "no trajectory for this scene"))
    order = {k: i for i, k in enumerate(PROBLEM_KINDS)}
    problems.sort(key=lambda p: (order[p.kind], p.stage, p.token or ""))
    return CheckReport(tuple(problems), checked)


def scorable_poses(raw: RawSubmission, report: CheckReport, stage: int) -> dict[str, np.ndarray]:
    """token -> [8, 3] (0.5 s) or [40, 3] (0.1 s) float64 poses of ``stage`` for every token without an unscorable
    problem (first entry); ``pose_interval_s`` gives each one's interval."""
    bad = report.unscorable(stage)
    out: dict[str, np.ndarray] = {}
    for token, prediction in raw.entries.get(stage, ()):
        if token not in bad and token not in out:
            out[token] = np.array(prediction.poses, dtype=np.float64)
    return out
