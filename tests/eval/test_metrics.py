"""rMSE, trimmed rMSE, round statistics and the unbiasedness test (DESIGN.md section 8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.eval.metrics import (
    Rounds,
    json_float,
    nonfinite_pixels,
    relative_error_image,
    rmse,
    rmse_estimate,
    rmse_trimmed,
    trimmed_count,
    unbiasedness_test,
)


def test_identical_images_have_zero_error():
    x = np.random.default_rng(0).uniform(0, 5, size=(7, 9, 3))
    assert rmse(x, x) == 0.0
    assert rmse_trimmed(x, x) == 0.0
    assert np.all(relative_error_image(x, x) == 0.0)


def test_hand_computed_2x2():
    ref = np.array([[0.0, 1.0], [0.1, 3.0]])
    x = np.array([[0.1, 1.0], [0.2, 2.0]])
    # (0.01 / 0.01, 0, 0.01 / 0.02, 1 / 9.01)
    terms = np.array([[1.0, 0.0], [0.5, 1.0 / 9.01]])
    assert rmse(x, ref) == pytest.approx((1.0 + 0.5 + 1.0 / 9.01) / 4, rel=1e-12)
    np.testing.assert_allclose(relative_error_image(x, ref), terms, rtol=1e-12)
    # As RGB with the same values in every channel but one channel exact: per-pixel mean of 3.
    rgb_ref = np.repeat(ref[..., None], 3, axis=2)
    rgb_x = np.repeat(x[..., None], 3, axis=2)
    rgb_x[..., 2] = rgb_ref[..., 2]
    np.testing.assert_allclose(relative_error_image(rgb_x, rgb_ref), terms * 2 / 3, rtol=1e-12)
    assert rmse(rgb_x, rgb_ref) == pytest.approx(terms.mean() * 2 / 3, rel=1e-12)


def test_black_reference_is_finite():
    x = np.random.default_rng(1).uniform(0, 1, size=(4, 5, 3))
    ref = np.zeros_like(x)
    assert rmse(x, ref) == pytest.approx(np.mean(x**2 / 0.01))
    assert math.isfinite(rmse_trimmed(x, ref))
    assert rmse(ref, ref) == 0.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_pixel_gives_inf(bad):
    ref = np.ones((40, 40, 3))
    x = ref.copy()
    x[3, 4, 1] = bad
    assert rmse(x, ref) == math.inf
    # 1600 pixels: one is trimmed, but a non-finite value must not vanish by trimming.
    assert trimmed_count(1600) == 1
    assert rmse_trimmed(x, ref) == math.inf
    err = relative_error_image(x, ref)
    assert err[3, 4] == math.inf and np.count_nonzero(err) == 1
    assert nonfinite_pixels(x) == 1


def test_nonfinite_reference_is_refused():
    ref = np.ones((2, 2, 3))
    ref[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="reference"):
        rmse(np.ones((2, 2, 3)), ref)
    with pytest.raises(ValueError, match="shape"):
        rmse(np.ones((2, 3, 3)), np.ones((2, 2, 3)))


def test_trimming_drops_exactly_the_top_pixels():
    ref = np.ones((100, 100, 3))  # 10000 pixels: floor(0.001 * 10000) = 10 are discarded
    x = ref.copy()
    top = [(i, 7 * i + 3) for i in range(10)]
    for i, (r, c) in enumerate(top):
        x[r, c, :] = 11.0 + i  # per-pixel error >= 100 / 1.01
    x[50, 50, 0] = 1.5  # the largest error that remains: 0.25 / 1.01 / 3 (one channel of three)
    x[60, 60, :] = 1.1  # a smaller one
    kept = 0.25 / 1.01 / 3 + 0.01 / 1.01
    assert rmse_trimmed(x, ref) == pytest.approx(kept / 9990, rel=1e-12)
    assert rmse(x, ref) > 100 * 10 / 10000
    # One more large pixel than is trimmed: it stays in.
    x[99, 99, :] = 5.0
    assert rmse_trimmed(x, ref) == pytest.approx((kept + 16 / 1.01) / 9990, rel=1e-12)
    # Fewer than 1000 pixels: nothing is discarded.
    small = np.ones((30, 33, 3))
    noisy = small + np.random.default_rng(2).normal(0, 0.1, size=small.shape)
    assert trimmed_count(990) == 0
    assert rmse_trimmed(noisy, small) == rmse(noisy, small)
    # Exact multiples are not lost to rounding: 0.001 * 3000 = 3.0000000000000004.
    assert trimmed_count(3000) == 3 and trimmed_count(2999) == 2
    with pytest.raises(ValueError, match="fraction"):
        rmse_trimmed(noisy, small, fraction=1.0)


def test_rounds_mean_variance_and_incremental():
    rng = np.random.default_rng(3)
    images = rng.uniform(0, 1, size=(5, 6, 7, 3)).astype(np.float32)
    whole = Rounds(images)
    incr = Rounds()
    for image in images:
        incr.add(image)
    assert whole.count == incr.count == len(whole) == 5 and whole.shape == (6, 7, 3)
    np.testing.assert_array_equal(whole.mean, incr.mean)
    assert whole.mean.dtype == np.float64
    np.testing.assert_allclose(whole.mean, images.astype(np.float64).mean(axis=0))
    np.testing.assert_allclose(whole.var_of_mean, images.astype(np.float64).var(0, ddof=1) / 5)
    with pytest.raises(ValueError, match="shape"):
        incr.add(np.zeros((6, 8, 3)))


def test_block_stats_constant_images():
    rounds = Rounds(np.full((3, 10, 13, 3), 2.0))
    mean, se = rounds.block_stats(4)
    assert mean.shape == se.shape == (3, 4, 3)  # partial edge blocks included
    np.testing.assert_allclose(mean, 2.0)
    assert np.all(se == 0.0)
    lum_mean, lum_se = rounds.block_stats(4, luminance=True)
    assert lum_mean.shape == (3, 4)
    np.testing.assert_allclose(lum_mean, 2.0)
    np.testing.assert_allclose(lum_se, 0.0, atol=1e-15)


def test_block_stats_match_a_direct_computation():
    rng = np.random.default_rng(4)
    images = rng.uniform(0, 1, size=(4, 10, 13, 3))
    mean, se = Rounds(images).block_stats(4)
    for by in range(3):
        for bx in range(4):
            part = images[:, 4 * by:4 * by + 4, 4 * bx:4 * bx + 4].mean(axis=(1, 2))  # (K, 3)
            np.testing.assert_allclose(mean[by, bx], part.mean(axis=0), rtol=1e-12)
            np.testing.assert_allclose(se[by, bx], part.std(axis=0, ddof=1) / 2, rtol=1e-12)


def test_fewer_than_two_rounds_is_refused():
    one = Rounds(np.ones((1, 4, 4, 3)))
    np.testing.assert_array_equal(one.mean, 1.0)
    with pytest.raises(ValueError, match="at least 2 rounds"):
        one.block_stats(2)
    with pytest.raises(ValueError, match="at least 2 rounds"):
        rmse_estimate(one)
    with pytest.raises(ValueError, match="at least 2 rounds"):
        unbiasedness_test(one, Rounds(np.ones((3, 4, 4, 3))))


def test_rmse_estimate_known_value():
    a = np.zeros((2, 2, 3))
    b = np.full((2, 2, 3), 0.2)
    # mean 0.1, var_of_mean = (0.2^2 / 2) / 2 = 0.01, denominator 0.01 + 0.01
    assert rmse_estimate(Rounds(np.stack([a, b]))) == pytest.approx(0.5)


def _rejections(rng, pairs, k, size, shape, bias):
    """Rejections among ``pairs`` tests of gamma-noise rounds around one mean image."""
    base = rng.uniform(0.2, 1.0, size=(size, size, 3))
    rejected = 0
    for _ in range(pairs):
        method = rng.gamma(shape, 1.0 / shape, size=(k, size, size, 3)) * base * (1.0 + bias)
        reference = rng.gamma(shape, 1.0 / shape, size=(k, size, size, 3)) * base
        result = unbiasedness_test(Rounds(method), Rounds(reference), block=8, alpha=0.05)
        rejected += not result["passed"]
    return rejected


def test_unbiasedness_false_alarm_rate():
    # Exponential noise (the heaviest gamma), K = 8 rounds: about 10 of 200 expected rejections;
    # P(binomial(200, 0.05) > 25) < 1e-4.
    assert _rejections(np.random.default_rng(5), 200, 8, 32, 1.0, 0.0) <= 25


def test_unbiasedness_detects_a_small_bias():
    # 3 % bias, per-round per-pixel noise of 25 % (gamma shape 16), K = 16 rounds of 32 x 32.
    assert _rejections(np.random.default_rng(6), 200, 16, 32, 16.0, 0.03) >= 190


def test_the_reference_floor_catches_a_missed_heavy_tail():
    """A method whose rounds all missed a rare, huge sample (expected 0.3 of them per block)
    sits below the truth with a tiny standard error of its own: the plain test rejects it, the
    floor (the reference's variance per sample; the reference, with 32x the samples, has seen
    the tail) does not. A bias of many of the floor's standard errors is still rejected."""
    rng = np.random.default_rng(11)
    h = w = 16
    k_r, k_m, spp_r, spp_m = 16, 8, 4096, 256
    q, big = 1e-5, 5e4  # per sample: 1, or 1 + big with probability q (q big = 0.5 of the mean)
    truth = 1.0 + q * big

    def rounds(k, spp, hit, scale=1.0):
        n = rng.binomial(spp, q if hit else 0.0, size=(k, h, w, 1))
        noise = rng.normal(0, 0.05 / np.sqrt(spp), size=(k, h, w, 1))
        return np.repeat(scale * (1.0 + noise) + n * big / spp, 3, axis=3)

    ref = Rounds(rounds(k_r, spp_r, True))
    spp = (k_m * spp_m, k_r * spp_r)
    missed = Rounds(rounds(k_m, spp_m, False))
    assert missed.mean.mean() < truth - 0.4
    plain = unbiasedness_test(missed, ref, block=4)
    floored = unbiasedness_test(missed, ref, block=4, spp=spp)
    assert not plain["passed"] and floored["passed"] and floored["reference_floor"]
    biased = Rounds(rounds(k_m, spp_m, False, scale=6.0))  # 4x the truth
    assert not unbiasedness_test(biased, ref, block=4, spp=spp)["passed"]


