"""Ordered parallel map over work units: in this process, on a ``spawn`` process pool, or on Ray.

``ordered_map(function, units, workers=..., backend=...)`` yields ``function(unit)`` for every unit in input order,
whatever the backend, so a command writes the same rows in the same order (and so the same shard bytes) with any
worker count. At most ``IN_FLIGHT_PER_WORKER x workers`` units are submitted and not yet consumed, so memory is
bounded by the workers, not by the input.

* ``local``, ``workers = 0``: in this process (exceptions propagate as they are).
* ``local``, ``workers >= 1``: a ``spawn`` ``ProcessPoolExecutor``. Each worker is one core (BLAS / OpenMP pools
  limited to one thread), ignores SIGINT (the driver stops the pool) and dies with the driver, even after
  ``kill -9`` (``dreamerad_data.lifetime.die_with_parent``, as the label workers). The pool is used from the thread
  that iterates the results (the parent-death signal follows the thread that started a worker).
* ``ray``: one task per unit on one CPU of the running Ray session; without one, ``ray.init`` joins
  ``RAY_ADDRESS`` when set, else starts a local session of ``workers`` CPUs (0 = all) that dies with the driver
  (``dreamerad_data.ray_reaper.init_local_ray``). A cluster the driver joined is left alone.

An exception raised by ``function`` in a worker is sent back as its type, arguments and attributes and raised in
the driver when its unit's turn comes, so the error a user sees is the one-line message of the one-process run
(the worker's traceback is chained as the cause). Exceptions whose ``__init__`` takes other arguments than
``args`` (``CacheError``, ``InputError``) are rebuilt without calling ``__init__``.
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import pickle
import signal
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from dreamerad_data.extras import require
from dreamerad_data.lifetime import die_with_parent

BACKENDS: tuple[str, ...] = ("local", "ray")
#: Units submitted and not yet consumed, per worker.
IN_FLIGHT_PER_WORKER = 2

Unit = TypeVar("Unit")
Result = TypeVar("Result")


class WorkerTraceback(Exception):
    """The formatted traceback of an exception raised in a worker (chained as the cause of the re-raised error)."""


@dataclass(frozen=True)
class _Failure:
    """An exception raised in a worker, as its type, ``args``, attributes and formatted traceback."""

    error_type: type[BaseException]
    args: tuple[Any, ...]
    state: dict[str, Any]
    traceback: str

    def rebuild(self) -> BaseException:
        """The exception again (``__init__`` is not called: ``args`` and attributes are set as they were)."""
        error = self.error_type.__new__(self.error_type)
        error.args = self.args
        error.__dict__.update(self.state)
        return error


@dataclass(frozen=True)
class _Done(Generic[Result]):
    value: Result


def _failure(error: BaseException) -> _Failure:
    """A picklable record of ``error``; its attributes are dropped, and then its arguments, if they do not pickle."""
    text = traceback.format_exc()
    state = {k: v for k, v in vars(error).items() if not k.startswith("__")}
    for args, kept in ((error.args, state), (error.args, {}), ((str(error),), {})):
        failure = _Failure(type(error), tuple(args), kept, text)
        try:
            pickle.loads(pickle.dumps(failure))
        except Exception:  # noqa: BLE001 - any pickling failure means: send less
            continue
        return failure
    return _Failure(RuntimeError, (f"{type(error).__name__}: {error}",), {}, text)


def call_unit(function: Callable[..., Result], unit: Unit, *shared: Any) -> _Done[Result] | _Failure:
    """``function(unit, *shared)`` in a worker: its value, or the exception it raised as a ``_Failure``."""
    try:
        return _Done(function(unit, *shared))
    except Exception as error:  # noqa: BLE001 - every failure goes back to the driver
        return _failure(error)


#: The run's shared object inside a pool worker, set once by ``_init_worker`` (a pool serves one map).
_WORKER_SHARED: list[Any] = []


def _call_with_shared(function: Callable[..., Result], unit: Unit) -> _Done[Result] | _Failure:
    return call_unit(function, unit, *_WORKER_SHARED[-1:])


def _unwrap(outcome: _Done[Result] | _Failure) -> Result:
    if isinstance(outcome, _Failure):
        raise outcome.rebuild() from WorkerTraceback(outcome.traceback)
    return outcome.value


def _init_worker(parent_pid: int, shared: tuple[Any, ...]) -> None:
    """Pool-worker initializer: die with the driver, leave Ctrl-C to it, one BLAS / OpenMP thread; keep the map's
    shared object (if any) for every unit of this worker."""
    die_with_parent(parent_pid)
    _WORKER_SHARED.extend(shared)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def check_backend(backend: str, workers: int) -> None:
    """ValueError naming the flag when ``--backend`` or ``--workers`` is out of range; MissingPackageError (one
    line naming the extra) for ``ray`` without ray. Call it before any work."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if backend == "ray":
        require("ray", "--backend ray")


