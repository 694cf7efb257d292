"""Data-parallel training with torch.distributed (one process per GPU, or per CPU for tests).

Each rank owns its own environments and collects its own rollouts. The ranks stay in lockstep because
everything that changes the model is made identical on every rank:

* parameters (and normalizer statistics) are broadcast from rank 0 when the runner starts;
* gradients are averaged over ranks (one all-reduce of a flat buffer) before clipping and the step;
* observation-normalizer statistics are merged over ranks once per iteration (Chan's formula);
* the KL used by the adaptive learning rate is averaged over ranks, so every rank picks the same lr.

Only rank 0 writes checkpoints, metrics and TensorBoard files. Launch with torchrun:
``torchrun --nproc_per_node=N train.py ... train.distributed=true``; torchrun sets RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR and MASTER_PORT, which :func:`init_distributed` reads.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from shapeverse_warp.errors import ConfigError


@dataclass
class DistributedContext:
    """This process's place in a torch.distributed job.

    Attributes:
        rank: global rank of this process, 0 .. world_size - 1.
        world_size: number of processes.
        local_rank: rank on this host (selects the GPU).
        backend: "nccl" (CUDA) or "gloo" (CPU).
        device: the torch device this rank computes on.
    """

    rank: int
    world_size: int
    local_rank: int
    backend: str
    device: torch.device

    @property
    def is_main(self) -> bool:
        """True on rank 0, the only rank that writes files."""
        return self.rank == 0

    def all_reduce_sum(self, tensor: torch.Tensor) -> torch.Tensor:
        """Sums ``tensor`` over ranks in place and returns it."""
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
        return tensor

    def all_reduce_mean(self, tensor: torch.Tensor) -> torch.Tensor:
        """Averages ``tensor`` over ranks in place and returns it."""
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
        tensor /= self.world_size
        return tensor

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Copies every parameter and buffer of ``module`` from rank 0 to all ranks."""
        for tensor in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(tensor.data, src=0)

    def all_reduce_gradients(self, parameters: list[torch.nn.Parameter]) -> None:
        """Replaces each parameter's gradient by its mean over ranks (one flat all-reduce)."""
        grads = [p.grad for p in parameters if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        self.all_reduce_mean(flat)
        offset = 0
        for g in grads:
            g.copy_(flat[offset:offset + g.numel()].view_as(g))
            offset += g.numel()

    def all_gather_object(self, obj: Any) -> list[Any]:
        """Gathers one picklable object per rank; returns the list (rank order) on every rank."""
        gathered: list[Any] = [None] * self.world_size
        dist.all_gather_object(gathered, obj)
        return gathered

    def barrier(self) -> None:
        """Waits for every rank."""
        dist.barrier()


def init_distributed(device: str | torch.device = "auto") -> DistributedContext:
    """Joins the torch.distributed job described by torchrun's environment variables.

    Args:
        device: "auto" (CUDA when present, else CPU), "cpu" or "cuda". With CUDA each rank takes
            GPU ``LOCAL_RANK`` and the backend is NCCL; on the CPU the backend is gloo.

    Raises:
        ConfigError: when the torchrun variables (RANK, WORLD_SIZE, LOCAL_RANK) are missing.
    """
    missing = [name for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK") if name not in os.environ]
    if missing:
        raise ConfigError(f"train.distributed: environment variables {missing} are not set; "
                          "launch with torchrun --nproc_per_node=N")
    rank = int(os.environ["RANK"])
    world_size = int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ["LOCAL_RANK"])
    device_type = torch.device(device).type if str(device) != "auto" else (
        "cuda" if torch.cuda.is_available() else "cpu")
    if device_type == "cuda":
        torch_device = torch.device("cuda", local_rank)
        torch.cuda.set_device(torch_device)
        backend = "nccl"
    else:
        torch_device = torch.device("cpu")
        backend = "gloo"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend, init_method="env://", rank=rank, world_size=world_size)
    return DistributedContext(rank, world_size, local_rank, backend, torch_device)


def shutdown_distributed() -> None:
    """Leaves the job (call at the end of the program on every rank).

    Every rank waits at a barrier first, so no rank tears its process group down while another is still
    talking to it: with gloo, a rank that destroys its group early can make a slower peer abort
    ("terminate called without an active exception").
    """
    if dist.is_initialized():
        dist.barrier()
        dist.destroy_process_group()
