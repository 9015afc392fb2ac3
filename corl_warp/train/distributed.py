"""Training in several processes (torchrun): which process this is, its device, its process group.

``torchrun --standalone --nproc-per-node N -m corl_warp.cli train ...`` (or ``corl-warp train --nproc
N``, which launches it) starts N processes; each owns ``num_envs`` worlds on its own device
(``cuda:<LOCAL_RANK>`` on GPUs, the CPU otherwise) and PPO runs as rsl-rl's multi-GPU PPO: the
parameters are broadcast from rank 0 at the start, the gradients are all-reduced (averaged) at every
mini-batch, the adaptive learning rate is rank 0's, so every process holds the same policy after
every update. The process group is NCCL's on GPUs (as rsl-rl's own set-up, which knows NCCL only)
and gloo's on the CPU, made by :class:`~corl_warp.train.runner.PoseRunner`'s multi-GPU configuration. Rank 0 alone prints, logs, checkpoints and exports;
a checkpoint is rank 0's, in the one-process format, so it resumes on any number of processes.

This module imports torch only inside its functions that need it.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

from ..errors import InputError

__all__ = ["Ranks", "ranks_from_env", "rank_device", "rank_seed", "backend_for", "init_process_group",
           "agree_any", "check_nproc", "torchrun_command", "RANK_SEED_STRIDE"]

RANK_SEED_STRIDE = 100_003  # rank r draws from seed + r * this (torch and the env's streams); rank 0 = one process


@dataclass(frozen=True)
class Ranks:
    """This process among torchrun's: ``rank`` (global), ``local_rank`` (on its node), ``world_size``."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the process that prints, logs, checkpoints and exports."""
        return self.rank == 0


def ranks_from_env(environ=None) -> Ranks:
    """The ranks torchrun sets (``RANK``, ``LOCAL_RANK``, ``WORLD_SIZE``; unset: one process)."""
    environ = os.environ if environ is None else environ
    values = {}
    for name, default in (("RANK", 0), ("LOCAL_RANK", 0), ("WORLD_SIZE", 1)):
        text = environ.get(name)
        try:
            values[name] = default if text in (None, "") else int(text)
        except ValueError:
            raise InputError(f"environment variable {name}={text!r}: expected a whole number "
                             f"(torchrun sets it)") from None
    r = Ranks(values["RANK"], values["LOCAL_RANK"], values["WORLD_SIZE"])
    if r.world_size < 1 or not (0 <= r.rank < r.world_size) or not (0 <= r.local_rank < r.world_size):
        raise InputError(f"RANK={r.rank}, LOCAL_RANK={r.local_rank}, WORLD_SIZE={r.world_size}: need "
                         f"0 <= RANK, LOCAL_RANK < WORLD_SIZE")
    return r


def rank_device(device: str | None, ranks: Ranks, cuda_available: bool | None = None) -> str:
    """The device of this process: "cpu", or on GPUs ``cuda:<local_rank>`` (``device`` None or "cuda";
    None means CUDA when available). One process: :func:`~corl_warp.train.runner.resolve_device`'s.
    InputError for a pinned ``cuda:<k>`` other than the local rank's."""
    from .runner import resolve_device

    if not ranks.distributed:
        return resolve_device(device)
    if cuda_available is None:
        cuda_available = resolve_device(None).startswith("cuda")
    if device == "cpu" or (device is None and not cuda_available):
        return "cpu"
    mine = f"cuda:{ranks.local_rank}"
    if device not in (None, "cuda", mine):
        raise InputError(f"device '{device}' in process {ranks.rank} of {ranks.world_size}: each process uses "
                         f"cuda:<LOCAL_RANK> ({mine} here); pass --device cuda (or cpu)")
    resolved = resolve_device(mine)
    import torch

    if ranks.local_rank >= torch.cuda.device_count():
        raise InputError(f"process {ranks.rank} needs {mine}, but only {torch.cuda.device_count()} GPU(s) are "
                         f"visible: start at most that many processes per node")
    return resolved


def rank_seed(seed: int, ranks: Ranks) -> int:
    """The seed of this process's torch generator and env streams (rank 0: ``seed`` itself)."""
    return int(seed) + RANK_SEED_STRIDE * ranks.rank


def backend_for(device: str) -> str:
    """The process group's backend for a device: NCCL on CUDA, gloo on the CPU."""
    return "nccl" if str(device).startswith("cuda") else "gloo"


def init_process_group(device: str, ranks: Ranks) -> bool:
    """The default process group of torchrun's environment with :func:`backend_for` ``device``; nothing
    when one exists (its backend must suit the device). Returns True when it made one."""
    import torch.distributed as dist

    if not dist.is_available():
        raise InputError("this torch has no torch.distributed: several processes need it")
    if dist.is_initialized():
        backend = str(dist.get_backend())
        if backend_for(device) not in backend:
            raise InputError(f"a {backend} process group exists, but device {device} needs {backend_for(device)}")
        return False
    dist.init_process_group(backend=backend_for(device), rank=ranks.rank, world_size=ranks.world_size)
    return True


def agree_any(flag: bool, device: str) -> bool:
    """True in every process when ``flag`` is True in any (one collective; every process must call it)."""
    import torch
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()):
        return bool(flag)
    t = torch.tensor([1 if flag else 0], dtype=torch.int32, device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def check_nproc(nproc: int, device: str, n_gpus: int) -> None:
    """``--nproc`` against the machine: at most one process per visible GPU on CUDA (any count on the CPU)."""
    if nproc < 1:
        raise InputError(f"--nproc must be >= 1, got {nproc}")
    if str(device).startswith("cuda") and nproc > n_gpus:
        raise InputError(f"--nproc {nproc}: only {n_gpus} GPU(s) are visible (one process per GPU); "
                         f"use --nproc {max(n_gpus, 1)}, or --device cpu for processes on the CPU (gloo)")


def torchrun_command(nproc: int, argv: list[str]) -> list[str]:
    """The command that runs ``python -m corl_warp.cli <argv>`` in ``nproc`` processes of this node
    (torch.distributed.run, standalone: a free port of its own, so runs side by side do not clash)."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1",
            "--nproc-per-node", str(int(nproc)), "-m", "corl_warp.cli", *argv]
