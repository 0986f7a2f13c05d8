"""Alias tables: the probabilities they realize are the rows they were built from, up to the
quantization of the thresholds; padding keeps no mass; degenerate rows survive."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions.alias import alias_bits, alias_tables


def _rows(rng: np.random.Generator, k: int) -> np.ndarray:
    rows = [rng.lognormal(0.0, 3.0, k), np.ones(k), np.eye(1, k, k - 1)[0],
            np.where(rng.random(k) < 0.7, 0.0, rng.random(k))]
    rows[-1][0] += 1.0  # at least one entry with mass
    p = np.array(rows)
    return p / p.sum(1, keepdims=True)


@pytest.mark.parametrize("k", [1, 2, 3, 16, 100, 256, 1000])
def test_realized_probabilities_are_the_rows(k):
    p = _rows(np.random.default_rng(k), k)
    t = alias_tables(p)
    assert t.words.shape == (4, 1 << alias_bits(k))
    th = t.thresholds()
    assert np.all((th >= 0) & (th <= 1))
    assert np.all(t.aliases() < k)  # mass only ever moves to a real entry
    assert np.all(th[:, k:] == 0)
    real = t.realized()
    assert real.sum(1) == pytest.approx(1.0, abs=1e-12)
    # Each threshold is off by at most half a step, and a leaf takes from at most Kpad entries.
    assert np.abs(real - p).max() <= 2.0 ** -(31 - t.abits)


def test_a_one_hot_row_always_gives_its_entry():
    t = alias_tables(np.eye(1, 256, 77))
    j = np.arange(256)
    chosen = np.where(t.thresholds()[0] > 0.5, j, t.aliases()[0])
    assert np.all(chosen == 77)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="rows, entries"):
        alias_tables(np.ones(4) / 4)
    with pytest.raises(ValueError, match="at most 65536"):
        alias_bits(70_000)
