"""A training process's place in a data-parallel run, and losses that stay exact across it.

Every process builds the same global batch (the batch is a function of the step and the seed)
and computes the rows of its ``shard``; DDP averages the gradients. A loss that is a mean over
the batch (masked pixels, valid entries) must then divide by the *global* count, not its shard's,
or shards with fewer valid pixels would weigh more: inside ``sharded(world)``, ``global_sum``
sums a statistic over every process (no gradient flows through it), and outside it, or in a
single process, it is the identity. Each process's loss is then its share of the global loss;
``World.backward`` scales it by the world size, undoing DDP's averaging, so the gradient is the
single-process gradient of the same global batch, up to the order of float sums.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class World:
    """Rank and size of a data-parallel run (``SINGLE``: one process)."""

    rank: int = 0
    size: int = 1
    device: str = "cpu"
    """This process's torch device ("cpu" or "cuda:<rank's GPU>")."""

    @property
    def main(self) -> bool:
        """The process that logs, checkpoints and returns the result."""
        return self.rank == 0

    def shard(self, n: int) -> slice:
        """This process's rows of a global batch of ``n`` (contiguous, sizes differing by at
        most one, as ``numpy.array_split``)."""
        q, r = divmod(n, self.size)
        start = self.rank * q + min(self.rank, r)
        return slice(start, start + q + (self.rank < r))

    def backward(self, loss: torch.Tensor) -> None:
        """``loss.backward()`` for this process's shard: DDP averages gradients over the
        processes, and each shard's loss is already its share of the global sum, so it is
        scaled by the world size first (in a single process, nothing is scaled)."""
        (loss * self.size if self.size > 1 else loss).backward()

    def wrap(self, net: torch.nn.Module) -> torch.nn.Module:
        """``net`` under DistributedDataParallel (gradients averaged in backward); ``net``
        itself in a single process."""
        if self.size == 1:
            return net
        from torch.nn.parallel import DistributedDataParallel

        ids = [torch.device(self.device).index] if self.device.startswith("cuda") else None
        return DistributedDataParallel(net, device_ids=ids)

    def total(self, value: float) -> float:
        """``value`` summed over every process (a shard's loss -> the global loss)."""
        if self.size == 1:
            return value
        t = torch.tensor([value], dtype=torch.float64, device=self.device)
        torch.distributed.all_reduce(t)
        return float(t.item())


SINGLE = World()

_CURRENT: ContextVar[World] = ContextVar("sharded_world", default=SINGLE)


@contextlib.contextmanager
def sharded(world: World) -> Iterator[None]:
    """Within: the loss being computed is over ``world``'s shard of a global batch."""
    token = _CURRENT.set(world)
    try:
        yield
    finally:
        _CURRENT.reset(token)


def global_sum(t: torch.Tensor) -> torch.Tensor:
    """``t`` summed over the processes of the current ``sharded`` world, detached (a count or a
    batch statistic, not a quantity to differentiate); ``t`` itself otherwise."""
    world = _CURRENT.get()
    if world.size == 1:
        return t
    out = t.detach().clone()
    torch.distributed.all_reduce(out)
    return out
