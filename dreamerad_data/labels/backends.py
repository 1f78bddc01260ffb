"""Where ``label_scene`` runs: in this process, a process pool, or Ray; every backend yields results in input order.

At most ``2 x workers`` scenes are in flight, so memory is bounded by the workers, not by the dataset. The same
per-scene function runs everywhere, so the backend never changes a label. A worker is one core: BLAS / OpenMP
thread pools are limited to one thread while labelling (the scorer's many small matrix products run several times
slower when BLAS threads compete for the cores; Ray does the same for its ``num_cpus = 1`` tasks).
"""

from __future__ import annotations

import collections
import multiprocessing
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from dreamerad_data.labels.pipeline import LabelConfig, StageSeconds, label_scene_timed
from dreamerad_data.labels.schema import SceneLabels
from dreamerad_data.scene import Scene
from eval.pdm.inputs import FloatArray, IntArray

BACKENDS: tuple[str, ...] = ("local", "ray")
#: Tasks in flight per worker.
_IN_FLIGHT_PER_WORKER = 2

Task = tuple[Scene, "IntArray | None"]  # (scene, its own candidate rows or None for the filter)
Outcome = tuple[SceneLabels, StageSeconds]


def run_inline(tasks: Iterable[Task], vocabulary: FloatArray, config: LabelConfig) -> Iterator[Outcome]:
    """Label each (scene, candidates) in this process (BLAS limited to one thread meanwhile)."""
    from threadpoolctl import threadpool_limits

    for scene, candidates in tasks:
        with threadpool_limits(limits=1):
            outcome = label_scene_timed(scene, vocabulary, config, candidates)
        yield outcome


def _one_thread_per_worker() -> None:
    """Pool-worker initializer: BLAS / OpenMP pools of this worker process use one thread."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def run_pool(tasks: Iterable[Task], vocabulary: FloatArray, config: LabelConfig, workers: int) -> Iterator[Outcome]:
    """Label on a ``spawn`` process pool of ``workers`` processes, results in input order."""
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_one_thread_per_worker) as pool:
        pending: collections.deque[Future[Outcome]] = collections.deque()
        for scene, candidates in tasks:
            pending.append(pool.submit(label_scene_timed, scene, vocabulary, config, candidates))
            if len(pending) >= _IN_FLIGHT_PER_WORKER * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def run_ray(tasks: Iterable[Task], vocabulary: FloatArray, config: LabelConfig, workers: int) -> Iterator[Outcome]:
    """Label on Ray (an existing ``ray.init`` is used, else a local one is started); results in input order.

    The vocabulary goes to the object store once; each task is one scene on one CPU.
    """
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=workers or None, include_dashboard=False, log_to_driver=False)
    remote = ray.remote(num_cpus=1)(label_scene_timed)
    vocab_ref = ray.put(vocabulary)
    limit = _IN_FLIGHT_PER_WORKER * max(workers, int(ray.available_resources().get("CPU", 1)), 1)
    pending: collections.deque[Any] = collections.deque()
    for scene, candidates in tasks:
        pending.append(remote.remote(scene, vocab_ref, config, candidates))
        if len(pending) >= limit:
            yield ray.get(pending.popleft())
    while pending:
        yield ray.get(pending.popleft())


def run_backend(
    backend: str, tasks: Iterable[Task], vocabulary: FloatArray, config: LabelConfig, workers: int
) -> Iterator[Outcome]:
    """Dispatch to a backend: ``local`` (inline when ``workers`` is 0, else a process pool) or ``ray``."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if backend == "ray":
        return run_ray(tasks, vocabulary, config, workers)
    if workers == 0:
        return run_inline(tasks, vocabulary, config)
    return run_pool(tasks, vocabulary, config, workers)
