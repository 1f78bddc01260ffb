"""AD-RM end to end from real shards: synthetic scenes -> labels -> candidate latent clips -> frozen SF-WM ->
imagination (cached or in memory) -> training, evaluation, the CLI, reward_logits, and the clear errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shard_files import manifest_json
import torch
from click.testing import CliRunner

from dreamerad_data.commands.scenes import synth
from dreamerad_data.labels.filter import FilterConfig
from dreamerad_data.labels.job import run_labels
from dreamerad_data.labels.pipeline import LabelConfig
from dreamerad_data.labels.reader import LabelReader
from dreamerad_data.latents import FRAMES, LatentFrame, latent_writer, read_latent_clips
from dreamerad_data.latents.frames import compose, frame_actions, frame_poses
from dreamerad_data.scene_shards import read_scenes
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, training_futures, vocabulary_hash
from dreamerad_models.checkpoint import save_checkpoint
from dreamerad_models.commands_reward import reward_model_command
from dreamerad_models.imagination import (
    cache_rollouts,
    clip_poses,
    imagine,
    imagine_clips,
    load_frozen_world_model,
    poses_to_actions,
    reward_logits,
)
from dreamerad_models.reward_model import PRESETS, RewardModel
from dreamerad_models.train_reward_model import (
    RewardDataError,
    RewardTrainConfig,
    evaluate_reward_model,
    format_table,
    load_reward_model,
    train_reward_model,
)
from dreamerad_models import world_model
from dreamerad_models.world_model import WorldModel, WorldModelConfig, config_to_dict

torch.set_num_threads(1)
L, C = 64, 8  # the tiny presets' latents
V = 4  # vocabulary entries
SKIPPED_INDEX = 3  # not written as a clip: latent shards may hold a subset of the label candidates
TRAIN_SCENES, EVAL_SCENES = 16, 6
FAST = RewardTrainConfig(steps=3, batch_size=8, threads=1)


def _write_latents(scenes_dir, vocabulary, out, vocab_hash=None, extra_index=None):
    """Human clip + one clip per vocabulary row except SKIPPED_INDEX, per scene; frames -3 .. 0 shared, random
    latents (seeded per scene), actions from the scene's history poses followed by the candidate's."""
    config = {"latent_tokens": L, "latent_channels": C, "source": "test",
              "vocabulary": {"hash": vocab_hash or vocabulary_hash(vocabulary), "size": int(vocabulary.shape[0])}}
    with latent_writer(out, config, shard_size=200) as writer:
        for n, scene in enumerate(read_scenes(scenes_dir)):
            rng = np.random.default_rng(n)
            poses = frame_poses(scene.inputs)
            history = rng.standard_normal((4, L, C))
            indices = [i for i in range(V) if i != SKIPPED_INDEX] + ([extra_index] if extra_index is not None else [])
            trajectories = [(0, poses)] + [
                (1 + i, np.concatenate([poses[:4], compose(poses[3], vocabulary[i % V])])) for i in indices
            ]
            for trajectory, trajectory_poses in trajectories:
                latents = np.concatenate([history, rng.standard_normal((8, L, C))])
                for f, frame in enumerate(FRAMES):
                    writer.write(LatentFrame(scene.token, trajectory, frame, frame_actions(trajectory_poses)[f], latents[f]))
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("rm")
    synth(TRAIN_SCENES, 3, "train", root / "scenes", shard_size=8, progress=False)
    synth(EVAL_SCENES, 4, "val", root / "eval_scenes", shard_size=8, progress=False)
    vocabulary = build_vocabulary(training_futures(root / "scenes"), KMeansConfig(k=V, seed=0))
    label_config = LabelConfig(filter=FilterConfig(k=V))
    for scenes, labels in (("scenes", "labels"), ("eval_scenes", "eval_labels")):
        tokens = [s.token for s in read_scenes(root / scenes)]
        run_labels(root / scenes, vocabulary, root / labels, config=label_config,
                   candidates={t: np.arange(V) for t in tokens}, workers=0)
        _write_latents(root / scenes, vocabulary, root / labels.replace("labels", "latents"))
    _save_world_model(root / "wm.pt", seed=0)
    return root, vocabulary


def _save_world_model(path, seed: int, config: WorldModelConfig | None = None):
    """A frozen world model's checkpoint (AD-RM never trains it; random weights suffice for the pipeline)."""
    torch.manual_seed(seed)
    config = world_model.tiny() if config is None else config
    return save_checkpoint(path, WorldModel(config), config_to_dict(config), {"seed": seed})


