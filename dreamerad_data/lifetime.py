"""Helper processes that die with the process that started them, even when it is killed by ``kill -9``.

``die_with_parent`` (called in a worker) arms Linux's parent-death signal (``PR_SET_PDEATHSIG``: the kernel sends
SIGKILL when the parent dies) and starts a daemon thread that polls the parent pid (the only guard elsewhere).
Linux sends the signal when the *thread* that started the worker exits, so a pool should be used from one thread.
``process_table`` and ``descendants`` read ``/proc`` (Linux) for the Ray session reaper
(``dreamerad_data.ray_reaper``) and for tests.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

#: How often a watchdog thread looks at its parent pid [s].
PARENT_POLL_S = 0.5
#: ``prctl`` option: the signal this process gets when its parent exits (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ProcessInfo:
    """One process of ``/proc``: its parent pid and its start time (clock ticks after boot; a reused pid has
    another)."""

    ppid: int
    start_ticks: int


def die_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Make this process exit when its parent ``parent_pid`` dies: SIGKILL from the kernel (Linux) and a
    watchdog thread polling ``os.getppid()``; exit now if the parent is already gone."""
    _arm_parent_death_signal()
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, poll_s), name="parent-watchdog", daemon=True).start()


def _arm_parent_death_signal() -> bool:
    """``prctl(PR_SET_PDEATHSIG, SIGKILL)``; False where there is no such call."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, ctypes.c_ulong(signal.SIGKILL), ctypes.c_ulong(0), ctypes.c_ulong(0),
                          ctypes.c_ulong(0)) == 0
    except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
        return False


def _watch_parent(parent_pid: int, poll_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(1)


def process_info(pid: int) -> ProcessInfo | None:
    """Parent pid and start time of a live (or not yet reaped) process, None when there is none (Linux)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (OSError, ValueError):
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state, ppid, ... starttime is field 22
    return ProcessInfo(ppid=int(fields[1]), start_ticks=int(fields[19]))


def process_table() -> dict[int, ProcessInfo]:
    """Every process of this machine (``/proc``; empty elsewhere): pid -> parent pid and start time."""
    table: dict[int, ProcessInfo] = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return table
    for name in names:
        if name.isdigit():
            info = process_info(int(name))
            if info is not None:
                table[int(name)] = info
    return table


def children(table: dict[int, ProcessInfo], pid: int) -> set[int]:
    """Pids whose parent is ``pid``."""
    return {child for child, info in table.items() if info.ppid == pid}


def descendants(table: dict[int, ProcessInfo], roots: Iterable[int]) -> set[int]:
    """The ``roots`` found in ``table`` and every process below them."""
    below: dict[int, list[int]] = {}
    for pid, info in table.items():
        below.setdefault(info.ppid, []).append(pid)
    found: set[int] = set()
    stack = [pid for pid in roots if pid in table]
    while stack:
        pid = stack.pop()
        if pid not in found:
            found.add(pid)
            stack.extend(below.get(pid, ()))
    return found
