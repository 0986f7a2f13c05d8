"""Module-level functions for the launcher's tests (spawned processes import them by name)."""

from __future__ import annotations

import time

from pipeline.distributed import World


def sleep_long(world: World, seconds: float) -> int:
    time.sleep(seconds)
    return world.rank


if __name__ == "__main__":  # a task process that launches two sleepers and waits
    from pipeline.distributed import launch

    launch(sleep_long, 2, "cpu", 120.0)