@pytest.fixture(scope="module")
def cache(world, tmp_path_factory):
    """Rollouts of the training clips with the trainer's default imagination settings (FAST.rollout())."""
    root, _ = world
    return cache_rollouts(root / "wm.pt", root / "latents", tmp_path_factory.mktemp("cache") / "c", FAST.rollout(),
                          shard_size=500)


def test_candidate_poses_come_back_from_the_clip_actions(world):
    root, vocabulary = world
    clips = [c for c in read_latent_clips(root / "latents") if c.trajectory_id >= 1][: V - 1]
    np.testing.assert_allclose(clip_poses(clips).numpy(), vocabulary[[c.trajectory_id - 1 for c in clips]], atol=1e-4)
    # poses_to_actions is the inverse: the stored actions of frames 0 .. 7.
    actions = poses_to_actions(torch.from_numpy(vocabulary[: V - 1]))
    np.testing.assert_allclose(actions.numpy(), np.stack([c.actions[3:11] for c in clips]), atol=1e-5)


def test_rollout_cache_keeps_history_and_actions_and_equals_imagination_in_memory(world, cache):
    root, vocabulary = world
    config = FAST.rollout()
    source = [c for c in read_latent_clips(root / "latents") if c.trajectory_id >= 1]
    cached = list(read_latent_clips(cache.out))
    assert cache.clips == len(source) == len(cached) == TRAIN_SCENES * (V - 1) and cache.rows == 12 * len(source)
    manifest = manifest_json(cache.out)["config"]
    assert manifest["source"] == "world_model_rollout" and manifest["world_model"]["preset"] == "tiny"
    assert manifest["vocabulary"]["hash"] == vocabulary_hash(vocabulary) and manifest["rollout"]["seed"] == config.seed
    for a, b in zip(source, cached):
        assert (a.token, a.trajectory_id) == (b.token, b.trajectory_id)
        np.testing.assert_array_equal(a.latents[:4], b.latents[:4])
        np.testing.assert_array_equal(a.actions, b.actions)
        assert not np.array_equal(a.latents[4:], b.latents[4:])
    model = load_frozen_world_model(root / "wm.pt").model
    memory = imagine_clips(model, source, config.steps, config.seed, config.batch_size)
    np.testing.assert_array_equal(memory.numpy(), np.stack([c.latents[4:] for c in cached]).astype(np.float32))


def test_training_lowers_the_loss_and_the_checkpoint_carries_configs(world, tmp_path):
    root, vocabulary = world
    config = RewardTrainConfig(steps=60, batch_size=16, learning_rate=3e-3, seed=1, threads=1)
    run = train_reward_model(root / "labels", root / "latents", root / "wm.pt", tmp_path / "rm.pt", "tiny", config)
    assert run.clips == TRAIN_SCENES * (V - 1) and run.vocabulary_hash == vocabulary_hash(vocabulary)
    assert np.mean(run.losses[-10:]) < 0.85 * np.mean(run.losses[:10])
    model, record = load_reward_model(run.checkpoint)
    assert model.config.latent_tokens == L and record["preset"] == "tiny" and record["steps"] == 60
    assert record["vocabulary"] == {"hash": vocabulary_hash(vocabulary), "size": V, "poses": 8}
    assert record["world_model"]["preset"] == "tiny" and len(record["world_model"]["sha256"]) == 16


def test_training_on_the_rollout_cache_equals_training_with_imagination_in_memory(world, cache, tmp_path):
    root, _ = world
    memory = train_reward_model(root / "labels", root / "latents", root / "wm.pt", tmp_path / "a.pt", "tiny", FAST)
    cached = train_reward_model(root / "labels", cache.out, root / "wm.pt", tmp_path / "b.pt", "tiny", FAST)
    assert memory.losses == cached.losses
    other_seed = train_reward_model(root / "labels", cache.out, root / "wm.pt", tmp_path / "c.pt", "tiny",
                                    replace(FAST, seed=1))
    assert other_seed.losses != cached.losses


