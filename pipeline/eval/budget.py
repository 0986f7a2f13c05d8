"""Rendering to a time budget in equal-spp rounds (DESIGN.md section 8: equal time, all costs).

A method's clock starts before its preprocessing (pilot tracing, training) and stops after its
last round. After the preprocessing, rounds of ``spp_round`` samples per pixel are rendered with
independent seeds while the next round still fits in the budget; the first (1 spp) round
calibrates ``spp_round`` so that about ``target_rounds`` rounds fill what is left, and the round
time is re-estimated after every round. At least ``min_rounds`` rounds are always rendered (the
unbiasedness test needs a between-round variance), so a tiny budget can be overrun; the measured
time is what is reported. The calibration round is an ordinary 1-spp round only when
``spp_round`` is 1; otherwise its samples are discarded (its time is counted), as are those of
a second, warm calibration render (the first one also compiles the kernels).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.seeds import uint32_seed


@dataclass
class BudgetRun:
    """The rounds one method rendered for one budget."""

    rounds: list[np.ndarray]
    """Each (H, W, 3) float32, ``spp_round`` samples per pixel."""
    spp_round: int
    time_s: float
    """Everything the method spent, preprocessing included."""
    preprocess_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)
    prior: list[tuple[int, np.ndarray]] = field(default_factory=list)
    """(spp, image) rendered before the rounds by the same unbiased estimator (an online
    method's training passes): part of the image, not of the between-round statistics."""

    @property
    def spp(self) -> int:
        return self.spp_round * len(self.rounds) + sum(n for n, _ in self.prior)

    @property
    def mean(self) -> np.ndarray:
        """The mean of the rounds (what the unbiasedness test sees)."""
        return np.mean(np.stack(self.rounds), axis=0, dtype=np.float64).astype(np.float32)

    @property
    def image(self) -> np.ndarray:
        """The method's image: every sample it rendered, rounds and prior, weighted by spp
        (fixed weights: unbiased, unlike weights estimated from the images)."""
        return spp_weighted_mean([(self.spp_round, r) for r in self.rounds]
                                 + self.prior).astype(np.float32)


def spp_weighted_mean(images: list[tuple[int, np.ndarray]]) -> np.ndarray:
    """float64 mean of (spp, image) pairs weighted by their spp: the image of all their samples."""
    total = sum(n * img.astype(np.float64) for n, img in images)
    return total / sum(n for n, _ in images)


def render_image(mi: Any, scene: Any, integrator: Any, spp: int, seed: int) -> np.ndarray:
    """One ``mi.render`` to numpy (H, W, 3) float32, synchronized (the clock stops after it)."""
    import drjit as dr

    img = mi.render(scene, integrator=integrator, spp=int(spp), seed=int(seed))
    out = np.array(img, dtype=np.float32)[..., :3]
    dr.sync_thread()
    return out


def render_budget(mi: Any, scene: Any, integrator: Any, budget_s: float, seed: int,
                  t_start: float, *, min_rounds: int = 2, target_rounds: int = 8,
                  max_spp: int = 1 << 16,
                  on_round: Callable[[int, int], None] | None = None) -> BudgetRun:
    """Render rounds until ``budget_s`` seconds after ``t_start`` (a ``time.perf_counter()``)."""
    t_pre = time.perf_counter() - t_start
    # Calibration: the first render also compiles the kernels, so it cannot time a sample;
    # the second (warm, 4 spp) does. Both are counted; their samples are not kept (unless the
    # rounds are 1 spp), so every kept round has the same spp.
    first = render_image(mi, scene, integrator, 1, uint32_seed(seed, "round", 0))
    t0 = time.perf_counter()
    render_image(mi, scene, integrator, 4, uint32_seed(seed, "calibration"))
    t_spp = max((time.perf_counter() - t0) / 4, 1e-6)
    remaining = budget_s - (time.perf_counter() - t_start)
    spp_round = int(np.clip(remaining / max(target_rounds, 1) / t_spp, 1, max_spp))
    rounds = [first] if spp_round == 1 else []
    k = 1
    while True:
        elapsed = time.perf_counter() - t_start
        enough = len(rounds) >= min_rounds
        if enough and elapsed + spp_round * t_spp > budget_s:
            break
        t0 = time.perf_counter()
        rounds.append(render_image(mi, scene, integrator, spp_round,
                                   uint32_seed(seed, "round", k)))
        t_spp = max((time.perf_counter() - t0) / spp_round, 1e-9)
        k += 1
        if on_round is not None:
            on_round(len(rounds), spp_round)
    return BudgetRun(rounds, spp_round, time.perf_counter() - t_start, t_pre)
