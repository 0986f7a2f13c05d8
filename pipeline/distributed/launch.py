"""Running a training function in N data-parallel processes on this machine.

``launch(fn, n, device, *args, **kwargs)`` spawns ``n`` processes (gloo on the CPU, NCCL on CUDA
with one GPU each), which meet through a file in a fresh temporary folder (no port to collide
with another run's), calls ``fn(world, *args, **kwargs)`` in each and returns what rank 0
returned. With ``n = 1`` it calls ``fn`` here, in this process. ``fn`` and its arguments must be
picklable (module-level functions, plain data); rank 0's result comes back through
``torch.save``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from pipeline.distributed.world import SINGLE, World

RESULT = "result.pt"
PR_SET_PDEATHSIG = 1


def _device_of(rank: int, device: str) -> str:
    if not device.startswith("cuda"):
        return "cpu"
    return f"cuda:{rank % max(1, torch.cuda.device_count())}"


def _die_with_parent(parent: int) -> None:
    """Linux: this process gets SIGKILL when the task's process ``parent`` dies (killed,
    crashed), so no orphan goes on training, and checkpointing, beside the task's rerun. A
    parent that died before this ran (while this process imported torch) ends it here."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:
        os._exit(1)


def _entry(rank: int, fn: Callable[..., Any], size: int, device: str, folder: str,
           threads: int, parent: int, args: tuple[Any, ...], kwargs: dict[str, Any]
           ) -> None:
    import torch.distributed as dist

    _die_with_parent(parent)
    torch.set_num_threads(threads)
    dev = _device_of(rank, device)
    if dev.startswith("cuda"):
        torch.cuda.set_device(dev)
    dist.init_process_group("nccl" if dev.startswith("cuda") else "gloo",
                            init_method=f"file://{folder}/rendezvous", rank=rank,
                            world_size=size)
    try:
        result = fn(World(rank, size, dev), *args, **kwargs)
        if rank == 0:
            torch.save(result, os.path.join(folder, RESULT))
        dist.barrier()
    finally:
        dist.destroy_process_group()


def launch(fn: Callable[..., Any], processes: int, device: str, /, *args: Any,
           threads: int | None = None, **kwargs: Any) -> Any:
    """``fn(world, *args, **kwargs)`` in ``processes`` data-parallel processes; rank 0's
    result. ``threads``: the task's torch threads, shared among its processes (each gets
    ``threads // processes``, at least 1; None counts as 1)."""
    if processes <= 1:
        return fn(SINGLE if device == "cpu" else World(0, 1, device), *args, **kwargs)
    if device.startswith("cuda") and torch.cuda.device_count() < 1:
        raise RuntimeError("data-parallel training on cuda: torch sees no CUDA device")
    with tempfile.TemporaryDirectory(prefix="ddp-") as folder:
        each = max(1, (threads or 1) // processes)
        torch.multiprocessing.spawn(_entry, args=(fn, processes, device, folder, each,
                                                      os.getpid(), args, kwargs),
                                    nprocs=processes, join=True)
        return torch.load(Path(folder) / RESULT, weights_only=False)
