"""One writer at a time per output: an exclusive OS lock on a sibling ``<out>.lock`` file holding its holder record.

``fcntl.flock`` on ``<out>.lock`` (beside the output, never inside it, so a shard directory at rest holds only
Parquet files). The lock file holds the holder's pid, host, start time and command while the run lasts; a clean
exit removes it. After ``kill -9`` the OS drops the lock and only the record is left: the next writer takes the
lock (the holder is gone, so the record is stale) and overwrites the record. POSIX file systems only; fsspec URLs
get no lock (see ``docs/shards.md``).
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import socket
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

LOCK_SUFFIX = ".lock"


class OutputLocked(ValueError):
    """Another process holds the lock of the output; the message names the holder."""


@dataclass(frozen=True)
class Holder:
    """Who writes an output: process id, host name, start time (UTC, ISO 8601) and command line."""

    pid: int
    host: str
    started: str
    command: str

    @staticmethod
    def current() -> Holder:
        """This process."""
        started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        return Holder(os.getpid(), socket.gethostname(), started, " ".join(sys.argv)[:500])

    def describe(self) -> str:
        """``pid P on HOST, started T``."""
        return f"pid {self.pid} on {self.host}, started {self.started}"


def lock_path(output: str | Path) -> Path:
    """The lock file of ``output``: ``<output>.lock`` beside it."""
    path = Path(output)
    return path.with_name(path.name + LOCK_SUFFIX)


def _read_holder(fd: int) -> Holder | None:
    os.lseek(fd, 0, os.SEEK_SET)
    data = b""
    while chunk := os.read(fd, 4096):
        data += chunk
    try:
        record: Any = json.loads(data.decode("utf-8"))
        return Holder(int(record["pid"]), str(record["host"]), str(record["started"]), str(record.get("command", "")))
    except (ValueError, KeyError, TypeError):
        return None


class OutputLock:
    """Exclusive lock of one output, held from ``acquire`` to ``release`` (or as a context manager).

    ``stale`` is the record a killed holder left (None when the lock file was absent or empty)."""

    def __init__(self, output: str | Path) -> None:
        self.output = Path(output)
        self.path = lock_path(output)
        self.stale: Holder | None = None
        self._fd: int | None = None

    def _held_by(self, holder: Holder | None) -> str:
        who = holder.describe() if holder else "a process that has not written its record yet"
        return f"{self.output}: another writer holds it ({who}; lock {self.path}); wait for it or stop it"

    def acquire(self) -> OutputLock:
        """Take the lock or raise OutputLocked naming the holder; never waits."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise OutputLocked(self._held_by(holder)) from None
            try:  # the file may have been removed by a holder that just finished: lock the file at the path
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        self.stale = _read_holder(fd)
        record = json.dumps(asdict(Holder.current())).encode("utf-8")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, record)
        os.fsync(fd)
        self._fd = fd
        return self

    def check_free(self) -> None:
        """Raise OutputLocked naming the holder when another process holds the lock now; creates nothing."""
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except FileNotFoundError:
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputLocked(self._held_by(_read_holder(fd))) from None
        finally:
            os.close(fd)

    def release(self) -> None:
        """Remove the lock file and drop the lock (no-op when not held)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()
