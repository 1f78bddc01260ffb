"""Evaluate a submission on a scene set: check it, pair frames for EC, score every token in a process pool.

EC follows NavSim's one-stage script (``infer_start_adjacent_mapping``, ``eval.pdm.frame_pairs``): of the stage-1
frames the submission covers (NavSim's ORIGINAL frames; scenes tagged as NavSim SYNTHETIC frames are left out),
grouped by log and sorted by start time, a frame is scored with the plan of the frame before it when the two start
less than 0.55 s apart; otherwise EC is NaN and the score is the /14 formula. Only stage-1 scenes are scored unless
``two_stage``; stage-2 scenes (``identity.stage == 2``) then use the submission's second-stage trajectories, and a
stage-2 frame takes its EC from its ``identity.previous_token`` frame 0.5 s earlier.
"""

from __future__ import annotations

import hashlib
import multiprocessing
from collections import deque
from collections.abc import Iterator, Mapping
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dreamerad_data.importers.navsim import SYNTHETIC_FRAME_TAG
from dreamerad_data.scene_shards import iter_scene_tables, open_scene_shards, read_scenes
from eval.leaderboard.checks import (
    DEFAULT_CHECK,
    CheckConfig,
    CheckReport,
    check_submission,
    pose_interval_s,
    scorable_poses,
)
from eval.leaderboard.raw import RawSubmission, read_raw
from eval.leaderboard.scoring import ScoreTask, TokenScore, score_batch, score_task
from eval.pdm.frame_pairs import FramePair, adjacent_frames
from eval.pdm.inputs import EgoStates

#: Largest start-time gap of an EC pair [us] (NavSim's ``time_gap_threshold`` 0.55 s).
MAX_PREVIOUS_GAP_US = 550_000
#: Tasks per worker call.
BATCH_SIZE = 4
_INDEX_COLUMNS = [
    "token", "log_name", "timestamp_us", "previous_token", "stage", "parent_token", "tags", "ego_initial_state",
]  # fmt: skip


class SubmissionRefused(ValueError):
    """The submission has problems and ``allow_missing`` is off, or (``strict``) holds tokens the scene set does not
    have; ``report`` lists them and the message names the first extra token and their count when strict."""

    def __init__(self, report: CheckReport, strict: bool = False) -> None:
        lines = [p.line() for p in report.refusing(strict)]
        shown = "\n  ".join(lines[:50]) + (f"\n  ... and {len(lines) - 50} more" if len(lines) > 50 else "")
        extra = report.extra_tokens
        if strict and extra:
            head = (f"submission refused (--strict): {len(extra)} token(s) not in the scene set, the first "
                    f"{extra[0].token} (stage {extra[0].stage}); without --strict they are ignored")
        else:
            head = f"submission refused, {len(lines)} problem(s) (use --allow-missing to score anyway)"
        super().__init__(f"{head}:\n  {shown}")
        self.report = report


@dataclass(frozen=True)
class SceneEntry:
    """What evaluation needs of a scene before reading it: log, time, stage, links, whether it is a NavSim
    SYNTHETIC frame, and the initial ego state."""

    token: str
    log_name: str
    timestamp_us: int
    stage: int
    previous_token: str | None
    parent_token: str | None
    synthetic: bool
    initial_state: np.ndarray


@dataclass(frozen=True)
class SceneIndex:
    """Every scene of a shard directory by token (file order), and the directory's content hash."""

    entries: Mapping[str, SceneEntry]
    content_hash: str

    def tokens(self, stage: int) -> frozenset[str]:
        """Tokens of ``stage``."""
        return frozenset(t for t, e in self.entries.items() if e.stage == stage)


@dataclass(frozen=True)
class EvaluateOptions:
    """How to evaluate: the human filter (NavSim's scorer default: on), two-stage, failing missing tokens instead
    of refusing, refusing tokens the scene set does not have instead of ignoring them (``strict``; NavSim ignores
    them), worker processes, the check limits and a progress bar."""

    human_filter: bool = True
    two_stage: bool = False
    allow_missing: bool = False
    strict: bool = False
    workers: int = 1
    check: CheckConfig = DEFAULT_CHECK
    progress: bool = True


