"""Where label shard tasks run: in this process, a process pool, or Ray (``dreamerad_data.parallel``); every
backend yields results in task order.

A task is one output shard (``dreamerad_data.labels.shard_tasks``): the worker reads its scene rows, labels them
and writes the shard itself, so this process only sends a small task description and receives a small record.
The run's ``LabelContext`` (vocabulary, config, candidate sets) reaches each worker once: as the pool initializer's
argument, or as one ``ray.put`` object. At most ``2 x workers`` tasks are in flight. A worker is one core (BLAS /
OpenMP thread pools limited to one thread: the scorer's many small matrix products run several times slower when
BLAS threads compete for the cores) and dies with the driver, even after ``kill -9``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from dreamerad_data.labels.shard_tasks import LabelContext, ShardResult, ShardTask, write_label_shard
from dreamerad_data.parallel import BACKENDS, check_backend, ordered_map

__all__ = ["BACKENDS", "check_backend", "run_shard_tasks"]


def run_shard_tasks(
    backend: str, tasks: Sequence[ShardTask], context: LabelContext, workers: int, ray_address: str | None = None
) -> Iterator[ShardResult]:
    """Each task's shard, in task order: in this process (``workers`` 0), on a pool of ``workers`` processes, or
    on Ray (the cluster at ``ray_address`` or ``RAY_ADDRESS``, else a local session of ``workers`` CPUs)."""
    return ordered_map(write_label_shard, tasks, workers=min(workers, max(len(tasks), 1)), backend=backend,
                       shared=context, ray_address=ray_address)
