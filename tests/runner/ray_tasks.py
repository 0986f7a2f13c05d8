"""Module-level task functions for the Ray executor's tests (Ray workers import them by name)."""

from __future__ import annotations

import os


def square(x: int) -> int:
    return x * x


def die(x: int) -> int:
    """Ends its worker process as a crash would, every time."""
    os._exit(3)


def sleep_then_count(item: tuple[str, float]) -> tuple[int, int]:
    """Marks itself running in folder ``item[0]`` for ``item[1]`` s (plus a little); returns how
    many tasks were marked running when it started, and when it ended (ns)."""
    import time
    from pathlib import Path

    folder, seconds = item
    me = Path(folder) / f"{os.getpid()}-{time.time_ns()}"
    me.touch()
    running = len(os.listdir(folder))
    time.sleep(seconds + 0.3)
    me.unlink()
    return running, time.time_ns()
