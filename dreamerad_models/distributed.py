"""Multi-process training under ``torchrun``: process group from the environment, per-rank batches, rank-0 saving.

``torchrun --nproc_per_node=N`` sets ``RANK``, ``LOCAL_RANK``, ``WORLD_SIZE``, ``MASTER_ADDR`` and ``MASTER_PORT``;
without them training runs in one process. The backend is NCCL on CUDA and gloo on CPU. Every rank draws the same
global batch of ``N * B`` clip indices from the shared seed and keeps its own disjoint slice of ``B``
(DistributedSampler-style); DDP averages the gradients, so the weights stay identical on every rank.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel


@dataclass(frozen=True)
class DistributedContext:
    """Where this process stands: ``rank`` of ``world_size``, its ``local_rank`` on the node, its ``device``, and
    whether this call created the process group (and so must destroy it)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        """True on rank 0 (the one that saves)."""
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        """True when more than one process trains."""
        return self.world_size > 1


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value is None:
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def init_from_env(device: str = "auto") -> DistributedContext:
    """Context from torchrun's environment (one process without it); initialises the process group when
    ``WORLD_SIZE`` > 1: NCCL on CUDA, gloo on CPU. ``device``: "auto" (CUDA when available), "cpu" or "cuda"."""
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"--device must be auto, cpu or cuda, got {device!r}")
    use_cuda = torch.cuda.is_available() if device == "auto" else device == "cuda"
    if use_cuda and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available")
    world_size, rank, local_rank = _env_int("WORLD_SIZE", 1), _env_int("RANK", 0), _env_int("LOCAL_RANK", 0)
    torch_device = torch.device("cuda", local_rank) if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(torch_device)
    owns = False
    if world_size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
        owns = True
    if world_size > 1:
        rank, world_size = dist.get_rank(), dist.get_world_size()
    return DistributedContext(rank, world_size, local_rank, torch_device, owns)


def shutdown(context: DistributedContext) -> None:
    """Destroy the process group if ``init_from_env`` created it."""
    if context.owns_group and dist.is_initialized():
        dist.destroy_process_group()


def rank_slice(global_indices: torch.Tensor, context: DistributedContext) -> torch.Tensor:
    """This rank's disjoint part ``[B]`` of a global batch ``[world_size * B, ...]`` drawn identically everywhere."""
    if global_indices.shape[0] % context.world_size:
        raise ValueError(f"global batch {global_indices.shape[0]} is not divisible by world size {context.world_size}")
    per_rank = global_indices.shape[0] // context.world_size
    return global_indices[context.rank * per_rank : (context.rank + 1) * per_rank]


def wrap(module: torch.nn.Module, context: DistributedContext) -> torch.nn.Module:
    """``module`` in DistributedDataParallel when several processes train, else unchanged."""
    if not context.enabled:
        return module
    return DistributedDataParallel(module)


def barrier(context: DistributedContext) -> None:
    """Wait for every rank (no-op in one process)."""
    if context.enabled:
        dist.barrier()
