"""Data-parallel training (torch.distributed): the world a training process is part of, the
sums its loss takes over every process's shard, and the launcher of a task's processes."""

from pipeline.distributed.launch import launch
from pipeline.distributed.world import SINGLE, World, global_sum, sharded

__all__ = ["SINGLE", "World", "global_sum", "launch", "sharded"]
