"""Where label shard tasks run: in this process, a process pool, or Ray; every backend yields results in task order.

A task is one output shard (``dreamerad_data.labels.shard_tasks``): the worker reads its scene rows, labels them
and writes the shard itself, so this process only sends a small task description and receives a small record.
The run's ``LabelContext`` (vocabulary, config, candidate sets) reaches each worker once: as the pool initializer's
argument, or as one ``ray.put`` object. At most ``2 x workers`` tasks are in flight. A worker is one core: BLAS /
OpenMP thread pools are limited to one thread (the scorer's many small matrix products run several times slower
when BLAS threads compete for the cores; Ray does the same for its ``num_cpus = 1`` tasks).
"""

from __future__ import annotations

import collections
import multiprocessing
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from dreamerad_data.extras import require
from dreamerad_data.labels.shard_tasks import LabelContext, ShardResult, ShardTask, write_label_shard
from dreamerad_data.lifetime import die_with_parent
from dreamerad_data.ray_reaper import init_local_ray

BACKENDS: tuple[str, ...] = ("local", "ray")
#: Tasks in flight per worker.
_IN_FLIGHT_PER_WORKER = 2

#: The run's context inside a pool worker process, set once by ``_init_worker`` (a worker serves one run).
_WORKER_CONTEXT: list[LabelContext] = []


def check_backend(backend: str, workers: int) -> None:
    """ValueError for an unknown backend or a negative worker count, MissingPackageError for ``ray`` without ray."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if backend == "ray":
        require("ray", "--backend ray")


def _one_thread_per_worker() -> None:
    """Pool-worker initializer: BLAS / OpenMP pools of this worker process use one thread."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def _init_worker(context: LabelContext, driver_pid: int) -> None:
    """Pool-worker initializer: die with the driver (even by ``kill -9``), one BLAS thread, and the run's context
    kept for every task of this worker."""
    die_with_parent(driver_pid)
    _one_thread_per_worker()
    _WORKER_CONTEXT.append(context)


def _pool_task(task: ShardTask) -> ShardResult:
    return write_label_shard(task, _WORKER_CONTEXT[-1])


def run_inline(tasks: Sequence[ShardTask], context: LabelContext) -> Iterator[ShardResult]:
    """Run each task in this process."""
    for task in tasks:
        yield write_label_shard(task, context)


def run_pool(tasks: Sequence[ShardTask], context: LabelContext, workers: int) -> Iterator[ShardResult]:
    """Run the tasks on a ``spawn`` process pool of ``workers`` processes, results in task order. Closing the
    iterator early cancels the queued tasks and waits for the running ones."""
    context_mp = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(tasks))), mp_context=context_mp,
                               initializer=_init_worker, initargs=(context, os.getpid()))
    try:
        pending: collections.deque[Future[ShardResult]] = collections.deque()
        for task in tasks:
            pending.append(pool.submit(_pool_task, task))
            if len(pending) >= _IN_FLIGHT_PER_WORKER * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_task(task: ShardTask, context: LabelContext) -> ShardResult:
    return write_label_shard(task, context)


def run_ray(tasks: Sequence[ShardTask], context: LabelContext, workers: int, address: str | None) -> Iterator[ShardResult]:
    """Run the tasks on Ray, results in task order: the cluster at ``address`` (else ``RAY_ADDRESS``), or a local
    session of ``workers`` CPUs when neither is given; an already initialised Ray is used as it is. The context
    goes to the object store once; each task is one shard on one CPU."""
    import ray

    if not ray.is_initialized():
        address = address or os.environ.get("RAY_ADDRESS") or None
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            init_local_ray(workers or None)  # its processes die with this one (dreamerad_data.ray_reaper)
    remote = ray.remote(num_cpus=1)(_ray_task)
    context_ref = ray.put(context)
    limit = _IN_FLIGHT_PER_WORKER * max(workers, int(ray.available_resources().get("CPU", 1)), 1)
    pending: collections.deque[Any] = collections.deque()
    try:
        for task in tasks:
            pending.append(remote.remote(task, context_ref))
            if len(pending) >= limit:
                yield ray.get(pending.popleft())
        while pending:
            yield ray.get(pending.popleft())
    finally:
        for ref in pending:
            ray.cancel(ref)


def run_shard_tasks(
    backend: str, tasks: Sequence[ShardTask], context: LabelContext, workers: int, ray_address: str | None = None
) -> Iterator[ShardResult]:
    """Dispatch to a backend: ``local`` (inline when ``workers`` is 0, else a process pool) or ``ray``."""
    check_backend(backend, workers)
    if backend == "ray":
        return run_ray(tasks, context, workers, ray_address)
    if workers == 0:
        return run_inline(tasks, context)
    return run_pool(tasks, context, workers)