def ordered_map(
    function: Callable[..., Result], units: Iterable[Unit], *, workers: int = 0, backend: str = "local",
    shared: Any = None, ray_address: str | None = None,
) -> Iterator[Result]:
    """``function(unit)`` for each unit, or ``function(unit, shared)`` when ``shared`` is given, in input order, on
    ``backend`` with ``workers`` processes (module docstring). ``shared`` (a vocabulary, a config ...) reaches each
    worker once: as the pool initializer's argument, or as one ``ray.put`` object, never with every unit.
    ``ray_address`` joins that Ray cluster (else ``RAY_ADDRESS``). ``function`` and the units must pickle (a
    module-level function and plain data). Closing the iterator early cancels the queued units and waits for the
    running ones."""
    check_backend(backend, workers)
    extra = () if shared is None else (shared,)
    if backend == "ray":
        return _ray_map(function, units, workers, extra, ray_address)
    if workers == 0:
        return (function(unit, *extra) for unit in units)
    return _pool_map(function, units, workers, extra)


def _pool_map(function: Callable[..., Result], units: Iterable[Unit], workers: int,
              shared: tuple[Any, ...]) -> Iterator[Result]:
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(os.getpid(), shared)
    )
    pending: collections.deque[Future[Any]] = collections.deque()
    try:
        for unit in units:
            pending.append(pool.submit(_call_with_shared, function, unit))
            if len(pending) >= IN_FLIGHT_PER_WORKER * workers:
                yield _unwrap(pending.popleft().result())
        while pending:
            yield _unwrap(pending.popleft().result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def ray_session(workers: int, address: str | None = None) -> Any:
    """The ``ray`` module with a session: the running one, else the cluster at ``address`` or ``RAY_ADDRESS``,
    else a new local one of ``workers`` CPUs (0 = all) whose processes all die with this one
    (``dreamerad_data.ray_reaper``)."""
    require("ray", "--backend ray")
    import ray

    from dreamerad_data.ray_reaper import init_local_ray

    if not ray.is_initialized():
        address = address or os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            init_local_ray(workers or None)
    return ray


def _ray_map(function: Callable[..., Result], units: Iterable[Unit], workers: int, shared: tuple[Any, ...],
             address: str | None) -> Iterator[Result]:
    ray = ray_session(workers, address)
    remote = ray.remote(num_cpus=1)(call_unit)
    shared_refs = tuple(ray.put(x) for x in shared)  # the object store holds it once; tasks get it zero-copy
    slots = workers or max(int(ray.cluster_resources().get("CPU", 1)), 1)
    pending: collections.deque[Any] = collections.deque()
    try:
        for unit in units:
            pending.append(remote.remote(function, unit, *shared_refs))
            if len(pending) >= IN_FLIGHT_PER_WORKER * slots:
                yield _unwrap(ray.get(pending.popleft()))
        while pending:
            yield _unwrap(ray.get(pending.popleft()))
    finally:
        for ref in pending:
            ray.cancel(ref)
