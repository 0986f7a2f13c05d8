"""Image error metrics and the unbiasedness test (DESIGN.md section 8, "Metrics and protocol").

rMSE (relative MSE) of an image ``x`` against a reference ``ref``::

    rmse = mean over pixels and channels of (x - ref)^2 / (ref^2 + 0.01)

The 0.01 keeps black reference pixels (normal in renders) finite. Non-finite values are never
dropped: a pixel with a NaN or Inf in any channel has per-pixel error ``inf``, so ``rmse`` is
``inf`` (``nonfinite_pixels`` counts such pixels). ``rmse_trimmed`` discards the
``floor(fraction * n)`` pixels of highest per-pixel error (per-pixel error = the rMSE terms averaged
over channels; the default fraction is 0.1 %): with fewer than 1000 pixels nothing is discarded.
A non-finite pixel makes the trimmed rMSE ``inf`` as well, even when it would be among the trimmed
ones, so that a NaN cannot vanish by trimming.

``Rounds`` holds K independent equal-spp renders ("rounds") of one method. Their mean is the
method's estimate; the spread between rounds gives standard errors without any assumption about
correlations between pixels within a round (block statistics average each round over the block
first, then take the between-round variance of those block means).

``rmse_estimate`` is the expected rMSE of a reference built from rounds (its own error, to be
stated beside it). ``unbiasedness_test`` compares a method's rounds with the reference's rounds by
Welch t-tests on pixel-block means, one per (block, channel), with a Sidak family-wise level: an
unbiased method is rejected with probability ``alpha`` (for independent tests; the channels of a
block are positively correlated, which makes Sidak conservative).

Values returned for JSON use ``json_float``: finite floats as they are, non-finite ones as the
strings "inf", "-inf", "nan" (which ``float()`` reads back), since the project's canonical JSON
refuses NaN/Inf.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats

from pipeline.imaging import LUMINANCE

EPSILON = 0.01
"""The constant in the rMSE denominator ``ref^2 + EPSILON``."""

TRIM_FRACTION = 0.001
"""Fraction of pixels (highest per-pixel error) that ``rmse_trimmed`` discards by default."""


def json_float(x: float) -> float | str:
    """``x`` as a float if finite, else "inf", "-inf" or "nan" (canonical JSON refuses NaN/Inf)."""
    x = float(x)
    if math.isfinite(x):
        return x
    if math.isnan(x):
        return "nan"
    return "inf" if x > 0 else "-inf"


def _pair(x: Any, ref: Any) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64)
    ref = np.asarray(ref, dtype=np.float64)
    if x.shape != ref.shape:
        raise ValueError(f"image shape {x.shape} differs from the reference shape {ref.shape}")
    if x.ndim not in (2, 3) or x.size == 0:
        raise ValueError(f"expected a non-empty (H, W) or (H, W, C) image, got shape {x.shape}")
    if not np.all(np.isfinite(ref)):
        raise ValueError("the reference image has non-finite values")
    return x, ref


def relative_error_image(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per-pixel rMSE, averaged over channels: (H, W) float64; ``inf`` where ``x`` is non-finite.

    ``x`` and ``ref`` are (H, W) or (H, W, C) arrays of equal shape; ``ref`` must be finite.
    """
    x, ref = _pair(x, ref)
    with np.errstate(invalid="ignore", over="ignore"):
        err = np.square(x - ref) / (np.square(ref) + EPSILON)
    if err.ndim == 3:
        bad = ~np.all(np.isfinite(err), axis=2)
        err = err.mean(axis=2)
    else:
        bad = ~np.isfinite(err)
    err[bad] = np.inf
    return err


def nonfinite_pixels(x: np.ndarray) -> int:
    """Number of pixels of an (H, W) or (H, W, C) image with a NaN or Inf in any channel."""
    x = np.asarray(x)
    finite = np.isfinite(x)
    if x.ndim == 3:
        finite = np.all(finite, axis=2)
    return int(finite.size - np.count_nonzero(finite))


