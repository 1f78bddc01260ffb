"""SFT and GRPO end to end from real shards: synthetic scenes, a small vocabulary, labels from the labels job,
latent shards written with latent_writer, a tiny world model and AD-RM trained a few steps; then the policies'
submissions scored by eval.leaderboard, the CLI, and the errors for mismatched inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader
from dreamerad_data.latents import LatentFrame, latent_writer
from dreamerad_data.latents.candidates import vocabulary_entry
from dreamerad_data.latents.frames import compose, frame_actions, frame_poses, relative
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, save_vocabulary, training_futures
from dreamerad_models.checkpoint import save_checkpoint
from dreamerad_models.commands_rl import grpo_command, sft_command
from dreamerad_models.grpo import SamplingConfig
from dreamerad_models.policy_submission import evaluate_policy, policy_submission
from dreamerad_models.train_grpo import GrpoConfig, train_grpo
from dreamerad_models.train_policy import SftConfig, load_policy, load_policy_data, train_policy
from dreamerad_models.train_reward_model import RewardTrainConfig, train_reward_model
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model
from dreamerad_models.world_model import WorldModel, config_to_dict, tiny

L, C = 64, 8  # the tiny presets' latent shape
VOCAB_SIZE = 8
#: Four groups of four in the tests (K = 8 candidates per scene).
SMALL_GROUP = SamplingConfig(g1=2, g2=2)


def _featurise(poses: np.ndarray) -> np.ndarray:
    """Frame poses [12, 3] -> latents [12, L, C]: a fixed random projection of each frame's pose relative to the
    planning frame (a cheap stand-in for the autoencoder that still tells trajectories apart)."""
    rel = relative(np.repeat(poses[3:4], 12, axis=0), poses) / np.array([10.0, 3.0, 0.3])
    weights = np.random.default_rng(0).normal(size=(3, L * C))
    return np.tanh(rel @ weights).reshape(12, L, C)


def _write_latents(scenes: Path, out: Path, vocabulary: np.ndarray | None, labels: Path | None) -> None:
    """Human clip (trajectory 0) of every scene; with labels also clip 1 + v of every valid candidate v."""
    candidates = {}
    if labels is not None:
        candidates = {s["token"]: s["candidate_index"][s["valid"]] for s in LabelReader(labels, shuffle=False)}
    config = {"latent_tokens": L, "latent_channels": C, "source": "test_featuriser",
              "vocabulary": None if vocabulary is None else vocabulary_entry(vocabulary)}
    with latent_writer(out, config, shard_size=4096) as writer:
        for scene in read_scenes(scenes):
            poses = frame_poses(scene.inputs)
            clips = [(0, poses)]
            for v in candidates.get(scene.token, []):
                clips.append((1 + int(v), np.concatenate([poses[:4], compose(poses[3], vocabulary[v])])))
            for trajectory, clip in clips:
                for frame, action, latent in zip(range(-3, 9), frame_actions(clip), _featurise(clip)):
                    writer.write(LatentFrame(scene.token, trajectory, frame, action, latent))


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("rl")
    synth(32, 0, "train", root / "scenes", shard_size=32, progress=False)
    synth(6, 1, "test", root / "test", shard_size=6, progress=False)
    vocabulary = build_vocabulary(training_futures(root / "scenes"), KMeansConfig(k=VOCAB_SIZE, seed=0))
    save_vocabulary(root / "vocab.npy", vocabulary)
    everything = FilterConfig(k=VOCAB_SIZE, max_dx_m=1e3, max_dy_m=1e3, max_dheading_deg=180.0)
    run_labels(root / "scenes", vocabulary, root / "labels", config=LabelConfig(filter=everything), workers=0)
    _write_latents(root / "scenes", root / "latents", vocabulary, root / "labels")
    _write_latents(root / "test", root / "test_latents", None, None)
    train_world_model(root / "latents", root / "wm.pt", "tiny",
                      WorldModelTrainConfig(flow_steps=4, shortcut_steps=0, batch_size=8, threads=1))
    train_reward_model(root / "labels", root / "latents", root / "wm.pt", root / "rm.pt", "tiny",
                       RewardTrainConfig(steps=10, batch_size=16, threads=1))
    sft = train_policy(root / "latents", root / "vocab.npy", root / "sft.pt", "tiny", SftConfig(steps=60, batch_size=16))
    return root, vocabulary, sft


def _outputs(checkpoint: Path, latents: Path) -> torch.Tensor:
    policy, _ = load_policy(checkpoint)
    data = load_policy_data(latents)
    with torch.no_grad():
        return policy(data.history, data.ego)


def _grpo(root: Path, out: str, **kwargs) -> object:
    config = GrpoConfig(iterations=kwargs.pop("iterations", 4), scenes_per_iteration=6, sampling=SMALL_GROUP,
                        **kwargs)
    return train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", root / out,
                      root / "wm.pt", root / "rm.pt", "tiny", config)


def test_sft_fits_the_human_future_and_records_the_vocabulary(shards):
    root, vocabulary, sft = shards
    # The fresh policy is the constant-velocity agent: x_t = t * |(dx, dy)| of frame -1, y = heading = 0. Behaviour
    # cloning must beat it on the human futures (mean L1 over x, y, heading).
    data = load_policy_data(root / "latents")
    prior = torch.zeros_like(data.human)
    prior[..., 0] = data.ego[:, -1, :2].norm(dim=-1)[:, None] * torch.arange(1, 9)
    with torch.no_grad():
        trained = (load_policy(sft.checkpoint)[0](data.history, data.ego) - data.human).abs().mean()
    assert trained < 0.97 * (prior - data.human).abs().mean()
    _, record = load_policy(sft.checkpoint)
    assert record["stage"] == "sft" and record["vocabulary"] == vocabulary_entry(vocabulary)
    state = torch.load(sft.checkpoint, weights_only=True)
    assert state["model_config"]["latent_tokens"] == L and state["train_config"]["steps"] == 60
    again = train_policy(root / "latents", root / "vocab.npy", root / "sft2.pt", "tiny", SftConfig(steps=60, batch_size=16))
    assert again.losses == sft.losses  # seeded


def test_grpo_with_ad_rm_rewards_changes_the_policy(shards):
    root, _, _ = shards
    run = _grpo(root, "grpo.pt")
    assert run.scenes == 32 and not run.skipped and len(run.rewards) == 4 and len(run.losses) == 8
    assert all(np.isfinite(run.losses)) and all(r < 0 for r in run.rewards)  # r_total = log of a score <= 1
    moved = (_outputs(run.checkpoint, root / "latents") - _outputs(root / "sft.pt", root / "latents")).abs().max()
    assert moved > 1e-3
    _, record = load_policy(run.checkpoint)
    assert record["stage"] == "grpo" and record["reward_source"] == "ad-rm" and record["world_model"]["preset"] == "tiny"
    again = _grpo(root, "grpo_again.pt")
    assert again.losses == run.losses  # seeded


def test_oracle_rewards_and_gaussian_exploration(shards):
    root, _, _ = shards
    oracle = train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", root / "oracle.pt",
                        None, None, "tiny", GrpoConfig(iterations=3, scenes_per_iteration=6, sampling=SMALL_GROUP))
    _, record = load_policy(oracle.checkpoint)
    assert record["reward_source"] == "oracle" and record["world_model"] is None
    gaussian = _grpo(root, "gaussian.pt", exploration="gaussian", iterations=2)
    assert len(gaussian.rewards) == 2 and all(np.isfinite(gaussian.losses))
    with pytest.raises(ValueError, match="oracle rewards exist for vocabulary candidates only"):
        train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", root / "x.pt", None, None,
                   "tiny", GrpoConfig(iterations=1, exploration="gaussian", sampling=SMALL_GROUP))


def test_groups_larger_than_the_candidate_vocabulary_are_refused(shards):
    root, _, _ = shards
    with pytest.raises(ValueError, match=r"no scene has >= 12 candidates"):
        train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", root / "x.pt", None, None,
                   "tiny", GrpoConfig(iterations=1, sampling=SamplingConfig(g1=6, g2=6)))


def test_another_vocabulary_is_refused_naming_the_input(shards, tmp_path):
    root, vocabulary, _ = shards
    other = vocabulary.copy()
    other[0, -1, 0] += 1.0
    save_vocabulary(tmp_path / "other.npy", other)
    with pytest.raises(ValueError, match=r"--sft .* vocabulary hash"):
        train_grpo(root / "labels", root / "latents", tmp_path / "other.npy", root / "sft.pt", tmp_path / "x.pt")
    # A policy trained for the other vocabulary meets labels of the first one.
    _write_latents(root / "scenes", tmp_path / "human_latents", None, None)
    train_policy(tmp_path / "human_latents", tmp_path / "other.npy", tmp_path / "sft.pt", "tiny", SftConfig(steps=1))
    with pytest.raises(ValueError, match=r"--labels .* vocabulary hash"):
        train_grpo(root / "labels", tmp_path / "human_latents", tmp_path / "other.npy", tmp_path / "sft.pt",
                   tmp_path / "x.pt")
    with pytest.raises(ValueError, match=r"--latents .* vocabulary hash"):
        train_policy(root / "latents", tmp_path / "other.npy", tmp_path / "sft2.pt", "tiny", SftConfig(steps=1))


def test_world_model_of_another_preset_or_latent_shape_is_refused(shards, tmp_path):
    root, _, _ = shards
    with pytest.raises(ValueError, match=r"is the 'tiny' world model, --preset is 'base'"):
        train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", tmp_path / "x.pt",
                   root / "wm.pt", root / "rm.pt", "base", GrpoConfig(iterations=1, sampling=SMALL_GROUP))
    narrow = WorldModel(tiny().__class__(latent_tokens=4))
    save_checkpoint(tmp_path / "wm4.pt", narrow, config_to_dict(narrow.config), {})
    with pytest.raises(ValueError, match=r"latents \[L, C\] = \[4, 8\], the latent shards hold \[64, 8\]"):
        train_grpo(root / "labels", root / "latents", root / "vocab.npy", root / "sft.pt", tmp_path / "x.pt",
                   tmp_path / "wm4.pt", root / "rm.pt", "tiny", GrpoConfig(iterations=1, sampling=SMALL_GROUP))


def test_submission_covers_every_test_scene_and_is_scored_by_the_leaderboard(shards, tmp_path):
    root, _, _ = shards
    policy, _ = load_policy(root / "sft.pt")
    submission = policy_submission(policy, root / "test", root / "test_latents", "sft")
    tokens = [s.token for s in read_scenes(root / "test")]
    assert sorted(submission.first_stage) == sorted(tokens)
    assert all(p.shape == (8, 3) and p.dtype == np.float64 for p in submission.first_stage.values())
    evaluation = evaluate_policy(root / "sft.pt", root / "test", root / "test_latents", tmp_path, "sft")
    summary = evaluation.result.summary
    assert summary.counts["scored"] == len(tokens) and 0.0 <= summary.headline <= 1.0
    assert (tmp_path / "sft.parquet").is_file() and (tmp_path / "sft" / "scores.csv").is_file()
    with pytest.raises(ValueError, match=r"scene .*: no human latent clip"):
        policy_submission(policy, root / "test", root / "latents", "sft")


def test_cli_trains_sft_then_grpo_and_prints_both_epdms_tables(shards, tmp_path):
    root, _, _ = shards
    runner = CliRunner()
    done = runner.invoke(sft_command, ["--latents", str(root / "latents"), "--vocab", str(root / "vocab.npy"),
                                       "--out", str(tmp_path / "sft.pt"), "--steps", "3", "--batch-size", "4"])
    assert done.exit_code == 0 and "over 3 steps" in done.output, done.output
    args = ["--labels", str(root / "labels"), "--latents", str(root / "latents"), "--vocab", str(root / "vocab.npy"),
            "--sft", str(tmp_path / "sft.pt"), "--out", str(tmp_path / "grpo.pt"), "--test-scenes", str(root / "test"),
            "--test-latents", str(root / "test_latents"), "--iterations", "2", "--g1", "2", "--g2", "2"]
    done = runner.invoke(grpo_command, args + ["--world-model", str(root / "wm.pt"), "--reward-model", str(root / "rm.pt")])
    assert done.exit_code == 0, done.output
    assert "SFT policy" in done.output and "GRPO policy" in done.output and "| EPDMS |" in done.output
    assert "EPDMS sft " in done.output and (tmp_path / "grpo_eval" / "grpo" / "summary.json").is_file()
    done = runner.invoke(grpo_command, args + ["--oracle", "--reward-model", str(root / "rm.pt")])
    assert done.exit_code != 0 and "exactly one of --reward-model and --oracle" in done.output
