"""benchmarks/cuda_check.py on the CPU (``--device cpu --quick``): every check runs, and the ones that do not depend
on timing pass (CPU against CPU agrees exactly); asking for CUDA where there is none fails at the first row with
exit status 1."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from dreamerad_models.world_model import WorldModel, tiny

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "cuda_check.py"


def _module():
    spec = importlib.util.spec_from_file_location("cuda_check", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["cuda_check"] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("cuda_check") / "report.json"
    rows = _module().main(["--device", "cpu", "--quick", "--out", str(out)])
    return rows, json.loads(out.read_text())


def _row(rows, prefix):
    matches = [r for r in rows if r.name.startswith(prefix)]
    assert len(matches) == 1, [r.name for r in rows]
    return matches[0]


def test_cpu_run_passes_every_check_that_does_not_time(report):
    rows, _ = report
    assert _row(rows, "environment").status == "passed"
    first = _row(rows, "tiny fp32: first-step loss")
    # CPU against CPU: the same seed gives the same weights, batches and noise, so the losses are equal exactly.
    assert first.status == "passed" and first.values["first_rel_diff"] == 0.0 and first.values["max_rel_diff"] == 0.0
    assert _row(rows, "tiny fp32: loss falls").status == "passed"
    bf16 = _row(rows, "tiny bf16")
    assert bf16.status == "passed"
    assert bf16.values["losses"] != first.values["device_losses"], "bf16 autocast must change the arithmetic"
    rollout = _row(rows, "checkpoint from the device")
    assert rollout.status == "passed" and rollout.values["max_abs_diff"] == 0.0
    ddp = _row(rows, "torchrun on gloo")  # on the CPU the DDP check runs 2 gloo ranks (NCCL needs >= 2 GPUs)
    assert ddp.status == "passed" and ddp.values["ranks"] == 2
    assert [r["world"] for r in ddp.values["reports"]] == [2, 2]
    reward = _row(rows, "AD-RM from shards")  # the README chain on synthetic scenes, then AD-RM twice
    assert reward.status == "passed" and reward.values["first_rel_diff"] == 0.0 and reward.values["clips"] > 0
    assert reward.values["cpu_losses"] == reward.values["device_losses"]


def test_large_preset_rows_measure_training_and_latency(report):
    rows, _ = report
    train = _row(rows, "tiny preset: bf16 training steps")
    assert train.status == "passed"
    assert train.values["parameters"] == sum(p.numel() for p in WorldModel(tiny()).parameters())
    assert len(train.values["losses"]) == 2 and all(v == v for v in train.values["losses"])
    assert train.values["peak_memory_gib"] is None  # measured on CUDA only
    latency = _row(rows, "tiny preset: sampling latency")
    ms = latency.values["ms_per_frame"]
    assert sorted(ms) == [1, 4, 16] and all(v > 0 for v in ms.values())
    assert latency.values["ratios"][1] == 1.0


def test_report_file_and_summary_count_the_rows(report):
    rows, data = report
    assert [c["name"] for c in data["checks"]] == [r.name for r in rows]
    passed = sum(r.status == "passed" for r in rows)
    failed = sum(r.status == "failed" for r in rows)
    assert data["summary"] == f"cuda check: {passed} passed, {failed} failed, 0 not run"
    assert data["config"]["large_preset"] == "tiny"


def test_falls_needs_a_lower_last_quarter_and_finite_values():
    module = _module()
    assert module.falls((1.0, 0.9, 0.8, 0.5))
    assert not module.falls((0.5, 0.8, 0.9, 1.0))
    assert not module.falls((1.0, 0.5, float("nan"), 0.1))


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_asking_for_cuda_without_a_gpu_fails_at_the_first_row(tmp_path):
    out = tmp_path / "report.json"
    done = subprocess.run([sys.executable, str(SCRIPT), "--device", "cuda", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stderr[-2000:]
    data = json.loads(out.read_text())
    assert [c["status"] for c in data["checks"]] == ["failed"]
    assert data["summary"] == "cuda check: 0 passed, 1 failed, 0 not run"


def test_a_check_that_raises_becomes_one_failed_row_naming_the_error():
    module = _module()

    def out_of_memory():
        raise RuntimeError("CUDA out of memory. Tried to allocate 2.00 GiB")

    rows = module.guarded("paper preset: bf16 training steps on the device", out_of_memory)
    assert [(r.name, r.status) for r in rows] == [("paper preset: bf16 training steps on the device", "failed")]
    assert rows[0].detail == "raised RuntimeError: CUDA out of memory. Tried to allocate 2.00 GiB"
    fine = module.Check("x", "passed", "", {})
    assert module.guarded("x", lambda: fine) == [fine] and module.guarded("x", lambda: [fine, fine]) == [fine, fine]
