"""The full PDM score pipeline: ego-frame poses -> simulated states -> sub-scores -> filter -> EC -> final scores.

``score`` scores many proposals of one scene in one vectorised call, in NavSim's two modes:

* ``pairwise`` — every proposal scored together with the reference, exactly NavSim's ``pdm_score`` on
  ``[reference, agent]`` (EP normalised per pair). The leaderboard's and the labels' mode.
* ``batch`` — the reference and all proposals scored together, NavSim's ``score_proposals`` on one batch.

Final scores follow NavSim's ``compute_final_scores``: product x (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16 when the
plans made 0.5 s earlier are given (EC), else product x (5 EP + 5 TTC + 2 LK + 2 HC) / 14 with EC NaN, as NavSim's
one-stage script does for a frame without a previous frame.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from eval.pdm import aggregate
from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.frames import sample_times_us
from eval.pdm.human_filter import FILTER_VARIANTS, SUB_SCORES, FilteredScores, human_penalty_filter
from eval.pdm.inputs import (
    DRIVABLE_MAP_LAYERS,
    TRAJECTORY_INTERVAL_S,
    BoolArray,
    EgoStates,
    FloatArray,
    InputError,
    SceneInputs,
)
from eval.pdm.metrics.comfort import two_frame_extended_comfort
from eval.pdm.metrics.scorer import ScoreResult, score_states
from eval.pdm.prepared import PreparedScene, prepare_scene
from eval.pdm.simulate import SimulatorConfig, simulate, simulate_states, trajectory_to_states
from eval.pdm.simulate.interpolate import interpolate_states
from eval.pdm.versions import library_versions, toolkit_version

MODES: tuple[str, ...] = ("pairwise", "batch")
#: Proposal sampling of a trajectory handed to the toolkit (NavSim: 8 poses at 0.5 s).
DEFAULT_TRAJECTORY_INTERVAL_S: float = 0.5


@dataclass(frozen=True)
class PreviousPlans:
    """The plans made 0.5 s earlier (for EC): ``initial`` the previous frame's ego state (one row), ``poses: [P, N, 3]``
    ego-frame poses in that frame, one per proposal (row i is the previous plan of proposal i), at ``interval_s``;
    ``gap_s`` the start-time gap between the frames (None: the scorer config's 0.5 s; NavSim shifts the overlap by
    ``round(gap / 0.1)`` samples, see ``eval.pdm.frame_pairs``)."""

    initial: EgoStates
    poses: FloatArray
    interval_s: float = DEFAULT_TRAJECTORY_INTERVAL_S
    gap_s: float | None = None


@dataclass(frozen=True)
class RunRecord:
    """What was computed: mode, horizons [s], filter setting and variant, EC availability, scorer/simulator config
    hash, toolkit and library versions. Stored with every result."""

    mode: str
    horizons_s: tuple[float, ...]
    human_filter: bool
    filter_variant: str
    with_extended_comfort: bool
    config_hash: str
    toolkit_version: str
    library_versions: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class PDMScoreResult:
    """Scores of ``P`` proposals at ``H`` horizons.

    ``sub_scores: [P, H, 8]`` in ``human_filter.SUB_SCORES`` order, after the filter when it is on;
    ``multiplicative_metrics_prod: [P, H]`` and ``weighted_metrics: [P, H, 5]`` likewise (EC slot holds EC or 0);
    ``two_frame_extended_comfort: [P]`` (NaN without previous plans); ``score: [P, H]`` the final score every user
    sees (NavSim's ``compute_final_scores``); ``navsim_pdm_score_raw: [P, H]`` NavSim's own ``pdm_score`` column
    (stale after the post-#151 filter, kept for comparison); ``filter_changed: [P, H, 8]`` which sub-scores the
    filter set to 1; ``unfiltered`` / ``reference`` / ``human`` the scorer outputs before the filter, of the
    reference (pairwise: scored alone; batch: row 0 of the batch) and of the human alone (None when the filter is
    off); ``simulated_states: [P, 41, 11]``, ``reference_states: [41, 11]``; ``record`` how it was computed.
    """

    token: str
    sub_scores: FloatArray
    multiplicative_metrics_prod: FloatArray
    weighted_metrics: FloatArray
    two_frame_extended_comfort: FloatArray
    score: FloatArray
    navsim_pdm_score_raw: FloatArray
    filter_changed: BoolArray
    unfiltered: ScoreResult
    reference: ScoreResult
    human: ScoreResult | None
    simulated_states: FloatArray
    reference_states: FloatArray
    record: RunRecord

    def metric(self, name: str) -> FloatArray:
        """One sub-score ``[P, H]`` by NavSim name (after the filter)."""
        return self.sub_scores[..., SUB_SCORES.index(name)]


def config_hash(scorer: ScorerConfig, simulator: SimulatorConfig) -> str:
    """Short sha256 of both configs' fields (changes whenever a threshold, weight or gain does)."""
    payload = json.dumps(
        {"scorer": dataclasses.asdict(scorer), "simulator": dataclasses.asdict(simulator)}, sort_keys=True, default=str
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def reference_to_states(reference: EgoStates, simulator: SimulatorConfig = SimulatorConfig()) -> FloatArray:
    """Timed global reference states -> resampled [41, 11] as ``get_trajectory_as_array`` samples an
    ``InterpolatedTrajectory`` (stamps clipped to the trajectory's span)."""
    start = int(reference.time_us[0])
    samples = np.clip(
        sample_times_us(start, simulator.horizon_s, simulator.interval_s), reference.time_us[0], reference.time_us[-1]
    )
    return interpolate_states(reference.time_us, reference.states[None], samples)[0]


def _sub_scores(result: ScoreResult) -> FloatArray:
    return np.stack([getattr(result, name) for name in SUB_SCORES], axis=-1)


def _rows(result: ScoreResult, rows: slice) -> ScoreResult:
    """The ScoreResult restricted to proposal rows (``[P, ...]`` arrays sliced, others kept)."""
    changes = {}
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        if f.name == "horizons_s":
            continue
        if isinstance(value, np.ndarray):
            changes[f.name] = value[rows]
    areas = result.ego_areas
    changes["ego_areas"] = dataclasses.replace(
        areas, **{f.name: getattr(areas, f.name)[rows] for f in dataclasses.fields(areas)
                  if isinstance(getattr(areas, f.name), np.ndarray)}
    )
    changes["explanations"] = {
        name: dataclasses.replace(e, time_idx=e.time_idx[rows], cause=e.cause[rows])
        for name, e in result.explanations.items()
    }
    return dataclasses.replace(result, **changes)


def _check_poses(poses: FloatArray, field_name: str, token: str) -> FloatArray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[2] != 3:
        raise InputError(field_name, f"expected [P, N, 3] ego-frame poses, got shape {poses.shape}", token)
    if poses.shape[0] == 0:
        raise InputError(field_name, "zero proposals", token)
    return poses


def validate_for_scoring(inputs: SceneInputs) -> None:
    """``inputs.validate()`` plus what the scorer cannot work without: a non-empty drivable map."""
    inputs.validate()
    if not np.isin(inputs.map.layers, DRIVABLE_MAP_LAYERS).any():
        raise InputError("map.layers", "the map has no drivable polygon (ROADBLOCK, LANE, INTERSECTION, ...)", inputs.token)


def score(
    inputs: SceneInputs,
    poses: FloatArray,
    *,
    interval_s: float = DEFAULT_TRAJECTORY_INTERVAL_S,
    mode: str = "pairwise",
    horizons_s: tuple[float, ...] = (4.0,),
    human_filter: bool = True,
    filter_variant: str = "post_151",
    previous: PreviousPlans | None = None,
    scorer_config: ScorerConfig = DEFAULT_CONFIG,
    simulator_config: SimulatorConfig = SimulatorConfig(),
    prepared: PreparedScene | None = None,
) -> PDMScoreResult:
    """Score ego-frame ``poses: [P, N, 3]`` (at ``interval_s``) of one scene -> ``PDMScoreResult`` of ``[P, H]``.

    ``prepared`` (from ``prepare_scene(inputs, scorer_config)`` after ``validate_for_scoring(inputs)``) may be
    passed to reuse the per-scene structures across calls; without it the inputs are validated here. Raises ``InputError`` naming the scene token and the field on bad input.
    """
    token = inputs.token
    if mode not in MODES:
        raise InputError("mode", f"must be one of {MODES}, got {mode!r}", token)
    if filter_variant not in FILTER_VARIANTS:
        raise InputError("filter_variant", f"must be one of {FILTER_VARIANTS}, got {filter_variant!r}", token)
    if not horizons_s:
        raise InputError("horizons_s", "at least one horizon is needed", token)
    poses = _check_poses(poses, "poses", token)
    if prepared is None:
        validate_for_scoring(inputs)
        prepared = prepare_scene(inputs, scorer_config)
    initial = inputs.initial_state
    vehicle = inputs.vehicle

    # 1. Resample the reference, the proposals and (for the filter) the human future, then simulate them in one
    #    batch (the LQR + bicycle treats rows independently, so batching does not change any row).
    num_p = poses.shape[0]
    samples = [reference_to_states(inputs.reference, simulator_config)[None]]
    samples.append(trajectory_to_states(initial, inputs.time_us, poses, interval_s, simulator_config.horizon_s,
                                        simulator_config.interval_s, token))
    if human_filter:
        human_poses = _check_poses(inputs.human_future[None], "human_future", token)
        # the logged human future keeps its own sampling (0.5 s) whatever the proposals' interval
        samples.append(trajectory_to_states(initial, inputs.time_us, human_poses, TRAJECTORY_INTERVAL_S,
                                            simulator_config.horizon_s, simulator_config.interval_s, token))
    simulated = simulate_states(initial, np.concatenate(samples), vehicle, simulator_config, token)
    reference_states, proposal_states = simulated[0], simulated[1 : num_p + 1]

    # 2. Score in one call: row 0 is the reference, then the proposals; the human future (filter on) is the last
    #    row, scored as NavSim's filter scores it: alone and without the past trajectory.
    raw = score_states(
        prepared, simulated, scorer_config, horizons_s, pairwise=(mode == "pairwise"), alone_rows=int(human_filter)
    )
    proposals = _rows(raw, slice(1, num_p + 1))
    reference = _rows(raw, slice(0, 1))

    # 3. Human-penalty filter: every sub-score the lone human gets exactly 0 on is set to 1.
    sub = _sub_scores(proposals)
    product = proposals.multiplicative_metrics_prod
    weighted = proposals.weighted_metrics
    pdm_column = proposals.pdm_score
    changed = np.zeros(sub.shape, dtype=bool)
    human: ScoreResult | None = None
    if human_filter:
        human = _rows(raw, slice(num_p + 1, num_p + 2))
        filtered: FilteredScores = human_penalty_filter(
            sub, product, weighted, pdm_column, _sub_scores(human)[0], human.pdm_score[0], filter_variant
        )
        sub, product, weighted, pdm_column, changed = (
            filtered.sub_scores, filtered.product, filtered.weighted, filtered.pdm_score_column, filtered.changed,
        )

    # 4. Two-frame extended comfort against the plans made 0.5 s earlier, then the final scores.
    ec = np.full(num_p, np.nan)
    if previous is not None:
        previous_poses = _check_poses(previous.poses, "previous.poses", token)
        if previous_poses.shape[0] != num_p:
            raise InputError("previous.poses", f"{previous_poses.shape[0]} previous plans for {num_p} proposals", token)
        previous_states = simulate(
            previous.initial.states[0], int(previous.initial.time_us[0]), previous_poses, previous.interval_s,
            vehicle, simulator_config, token,
        )
        ec = two_frame_extended_comfort(proposal_states, previous_states, scorer_config, previous.gap_s)
        weighted = np.array(weighted, copy=True)
        weighted[..., 4] = ec[:, None]
        final = aggregate.epdms(product, weighted, ec[:, None], scorer_config)
    else:
        final = aggregate.pdm_score_without_ec(product, weighted, scorer_config)

    record = RunRecord(
        mode=mode,
        horizons_s=tuple(float(h) for h in horizons_s),
        human_filter=human_filter,
        filter_variant=filter_variant,
        with_extended_comfort=previous is not None,
        config_hash=config_hash(scorer_config, simulator_config),
        toolkit_version=toolkit_version(),
        library_versions=library_versions(),
    )
    return PDMScoreResult(
        token=token,
        sub_scores=sub,
        multiplicative_metrics_prod=product,
        weighted_metrics=weighted,
        two_frame_extended_comfort=ec,
        score=final,
        navsim_pdm_score_raw=pdm_column,
        filter_changed=changed,
        unfiltered=proposals,
        reference=reference,
        human=human,
        simulated_states=proposal_states,
        reference_states=reference_states,
        record=record,
    )
