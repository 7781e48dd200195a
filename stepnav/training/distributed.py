"""Data-parallel training under ``torchrun``: one process per device, gradients averaged.

``torchrun`` tells each process its place through WORLD_SIZE, RANK, LOCAL_RANK and
LOCAL_WORLD_SIZE; without them (or with a world of one) training stays one process and nothing
here does anything. Every rank takes its share of each global batch from one DistributedSampler
permutation, so that together the ranks see the batches a single process would.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class World:
    rank: int = 0
    size: int = 1
    local_rank: int = 0
    local_size: int = 1  # processes on this machine, which share its cores

    @property
    def distributed(self) -> bool:
        return self.size > 1

    @property
    def main(self) -> bool:
        """Only this rank writes checkpoints and logs."""
        return self.rank == 0


def from_env(env=os.environ) -> World:
    """The world ``torchrun`` launched this process into; a single process when none."""
    try:
        size = int(env.get("WORLD_SIZE", "1"))
        rank = int(env.get("RANK", "0"))
        local = int(env.get("LOCAL_RANK", str(rank)))
        local_size = int(env.get("LOCAL_WORLD_SIZE", str(size)))
    except ValueError as exc:
        raise ValueError(f"WORLD_SIZE, RANK, LOCAL_RANK and LOCAL_WORLD_SIZE must be integers: "
                         f"{exc}") from None
    if size < 1 or not 0 <= rank < size:
        raise ValueError(f"RANK must be in [0, WORLD_SIZE), got RANK={rank} WORLD_SIZE={size}")
    return World(rank, size, local, max(1, local_size))


@contextlib.contextmanager
def session(world: World, device: torch.device):
    """Join the process group (nccl on CUDA, gloo on CPU) for the block; yields this rank's
    device. A group that the caller already started is left to the caller."""
    if not world.distributed:
        yield device
        return
    import torch.distributed as dist

    if device.type == "cuda":
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    owned = not dist.is_initialized()
    if owned:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    try:
        yield device
    finally:
        if owned:
            dist.destroy_process_group()


def rank_batch(batch_size: int, world: World) -> int:
    """The per-rank batch: ``batch_size`` stays the global batch whatever the world size."""
    if batch_size % world.size:
        raise ValueError(f"batch_size {batch_size} must be a multiple of the world size "
                         f"{world.size}, so that the global batch stays {batch_size}")
    return batch_size // world.size


class _Loss(nn.Module):
    """DDP synchronises gradients only for what runs through its forward, and the methods
    train through ``loss``: this makes ``loss`` the forward."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch: dict, generator: torch.Generator) -> dict:
        return self.model.loss(batch, generator)


def loss_fn(model: nn.Module, world: World, device: torch.device):
    """``model.loss``, or, when distributed, the same through DistributedDataParallel (each
    rank's batch norm then normalises over its own share: torch has no SyncBatchNorm on CPU)."""
    if not world.distributed:
        return model.loss
    from torch.nn.parallel import DistributedDataParallel

    ids = [device.index] if device.type == "cuda" else None
    # Every registered method's loss reaches all its trainable parameters; were one left out,
    # DDP would stop at the next step with an error naming it.
    return DistributedDataParallel(_Loss(model), device_ids=ids)


def sum_all(values: list[float], world: World, device: torch.device) -> list[float]:
    """Element-wise sum over ranks (the values themselves in a single process)."""
    if not world.distributed:
        return list(values)
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return t.tolist()