def test_unbiasedness_result_format_and_edge_cases():
    rng = np.random.default_rng(7)
    image, other = rng.uniform(0, 1, size=(2, 4, 20, 20, 3))  # two unbiased estimates
    image[:, :8, :8] = other[:, :8, :8] = 0.0  # one black block in every round of both: skipped
    result = unbiasedness_test(Rounds(image), Rounds(other), block=8, alpha=0.01)
    assert set(result) == {"test", "block", "channels", "reference_floor", "blocks", "skipped",
                           "nonfinite", "rounds", "min_p", "max_abs_t", "level",
                           "false_alarm_rate", "passed"}
    assert result["channels"] == "rgb" and result["reference_floor"] is False
    lum = unbiasedness_test(Rounds(image), Rounds(other), block=8, luminance=True)
    assert lum["channels"] == "luminance" and lum["blocks"] == 9 - 1  # one test a block
    assert result["test"] == "welch-t over pixel blocks"
    assert result["skipped"] == 3 and result["blocks"] == 9 * 3 - 3
    assert result["rounds"] == [4, 4] and result["passed"] and 0.0 < result["min_p"] < 1.0
    assert 0.0 < result["max_abs_t"] < np.inf
    assert result["level"] == pytest.approx(1 - 0.99 ** (1 / 24))
    assert result["false_alarm_rate"] == 0.01
    json.dumps(result, allow_nan=False)
    # Zero standard error but different means: a failure with p = 0.
    const = Rounds(np.ones((3, 8, 8, 3)))
    shifted = Rounds(np.full((3, 8, 8, 3), 1.01))
    failed = unbiasedness_test(const, shifted)
    assert not failed["passed"] and failed["min_p"] == 0.0 and failed["max_abs_t"] == "inf"
    json.dumps(failed, allow_nan=False)
    # A NaN in the method fails (and is counted), rather than vanishing.
    nan = image.copy()
    nan[1, 15, 15, 0] = np.nan
    bad = unbiasedness_test(Rounds(nan), Rounds(image))
    assert not bad["passed"] and bad["nonfinite"] == 1
    with pytest.raises(ValueError, match="shape"):
        unbiasedness_test(Rounds(image), Rounds(image[:, :10]))


def test_json_float():
    assert json_float(1.5) == 1.5 and json_float(np.float32(2.0)) == 2.0
    assert [json_float(v) for v in (math.inf, -math.inf, math.nan)] == ["inf", "-inf", "nan"]
    assert float(json_float(math.inf)) == math.inf
