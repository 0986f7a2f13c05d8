"""Timing for benchmarks on a shared, noisy machine: warm up both sides, then alternate."""

from __future__ import annotations

from collections.abc import Callable


def alternate(ours: Callable[[int], float], theirs: Callable[[int], float],
              repeats: int) -> tuple[list[float], list[float]]:
    """Run each once untimed (kernel compilation), then ``repeats`` alternating timed rounds,
    so drift on the machine hits both. Each callable takes a round index and returns seconds."""
    ours(10_000)
    theirs(10_000)
    a, b = [], []
    for k in range(repeats):
        a.append(ours(k))
        b.append(theirs(k))
    return a, b
