"""Block ids: areas, bounds, parents, children, containment, keys."""

from __future__ import annotations

import numpy as np

from pipeline.directions import blocks as B


def test_area_and_bounds():
    assert B.block_area(0) == 1.0 and B.block_area(5) == 2.0**-20
    u0, u1, v0, v1 = B.block_bounds(2, 3, 15)
    assert (u0, u1, v0, v1) == (3 / 16, 4 / 16, 15 / 16, 1.0)


def test_children_partition_parent():
    rng = np.random.default_rng(0)
    for d in range(5):
        n = 4**d
        iu, iv = rng.integers(n, size=20), rng.integers(n, size=20)
        cd, ciu, civ = B.children(np.full(20, d), iu, iv)
        assert cd.shape == (20, 16)
        assert np.allclose(B.block_area(cd).sum(1), B.block_area(d))
        pd, piu, piv = B.parent(cd, ciu, civ)
        assert (pd == d).all() and (piu == iu[:, None]).all() and (piv == iv[:, None]).all()
        assert B.contains(d, iu[:, None], iv[:, None], cd, ciu, civ).all()
        pu0, pu1, pv0, pv1 = B.block_bounds(d, iu, iv)
        cu0, cu1, cv0, cv1 = B.block_bounds(cd, ciu, civ)
        assert (cu0.min(1) == pu0).all() and (cu1.max(1) == pu1).all()
        assert (cv0.min(1) == pv0).all() and (cv1.max(1) == pv1).all()


def test_contains():
    assert not B.contains(2, 0, 0, 1, 0, 0)  # a parent is not inside its child
    assert B.contains(1, 0, 0, 1, 0, 0)


def test_keys_round_trip():
    rng = np.random.default_rng(1)
    d = rng.integers(0, 6, 1000)
    iu = rng.integers(0, 4**d)
    iv = rng.integers(0, 4**d)
    back = B.unpack_key(B.block_key(d, iu, iv))
    assert all((a == b).all() for a, b in zip(back, (d, iu, iv), strict=True))
