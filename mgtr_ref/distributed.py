"""Data-parallel training over several processes (not in the paper; it trains on 8 GPUs).

``torchrun --nproc_per_node=N -m mgtr_ref.cli train ...`` (or ``torchrun ... $(which
mgtr-ref) train ...``) starts N copies of the same ``train``; torchrun tells each its rank
through the environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``...), and
``Group.from_environment`` joins them into one process group: ``gloo`` on the CPU, ``nccl``
on CUDA (each process on the GPU of its ``LOCAL_RANK``). Several machines are the same
command with ``--nnodes`` and ``--rdzv-endpoint``.

The model is wrapped in ``torch.nn.parallel.DistributedDataParallel`` (DDP), which averages
the gradients of all processes during the backward pass. Every global batch of
``epoch_batches`` (``batch_size`` samples, the same order in every process) is cut into N
contiguous shards of sizes differing by at most one, shard ``r`` for rank ``r``. Each rank's
loss is a mean over its own samples, so it is scaled by ``N·n_r / n`` before the backward
pass: DDP's average of the N scaled losses' gradients is then exactly the gradient of the
mean over the whole batch (``local_weight``), whatever the shard sizes. A global batch with
fewer samples than processes (the last one of an epoch, at most) is skipped by all ranks.

Rank 0 alone writes checkpoints, ``metrics.jsonl`` and TensorBoard files; every rank keeps
its own torch random state (seeded ``seed + rank`` after the model is built, so dropout masks
differ between ranks), and the checkpoint holds all of them so that a resume restores each.
Validation is shared out in the same way and scored once, on rank 0, over all ranks'
predictions.

Deviations from the paper: none (the paper's 8 GPUs × batch 10 is this with N = 8).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Group:
    """This process's place among the training processes (one process: rank 0 of 1)."""

    rank: int = 0
    world: int = 1

    @classmethod
    def from_environment(cls, device: str) -> "Group":
        """Join the process group torchrun describes in the environment, if any."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        if not dist.is_available():
            raise ValueError("WORLD_SIZE > 1 but this torch has no torch.distributed")
        cuda = torch.device(device).type == "cuda"
        if cuda:
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        if not dist.is_initialized():
            dist.init_process_group("nccl" if cuda else "gloo")
        return cls(rank=dist.get_rank(), world=dist.get_world_size())

    @property
    def main(self) -> bool:
        """Rank 0: the process that writes files and shows progress."""
        return self.rank == 0

    def shard(self, batch: np.ndarray) -> np.ndarray:
        """This rank's contiguous part of a global batch (sizes differ by at most one)."""
        return np.array_split(batch, self.world)[self.rank]

    def local_weight(self, batch: np.ndarray) -> float:
        """``N·n_r / n``: the factor that turns this rank's mean loss into its share of the
        global mean under DDP's gradient average (module docstring)."""
        return self.world * len(self.shard(batch)) / len(batch)

    def barrier(self) -> None:
        if self.world > 1:
            dist.barrier()

    def sum(self, values: dict[str, float]) -> dict[str, float]:
        """Each key's sum over the ranks (the same keys in every rank)."""
        if self.world == 1:
            return values
        keys = sorted(values)
        total = torch.tensor([values[k] for k in keys], dtype=torch.float64)  # (keys,)
        dist.all_reduce(total)
        return dict(zip(keys, total.tolist(), strict=True))

    def gather(self, obj) -> list:
        """Every rank's ``obj``, in rank order (on every rank)."""
        if self.world == 1:
            return [obj]
        out = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def broadcast(self, obj):
        """Rank 0's ``obj`` on every rank."""
        if self.world == 1:
            return obj
        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]
