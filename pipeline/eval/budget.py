"""Rendering to a time budget in equal-spp rounds (DESIGN.md section 8: equal time, all costs).

A method's clock starts before its preprocessing (pilot tracing, training) and stops after its
last round. After the preprocessing, calibration renders (a 1-spp one that compiles, then warm
ones of 4, 16, 64, ... spp) measure the time per sample apart from a render's fixed cost, and
rounds of ``spp_round`` samples per pixel follow with independent seeds while the next round
still fits in the budget, about ``target_rounds`` of them; the round time is re-measured after
every round. At least ``min_rounds`` rounds are always rendered (the unbiasedness test needs a
between-round variance), so a tiny budget can be overrun; the measured time is what is
reported. The calibration renders are the same estimator's samples, their sizes chosen by the
clock alone: they are kept in the image as ``prior`` (not in the between-round statistics),
and so is a last, smaller render in the time a whole round no longer fits in
(``extra["tail_spp"]``).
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
    final: np.ndarray | None = None
    """(H, W, 3) the method's image when it is not the mean of its samples (a denoised one)."""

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
        (fixed weights: unbiased, unlike weights estimated from the images); ``final`` if
        set."""
        if self.final is not None:
            return self.final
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


TAIL_MARGIN = 0.9
"""The last render of a budget is sized to this share of the time left (its cost per sample
is the last round's, which a smaller render does not quite reach)."""


def render_budget(mi: Any, scene: Any, integrator: Any, budget_s: float, seed: int,
                  t_start: float, *, min_rounds: int = 2, target_rounds: int = 8,
                  max_spp: int = 1 << 16, calibration_share: float = 0.03,
                  on_round: Callable[[int, int], None] | None = None) -> BudgetRun:
    """Render rounds until ``budget_s`` seconds after ``t_start`` (a ``time.perf_counter()``)."""
    t_pre = time.perf_counter() - t_start
    # Calibration: the first render also compiles the kernels, so it cannot time a sample.
    # Warm renders of 4, 16, 64, ... spp follow until one takes ``calibration_share`` of the
    # budget left: the difference of the last two is the time per sample without the fixed
    # cost of a render (tens of ms for a Python integrator, which a small render is all of).
    # Their samples are the same estimator's, chosen by the clock alone: kept in the image.
    prior = [(1, render_image(mi, scene, integrator, 1, uint32_seed(seed, "round", 0)))]
    timed: list[tuple[int, float]] = []
    spp = 4
    while True:
        t0 = time.perf_counter()
        prior.append((spp, render_image(mi, scene, integrator, spp,
                                        uint32_seed(seed, "calibration", spp))))
        timed.append((spp, time.perf_counter() - t0))
        left = budget_s - (time.perf_counter() - t_start)
        if timed[-1][1] >= calibration_share * max(left, 0.0) or 4 * spp > max_spp:
            break
        spp *= 4
    if len(timed) >= 2:
        (n0, t0_), (n1, t1_) = timed[-2], timed[-1]
        t_spp = max((t1_ - t0_) / (n1 - n0), t1_ / n1 * 0.05, 1e-9)
        fixed = max(t1_ - n1 * t_spp, 0.0)
    else:
        t_spp, fixed = max(timed[-1][1] / timed[-1][0], 1e-9), 0.0
    remaining = budget_s - (time.perf_counter() - t_start)
    per_round = remaining / max(target_rounds, 1) - fixed
    spp_round = int(np.clip(per_round / t_spp, 1, max_spp))
    rounds: list[np.ndarray] = []
    t_round = fixed + spp_round * t_spp
    k = 1
    while True:
        elapsed = time.perf_counter() - t_start
        enough = len(rounds) >= min_rounds
        if enough and elapsed + t_round > budget_s:
            break
        t0 = time.perf_counter()
        rounds.append(render_image(mi, scene, integrator, spp_round,
                                   uint32_seed(seed, "round", k)))
        t_round = max(time.perf_counter() - t0, 1e-9)
        k += 1
        if on_round is not None:
            on_round(len(rounds), spp_round)
    # The time a whole round no longer fits in: one last, smaller render of the same estimator
    # (its size chosen by the clock alone, kept in the image as the calibration is). Without it
    # a run ends anywhere up to a round short, and two runs of one estimator at equal time
    # differ by up to a round's spp (an eighth of the budget).
    left = budget_s - (time.perf_counter() - t_start)
    s_spp = max((t_round - fixed) / spp_round, t_spp * 0.5, 1e-9)
    tail = int(min(TAIL_MARGIN * (left - fixed) / s_spp, max_spp))
    extra = {}
    if len(rounds) >= min_rounds and tail >= 1:
        prior.append((tail, render_image(mi, scene, integrator, tail,
                                         uint32_seed(seed, "tail"))))
        extra["tail_spp"] = tail
    return BudgetRun(rounds, spp_round, time.perf_counter() - t_start, t_pre, prior=prior,
                     extra=extra)


@dataclass(frozen=True)
class SppBudgets:
    """Time budgets given in path-tracer samples a pixel, measured on one film."""

    spp: list[int]
    """N of each budget, ascending."""
    seconds: list[float]
    """The time of N samples a pixel of the path tracer: N times ``s_per_spp``."""
    s_per_spp: float
    """The path tracer's median seconds per sample a pixel over the timed rounds (warm)."""
    round_spp: int
    round_s: list[float]
    """Each timed round's seconds (``round_spp`` samples a pixel)."""

    def to_json(self) -> dict[str, Any]:
        return {"spp": self.spp, "seconds": self.seconds, "s_per_spp": self.s_per_spp,
                "round_spp": self.round_spp, "round_s": self.round_s}


def spp_budgets(mi: Any, scene: Any, integrator: Any, spps: list[int], seed: int,
                rounds: int = 3, target_rounds: int = 8) -> SppBudgets:
    """The time budgets of ``spps`` path-tracer samples a pixel on ``scene``'s film:
    ``integrator`` (the evaluation's path tracer) renders one untimed round (it compiles),
    then ``rounds`` timed rounds of ``min(spps) // target_rounds`` samples a pixel, the size of
    the rounds ``render_budget`` renders the smallest budget in (a sample costs more in a larger
    render: 63 ms a sample at 64 spp, about 75 at 166, living-room at 256 px); a budget is N
    times their median time per sample. Budgets so made follow the machine's speed, so tables
    of one manifest compare across runs on a shared or another machine."""
    import statistics

    if not spps or any(int(n) < 1 for n in spps):
        raise ValueError(f"budget spp must be positive sample counts, got {spps}")
    k = int(max(1, min(spps) // max(1, int(target_rounds))))
    render_image(mi, scene, integrator, k, uint32_seed(seed, "budget-spp", "warm"))
    times = []
    for r in range(max(1, int(rounds))):
        t0 = time.perf_counter()
        render_image(mi, scene, integrator, k, uint32_seed(seed, "budget-spp", r))
        times.append(time.perf_counter() - t0)
    s_per_spp = statistics.median(times) / k
    ns = sorted(int(n) for n in spps)
    return SppBudgets(ns, [n * s_per_spp for n in ns], s_per_spp, k, times)