def test_without_steps_a_run_lasts_the_given_epochs(world, cache, tmp_path):
    root, _ = world
    clips = TRAIN_SCENES * (V - 1)  # 48
    config = RewardTrainConfig(epochs=0.5, batch_size=10, threads=1)
    run = train_reward_model(root / "labels", cache.out, root / "wm.pt", tmp_path / "rm.pt", "tiny", config)
    assert len(run.losses) == 3  # ceil(0.5 * 48 / 10)
    assert load_reward_model(run.checkpoint)[1]["optimiser_steps"] == 3
    assert config.total_steps(clips) == 3 and replace(config, steps=7).total_steps(clips) == 7
    assert RewardTrainConfig().epochs == 12.0  # the paper trains AD-RM for 12 epochs
    for bad in (replace(config, epochs=0.0), replace(config, steps=0)):
        with pytest.raises(ValueError, match="RewardTrainConfig.(epochs|steps)"):
            bad.validate()


def test_evaluation_reports_every_dimension_and_horizon(world, cache, tmp_path):
    root, _ = world
    run = train_reward_model(root / "labels", cache.out, root / "wm.pt", tmp_path / "rm.pt", "tiny", FAST)
    evaluation = evaluate_reward_model(run.checkpoint, root / "eval_labels", root / "eval_latents", root / "wm.pt")
    metrics = evaluation.metrics
    assert metrics.count == EVAL_SCENES * (V - 1) and metrics.auc.shape == metrics.ece.shape == (8, 8)
    assert ((metrics.accuracy >= 0) & (metrics.accuracy <= 1)).all()
    # Positive rates from the label shards themselves (label >= 0.5), for the candidates present as clips.
    rows = [s["sub_scores"][s["candidate_index"] != SKIPPED_INDEX] for s in LabelReader(root / "eval_labels")]
    np.testing.assert_allclose(metrics.positives, (np.concatenate(rows) >= 0.5).mean(axis=0).T)
    table = format_table(metrics)
    assert "AUC" in table and "ECE" in table and table.count("\nhc ") == 3 and "4.0s" in table
    assert -1.0 <= evaluation.ranking <= 1.0 and 0 < evaluation.ranked_scenes <= EVAL_SCENES


def test_reward_logits_imagine_candidates_from_their_poses(world):
    root, vocabulary = world
    wm = load_frozen_world_model(root / "wm.pt").model
    torch.manual_seed(0)
    rm = RewardModel(PRESETS["tiny"]()).eval()
    clips = [c for c in read_latent_clips(root / "latents") if c.trajectory_id >= 1][: V - 1]
    history = torch.from_numpy(clips[0].latents[None, :4].astype(np.float32))
    poses = torch.from_numpy(vocabulary[None, : V - 1]).float()
    logits = reward_logits(rm, wm, history, torch.from_numpy(clips[0].actions[None, :3]), poses, steps=1,
                           generator=torch.Generator().manual_seed(9))
    assert logits.shape == (1, V - 1, 8, 8)
    # The same rollouts from the stored clip actions, with the same noise.
    actions = torch.from_numpy(np.stack([c.actions[:11] for c in clips]))
    imagined = imagine(wm, history.expand(V - 1, -1, -1, -1), actions, 1, torch.Generator().manual_seed(9))
    expected = rm(history.expand(V - 1, -1, -1, -1), imagined, poses[0])
    torch.testing.assert_close(logits[0], expected, atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="history_actions: shape"):
        reward_logits(rm, wm, history, torch.from_numpy(clips[0].actions[None, :4]), poses)


