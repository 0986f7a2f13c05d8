"""Block hierarchies: leaves partition the square, canonical order, point location."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy


def _brute_leaf(h: Hierarchy, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    d, iu, iv = h.leaves
    u0, u1, v0, v1 = B.block_bounds(d, iu, iv)
    inside = (u[:, None] >= u0) & (u[:, None] < u1) & (v[:, None] >= v0) & (v[:, None] < v1)
    assert (inside.sum(1) == 1).all(), "leaves must partition the square"
    return inside.argmax(1)


def test_uniform_and_refine():
    h = Hierarchy.uniform(1)
    assert h.n_leaves == 16 and h.max_depth == 1
    h.refine(1, 2, 3)
    assert h.n_leaves == 31 and h.max_depth == 2
    assert not h.is_leaf(1, 2, 3) and h.is_leaf(2, 8, 12)
    with pytest.raises(ValueError):
        h.refine(1, 2, 3)  # no longer a leaf
    with pytest.raises(ValueError):
        h.refine(3, 0, 0)  # not in the hierarchy
    assert Hierarchy.uniform(2).n_leaves == 256


@pytest.mark.parametrize("seed", range(6))
def test_random_hierarchies_partition_and_locate(seed):
    rng = np.random.default_rng(seed)
    h = Hierarchy.random(rng, max_depth=5, refinements=40)
    assert h.leaf_areas.sum() == pytest.approx(1.0, abs=1e-12)
    u, v = rng.random(5000), rng.random(5000)
    # Points exactly on block edges, at 0 and just below 1.
    u = np.concatenate([u, [0.0, 0.25, 0.5, np.nextafter(1.0, 0)]])
    v = np.concatenate([v, [0.0, 0.75, 0.5, np.nextafter(1.0, 0)]])
    assert (h.leaf_of(u, v) == _brute_leaf(h, u, v)).all()


def test_canonical_order_does_not_depend_on_refinement_order():
    a, b = Hierarchy.uniform(1), Hierarchy.uniform(1)
    blocks = [(1, 0, 0), (1, 3, 3), (2, 1, 1), (3, 5, 6)]
    for blk in blocks:
        a.refine(*blk)
    b.refine(1, 3, 3)
    b.refine(1, 0, 0)
    b.refine(2, 1, 1)
    b.refine(3, 5, 6)
    assert a == b
    assert all((x == y).all() for x, y in zip(a.leaves, b.leaves, strict=True))
    assert (a.node_table == b.node_table).all()


def test_deep_hierarchy_to_depth_5():
    h = Hierarchy.uniform(1)
    for d in range(1, 5):
        h.refine(d, 0, 0)
    assert h.max_depth == 5
    assert h.leaf_areas.min() == 2.0**-20
    k = h.leaf_of(np.array([1e-7]), np.array([1e-7]))[0]
    assert h.leaves[0][k] == 5
    assert h.max_depth_inside(1, 0, 0) == 5
    assert h.max_depth_inside(1, 3, 3) == 1
    assert h.max_depth_inside(2, 15, 15) == 1  # inside a depth-1 leaf
