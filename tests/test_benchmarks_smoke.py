"""Smoke test of the benchmark scripts at tiny sizes: they run and print their ratio lines (no timing asserts)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import GOLDEN_DEV, REPO_ROOT


def _run(script: str, *args: str) -> str:
    done = subprocess.run(
        [sys.executable, script, *args], capture_output=True, text=True, timeout=300, cwd=REPO_ROOT / "benchmarks"
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_pdm_score_benchmark_prints_its_ratios():
    if not GOLDEN_DEV.is_file():
        pytest.skip("golden vectors not found")
    out = _run("bench_pdm_score.py", "--repeats", "1", "--sizes", "2", "4")
    lines = out.strip().splitlines()
    assert any(line.split()[:1] == ["4"] and len(line.split()) >= 4 for line in lines)  # P, 1h, 8h, 8h/1h
    assert "ratio 4/2 at one horizon" in lines[-1]


def test_synth_benchmark_prints_throughput_and_rss():
    out = _run("bench_synth.py", "--n", "30", "--shard-size", "10")
    assert "x the 50 scenes/s target" in out


def test_world_model_benchmark_quick_prints_its_verdicts_and_leaves_the_strip_alone():
    strip = REPO_ROOT / "benchmarks" / "results" / "world_model_strip.png"
    before = strip.read_bytes() if strip.is_file() else None
    out = _run("bench_world_model.py", "--quick", "--seeds", "0")
    assert "| 0 | FM start 1 |" in out and "| 0 | FM start 16 |" in out and "SF 1-step / FM-start 1-step IoU" in out
    assert "FM 16-step / FM 1-step IoU (headroom)" in out and "from a 3-step flow-matching start" in out
    assert "seed 0: 1-step within 10% of 16-step:" in out and "16-step >= 8x 1-step latency:" in out
    assert (strip.read_bytes() if strip.is_file() else None) == before  # --quick writes its strip elsewhere


def test_labels_benchmark_against_a_baseline_tree_prints_the_ratio_and_the_bar():
    """This tree as its own baseline: both go through `python -m dreamerad`, so the mode runs without a second tree."""
    out = _run("bench_labels.py", "--scenes", "3", "--rounds", "1", "--baseline-tree", str(REPO_ROOT))
    assert "scene sets: 3 scenes per tree, the same tokens in both" in out
    assert "round 1  this tree / baseline:" in out
    assert "median of 1 rounds, this tree / baseline:" in out and "bar >= 0.95:" in out


@pytest.mark.parametrize("script", sorted(p.name for p in (REPO_ROOT / "benchmarks").glob("*.py")))
def test_benchmark_help_lists_its_options(script):
    """Every benchmark's --help renders (argparse formats help strings with %, which a stray % breaks)."""
    out = _run(script, "--help")
    assert out.startswith("usage:") and "--help" in out