def test_cli_trains_and_prints_the_evaluation_table(world, cache, tmp_path):
    root, _ = world
    args = ["--labels", str(root / "labels"), "--latents", str(cache.out), "--world-model", str(root / "wm.pt"),
            "--out", str(tmp_path / "rm.pt"), "--steps", "2", "--batch-size", "4", "--threads", "1"]
    done = CliRunner().invoke(reward_model_command, args + ["--eval-labels", str(root / "eval_labels"),
                                                            "--eval-latents", str(root / "eval_latents")])
    assert done.exit_code == 0, done.output
    assert f"over 2 steps on {TRAIN_SCENES * (V - 1)} clips" in done.output, done.output
    assert f"AD-RM on {EVAL_SCENES * (V - 1)} clips" in done.output
    assert "within-scene ranking of the fused reward r_final" in done.output
    done = CliRunner().invoke(reward_model_command, args + ["--eval-labels", str(root / "eval_labels")])
    assert done.exit_code == 2 and "--eval-labels and --eval-latents go together" in done.output


def test_labels_of_another_vocabulary_are_refused(world, tmp_path):
    root, vocabulary = world
    other = _write_latents(root / "scenes", vocabulary, tmp_path / "l", vocab_hash="0123456789abcdef")
    with pytest.raises(RewardDataError, match="vocabulary .* not the same"):
        train_reward_model(root / "labels", other, root / "wm.pt", tmp_path / "rm.pt", "tiny", FAST)


def test_clips_of_scenes_without_labels_name_the_token(world, tmp_path):
    root, _ = world
    with pytest.raises(RewardDataError, match=r"token '[0-9a-f]+': candidate clips in --latents but no label row"):
        train_reward_model(root / "labels", root / "eval_latents", root / "wm.pt", tmp_path / "rm.pt", "tiny", FAST)


def test_clip_of_a_vocabulary_index_outside_the_candidates_is_named(world, tmp_path):
    root, vocabulary = world
    latents = _write_latents(root / "scenes", vocabulary, tmp_path / "l", extra_index=V)
    with pytest.raises(RewardDataError, match=rf"trajectory_id {V + 1} \(vocabulary index {V}\) is not a valid"):
        train_reward_model(root / "labels", latents, root / "wm.pt", tmp_path / "rm.pt", "tiny", FAST)


def test_latents_without_candidates_are_refused(world, tmp_path):
    root, _ = world
    for n, config in enumerate(({"latent_tokens": L, "latent_channels": C, "source": "test"},
                                {"latent_tokens": L, "latent_channels": C, "source": "test", "vocabulary": None})):
        with latent_writer(tmp_path / f"l{n}", config, shard_size=20) as writer:
            for frame in FRAMES:
                writer.write(LatentFrame("a", 0, frame, np.zeros(3), np.zeros((L, C))))
        with pytest.raises(RewardDataError, match="records no 'vocabulary'"):
            train_reward_model(root / "labels", tmp_path / f"l{n}", root / "wm.pt", tmp_path / "rm.pt", "tiny", FAST)


def test_world_model_of_another_latent_shape_or_preset_is_refused(world, tmp_path):
    root, _ = world
    _save_world_model(tmp_path / "small.pt", 0, WorldModelConfig(latent_tokens=4, latent_channels=3))
    with pytest.raises(ValueError, match=r"--world-model .*latents \[L, C\] = \[4, 3\], the latent shards hold \[64, 8\]"):
        train_reward_model(root / "labels", root / "latents", tmp_path / "small.pt", tmp_path / "rm.pt", "tiny", FAST)
    with pytest.raises(ValueError, match=r"is the 'tiny' world model, --preset is 'base'"):
        train_reward_model(root / "labels", root / "latents", root / "wm.pt", tmp_path / "rm.pt", "base", FAST)
    _save_world_model(tmp_path / "wide.pt", 0, WorldModelConfig(width=32))
    with pytest.raises(ValueError, match=r"is the 'custom' world model, --preset is 'tiny'"):
        train_reward_model(root / "labels", root / "latents", tmp_path / "wide.pt", tmp_path / "rm.pt", "tiny", FAST)


def test_rollout_cache_of_another_world_model_is_refused(world, cache, tmp_path):
    root, _ = world
    _save_world_model(tmp_path / "wm2.pt", seed=1)
    with pytest.raises(RewardDataError, match="were imagined by world model"):
        train_reward_model(root / "labels", cache.out, tmp_path / "wm2.pt", tmp_path / "rm.pt", "tiny", FAST)