def rmse(x: np.ndarray, ref: np.ndarray) -> float:
    """Relative MSE of ``x`` against ``ref`` (``inf`` if ``x`` has a non-finite value)."""
    return float(relative_error_image(x, ref).mean())


def trimmed_count(pixels: int, fraction: float = TRIM_FRACTION) -> int:
    """How many of ``pixels`` per-pixel errors ``rmse_trimmed`` discards: floor(fraction * n)."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"trim fraction must be in [0, 1), got {fraction}")
    # The small tolerance keeps e.g. 0.001 * 3000 = 3.0000000000000004 (or 2.9999...) at 3.
    return min(int(math.floor(fraction * pixels + 1e-9)), pixels - 1)


def rmse_trimmed(x: np.ndarray, ref: np.ndarray, fraction: float = TRIM_FRACTION) -> float:
    """rMSE with the ``floor(fraction * n)`` highest per-pixel errors discarded (n = H * W).

    ``inf`` if any pixel of ``x`` is non-finite, whether or not it would be discarded.
    """
    err = relative_error_image(x, ref).ravel()
    k = trimmed_count(err.size, fraction)
    if not np.all(np.isfinite(err)):
        return math.inf
    if k == 0:
        return float(err.mean())
    keep = err.size - k
    return float(np.partition(err, keep - 1)[:keep].mean())


class Rounds:
    """K independent equal-spp renders of one method, kept in float64.

    Build it from a (K, H, W, C) array (``Rounds(images)``) or add (H, W, C) images one by one
    (``add``). Memory: K * H * W * C * 8 bytes (the rounds are kept, since block statistics need
    every round's block means), twice that for a moment when rounds were added one by one.
    """

    def __init__(self, images: np.ndarray | None = None) -> None:
        self._rounds: list[np.ndarray] = []
        self._stacked: np.ndarray | None = None
        if images is not None:
            arr = np.array(images, dtype=np.float64)  # one copy, kept as the stacked rounds
            if arr.ndim != 4 or arr[0:1].size == 0:
                raise ValueError(f"Rounds expects a (K, H, W, C) array, got shape {arr.shape}")
            self._stacked = arr
            self._rounds = list(arr)

    def add(self, image: np.ndarray) -> None:
        """Add one round: an (H, W, C) image of the same shape as the others."""
        image = np.array(image, dtype=np.float64)  # a copy: the caller may reuse its buffer
        if image.ndim != 3 or image.size == 0:
            raise ValueError(f"a round must be a non-empty (H, W, C) image, got {image.shape}")
        if self._rounds and image.shape != self._rounds[0].shape:
            first = self._rounds[0].shape
            raise ValueError(f"round of shape {image.shape} differs from earlier rounds' {first}")
        self._rounds.append(image)
        self._stacked = None

    @property
    def count(self) -> int:
        """K, the number of rounds."""
        return len(self._rounds)

    def __len__(self) -> int:
        return len(self._rounds)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(H, W, C) of one round."""
        self._need(1)
        return self._rounds[0].shape  # type: ignore[return-value]

    def _need(self, k: int) -> None:
        if len(self._rounds) < k:
            what = "a mean" if k == 1 else "a between-round variance"
            raise ValueError(f"{what} needs at least {k} rounds, got {len(self._rounds)}")

    def stacked(self) -> np.ndarray:
        """All rounds as one (K, H, W, C) float64 array (cached until the next ``add``)."""
        self._need(1)
        if self._stacked is None:
            self._stacked = np.stack(self._rounds)
            self._rounds = list(self._stacked)  # views: the rounds are not held twice
        return self._stacked

    @property
    def mean(self) -> np.ndarray:
        """Mean over rounds, (H, W, C) float64."""
        return self.stacked().mean(axis=0)

    @property
    def variance(self) -> np.ndarray:
        """Between-round sample variance (ddof = 1) per pixel and channel; needs K >= 2."""
        self._need(2)
        return self.stacked().var(axis=0, ddof=1)

    @property
    def var_of_mean(self) -> np.ndarray:
        """Estimated variance of ``mean``: between-round variance / K, per pixel and channel."""
        return self.variance / self.count

    def block_stats(self, block: int, luminance: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel block: (mean, standard error of the mean), from the between-round spread.

        Blocks are ``block`` x ``block`` pixels from the top-left corner; partial blocks at the
        right and bottom edges are included (averaged over their own pixels). Each round is
        averaged over the block, and the standard error is ``std(block means, ddof=1) / sqrt(K)``.
        Returns (By, Bx, C) arrays, By = ceil(H / block), Bx = ceil(W / block); with ``luminance``
        the Rec. 709 luminance of RGB rounds is used and the arrays are (By, Bx). Needs K >= 2.
        """
        self._need(2)
        if int(block) != block or block < 1:
            raise ValueError(f"block size must be a positive integer, got {block}")
        block = int(block)
        data = self.stacked()
        if luminance:
            if data.shape[3] != 3:
                raise ValueError(f"luminance needs RGB rounds, got {data.shape[3]} channels")
            data = (data @ LUMINANCE)[..., None]
        k, h, w, c = data.shape
        by, bx = -(-h // block), -(-w // block)
        padded = np.zeros((k, by * block, bx * block, c))
        padded[:, :h, :w] = data
        sums = padded.reshape(k, by, block, bx, block, c).sum(axis=(2, 4))
        rows = np.minimum(block, h - block * np.arange(by))
        cols = np.minimum(block, w - block * np.arange(bx))
        means = sums / (rows[:, None] * cols[None, :])[None, :, :, None]
        mean = means.mean(axis=0)
        se = np.sqrt(means.var(axis=0, ddof=1) / k)
        if luminance:
            return mean[..., 0], se[..., 0]
        return mean, se


def rmse_estimate(ref_rounds: Rounds) -> float:
    """Expected rMSE of the reference itself (the mean of its rounds).

    Mean over pixels and channels of ``var_of_mean / (ref^2 + 0.01)``, with ``ref`` the rounds'
    mean and ``var_of_mean`` the between-round variance / K. Needs K >= 2.
    """
    var = ref_rounds.var_of_mean
    ref = ref_rounds.mean
    return float(np.mean(var / (np.square(ref) + EPSILON)))


def sidak_level(alpha: float, tests: int) -> float:
    """Per-test level so that ``tests`` independent tests reject together with probability alpha."""
    if tests < 1:
        return alpha
    return float(-math.expm1(math.log1p(-alpha) / tests))


def unbiasedness_test(method: Rounds, reference: Rounds, block: int = 8,
                      alpha: float = 0.01, luminance: bool = False,
                      spp: tuple[int, int] | None = None) -> dict[str, Any]:
    """Test that ``method``'s mean image equals ``reference``'s within their statistical errors.

    Per pixel block and channel: Welch's t = (mean_m - mean_r) / sqrt(se_m^2 + se_r^2) with
    Welch-Satterthwaite degrees of freedom and a two-sided Student-t p-value. A pair with zero
    combined standard error is skipped if the means are equal (e.g. black in both) and fails
    (p = 0) if not; a pair with a non-finite mean or error fails (p = 0, counted in "nonfinite").
    The method is rejected if the smallest p is below the Sidak level ``1 - (1 - alpha)^(1/m)``
    over the m tested pairs, so an unbiased method is rejected with probability ``alpha``
    ("false_alarm_rate"). With m = 0 (everything skipped) it passes. With ``luminance`` one test
    per block is made on the Rec. 709 luminance instead of one per channel.

    ``spp = (method's spp, reference's spp)`` (per pixel, all rounds) puts a floor under the
    method's standard error: the reference's variance per sample at the method's spp. A heavy
    tail that the method's few rounds did not sample leaves its own standard error far too small
    (its mean then sits below the truth by many of them); the reference, with more samples, has
    seen more of that tail. For a method as noisy as pt or noisier the floor changes nothing
    that holds; a method much less noisy than pt is tested only to pt's precision at its spp.

    Returns a JSON-ready dict: test, block, blocks (m), skipped, nonfinite, rounds [K_m, K_r],
    min_p, max_abs_t, level, false_alarm_rate, passed.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if method.count and reference.count and method.shape != reference.shape:
        raise ValueError(
            f"method rounds have shape {method.shape}, reference rounds {reference.shape}"
        )
    mean_m, se_m = method.block_stats(block, luminance)
    mean_r, se_r = reference.block_stats(block, luminance)
    k_m, k_r = method.count, reference.count
    var_m, var_r = np.square(se_m), np.square(se_r)
    if spp is not None:
        var_m = np.maximum(var_m, var_r * (float(spp[1]) / float(spp[0])))
    with np.errstate(invalid="ignore", over="ignore"):
        var = var_m + var_r
        diff = mean_m - mean_r
    finite = np.isfinite(mean_m) & np.isfinite(mean_r) & np.isfinite(var)
    skipped = finite & (var == 0) & (diff == 0)
    zero_se_fail = finite & (var == 0) & (diff != 0)
    tested = finite & (var > 0)
    t = diff[tested] / np.sqrt(var[tested])
    # Welch-Satterthwaite in scale-free form (no underflow of var^2 for tiny values).
    frac_m, frac_r = var_m[tested] / var[tested], var_r[tested] / var[tested]
    dof = 1.0 / (np.square(frac_m) / (k_m - 1) + np.square(frac_r) / (k_r - 1))
    p = 2.0 * stats.t.sf(np.abs(t), dof)
    failures = int(np.count_nonzero(zero_se_fail)) + int(np.count_nonzero(~finite))
    m = int(t.size) + failures
    min_p = 0.0 if failures else float(p.min(initial=1.0))
    max_abs_t = math.inf if failures else float(np.abs(t).max(initial=0.0))
    level = sidak_level(alpha, m)
    return {
        "test": "welch-t over pixel blocks",
        "block": int(block),
        "channels": "luminance" if luminance else "rgb",
        "reference_floor": spp is not None,
        "blocks": m,
        "skipped": int(np.count_nonzero(skipped)),
        "nonfinite": int(np.count_nonzero(~finite)),
        "rounds": [k_m, k_r],
        "min_p": min_p,
        "max_abs_t": json_float(max_abs_t),
        "level": level,
        "false_alarm_rate": float(alpha),
        "passed": bool(not min_p < level),
    }


UnbiasednessConfig = tuple[int, bool, bool]
"""(block, luminance, reference floor) of one configuration of ``unbiasedness_test``."""


def unbiasedness_config_name(config: UnbiasednessConfig) -> str:
    """``BLOCK:rgb|lum[:floor]``, e.g. (16, True, True) -> "16:lum:floor"."""
    block, lum, floor = config
    return f"{block}:{'lum' if lum else 'rgb'}" + (":floor" if floor else "")


def parse_unbiasedness_configs(text: str) -> list[UnbiasednessConfig]:
    """'8:rgb,16:lum:floor' -> [(8, False, False), (16, True, True)] (``unbiasedness_config_name``'s
    inverse); ValueError naming the bad part."""
    out = []
    for part in text.split(","):
        fields = part.strip().split(":")
        block, ch, rest = fields[0], fields[1] if len(fields) > 1 else "", fields[2:]
        if (not block.isdigit() or int(block) < 1 or ch not in ("rgb", "lum")
                or rest not in ([], ["floor"])):
            raise ValueError(f"{part!r} is not BLOCK:rgb|lum[:floor]")
        out.append((int(block), ch == "lum", rest == ["floor"]))
    return out


def luminance_variance(rounds: np.ndarray, spp_round: float) -> tuple[np.ndarray, np.ndarray]:
    """(variance per sample, mean) of each pixel's luminance, both (P,), from (K, H, W, 3)
    equal-spp rounds of ``spp_round`` samples each (K >= 2)."""
    lum = np.asarray(rounds, np.float64).reshape(len(rounds), -1, 3) @ LUMINANCE
    return lum.var(axis=0, ddof=1) * float(spp_round), lum.mean(axis=0)
