"""The comparison over repeats: the paired bootstrap interval of the ratio of mean rMSEs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.eval.comparison import compare_to_baseline, ratio_of_means_interval, repeats_for


def test_ratio_and_verdicts():
    base = [1.0, 1.2, 0.9, 1.1, 1.0]
    c = compare_to_baseline([0.5 * x for x in base], base)
    assert c["ratio_of_means"] == pytest.approx(0.5)
    assert c["interval"][0] == pytest.approx(0.5) and c["interval"][1] == pytest.approx(0.5)
    assert c["verdict"] == "better"
    assert compare_to_baseline([2 * x for x in base], base)["verdict"] == "worse"
    noisy = compare_to_baseline([0.5, 1.6, 0.9, 1.4, 0.8], base)
    assert noisy["verdict"] == "not resolved"
    assert noisy["rmse_median"] == pytest.approx(0.9)
    assert noisy["rmse_mean"] == pytest.approx(1.04)
    one = compare_to_baseline([1.0], [2.0])
    assert one["verdict"] == "one repeat" and math.isnan(one["interval"][0])


def test_the_bootstrap_is_paired():
    """A method that is 0.8x pt in every repeat, under a load that swings pt 3x between repeats,
    is resolved: pairing removes the shared swing (an unpaired interval would not)."""
    rng = np.random.default_rng(1)
    base = rng.lognormal(0.0, 0.6, size=6)
    ratio, lo, hi = ratio_of_means_interval(0.8 * base * rng.uniform(0.97, 1.03, 6), base)
    assert 0.75 < lo <= ratio <= hi < 0.85


def test_interval_coverage_on_heavy_tailed_repeats():
    """Over many synthetic experiments with heavy-tailed (lognormal) paired rMSEs of known
    ratio of means, the 90 % interval covers the true ratio at close to its level: at 5 repeats
    a percentile bootstrap undercovers somewhat, at 20 it is near 90 %."""
    rng = np.random.default_rng(7)
    true_ratio = 0.8
    for n, least in ((5, 0.70), (20, 0.82)):
        hits = 0
        trials = 400
        for t in range(trials):
            shared = rng.lognormal(0.0, 0.5, n)  # the load and the scene's own swing
            base = shared * rng.lognormal(-0.18, 0.6, n)  # mean 1 per factor of exp(-s^2/2)
            x = true_ratio * shared * rng.lognormal(-0.18, 0.6, n)
            _, lo, hi = ratio_of_means_interval(x, base, resamples=800, seed=t)
            hits += lo <= true_ratio <= hi
        assert hits / trials >= least, (n, hits / trials)
        assert hits / trials <= 0.97, (n, hits / trials)


def test_repeats_for_scales_with_the_square_of_the_width():
    # Half-width |log 0.85| at n repeats: already enough.
    w = abs(math.log(0.85))
    assert repeats_for(math.exp(-w), math.exp(w), 5) == 5
    # Twice as wide: four times the repeats.
    assert repeats_for(math.exp(-2 * w), math.exp(2 * w), 5) == 20
    assert repeats_for(float("nan"), 1.0, 5) is None