DEFAULT_OPTIONS = EvaluateOptions()


@dataclass(frozen=True)
class Evaluation:
    """Result: per-token scores (scene-set order, stage 1 then stage 2), the check report, which tokens had EC,
    the scene-set and submission hashes, and the options."""

    scores: tuple[TokenScore, ...]
    report: CheckReport
    ec_tokens: frozenset[str]
    scene_index: SceneIndex
    scene_hash: str
    submission_hash: str
    submission_meta: Mapping[str, object]
    options: EvaluateOptions

    def stage(self, stage: int) -> tuple[TokenScore, ...]:
        """Scores of one stage."""
        return tuple(s for s in self.scores if s.stage == stage)


def read_scene_index(directory: str | Path) -> SceneIndex:
    """Index a scene shard directory from a few columns (no map or agent decoding)."""
    manifest = open_scene_shards(directory)
    entries: dict[str, SceneEntry] = {}
    for table in iter_scene_tables(directory, columns=_INDEX_COLUMNS):
        columns = {name: table.column(name).to_pylist() for name in _INDEX_COLUMNS}
        for i, token in enumerate(columns["token"]):
            entries[token] = SceneEntry(
                token, columns["log_name"][i], int(columns["timestamp_us"][i]), int(columns["stage"][i] or 1),
                columns["previous_token"][i], columns["parent_token"][i], SYNTHETIC_FRAME_TAG in columns["tags"][i],
                np.asarray(columns["ego_initial_state"][i], dtype=np.float64),
            )
    digest = hashlib.sha256("".join(f"{s.file}:{s.sha256};" for s in manifest.shards).encode()).hexdigest()
    return SceneIndex(entries, digest[:16])


def file_hash(path: str | Path) -> str:
    """Short sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def expected_tokens(index: SceneIndex, two_stage: bool) -> dict[int, frozenset[str]]:
    """Tokens the submission must cover per stage (stage 2 only when two-stage)."""
    return {1: index.tokens(1), 2: index.tokens(2) if two_stage else frozenset()}


def frame_pairs(index: SceneIndex, poses: Mapping[str, np.ndarray]) -> dict[str, FramePair]:
    """EC pairs of the stage-1 frames: NavSim's adjacency rule over the ORIGINAL frames the submission covers."""
    scored = [e for e in index.entries.values() if e.stage == 1 and not e.synthetic and e.token in poses]
    return adjacent_frames([e.token for e in scored], [e.log_name for e in scored], [e.timestamp_us for e in scored])


def _previous(
    index: SceneIndex, entry: SceneEntry, poses: Mapping[str, np.ndarray], pairs: Mapping[str, FramePair]
) -> tuple[EgoStates, np.ndarray, float | None] | None:
    """The previous frame's initial state, plan and start-time gap [s] for EC: a stage-1 frame's pair in ``pairs``;
    a stage-2 frame's ``previous_token`` frame when both are covered and it started at most 0.55 s earlier."""
    if entry.stage == 1:
        pair = pairs.get(entry.token)
        if pair is None:
            return None
        prev, gap_s = pair.previous, pair.gap_s
    else:
        prev, gap_s = entry.previous_token, None
        if not prev or prev not in index.entries or prev not in poses or entry.token not in poses:
            return None
        if not 0 < entry.timestamp_us - index.entries[prev].timestamp_us <= MAX_PREVIOUS_GAP_US:
            return None
    previous = index.entries[prev]
    initial = EgoStates(np.array([previous.timestamp_us], dtype=np.int64), previous.initial_state[None].copy())
    return initial, poses[prev], gap_s


