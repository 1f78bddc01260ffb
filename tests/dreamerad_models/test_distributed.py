"""Multi-process training: torchrun with 2 gloo ranks keeps the weights identical and only rank 0 saves; disjoint
per-rank batches; CPU bf16 autocast trains with a finite, falling loss."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from dreamerad_models.distributed import DistributedContext, rank_slice
from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model
from dreamerad_models.world_model import WorldModel, tiny

L, C = 64, 8
REPO = Path(__file__).resolve().parents[2]

_RANK_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import torch
    from dreamerad_models.distributed import init_from_env, shutdown
    from dreamerad_models.train_world_model import WorldModelTrainConfig, train_world_model

    latents, out, dump, buffer_clips = sys.argv[1:5]
    ctx = init_from_env("cpu")
    config = WorldModelTrainConfig(flow_steps=2, shortcut_steps=2, batch_size=4, threads=1, device="cpu",
                                   buffer_clips=int(buffer_clips))
    run = train_world_model(latents, out, "tiny", config, context=ctx)
    torch.save(run.model.state_dict(), f"{dump}/rank{ctx.rank}.pt")
    with open(f"{dump}/rank{ctx.rank}.json", "w") as f:
        json.dump({"world": ctx.world_size, "losses": run.losses, "saved": run.checkpoint is not None}, f)
    shutdown(ctx)
    """
)


@pytest.fixture(scope="module")
def latent_dir(drifting_latents):
    return drifting_latents


def test_rank_slices_are_disjoint_and_cover_the_global_batch():
    batch = torch.arange(12)
    parts = [rank_slice(batch, DistributedContext(rank=r, world_size=3)) for r in range(3)]
    assert [p.tolist() for p in parts] == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    with pytest.raises(ValueError, match="not divisible by world size 5"):
        rank_slice(batch, DistributedContext(rank=0, world_size=5))


@pytest.mark.parametrize("buffer_clips", [0, 3])  # every clip in memory; a 3-clip shuffle buffer of the 6 clips
def test_torchrun_two_gloo_ranks_keep_identical_weights(latent_dir, tmp_path, buffer_clips):
    script = tmp_path / "rank.py"
    script.write_text(_RANK_SCRIPT)
    torchrun = Path(sys.executable).parent / "torchrun"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    command = [str(torchrun), "--standalone", "--nproc_per_node=2", str(script), str(latent_dir),
               str(tmp_path / "wm.pt"), str(tmp_path), str(buffer_clips)]
    done = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    reports = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(2)]
    assert [r["world"] for r in reports] == [2, 2]
    assert [r["saved"] for r in reports] == [True, False]
    assert reports[0]["losses"] != reports[1]["losses"], "ranks must train on different batches"
    weights = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(2)]
    saved = torch.load(tmp_path / "wm.pt", weights_only=True)["model"]
    torch.manual_seed(0)  # the trainer seeds torch with its seed (0) before building the model
    initial = WorldModel(tiny()).state_dict()
    changed = False
    for name, value in weights[0].items():
        assert torch.equal(value, weights[1][name]), name
        assert torch.equal(value, saved[name]), name
        changed |= not torch.equal(value, initial[name])
    assert changed, "training must have moved the weights"


def test_cpu_bf16_autocast_loss_is_finite_and_falls(latent_dir, tmp_path):
    config = WorldModelTrainConfig(flow_steps=16, shortcut_steps=4, batch_size=8, learning_rate=3e-3, bf16=True,
                                   threads=1, device="cpu")
    run = train_world_model(latent_dir, tmp_path / "bf16.pt", "tiny", config)
    losses = np.array(run.losses)
    assert np.isfinite(losses).all()
    assert losses[-5:].mean() < 0.7 * losses[:5].mean()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        projected = run.model.encoder.latent_in(torch.zeros(1, 4, L, C))
    assert projected.dtype == torch.bfloat16, "the autocast path must really compute in bfloat16"
