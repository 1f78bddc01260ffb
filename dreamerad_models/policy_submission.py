"""A trained policy as a leaderboard submission: its trajectories for every scene of a scene directory, computed
from that directory's latent shards (the policy reads latents and ego motion only), then scored by
``eval.leaderboard`` with ``eval.pdm`` — never by the reward model."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dreamerad_data.importers.submission import Submission, write_submission_table
from dreamerad_models.policy import Policy
from dreamerad_models.train_policy import check_latent_shape, load_policy, load_policy_data
from eval.leaderboard.commands import EvaluateResult, run_evaluate
from eval.leaderboard.evaluate import EvaluateOptions, read_scene_index
from eval.leaderboard.summary import EPDMS_VIEW, Summary

#: Scenes per policy forward pass.
BATCH_SIZE = 256


@dataclass(frozen=True)
class PolicyEvaluation:
    """A policy's submission file and its leaderboard result."""

    submission: Path
    result: EvaluateResult


@torch.no_grad()
def policy_submission(policy: Policy, scenes: str | Path, latents: str | Path, team_name: str) -> Submission:
    """Trajectories ``[8, 3]`` float64 of ``policy`` for every scene of ``scenes`` (stage 2 too where the latent
    shards hold it); ValueError naming the first stage-1 scene without a human latent clip in ``latents``."""
    policy.eval()
    data = load_policy_data(latents)
    check_latent_shape(policy.config, data, f"--test-latents {latents}")
    index = read_scene_index(scenes)
    first = [t for t, e in index.entries.items() if e.stage == 1]
    known = set(data.tokens)
    second = [t for t, e in index.entries.items() if e.stage == 2 and t in known]
    tokens = first + second
    rows = data.index(tokens)
    poses = torch.cat([policy(data.history[rows[i : i + BATCH_SIZE]], data.ego[rows[i : i + BATCH_SIZE]])
                       for i in range(0, len(tokens), BATCH_SIZE)]).double().numpy()
    by_token = {t: poses[i] for i, t in enumerate(tokens)}
    return Submission(
        first_stage={t: by_token[t] for t in first}, second_stage={t: by_token[t] for t in second},
        meta={"team_name": team_name},
    )


def evaluate_policy(
    checkpoint: str | Path | Policy, scenes: str | Path, latents: str | Path, out: str | Path, name: str,
    workers: int = 1,
) -> PolicyEvaluation:
    """Write ``out/<name>.parquet`` (the policy's submission) and its leaderboard outputs under ``out/<name>/``
    (an earlier evaluation there is replaced; evaluate's ownership rule refuses anything else in it)."""
    policy = checkpoint if isinstance(checkpoint, Policy) else load_policy(checkpoint)[0]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = write_submission_table(policy_submission(policy, scenes, latents, name), out / f"{name}.parquet")
    options = EvaluateOptions(workers=workers, progress=False)
    return PolicyEvaluation(path, run_evaluate(scenes, path, out / name, "epdms", options, overwrite=True))


def epdms_table(summaries: Mapping[str, Summary]) -> str:
    """One Markdown row per policy: NC DAC DDC TLC EP TTC LK HC EC EPDMS in %."""
    names = [name for name, _ in EPDMS_VIEW]
    lines = ["| policy | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for policy, summary in summaries.items():
        cells = [summary.columns[n] for n in names]
        lines.append(f"| {policy} | " + " | ".join("-" if np.isnan(v) else f"{100 * v:.1f}" for v in cells) + " |")
    return "\n".join(lines) + "\n"
