"""Baseline agents: 8 ego-frame poses at 0.5 s (NavSim's trajectory sampling) for any scene.

* ``constant-velocity`` — NavSim's ``ConstantVelocityAgent`` (``navsim/agents/constant_velocity_agent.py``): poses
  ``((i + 1) * 0.5 s * |v|, 0, 0)`` with ``|v|`` the ego's current speed, built as float32 as NavSim does.
* ``human`` — the logged human future.
* ``pdm-closed`` — our PDM-Closed planner (``eval.pdm.closed``) sampled at 0.5 s; a scene whose reference already is
  PDM-Closed's (``reference_kind == "pdm_closed"``, from ``prepare``) reuses it. ``build_submission`` plans the
  other scenes in batches (``eval.pdm.closed.plan_many``).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dreamerad_data.importers.submission import Submission, write_submission_table
from dreamerad_data.scene import Scene
from eval.pdm.closed import plan, plan_many
from eval.pdm.closed.planner import DEFAULT_BATCH_SIZE
from eval.pdm.frames import global_to_ego
from eval.pdm.inputs import (
    NUM_TRAJECTORY_POSES,
    TRAJECTORY_INTERVAL_S,
    EgoStates,
    FloatArray,
    InputError,
    SceneInputs,
    StateIndex,
)

#: Steps of the 0.1 s PDM-Closed trajectory per 0.5 s pose.
_STEPS_PER_POSE = 5


def constant_velocity_poses(inputs: SceneInputs) -> FloatArray:
    """NavSim ``ConstantVelocityAgent``: straight ahead at the current speed -> [8, 3] ego-frame poses."""
    v = inputs.initial_state[[StateIndex.VELOCITY_X, StateIndex.VELOCITY_Y]]
    speed = (v**2).sum(-1) ** 0.5
    poses = np.array(
        [[(i + 1) * TRAJECTORY_INTERVAL_S * speed, 0.0, 0.0] for i in range(NUM_TRAJECTORY_POSES)], dtype=np.float32
    )
    return poses.astype(np.float64)


def human_poses(inputs: SceneInputs) -> FloatArray:
    """The human future -> [8, 3] ego-frame poses (InputError when the scene has fewer than 8)."""
    poses = np.asarray(inputs.human_future, dtype=np.float64)
    if poses.shape[0] < NUM_TRAJECTORY_POSES:
        raise InputError("human_future", f"needs {NUM_TRAJECTORY_POSES} poses, got {poses.shape[0]}", inputs.token)
    return poses[:NUM_TRAJECTORY_POSES].copy()


def sample_trajectory(inputs: SceneInputs, trajectory: EgoStates) -> FloatArray:
    """A 0.1 s global trajectory starting at the initial state -> its states at 0.5 ... 4.0 s in the ego frame
    [8, 3]."""
    rows = _STEPS_PER_POSE * np.arange(1, NUM_TRAJECTORY_POSES + 1)
    if trajectory.states.shape[0] <= rows[-1]:
        raise InputError("reference.states", f"needs {rows[-1] + 1} states at 0.1 s", inputs.token)
    return global_to_ego(inputs.initial_state[:3], trajectory.states[rows, :3])


def _has_closed_reference(inputs: SceneInputs) -> bool:
    """The scene's reference is a stored PDM-Closed trajectory long enough for 8 poses."""
    return inputs.reference_kind == "pdm_closed" and inputs.reference.states.shape[0] > _STEPS_PER_POSE * 8


def pdm_closed_poses(inputs: SceneInputs) -> FloatArray:
    """PDM-Closed's trajectory at 0.5 s -> [8, 3] ego-frame poses (the stored one for prepared scenes)."""
    if _has_closed_reference(inputs):
        return sample_trajectory(inputs, inputs.reference)
    return sample_trajectory(inputs, plan(inputs).trajectory)


def _pdm_closed_batched(
    scenes: Iterable[Scene], batch_size: int = DEFAULT_BATCH_SIZE
) -> Iterator[tuple[Scene, FloatArray]]:
    """``pdm_closed_poses`` of every scene, in order: ``batch_size`` scenes at a time, those without a stored
    reference planned in one ``plan_many`` batch."""
    iterator = iter(scenes)
    while chunk := list(itertools.islice(iterator, batch_size)):
        unplanned = [scene.inputs for scene in chunk if not _has_closed_reference(scene.inputs)]
        plans = plan_many(unplanned, batch_size=max(len(unplanned), 1))
        for scene in chunk:
            inputs = scene.inputs
            trajectory = inputs.reference if _has_closed_reference(inputs) else next(plans).trajectory
            yield scene, sample_trajectory(inputs, trajectory)


#: Agent name -> pose function (``SceneInputs`` -> [8, 3]).
AGENTS: dict[str, Callable[[SceneInputs], FloatArray]] = {
    "constant-velocity": constant_velocity_poses,
    "human": human_poses,
    "pdm-closed": pdm_closed_poses,
}


def agent_poses(name: str, scene: Scene) -> FloatArray:
    """Run agent ``name`` on one scene -> [8, 3] ego-frame poses (ValueError for an unknown name)."""
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r} (expected one of {', '.join(sorted(AGENTS))})")
    return AGENTS[name](scene.inputs)


@dataclass(frozen=True)
class AgentRun:
    """Outcome of ``run_agent``: the submission written, its path, scene counts per stage."""

    submission: Submission
    out: Path
    first_stage: int
    second_stage: int


def build_submission(name: str, scenes: Iterable[Scene]) -> Submission:
    """Run agent ``name`` on every scene; stage-2 scenes go to the second stage, the rest to the first."""
    first: dict[str, FloatArray] = {}
    second: dict[str, FloatArray] = {}
    if name == "pdm-closed":
        results: Iterable[tuple[Scene, FloatArray]] = _pdm_closed_batched(scenes)
    else:
        results = ((scene, agent_poses(name, scene)) for scene in scenes)
    for scene, poses in results:
        target = second if scene.identity.stage == 2 else first
        target[scene.token] = poses
    return Submission(first_stage=first, second_stage=second, meta={"team_name": f"baseline {name}"})


def run_agent(name: str, scenes: Iterable[Scene], out: str | Path) -> AgentRun:
    """Run agent ``name`` over ``scenes`` and write the submission table to ``out`` (.parquet or .csv)."""
    if name not in AGENTS:
        raise ValueError(f"--agent must be one of {', '.join(sorted(AGENTS))}, got {name!r}")
    submission = build_submission(name, scenes)
    path = write_submission_table(submission, out)
    return AgentRun(submission, path, len(submission.first_stage), len(submission.second_stage))
