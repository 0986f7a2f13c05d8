"""Per-row alias tables (Walker / Vose) of discrete distributions, built vectorized over rows.

A row of K probabilities is padded with zeros to ``Kpad = 2^abits`` entries. Entry j keeps its
own mass ``t_j`` and hands ``1 - t_j`` to its alias ``a_j``; a sample takes
``j = floor(s * Kpad)`` and then ``j`` if a second uniform number is below ``t_j``, else
``a_j``: O(1), where a CDF search costs log2(K) dependent reads.

For the Dr.Jit sampler (``guiding_dr``) threshold and alias share one 32-bit word: the alias in
the low ``abits`` bits, the threshold as a multiple of ``2^-(31 - abits)`` above them. Quantized
thresholds compared with uniform float32 numbers (multiples of ``2^-23``, as Mitsuba's samplers
make them) realize exactly the probabilities ``realized`` returns, so a pdf read from them is
exactly the density that the sampler draws.

The tables come from the two-pointer form of Vose's method on each row's sorted weights
``q = p * Kpad``: the smallest unprocessed entry (weight <= 1, since the unprocessed weights
average 1) takes its alias from the largest; when the largest falls below 1 it is processed
next, its alias the next largest. Each of the ``Kpad - 1`` passes handles one entry of every row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AliasTables:
    """Alias tables of R rows, packed for the Dr.Jit sampler."""

    words: np.ndarray
    """(R, Kpad) uint32: ``(threshold << abits) | alias``."""
    abits: int
    """log2(Kpad): the alias's bits."""
    leaves: int
    """K, the real entries of a row (the others, up to Kpad, have no mass)."""

    @property
    def padded(self) -> int:
        return 1 << self.abits

    @property
    def threshold_bits(self) -> int:
        """A threshold is an integer in [0, 2^threshold_bits], 1.0 at the top."""
        return 31 - self.abits

    def thresholds(self) -> np.ndarray:
        """(R, Kpad) float64 in [0, 1]: each entry's own mass."""
        return np.ldexp((self.words >> np.uint32(self.abits)).astype(np.float64),
                        -self.threshold_bits)

    def aliases(self) -> np.ndarray:
        """(R, Kpad) int64."""
        return (self.words & np.uint32(self.padded - 1)).astype(np.int64)

    def realized(self) -> np.ndarray:
        """(R, K) float64: the probability of each entry that the tables realize."""
        r, kp = self.words.shape
        t = self.thresholds()
        rows = np.arange(r, dtype=np.int64)[:, None] * kp
        p = np.bincount((rows + self.aliases()).ravel(), weights=(1.0 - t).ravel(),
                        minlength=r * kp).reshape(r, kp)
        return (p + t)[:, :self.leaves] / kp


def alias_bits(leaves: int) -> int:
    """log2 of the padded row length for ``leaves`` entries (at least 1)."""
    if leaves < 1:
        raise ValueError(f"an alias table needs at least one entry, got {leaves}")
    bits = max(1, int(np.ceil(np.log2(leaves))))
    if bits > 16:
        raise ValueError(f"alias tables hold at most 65536 entries a row, got {leaves}")
    return bits


def alias_tables(probs: np.ndarray) -> AliasTables:
    """Alias tables of the rows of ``probs`` (R, K), each non-negative and summing to 1."""
    probs = np.asarray(probs, dtype=np.float64)
    if probs.ndim != 2:
        raise ValueError(f"probs must be (rows, entries), got shape {probs.shape}")
    r, k = probs.shape
    abits = alias_bits(k)
    kp = 1 << abits
    q = np.zeros((r, kp))
    q[:, :k] = probs * kp
    order = np.argsort(q, axis=1, kind="stable")
    s = np.take_along_axis(q, order, axis=1)
    thr = np.zeros((r, kp))
    ali = np.broadcast_to(np.arange(kp), (r, kp)).copy()
    at = np.arange(r)
    lo = np.zeros(r, np.int64)
    hi = np.full(r, kp - 1, np.int64)
    w_hi = s[at, hi].copy()
    for _ in range(kp - 1):
        fell = w_hi < 1.0  # the largest has given away enough: it is the next small entry
        s_lo = s[at, lo]
        s_below = s[at, np.maximum(hi - 1, 0)]
        elem = np.where(fell, hi, lo)
        thr[at, elem] = np.where(fell, w_hi, s_lo)
        ali[at, elem] = np.where(fell, hi - 1, hi)
        w_hi = np.where(fell, s_below - (1.0 - w_hi), w_hi - (1.0 - s_lo))
        hi = np.where(fell, hi - 1, hi)
        lo = np.where(fell, lo, lo + 1)
    thr[at, lo] = 1.0  # the last entry keeps what is left: 1 up to rounding
    # Back from sorted positions to entries.
    t_out = np.empty((r, kp))
    a_out = np.empty((r, kp), np.int64)
    np.put_along_axis(t_out, order, thr, axis=1)
    np.put_along_axis(a_out, order, np.take_along_axis(order, ali, axis=1), axis=1)
    tb = 31 - abits
    t_int = np.rint(np.clip(t_out, 0.0, 1.0) * float(1 << tb)).astype(np.uint64)
    t_int[:, k:] = 0  # padding never keeps mass (rounding must not give it any)
    words = ((t_int << np.uint64(abits)) | a_out.astype(np.uint64)).astype(np.uint32)
    return AliasTables(words, abits, k)
