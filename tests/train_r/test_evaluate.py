"""Fig. 7's scores cannot be won by a trivial answer: black loses on every row, the truth scores
0 within noise, half the truth loses to the truth, the second GT sits at the noise floor, and the
energy ratio reads what was kept."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.train_r.evaluate import Scores, image_ratio, pixel_scores, worst_ratio
from pipeline.train_r.examples import CropExamples

H = W = 8


def _examples(rng: np.random.Generator, spb: int, depth: int, gt_samples: int,
              n: int = 6) -> tuple[CropExamples, np.ndarray]:
    """Examples of a known smooth positive field (grey: R = G = B), a GT of ``gt_samples``
    exponential-noise samples a child (its variance stated), sample means of ``spb`` samples
    likewise, and a second GT. Returns the examples and the true child values."""
    level = rng.uniform(0.5, 2.0, (n, 1, 1, 1, 1))
    slot = np.arange(16).reshape(1, 16, 1, 1, 1)
    true = level * (1.0 + 0.8 * np.sin(slot / 2.0)) * np.ones((n, 16, 3, H, W))

    def draw(k: int) -> np.ndarray:
        grey = true[:, :, :1] * rng.gamma(k, 1.0 / k, true[:, :, :1].shape)  # mean of k Exp
        return np.repeat(grey, 3, 2)

    gt, gt2, samples = draw(gt_samples), draw(gt_samples), draw(spb)
    r = np.zeros((n, 16, 5, H, W), np.float32)
    r[:, :, :3] = np.log1p(samples)
    r[:, :, 4] = np.log1p(spb)
    mask = np.ones((n, H, W), bool)
    mask[:, 0, :3] = False  # some pixels hold no parent
    f32 = np.float32
    ex = CropExamples(
        g=np.zeros((n, 32, H, W), f32), r=r, target=gt.astype(f32),
        scale=np.ones((n, H, W), f32), reference=gt[:, :, 0].mean(1).astype(f32),
        coverage=np.ones((n, 16, H, W), f32), mask=mask, tiles=np.where(mask, 0, -1),
        wrap=np.full(n, depth == 1),
        spb=np.full(n, spb, np.int32), depth=np.full(n, depth, np.int32),
        target_var=(true[:, :, 0] ** 2 / gt_samples).astype(f32),
        reference_var=((true[:, :, 0] ** 2).sum(1) / gt_samples / 256).astype(f32),
        target2=gt2.astype(f32), reference2=gt2[:, :, 0].mean(1).astype(f32))
    return ex, true


@pytest.mark.parametrize("gt_samples", [2, 32])
def test_black_loses_and_the_truth_scores_zero_within_noise(gt_samples):
    rng = np.random.default_rng(0)
    sc = Scores()
    trues = []
    for spb, depth in ((1, 1), (4, 1), (16, 2)):
        for _ in range(8):
            ex, true = _examples(rng, spb, depth, gt_samples)
            sc.add_baselines(ex)
            sc.add("truth", true, ex)
            sc.add("half", 0.5 * true, ex)
            trues.append(pixel_scores(true, ex).block[ex.mask])
    for row in sc.rows("truth"):
        assert row["black"] > 0.8  # about mean(y^2) / E^2 >= 1 for a smooth field
        assert abs(row["network"]) < 0.1 * row["raw"]  # the truth: 0 within noise
        assert row["network"] < row["noise_floor"] and row["network"] < row["raw"]
        # The samples' error falls as 1 / spb (one exponential sample is as far off as black),
        # the second GT's as 1 / gt_samples.
        assert row["raw"] == pytest.approx(row["black"] / row["spb"], rel=0.25)
        assert row["noise_floor"] == pytest.approx(row["black"] / gt_samples, rel=0.25)
        assert row["energy_mean"] == pytest.approx(1.0, abs=0.05)
    spread = np.concatenate(trues)
    assert abs(spread.mean()) < 4 * spread.std() / np.sqrt(spread.size)
    for row in sc.rows("half"):
        assert row["network"] > 0.2  # a quarter of black's
        assert row["energy_mean"] == pytest.approx(0.5, abs=0.03)
        assert row["energy_median"] == pytest.approx(0.5, abs=0.03)
    assert worst_ratio(sc, "truth", "black") < 0.05
    assert worst_ratio(sc, "black", "raw") > 1.0  # black never beats the samples
    assert image_ratio(sc, "truth", 4) < 0.2
    for r in sc.image_rows("truth"):
        assert r["black"] > r["raw"] > abs(r["network"]) and r["black"] > 0.8


def test_the_old_score_rewarded_black_and_the_new_one_does_not():
    # The former score (x - y)^2 / (y^2 + floor) with a 2-sample GT: black scores below 1
    # and below the truth on a smooth field. The noise-corrected one ranks them right.
    rng = np.random.default_rng(1)
    ex, true = _examples(rng, 1, 1, 2, n=20)
    y = ex.target.astype(np.float64)
    floor = 0.01 * ex.reference[:, None, None].astype(np.float64) ** 2

    def old(x: np.ndarray) -> float:
        return float(((x - y) ** 2 / (y ** 2 + floor)).mean())

    assert old(np.zeros_like(y)) < 1.0 < old(true)
    new_black = pixel_scores(np.zeros_like(true), ex).block.mean()
    new_truth = pixel_scores(true, ex).block.mean()
    assert new_truth < 0.1 < new_black


def test_excluded_depths_are_not_scored():
    rng = np.random.default_rng(2)
    sc = Scores(depths={1})
    for spb, depth in ((1, 1), (1, 2)):
        ex, _ = _examples(rng, spb, depth, 32)
        sc.add_baselines(ex)
    assert sc.keys() == [(1, 1)]
