"""Workers die with their driver: after ``kill -9`` of ``dreamerad labels`` no pool worker, resource tracker or
process of the local Ray session it started is left (real pool, real Ray, processes read from ``/proc``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import REPO_ROOT

from dreamerad_data.commands.scenes import synth
from dreamerad_data.vocab import KMeansConfig, build_vocabulary, save_vocabulary, training_futures

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

#: Enough scenes that a 2-worker run is still labelling seconds after its first shard.
N_SCENES = 300
SHARD_SIZE = 10


def _stat(pid: int) -> tuple[int, str, int] | None:
    """(parent pid, state, start ticks) of a process, None when there is none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return int(fields[1]), fields[0], int(fields[19])


def _descendants(root: int) -> dict[int, int]:
    """pid -> start ticks of every live process below ``root``."""
    table = {int(n): s for n in os.listdir("/proc") if n.isdigit() and (s := _stat(int(n))) is not None}
    found: dict[int, int] = {}
    stack = [root]
    while stack:
        parent = stack.pop()
        for pid, (ppid, state, start) in table.items():
            if ppid == parent and pid not in found and state not in "ZX":
                found[pid] = start
                stack.append(pid)
    return found


def _alive(processes: dict[int, int]) -> dict[int, int]:
    """Those of ``processes`` still running (a zombie or a reused pid is not)."""
    alive = {}
    for pid, start in processes.items():
        stat = _stat(pid)
        if stat is not None and stat[1] not in "ZX" and stat[2] == start:
            alive[pid] = start
    return alive


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("lifetime")
    synth(60, 11, "train", root / "train", shard_size=30, progress=False)
    synth(N_SCENES, 11, "train", root / "scenes", shard_size=50, progress=False)
    vocabulary = build_vocabulary(training_futures(root / "train"), KMeansConfig(k=15, seed=0))
    return root / "scenes", save_vocabulary(root / "vocab.npy", vocabulary)


def _kill_driver_while_labelling(
    inputs, out: Path, backend: str, ready: Callable[[list[str]], bool]
) -> tuple[dict[int, int], list[str]]:
    """Start ``dreamerad labels`` on 2 workers; once it has begun a shard and the command lines of the processes
    below it are ``ready``, snapshot them and SIGKILL the driver. Returns the snapshot (pid -> start ticks) and
    its command lines."""
    scenes, vocab = inputs
    args = [sys.executable, "-m", "dreamerad", "labels", "--scenes", str(scenes), "--vocab", str(vocab), "--out",
            str(out), "--workers", "2", "--backend", backend, "--k", "8", "--shard-size", str(SHARD_SIZE)]
    driver = subprocess.Popen(args, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    processes: dict[int, int] = {}
    commands: list[str] = []
    try:
        deadline = time.monotonic() + 60
        while driver.poll() is None and time.monotonic() < deadline:
            if any(out.glob("part-*")):
                processes = _descendants(driver.pid)
                commands = [_cmdline(pid) for pid in processes]
                if ready(commands):
                    break
            time.sleep(0.05)
        assert driver.poll() is None, "the run ended before it could be killed"
        assert ready(commands), commands
    finally:
        driver.kill()  # SIGKILL, as ``kill -9``
        driver.wait()
    return processes, commands


def _wait_until_gone(processes: dict[int, int], timeout_s: float) -> tuple[dict[int, int], float]:
    """Poll until none of ``processes`` runs or ``timeout_s`` passed; (the survivors, seconds waited)."""
    started = time.monotonic()
    left = _alive(processes)
    while left and time.monotonic() - started < timeout_s:
        time.sleep(0.1)
        left = _alive(left)
    return left, time.monotonic() - started


def _kill_left(processes: dict[int, int]) -> None:
    for pid in _alive(processes):
        os.kill(pid, signal.SIGKILL)


def test_pool_workers_and_resource_tracker_die_within_5_s_of_a_killed_driver(inputs, tmp_path):
    def ready(commands: list[str]) -> bool:
        return sum("spawn_main" in c for c in commands) == 2 and any("resource_tracker" in c for c in commands)

    processes, _ = _kill_driver_while_labelling(inputs, tmp_path / "labels", "local", ready)
    try:
        left, waited = _wait_until_gone(processes, timeout_s=5.0)
        assert not left, f"alive {waited:.1f} s after the driver's death: {[_cmdline(p) for p in left]}"
    finally:
        _kill_left(processes)


def test_local_ray_session_dies_within_30_s_of_a_killed_driver(inputs, tmp_path):
    pytest.importorskip("ray")
    def ready(commands: list[str]) -> bool:  # the raylet's children (agents, workers) are "ray::..."
        return any("raylet" in c for c in commands) and sum(c.startswith("ray::") for c in commands) >= 3

    processes, _ = _kill_driver_while_labelling(inputs, tmp_path / "labels", "ray", ready)
    try:
        left, waited = _wait_until_gone(processes, timeout_s=30.0)
        assert not left, f"alive {waited:.1f} s after the driver's death: {[_cmdline(p) for p in left]}"
    finally:
        _kill_left(processes)
