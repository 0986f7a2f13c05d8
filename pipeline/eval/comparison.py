"""Comparing methods over repeated runs (DESIGN.md section 8, "compare methods over repeats").

rMSE at equal time is a heavy-tailed random variable: one run of a sunlit interior can be 2x
another at the same spp. A method is therefore judged by its **mean** rMSE over independent
repeats (a user's expected error), given with the median, and by the ratio of its mean to the
baseline's with a **paired bootstrap** interval: repeat ``r`` of every method ran in turn with
repeat ``r`` of the baseline (the same machine load), so the bootstrap resamples repeat indices
and takes the same indices for both.

A difference is **resolved** when the interval excludes 1. ``repeats_for`` says how many repeats
the same spread would need to resolve a given relative difference: the interval's half-width in
log-ratio shrinks like 1 / sqrt(n), so a ratio of ``1 - d`` (e.g. 0.85) is resolved when the
half-width is below ``|log(1 - d)|``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

LEVEL = 0.90
"""Coverage of the bootstrap interval of the ratio of means."""
BOOTSTRAP = 4000
"""Bootstrap resamples (of the paired repeats)."""
RESOLVE = 0.15
"""The relative difference that ``repeats_for`` sizes the protocol for."""


def ratio_of_means_interval(x: Sequence[float], base: Sequence[float], *, level: float = LEVEL,
                            resamples: int = BOOTSTRAP, seed: int = 0
                            ) -> tuple[float, float, float]:
    """(mean(x) / mean(base), lower, upper): the ratio and its paired percentile-bootstrap
    interval. ``x[i]`` and ``base[i]`` are repeat ``i`` of the two methods. With one repeat the
    interval is (nan, nan); a non-finite or non-positive baseline mean gives nan throughout."""
    x = np.asarray(x, np.float64)
    b = np.asarray(base, np.float64)
    if x.shape != b.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(f"paired repeats expected, got {x.shape} and {b.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(b))) or b.mean() <= 0:
        return math.nan, math.nan, math.nan
    ratio = float(x.mean() / b.mean())
    if x.size < 2:
        return ratio, math.nan, math.nan
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    den = b[idx].mean(axis=1)
    ok = den > 0
    r = x[idx].mean(axis=1)[ok] / den[ok]
    tail = (1.0 - level) / 2.0
    lo, hi = np.quantile(r, [tail, 1.0 - tail])
    return ratio, float(lo), float(hi)


def repeats_for(lo: float, hi: float, n: int, difference: float = RESOLVE) -> int | None:
    """Repeats needed for an interval as wide (in log ratio, per 1 / sqrt(n)) as (lo, hi) at
    ``n`` repeats to resolve a ratio of ``1 - difference``; None if the interval is undefined."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= 0 or hi <= 0 or n < 2:
        return None
    half = 0.5 * (math.log(hi) - math.log(lo))
    target = abs(math.log(1.0 - difference))
    return max(2, math.ceil(n * (half / target) ** 2 - 1e-9))


def compare_to_baseline(rmse: Sequence[float], base: Sequence[float], *, seed: int = 0,
                        level: float = LEVEL,
                        trimmed: tuple[Sequence[float], Sequence[float]] | None = None
                        ) -> dict[str, Any]:
    """Every statistic of one method against the baseline at one budget, JSON-ready:
    mean, median, ratio of means with its interval, whether it is resolved and which way, and
    the repeats a 15 % difference would need at this spread. ``trimmed`` (the method's and the
    baseline's trimmed rMSEs, paired likewise) adds the same ratio for the trimmed rMSE, which
    rare huge samples sway less (a steadier comparison, but not a user's expected error)."""
    x = np.asarray(rmse, np.float64)
    ratio, lo, hi = ratio_of_means_interval(x, base, level=level, seed=seed)
    extra = {}
    if trimmed is not None:
        rt, lt, ht = ratio_of_means_interval(trimmed[0], trimmed[1], level=level, seed=seed)
        extra = {"trimmed_ratio_of_means": rt, "trimmed_interval": [lt, ht]}
    if math.isfinite(lo) and hi < 1.0:
        verdict = "better"
    elif math.isfinite(lo) and lo > 1.0:
        verdict = "worse"
    elif math.isfinite(lo):
        verdict = "not resolved"
    else:
        verdict = "one repeat"
    return {"repeats": int(x.size), "rmse_mean": float(x.mean()),
            "rmse_median": float(np.median(x)), "ratio_of_means": ratio,
            "interval": [lo, hi], "level": level, "verdict": verdict,
            "repeats_for_15pct": repeats_for(lo, hi, int(x.size)), **extra}


def summarize(rmse: Sequence[float]) -> dict[str, Any]:
    """Mean and median of one method's repeats (the baseline's own row)."""
    x = np.asarray(rmse, np.float64)
    return {"repeats": int(x.size), "rmse_mean": float(x.mean()),
            "rmse_median": float(np.median(x))}
