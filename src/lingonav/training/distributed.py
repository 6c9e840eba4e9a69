"""Data-parallel training with ``torch.distributed`` (DDP): gloo on CPU, NCCL on GPUs.

Launch any lingonav trainer that supports it with ``torchrun``; one command for one machine
or several::

    torchrun --nproc_per_node 2 -m lingonav.training.ddp bc --demos out/demos --out out/bc_ddp
    torchrun --nnodes 2 --node_rank 0 --master_addr HOST --master_port 29500 \\
             --nproc_per_node 4 -m lingonav.training.ddp bc ...

Each process trains on its shard of the data (or collects its own rollouts); DDP averages
the gradients, so the weights stay identical on every rank. With the same total batch the
result equals one process that averages the per-shard losses (tested).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import torch
import torch.distributed as dist

T = TypeVar("T")


@dataclass(frozen=True)
class DistContext:
    """Where this process stands: its rank, the number of processes, and its local rank."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_from_env(backend: str | None = None, device: str | torch.device = "cpu") -> DistContext:
    """Join the process group that ``torchrun`` describes in the environment (``RANK``,
    ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``, ``MASTER_PORT``); a single process
    when those are absent. ``backend`` defaults to what the training ``device`` needs
    (:func:`lingonav.training.device.process_group_backend`: NCCL for CUDA tensors, gloo for
    CPU ones, whatever GPUs the machine has)."""
    from lingonav.training.device import process_group_backend, resolve_device

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext()
    if not dist.is_initialized():
        dev = resolve_device(device, local_rank=int(os.environ.get("LOCAL_RANK", "0")))
        if dev.type == "cuda":
            torch.cuda.set_device(dev)
        dist.init_process_group(backend=backend or process_group_backend(dev))
    return DistContext(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def shard(items: Sequence[T], ctx: DistContext) -> list[T]:
    """This rank's share of ``items``: every ``world_size``-th item starting at ``rank``."""
    return list(items[ctx.rank :: ctx.world_size])


def wrap(model: torch.nn.Module, ctx: DistContext) -> torch.nn.Module:
    """``model`` wrapped in DistributedDataParallel when running distributed (itself otherwise)."""
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    dev = next(model.parameters()).device
    return DistributedDataParallel(model, device_ids=[dev] if dev.type == "cuda" else None)


def all_reduce_sum(values: Sequence[float], ctx: DistContext) -> list[float]:
    """Sum ``values`` over all ranks (identity in one process)."""
    if not ctx.distributed:
        return list(values)
    # NCCL reduces CUDA tensors only; gloo takes CPU ones.
    on = torch.device("cuda", torch.cuda.current_device()) if dist.get_backend() == "nccl" else torch.device("cpu")
    t = torch.tensor(list(values), dtype=torch.float64, device=on)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.tolist()


def params_fingerprint(model: torch.nn.Module) -> torch.Tensor:
    """A float64 vector that changes with any parameter (sum and sum of squares per tensor)."""
    parts = []
    for p in model.parameters():
        d = p.detach().double()
        parts += [d.sum(), (d * d).sum()]
    return torch.stack(parts)


def average_gradients(model: torch.nn.Module, ctx: DistContext) -> None:
    """All-reduce every gradient to its mean over ranks (what DDP's hooks do), for training
    loops that call a model's methods other than ``forward`` (PPO's action evaluation)."""
    if not ctx.distributed:
        return
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= ctx.world_size
    offset = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[offset : offset + n].view_as(g))
        offset += n


def broadcast_parameters(model: torch.nn.Module, ctx: DistContext) -> None:
    """Copy rank 0's parameters and buffers to every rank."""
    if not ctx.distributed:
        return
    for t in list(model.parameters()) + list(model.buffers()):
        dist.broadcast(t.data, src=0)


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        dist.barrier()


@contextlib.contextmanager
def local_main_first(ctx: DistContext) -> Iterator[None]:
    """Run the body on each machine's local rank 0 first; the machine's other ranks wait at a
    barrier and run it after. For work whose result the other ranks then load instead of
    redoing, such as compiling the numba kernels into the on-disk cache: two ranks compiling
    the same kernels at once spend the CPU twice over and write the same cache files together.
    A no-op outside ``torchrun``. Every rank enters it the same number of times (one barrier
    each), so it never deadlocks on a uniform code path."""
    if ctx.distributed and ctx.local_rank != 0:
        dist.barrier()
    yield
    if ctx.distributed and ctx.local_rank == 0:
        dist.barrier()


def shutdown(ctx: DistContext) -> None:
    if ctx.distributed and dist.is_initialized():
        dist.destroy_process_group()


def unwrap(model: Any) -> Any:
    """The module inside a DDP wrapper (or the model itself)."""
    return getattr(model, "module", model)