def _tasks(
    directory: Path,
    index: SceneIndex,
    poses: Mapping[int, Mapping[str, np.ndarray]],
    pairs: Mapping[str, FramePair],
    options: EvaluateOptions,
) -> Iterator[ScoreTask]:
    for scene in read_scenes(directory):
        entry = index.entries[scene.token]
        if entry.stage == 2 and not options.two_stage:
            continue
        stage_poses = poses[entry.stage]
        if scene.token not in stage_poses:
            continue
        previous = _previous(index, entry, stage_poses, pairs)
        # NavSim filters ORIGINAL frames only; stage-2 follow-ups are synthetic frames (SceneFrameType.SYNTHETIC).
        human_filter = options.human_filter and entry.stage != 2 and not entry.synthetic
        plan = stage_poses[scene.token]
        # each plan at its own sampling (8 poses at 0.5 s or 40 at 0.1 s), as NavSim reads a Trajectory's
        interval_s = pose_interval_s(plan, options.check)
        previous_interval_s = pose_interval_s(previous[1], options.check) if previous else interval_s
        yield ScoreTask(scene.token, entry.stage, scene.inputs, plan, human_filter,
                        *(previous if previous else (None, None, None)), interval_s=interval_s,
                        previous_interval_s=previous_interval_s)


def _batches(tasks: Iterator[ScoreTask], size: int) -> Iterator[list[ScoreTask]]:
    batch: list[ScoreTask] = []
    for task in tasks:
        batch.append(task)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def _pooled(tasks: Iterator[ScoreTask], workers: int, batch_size: int) -> Iterator[TokenScore]:
    """Score in a process pool, at most ``4 x workers`` batches in flight (scenes are read lazily). Workers are
    forked from a fresh server process that has imported the scorer once (``forkserver``; ``spawn`` elsewhere)."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([score_batch.__module__])
    else:
        context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        pending: deque[Future[list[TokenScore]]] = deque()
        for batch in _batches(tasks, batch_size):
            pending.append(pool.submit(score_batch, batch))
            while len(pending) >= 4 * workers:
                yield from pending.popleft().result()
        while pending:
            yield from pending.popleft().result()


def _run(tasks: Iterator[ScoreTask], total: int, workers: int, progress: bool) -> dict[tuple[int, str], TokenScore]:
    bar = tqdm(total=total, desc="evaluate", unit="scene", disable=not progress, mininterval=0.5)
    results = map(score_task, tasks) if workers <= 1 else _pooled(tasks, workers, BATCH_SIZE)
    done: dict[tuple[int, str], TokenScore] = {}
    for result in results:
        done[(result.stage, result.token)] = result
        bar.update(1)
    bar.close()
    return done


def evaluate(scenes: str | Path, submission: str | Path, options: EvaluateOptions = DEFAULT_OPTIONS) -> Evaluation:
    """Check ``submission`` against the scene shards under ``scenes`` and score it (SubmissionRefused on problems
    unless ``allow_missing``, and on extra tokens when ``strict``; SubmissionError when the file cannot be read at
    all). Extra tokens are otherwise ignored and listed in the report."""
    directory = Path(scenes)
    index = read_scene_index(directory)
    raw: RawSubmission = read_raw(submission)
    report = check_submission(raw, expected_tokens(index, options.two_stage), options.check)
    if options.strict and report.extra_tokens:
        raise SubmissionRefused(report, strict=True)
    if report.refusing() and not options.allow_missing:
        raise SubmissionRefused(report)
    poses = {stage: scorable_poses(raw, report, stage) for stage in (1, 2)}
    wanted = expected_tokens(index, options.two_stage)
    total = sum(len(wanted[s] & poses[s].keys()) for s in (1, 2))
    pairs = frame_pairs(index, poses[1])
    done = _run(_tasks(directory, index, poses, pairs, options), total, options.workers, options.progress)
    ordered: list[TokenScore] = []
    ec_tokens: set[str] = set()
    for stage in (1, 2):
        for token, entry in index.entries.items():
            if entry.stage != stage or token not in wanted[stage]:
                continue
            result = done.get((stage, token))
            if result is None:
                problems = [p.kind for p in report.problems if p.token == token and p.stage == stage]
                result = TokenScore.failed(token, stage, ", ".join(problems) or "not scored")
            elif _previous(index, entry, poses[stage], pairs) is not None and result.valid:
                ec_tokens.add(token)
            ordered.append(result)
    return Evaluation(tuple(ordered), report, frozenset(ec_tokens), index, index.content_hash, file_hash(submission),
                      dict(raw.meta), options)
