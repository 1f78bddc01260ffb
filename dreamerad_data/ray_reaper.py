"""A local Ray session that dies with its driver: ``init_local_ray`` and the reaper process it starts.

``ray.init`` makes the processes it starts itself (GCS, raylet, monitor, dashboard, log monitor) die with the
driver (``PR_SET_PDEATHSIG``), and the raylet's workers exit with the raylet. The raylet's agents (dashboard
agent, runtime-env agent) do not: after ``kill -9`` of the driver they notice the raylet's death within 2 s and
then wait 60 s on a report to the dead GCS before exiting (Ray 2.61, ``ray._private.process_watcher``; the
timeout is fixed, no setting shortens it). So ``init_local_ray`` also starts ``python -m
dreamerad_data.ray_reaper``: it follows the processes that this ``ray.init`` started and everything below them,
SIGKILLs those still alive as soon as the driver is gone, and exits by itself once the session is shut down.
Linux only (elsewhere Ray runs a reaper of its own).
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from dreamerad_data.lifetime import children, descendants, process_info, process_table

#: How often the reaper looks at the driver and the session's processes [s].
REAP_POLL_S = 0.5
#: How long the driver waits for the reaper's first look at the session [s].
REAPER_START_TIMEOUT_S = 30.0


def init_local_ray(num_cpus: int | None) -> None:
    """Start a new local Ray session of ``num_cpus`` CPUs (None = all; no dashboard, worker logs not forwarded;
    never a ``ray start`` cluster of this machine) whose processes all die with this process."""
    import ray

    own = os.getpid()
    before = children(process_table(), own)
    ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    start_reaper(children(process_table(), own) - before)


def start_reaper(roots: set[int]) -> None:
    """Start the reaper of ``roots`` (children of this process) and their descendants (Linux; else nothing) and
    return once it has seen them (a driver killed earlier would orphan them unseen); a daemon thread waits for
    it, so it leaves no zombie."""
    if not roots or not sys.platform.startswith("linux"):
        return
    package_root = str(Path(__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH", "")) if p)
    reaper = subprocess.Popen(
        [sys.executable, "-m", "dreamerad_data.ray_reaper", str(os.getpid()), *map(str, sorted(roots))],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, close_fds=True,
        env={**os.environ, "PYTHONPATH": path},
    )
    assert reaper.stdout is not None
    with reaper.stdout:  # one line once the reaper has seen the session
        if select.select([reaper.stdout], [], [], REAPER_START_TIMEOUT_S)[0]:
            reaper.stdout.readline()
    threading.Thread(target=reaper.wait, name="ray-reaper-wait", daemon=True).start()


def reap(driver_pid: int, roots: dict[int, int], poll_s: float = REAP_POLL_S) -> None:
    """While ``driver_pid`` (this process's parent) lives, follow ``roots`` (pid -> start ticks) and their
    descendants; once it is gone, SIGKILL those still alive. Returns when all of them have exited. Writes one
    line to stdout after the first look."""
    previous: dict[int, int] = {}
    seen = False
    while True:
        table = process_table()
        live = [pid for pid, start in roots.items() if pid in table and table[pid].start_ticks == start]
        current = {pid: table[pid].start_ticks for pid in descendants(table, live)}
        if os.getppid() != driver_pid:
            # ``previous`` was read while the driver lived: it still holds what the raylet's death orphaned since
            kill_processes({**previous, **current})
            return
        if not current:
            return
        previous = current
        if not seen:  # the handshake start_reaper waits for
            sys.stdout.write(f"watching {len(current)} processes\n")
            sys.stdout.close()
            seen = True
        time.sleep(poll_s)


def kill_processes(processes: dict[int, int]) -> None:
    """SIGKILL each pid whose start time is still the recorded one (a reused pid is left alone)."""
    for pid, start in processes.items():
        info = process_info(pid)
        if info is None or info.start_ticks != start:
            continue
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def main(argv: list[str]) -> None:
    """``python -m dreamerad_data.ray_reaper DRIVER_PID ROOT_PID...``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's to handle; the reaper cleans up after
    driver_pid, *root_pids = (int(a) for a in argv)
    table = process_table()
    reap(driver_pid, {pid: table[pid].start_ticks for pid in root_pids if pid in table})


if __name__ == "__main__":
    main(sys.argv[1:])
