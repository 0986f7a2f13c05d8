"""Mueller et al.'s SD-tree: sphere map, DTree record/rebuild, SDTree splitting, Dr.Jit guide."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.render.guided.sdtree.tree import (
    FOUR_PI,
    DTree,
    SDTree,
    dir_to_square,
    square_to_dir,
)
from tests.stats import chi2_pvalue, sidak

RES = 64  # 2**max_dir_depth with the default max_dir_depth = 6


def _counts(tree: SDTree) -> np.ndarray:
    """Samples recorded per leaf in the current pass."""
    return np.array([t.n_samples for t in tree.building], dtype=np.int64)


def _leaf_boxes(tree: SDTree) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (n_leaves, 3) boxes of the leaves."""
    return tree.node_lo[tree.leaf_node], tree.node_hi[tree.leaf_node]


def _unit(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _np(v) -> np.ndarray:
    """(N, k) numpy array of a Dr.Jit vector type."""
    return np.array(v).T


def _train(background: bool, passes: int = 3, n: int = 150_000) -> SDTree:
    """A tree trained on synthetic records: each octant of the unit cube sees its own lobe."""
    rng = np.random.default_rng(7)
    tree = SDTree([0, 0, 0], [1, 1, 1], c=2000.0)
    for it in range(passes):
        x = rng.random((n, 3))
        axis = x - 0.5 + np.array([0.0, 0.0, 0.3])
        d = axis / np.linalg.norm(axis, axis=1, keepdims=True) + 0.06 * rng.normal(size=(n, 3))
        tree.record(x, d, np.ones(n), np.full(n, 1.0 / FOUR_PI))
        if background:
            # A weak deterministic floor at every raster cell: no cell has probability zero.
            c = (np.arange(RES) + 0.5) / RES
            uu, vv = np.meshgrid(c, c, indexing="ij")
            dirs = square_to_dir(uu.ravel(), vv.ravel())
            lo, hi = _leaf_boxes(tree)
            pos = np.repeat(0.5 * (lo + hi), dirs.shape[0], axis=0)
            tree.record(pos, np.tile(dirs, (tree.n_leaves, 1)),
                        np.full(pos.shape[0], 1e-3), np.ones(pos.shape[0]))
        tree.refine(it)
    return tree


@pytest.fixture(scope="module")
def trained():
    return _train(background=False)


@pytest.fixture(scope="module")
def trained_bg():
    return _train(background=True)


@pytest.fixture(scope="module")
def guide_dr(mi):
    from pipeline.render.guided.sdtree import guide_dr

    return guide_dr


# -- the cylindrical map ---------------------------------------------------------------------------


def test_map_round_trip_numpy():
    rng = np.random.default_rng(1)
    d = _unit(rng, 10_000)
    u, v = dir_to_square(d)
    assert np.all((u >= 0) & (u < 1) & (v >= 0) & (v < 1))
    np.testing.assert_allclose(square_to_dir(u, v), d, atol=1e-12)
    uv = rng.uniform(1e-3, 1 - 1e-3, size=(2, 10_000))
    np.testing.assert_allclose(np.stack(dir_to_square(square_to_dir(*uv))), uv, atol=1e-12)
    # Poles and the phi = 2 pi seam stay inside [0, 1) even after rounding to float32.
    edge = np.array([[0, 0, 1], [0, 0, -1], [1, -1e-30, 0], [-1, -1e-30, 0], [1, 0, 1.0 + 1e-9]])
    u, v = dir_to_square(edge)
    assert np.all(u.astype(np.float32) < 1) and np.all(v.astype(np.float32) < 1)
    assert np.all(u >= 0) and np.all(v >= 0)


def test_map_round_trip_dr(mi, guide_dr):
    rng = np.random.default_rng(2)
    d = _unit(rng, 10_000).astype(np.float32)
    uv = guide_dr.dir_to_square_dr(mi.Vector3f(d[:, 0], d[:, 1], d[:, 2]))
    np.testing.assert_allclose(_np(uv), np.stack(dir_to_square(d), axis=1), atol=2e-6)
    back = guide_dr.square_to_dir_dr(uv)
    np.testing.assert_allclose(_np(back), d, atol=1e-5)
    s = rng.uniform(1e-3, 1 - 1e-3, size=(10_000, 2)).astype(np.float32)
    np.testing.assert_allclose(_np(guide_dr.square_to_dir_dr(mi.Point2f(s[:, 0], s[:, 1]))),
                               square_to_dir(s[:, 0], s[:, 1]), atol=1e-5)
    edge = np.array([[0, 0, 1], [0, 0, -1], [1, -1e-30, 0], [-1, -1e-30, 0], [1, 0, 1.0001]],
                    dtype=np.float32)
    uv = _np(guide_dr.dir_to_square_dr(mi.Vector3f(edge[:, 0], edge[:, 1], edge[:, 2])))
    assert np.all((uv >= 0) & (uv < 1))


def test_map_is_area_preserving(mi):
    rng = np.random.default_rng(3)
    n = 400_000
    d = square_to_dir(rng.random(n), rng.random(n))
    # Uniform on the sphere <=> each coordinate is uniform on [-1, 1] (Archimedes); x and y are
    # not what the map makes uniform by construction, so they test the Jacobian.
    bins = 50
    for k in range(3):
        obs = np.histogram(d[:, k], bins=bins, range=(-1, 1))[0]
        p, _ = chi2_pvalue(obs, np.full(bins, n / bins))
        assert p > sidak(0.01, 3), (k, p)
    # Jacobian |dd/du x dd/dv| = 4 pi everywhere (finite differences).
    u, v, h = rng.uniform(0.05, 0.95, 1000), rng.random(1000), 1e-6
    du = (square_to_dir(u + h, v) - square_to_dir(u - h, v)) / (2 * h)
    dv = (square_to_dir(u, v + h) - square_to_dir(u, v - h)) / (2 * h)
    np.testing.assert_allclose(np.linalg.norm(np.cross(du, dv), axis=1), FOUR_PI, rtol=1e-6)


# -- DTree -----------------------------------------------------------------------------------------


def _irregular_dtree(rng) -> DTree:
    t = DTree.uniform(1)
    for _ in range(2):
        u = np.concatenate([rng.uniform(0.3, 0.35, 5000), rng.random(500)])
        v = np.concatenate([rng.uniform(0.6, 0.62, 5000), rng.random(500)])
        t.record(u, v, np.ones(u.shape))
        t = t.rebuilt(0.01, 6)
    return t


def test_dtree_record_conserves_energy():
    rng = np.random.default_rng(4)
    t = _irregular_dtree(rng)
    assert t.total == 0 and len(np.unique(t.depth[t.leaves])) > 2
    u, v, w = rng.random(20_000), rng.random(20_000), rng.exponential(size=20_000)
    t.record(u, v, w)
    assert t.n_samples == 20_000
    np.testing.assert_allclose([t.total, t.total_weight, t.subtree_energy()[0]], w.sum(),
                               rtol=1e-12)
    assert np.all(t.energy[t.child >= 0] == 0)
    leaf = t.leaf_of(u, v)
    assert np.all(t.child[leaf] < 0)
    assert np.all((t.u0[leaf] <= u) & (u < t.u0[leaf] + t.size[leaf]))
    assert np.all((t.v0[leaf] <= v) & (v < t.v0[leaf] + t.size[leaf]))
    np.testing.assert_allclose(t.energy, np.bincount(leaf, weights=w, minlength=t.n_nodes))


def test_dtree_rebuild_refines_where_energy_is():
    rng = np.random.default_rng(5)
    t = DTree.uniform(1)
    u, v = rng.uniform(0.30, 0.31, 10_000), rng.uniform(0.60, 0.61, 10_000)
    for _ in range(2):
        t.record(u, v, np.ones(u.shape))
        t = t.rebuilt(0.01, 6)
        assert t.total == 0 and t.n_samples == 0  # a fresh building tree
    assert t.max_depth == 6
    assert t.depth[t.leaf_of(np.array([0.305]), np.array([0.605]))][0] > 3
    empty = t.leaf_of(np.array([0.9, 0.1, 0.05, 0.9]), np.array([0.1, 0.1, 0.95, 0.9]))
    assert np.all(t.depth[empty] <= 2)
    assert t.n_nodes < 50  # coarse everywhere else


@pytest.mark.parametrize("rho", [0.01, 0.05])
def test_dtree_rebuild_respects_rho(rho):
    rng = np.random.default_rng(6)
    for old in (DTree.uniform(6), _irregular_dtree(rng)):
        u = np.concatenate([rng.beta(8, 2, 30_000), rng.random(3000)])
        v = np.concatenate([rng.beta(2, 5, 30_000), rng.random(3000)])
        old.record(u, v, rng.exponential(size=u.shape))
        new = old.rebuilt(rho, 6)
        # Energy fraction of every new node from the old tree's raster (leaf energy spread over
        # its area: Mueller's rule below an old leaf), independent of the rebuild's bookkeeping.
        grid = old.probabilities(RES)
        cum = np.pad(grid.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
        a = np.rint(new.u0 * RES).astype(int)
        b = np.rint(new.v0 * RES).astype(int)
        s = np.rint(new.size * RES).astype(int)
        frac = cum[a + s, b + s] - cum[a, b + s] - cum[a + s, b] + cum[a, b]
        inner = new.child >= 0
        assert new.max_depth <= 6 and inner[0]
        assert np.all(frac[inner & (new.depth > 0)] > rho)
        assert np.all(frac[~inner & (new.depth < 6)] <= rho)
        assert np.any(~inner & (new.depth < 6)) and np.any(inner & (new.depth > 1))


def test_dtree_probabilities_rasterize_leaves():
    t = DTree.uniform(1)
    t.energy[1:5] = [1.0, 2.0, 3.0, 4.0]  # quadrant q = bu + 2 bv
    g = t.probabilities(4)
    for q in range(4):
        bu, bv = q & 1, q >> 1
        np.testing.assert_allclose(g[2 * bu:2 * bu + 2, 2 * bv:2 * bv + 2], (q + 1) / 40)
    deep = DTree.uniform(3)
    deep.energy[deep.leaves] = np.random.default_rng(0).random(64)
    coarse = deep.probabilities(2)  # leaves finer than the raster add into their cell
    fine = deep.probabilities(8)
    np.testing.assert_allclose(coarse, fine.reshape(2, 4, 2, 4).sum(axis=(1, 3)))
    assert np.isclose(fine.sum(), 1.0)


def test_dtree_without_energy_is_uniform():
    np.testing.assert_array_equal(DTree.uniform(1).probabilities(8), 1 / 64)
    t = DTree.uniform(2)
    t.record(np.array([0.1]), np.array([0.2]), np.array([0.0]))  # recorded, but no energy
    np.testing.assert_array_equal(t.probabilities(8), 1 / 64)
    t.energy[t.leaves[0]] = np.inf
    assert t.is_uniform
    np.testing.assert_array_equal(t.probabilities(8), 1 / 64)
    assert np.all(t.rebuilt().depth[t.rebuilt().leaves] == 4)  # area rule: 4**-d > rho


# -- SDTree ----------------------------------------------------------------------------------------


def _records(rng, n, lo=0.0, hi=1.0):
    return (rng.uniform(lo, hi, (n, 3)), _unit(rng, n), rng.random(n), np.full(n, 0.5))


@pytest.mark.parametrize("n, leaves", [(200, 1), (201, 2), (401, 4), (801, 8)])
def test_sdtree_splits_at_threshold(n, leaves):
    rng = np.random.default_rng(8)
    tree = SDTree([0, 0, 0], [1, 1, 1], c=100.0, margin=0.0)
    assert tree.threshold(2) == 200.0
    assert tree.record(*_records(rng, n)) == 0
    assert _counts(tree).tolist() == [n]
    tree.refine(2)
    assert tree.n_leaves == leaves
    assert _counts(tree).sum() == 0  # building trees restart
    lo, hi = _leaf_boxes(tree)
    np.testing.assert_allclose(np.prod(hi - lo, axis=1).sum(), 1.0)
    # Halving cycles x, y, z: after k splits per path each leaf is 1/2 along the first k axes.
    k = int(np.log2(leaves))
    np.testing.assert_allclose(hi - lo, np.tile([0.5] * k + [1.0] * (3 - k), (leaves, 1)))
    if leaves >= 2:
        assert tree.axis[0] == 0 and tree.split[0] == np.float32(0.5)
        assert np.all(tree.axis[tree.child[0]:tree.child[0] + 2] == (1 if leaves > 2 else -1))


def test_sdtree_children_copy_the_leaf_dtrees():
    rng = np.random.default_rng(9)
    tree = SDTree([0, 0, 0], [1, 1, 1], c=100.0)
    pos, _, _, _ = _records(rng, 300)
    d = np.tile([0.0, 0.0, 1.0], (300, 1))  # all energy towards +z
    tree.record(pos, d, np.ones(300), np.ones(300))
    tree.refine(0)
    assert tree.n_leaves == 4
    grids = tree.to_grids()
    np.testing.assert_array_equal(grids, np.broadcast_to(grids[0], grids.shape))
    # Sampled with last pass's 2 x 2 structure: all in the quadrant u >= 1/2 (z > 0), v < 1/2.
    np.testing.assert_allclose(grids[0][RES // 2:, :RES // 2].sum(), 1.0)
    assert len({id(t) for t in tree.building}) == 4


def test_sdtree_leaf_cap():
    rng = np.random.default_rng(10)
    tree = SDTree([0, 0, 0], [1, 1, 1], c=10.0, max_spatial_leaves=5)
    tree.record(*_records(rng, 10_000))
    tree.refine(0)
    assert tree.n_leaves == 5


def test_sdtree_record_drops_bad_samples():
    rng = np.random.default_rng(11)
    pos, d, rad, pdf = _records(rng, 12)
    pos[0, 1] = np.nan
    d[1] = [np.inf, 0, 0]
    d[2] = 0.0
    rad[3] = np.nan
    rad[4] = -1.0
    pdf[5] = 0.0
    pdf[6] = -np.inf
    pdf[7], rad[7] = 1e-320, 1.0  # the ratio overflows
    rad[8] = 0.0  # valid: counts, adds no energy
    tree = SDTree([0, 0, 0], [1, 1, 1])
    assert tree.record(pos, d, rad, pdf) == 8
    assert tree.record(pos[8:], d[8:], rad[8:], pdf[8:]) == 0
    assert tree.n_dropped == 8
    assert _counts(tree).tolist() == [8]
    assert np.isfinite(tree.building[0].total) and tree.building[0].total > 0
    with pytest.raises(ValueError):
        tree.record(pos, d, rad[:3], pdf)


def test_sdtree_unsampled_leaf_falls_back_to_uniform():
    rng = np.random.default_rng(12)
    tree = SDTree([0, 0, 0], [1, 1, 1], c=100.0, margin=0.0)
    tree.record(*_records(rng, 150))
    tree.refine(0)  # two leaves: x < 0.5 and x >= 0.5
    assert tree.n_leaves == 2
    pos, d, rad, pdf = _records(rng, 120, 0.0, 0.49)  # below this pass's threshold 141
    tree.record(pos, np.tile([0.0, 0.0, 1.0], (120, 1)), rad, pdf)
    tree.refine(1)
    assert tree.n_leaves == 2
    grids = tree.to_grids()
    np.testing.assert_array_equal(grids[1], 1 / RES**2)
    np.testing.assert_allclose(grids[0][RES - 4:].sum(), 1.0)  # the depth-4 leaf at z = 1
    np.testing.assert_allclose(grids.sum(axis=(1, 2)), 1.0)


def test_lookup_agrees_with_numpy(mi, guide_dr):
    rng = np.random.default_rng(13)
    tree = SDTree([-1, 0, 2], [3, 1, 2.5], c=50.0)
    for it in range(3):  # clustered positions: an unbalanced tree
        n = 20_000
        pos = np.concatenate([rng.normal([0.0, 0.2, 2.1], 0.1, (n, 3)),
                              rng.uniform([-1, 0, 2], [3, 1, 2.5], (n // 10, 3))])
        tree.record(pos, _unit(rng, pos.shape[0]), np.ones(pos.shape[0]), np.ones(pos.shape[0]))
        tree.refine(it)
    assert tree.n_leaves > 50 and tree.depth > 10
    lo, hi = tree.node_lo[0], tree.node_hi[0]
    inside = rng.uniform(lo, hi, (20_000, 3))
    inner = np.flatnonzero(tree.axis >= 0)
    nodes = rng.choice(inner, 20_000)
    on_plane = rng.uniform(tree.node_lo[nodes], tree.node_hi[nodes])
    on_plane[np.arange(20_000), tree.axis[nodes]] = tree.split[nodes]
    outside = rng.uniform(lo - 3 * (hi - lo), hi + 3 * (hi - lo), (20_000, 3))
    odd = rng.uniform(lo, hi, (60, 3))  # NaN compares as +inf in both descents
    odd[np.arange(60), np.arange(60) % 3] = np.repeat([np.nan, np.inf, -np.inf], 20)
    p = np.concatenate([inside, on_plane, outside, odd]).astype(np.float32)
    leaf_np = tree.leaf_of(p)
    g = guide_dr.SDTreeGuideDr(tree)
    leaf_dr = np.array(g.lookup(mi.Point3f(p[:, 0], p[:, 1], p[:, 2])))
    np.testing.assert_array_equal(leaf_dr, leaf_np)
    # Independent check: a point lies in its leaf's box (closed), an outside point's clamp does.
    llo, lhi = _leaf_boxes(tree)
    c = np.clip(p[:-60].astype(np.float64), lo, hi)
    assert np.all((llo[leaf_np[:-60]] <= c) & (c <= lhi[leaf_np[:-60]]))
    on = slice(20_000, 40_000)  # on a split plane: the upper child
    assert np.all(p[on][np.arange(20_000), tree.axis[nodes]]
                  >= llo[leaf_np[on]][np.arange(20_000), tree.axis[nodes]])


def test_device_binning_equals_numpy_record(mi):
    """``record_dr.deposit`` (per-cell atomic sums on the device) gives ``SDTree.record``'s
    energies, counts and drops, on a refined tree with deep DTrees and invalid records."""
    import drjit as dr

    from pipeline.render.guided.sdtree.guide_dr import SpatialTreeDr
    from pipeline.render.guided.sdtree.record_dr import PassBins, deposit

    rng = np.random.default_rng(21)

    def records(n):
        pos, d, rad, pdf = _records(rng, n)
        d[: n // 2] = d[: n // 2] * 0.05 + [0.0, 0.0, 1.0]  # a lobe: DTrees refine to depth 6
        d[: n // 2] /= np.linalg.norm(d[: n // 2], axis=1, keepdims=True)
        rad[: n // 4] *= 50.0
        bad = rng.choice(n, 40, replace=False)
        pos[bad[:10], 0] = np.nan
        rad[bad[10:20]] = -1.0
        pdf[bad[20:30]] = 0.0
        d[bad[30:]] = 0.0
        return pos.astype(np.float32), d.astype(np.float32), rad.astype(np.float32), pdf

    a = SDTree([0, 0, 0], [1, 1, 1], c=500.0)
    b = SDTree([0, 0, 0], [1, 1, 1], c=500.0)
    for it in range(3):
        pos, d, rad, pdf = records(20_000)
        valid = rng.random(pos.shape[0]) < 0.9
        dropped_np = a.record(pos[valid], d[valid], rad[valid], pdf[valid])
        if it == 1:  # one pass in two chunks: PassBins sums them before the tree sees them
            bins = PassBins(b, SpatialTreeDr(b))
            for sl in (slice(0, 7000), slice(7000, None)):
                bins.add(mi.Point3f(*pos[sl].T), mi.Vector3f(*d[sl].T), mi.Float(rad[sl]),
                         mi.Float(pdf[sl].astype(np.float32)), mi.Bool(valid[sl]))
            rec, dropped = bins.flush()
        else:
            rec, dropped = deposit(b, SpatialTreeDr(b), mi.Point3f(*pos.T), mi.Vector3f(*d.T),
                                   mi.Float(rad), mi.Float(pdf.astype(np.float32)),
                                   mi.Bool(valid))
        assert dropped == dropped_np > 0
        assert rec == int(valid.sum()) - dropped
        np.testing.assert_array_equal(_counts(b), _counts(a))
        for ta, tb in zip(a.building, b.building, strict=True):
            np.testing.assert_allclose(tb.energy, ta.energy, rtol=2e-4, atol=1e-6)
        a.refine(it)
        b.refine(it)
        assert b.n_leaves == a.n_leaves > 1
    assert max(t.max_depth for t in b.sampling) == 6
    np.testing.assert_allclose(b.to_grids(), a.to_grids(), rtol=1e-3, atol=1e-9)
    dr.sync_thread()
    with pytest.raises(ValueError):
        deposit(a, SpatialTreeDr(SDTree([0, 0, 0], [1, 1, 1])), mi.Point3f(0.5),
                mi.Vector3f(0, 0, 1), mi.Float(1.0), mi.Float(1.0), mi.Bool(True))


def test_learned_alpha_is_the_argmin_and_is_inherited():
    tree = SDTree([0, 0, 0], [1, 1, 1], c=100.0, margin=0.0, alpha=0.5, min_alpha_records=10)
    g = tree.alpha_grid
    assert g[0] == 0.0 and g[-1] <= 0.8
    m = np.zeros((1, 2, g.size))
    m[0, 0] = (g - 0.3) ** 2 + 1.0        # diffuse class: minimum at 0.3
    m[0, 1] = np.linspace(1.0, 2.0, g.size)
    m[0, 1, 0] = np.inf                     # glossy class: 0 cannot sample it; then 0.1
    tree.record_moments(m, np.array([[10, 10]]))
    np.testing.assert_allclose(tree.learned_alpha(), [[0.3, 0.1]])
    tree.record(*_records(np.random.default_rng(3), 150))
    tree.refine(0)                          # 150 > 100 records: two children inherit
    assert tree.n_leaves == 2
    np.testing.assert_allclose(tree.alpha, [[0.3, 0.1], [0.3, 0.1]])
    assert tree.moments.shape == (2, 2, g.size) and not tree.moments.any()
    few = SDTree([0, 0, 0], [1, 1, 1], alpha=0.5, min_alpha_records=10)
    few.record_moments(m, np.array([[9, 10]]))  # too few diffuse records: keeps 0.5
    np.testing.assert_allclose(few.learned_alpha(), [[0.5, 0.1]])
    with pytest.raises(ValueError):
        few.record_moments(m[:, :1], np.array([[1]]))


@pytest.mark.parametrize("guide_kind, expected", [("matched", 0.8), ("wrong", 0.0)])
def test_device_moments_pick_the_alpha_that_helps(mi, guide_kind, expected):
    """Records drawn from the BSDF (uniform sphere, alpha 0 in use) of an integrand that is one
    lobe: a guide proportional to it is worth the largest alpha, a guide that gives the lobe no
    density is worth none, and the importance-weighted moments of ``deposit`` say so."""
    from pipeline.render.guided.sdtree.guide_dr import SpatialTreeDr
    from pipeline.render.guided.sdtree.record_dr import deposit

    rng = np.random.default_rng(5)
    n = 40_000
    d = _unit(rng, n)
    pb = np.full(n, 1.0 / FOUR_PI)
    lobe = np.maximum(d[:, 2], 0.0) ** 8
    lobe_pdf = lobe * 9.0 / (2.0 * np.pi)  # normalized cos^8 lobe over the sphere
    pg = lobe_pdf if guide_kind == "matched" else np.where(d[:, 2] > 0, 0.0, 1.0 / (2 * np.pi))
    c2 = (lobe / pb) ** 2                   # the vertex estimate drawn from pb, squared
    tree = SDTree([0, 0, 0], [1, 1, 1], min_alpha_records=100)
    f = lambda x: mi.Float(np.asarray(x, np.float32))  # noqa: E731
    pos = rng.random((n, 3)).astype(np.float32)
    sel = {"c2": f(c2), "pg": f(pg), "pb": f(pb), "eligible": mi.Bool(np.ones(n, bool)),
           "glossy": mi.Bool(np.zeros(n, bool))}
    deposit(tree, SpatialTreeDr(tree), mi.Point3f(*pos.T), mi.Vector3f(*d.T.astype(np.float32)),
            f(lobe), f(pb), mi.Bool(np.ones(n, bool)), sel)
    assert tree.moment_counts.tolist() == [[n, 0]]
    learned = tree.learned_alpha()
    assert learned[0, 0] == pytest.approx(expected)
    assert learned[0, 1] == 0.5             # no glossy records: the default stays
    # The estimate is the analytic second moment (matched guide, alpha 0.8) within noise.
    if guide_kind == "matched":
        mix = 0.8 * lobe_pdf + 0.2 * pb
        exact = np.mean(c2 * pb / mix)      # the same importance-weighted sum in float64
        assert tree.moments[0, 0, -1] / n == pytest.approx(exact, rel=1e-3)


# -- the Dr.Jit guide ------------------------------------------------------------------------------


def _draw(mi, g, leaf: int, n: int, seed: int):
    rng = np.random.default_rng(seed)
    s = rng.random((3, n)).astype(np.float32)
    return (mi.UInt32(np.full(n, leaf, dtype=np.uint32)), mi.Float(s[0]),
            mi.Point2f(s[1], s[2]))


def _leaves(tree: SDTree) -> list[int]:
    return [0, tree.n_leaves // 2, tree.n_leaves - 1]


def test_sample_matches_pdf_chi2(mi, guide_dr, trained_bg):
    g = guide_dr.SDTreeGuideDr(trained_bg)
    n, bins = 1_000_000, 32
    for leaf in _leaves(trained_bg):
        assert trained_bg.sampling[leaf].max_depth >= 5  # a concentrated lobe
        assert g.probs[leaf].max() > 50 / RES**2
        d, pdf = g.sample(*_draw(mi, g, leaf, n, leaf))
        u, v = dir_to_square(_np(d))  # float64 map: independent of the Dr.Jit one
        obs = np.histogram2d(u, v, bins=bins, range=((0, 1), (0, 1)))[0]
        expected = g.probs[leaf].reshape(bins, RES // bins, bins, RES // bins).sum(axis=(1, 3))
        p, dof = chi2_pvalue(obs, expected * n)
        assert p > sidak(0.01, 3), (leaf, p, dof)
        # The returned pdf is the table density of the sampled cell (up to round-trip edges).
        k = np.floor(u * RES).astype(int) * RES + np.floor(v * RES).astype(int)
        ref = (g.probs[leaf] * RES**2 / FOUR_PI).astype(np.float32)[k]
        assert np.mean(np.array(pdf) != ref) < 1e-4


def test_sample_square_chi2_with_empty_cells(mi, guide_dr, trained):
    g = guide_dr.SDTreeGuideDr(trained)
    n = 1_000_000
    for leaf in _leaves(trained):
        assert np.mean(g.probs[leaf] == 0) > 0.5  # many cells are never sampled
        uv, k = g.sample_square(*_draw(mi, g, leaf, n, 100 + leaf))
        uv, k = _np(uv), np.array(k)
        iu, iv = np.floor(uv[:, 0] * RES).astype(int), np.floor(uv[:, 1] * RES).astype(int)
        np.testing.assert_array_equal(iu * RES + iv, k)  # the point lies inside its cell
        obs = np.bincount(k, minlength=RES**2)
        p, dof = chi2_pvalue(obs, g.probs[leaf] * n)  # p = 0 if an empty cell is hit
        assert p > sidak(0.01, 3), (leaf, p, dof)


def test_sample_square_cell_edges(mi, guide_dr, trained):
    """s1 on a CDF value picks the next cell: cell k owns [cdf[k-1], cdf[k]), never an empty one."""
    g = guide_dr.SDTreeGuideDr(trained)
    leaf = _leaves(trained)[1]
    cdf = np.cumsum(g.probs[leaf]).astype(np.float32)
    s1 = np.unique(np.concatenate([[0.0], cdf[cdf < 1]])).astype(np.float32)
    n = s1.shape[0]
    assert n > 10 and g.probs[leaf][0] == 0
    _, k = g.sample_square(mi.UInt32(np.full(n, leaf, dtype=np.uint32)), mi.Float(s1),
                           mi.Point2f(np.full(n, 0.5, np.float32), np.full(n, 0.5, np.float32)))
    k = np.array(k)
    lower = np.concatenate([[0.0], cdf])[k]
    assert np.all(g.probs[leaf][k] > 0)
    assert np.all((lower <= s1) & (s1 < cdf[k]))


def test_bucketed_cell_search_equals_a_full_search(mi, guide_dr, trained):
    """The cell search restricted to the sample's bucket finds exactly the cell a binary search
    over the whole CDF row would, also on bucket edges, CDF values and their float neighbours,
    in every leaf (peaked, empty-celled and uniform rows)."""
    g = guide_dr.SDTreeGuideDr(trained)
    cells = g.resolution ** 2
    cdf = np.asarray(g.cdf, dtype=np.float32).reshape(g.n_leaves, cells)
    lo, hi = guide_dr.cell_ranges(cdf)
    assert np.all(lo <= hi) and hi.max() <= cells - 1
    assert np.mean(hi - lo) < 4  # the point: a short search for most buckets
    rng = np.random.default_rng(41)
    edges = np.arange(cells, dtype=np.float32) / cells
    for leaf in range(g.n_leaves):
        row = cdf[leaf]
        s1 = np.concatenate([rng.random(2000, dtype=np.float32), edges, row[row < 1],
                             np.nextafter(edges[1:], np.float32(0)),
                             np.nextafter(row[row < 1], np.float32(0))]).astype(np.float32)
        s1 = s1[(s1 >= 0) & (s1 < 1)]
        n = s1.shape[0]
        _, k = g.sample_square(mi.UInt32(np.full(n, leaf, dtype=np.uint32)), mi.Float(s1),
                               mi.Point2f(np.full(n, 0.5, np.float32),
                                          np.full(n, 0.5, np.float32)))
        want = np.minimum(np.searchsorted(row, s1, side="right"), cells - 1)
        np.testing.assert_array_equal(np.array(k), want)


def test_pdf_integrates_to_one(mi, guide_dr, trained):
    g = guide_dr.SDTreeGuideDr(trained)
    c = (np.arange(RES) + 0.5) / RES
    uu, vv = np.meshgrid(c, c, indexing="ij")
    d = square_to_dir(uu.ravel(), vv.ravel()).astype(np.float32)
    m = trained.n_leaves
    dd = np.tile(d, (m, 1))
    leaf = mi.UInt32(np.repeat(np.arange(m, dtype=np.uint32), RES**2))
    pdf = np.array(g.pdf(leaf, mi.Vector3f(dd[:, 0], dd[:, 1], dd[:, 2]))).reshape(m, -1)
    # pdf is constant per cell: the sum over cell centres times the cell solid angle is exact.
    np.testing.assert_allclose(pdf.sum(axis=1) * FOUR_PI / RES**2, 1.0, atol=1e-3)
    np.testing.assert_allclose(pdf * FOUR_PI / RES**2, g.probs, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(g.square_pdf_image(3), g.probs[3].reshape(RES, RES) * RES**2)
    # Monte Carlo with uniform directions on one leaf.
    rng = np.random.default_rng(14)
    n = 1_000_000
    dirs = _unit(rng, n).astype(np.float32)
    f = np.array(g.pdf(mi.UInt32(np.full(n, 5, dtype=np.uint32)),
                       mi.Vector3f(dirs[:, 0], dirs[:, 1], dirs[:, 2]))) * FOUR_PI
    assert abs(f.mean() - 1.0) < 5 * f.std() / np.sqrt(n)


def test_untrained_guide_is_uniform(mi, guide_dr):
    tree = SDTree([0, 0, 0], [1, 1, 1])
    tree.refine(0)  # nothing recorded: still uniform
    g = guide_dr.SDTreeGuideDr(tree)
    rng = np.random.default_rng(15)
    n = 200_000
    p = rng.random((n, 3)).astype(np.float32)
    dirs = _unit(rng, n).astype(np.float32)
    leaf = g.lookup(mi.Point3f(p[:, 0], p[:, 1], p[:, 2]))
    pdf = np.array(g.pdf(leaf, mi.Vector3f(dirs[:, 0], dirs[:, 1], dirs[:, 2])))
    np.testing.assert_allclose(pdf, 1 / FOUR_PI, rtol=1e-6)
    d, spdf = g.sample(*_draw(mi, g, 0, n, 16))
    np.testing.assert_allclose(np.array(spdf), 1 / FOUR_PI, rtol=1e-6)
    obs = np.histogram(_np(d)[:, 0], bins=40, range=(-1, 1))[0]
    assert chi2_pvalue(obs, np.full(40, n / 40))[0] > 0.01


def _walk(g, p, sampler):
    """Four guided steps per lane in one symbolic loop (dr.syntax: no closures)."""
    import drjit as dr
    import mitsuba as mi

    i = mi.UInt32(0)
    err = mi.Float(0.0)
    total = mi.Float(0.0)
    while i < 4:
        leaf = g.lookup(p, i < 4)
        d, pdf = g.sample(leaf, sampler, mi.Point2f(sampler, 1 - sampler), i < 4)
        err += dr.abs(pdf - g.pdf(leaf, d))
        total += pdf
        p = mi.Point3f(dr.fma(d, 0.1, p))  # moves to other leaves
        sampler = dr.fma(sampler, 7.31, 0.17)
        sampler -= dr.floor(sampler)
        i += 1
    return err, total


def test_guide_traces_in_symbolic_loop(mi, guide_dr, trained):
    import drjit as dr

    g = guide_dr.SDTreeGuideDr(trained)
    rng = np.random.default_rng(17)
    p0 = rng.random((1000, 3)).astype(np.float32)
    walk = dr.syntax(_walk)
    with dr.scoped_set_flag(dr.JitFlag.SymbolicLoops, True):
        err, total = walk(g, mi.Point3f(p0[:, 0], p0[:, 1], p0[:, 2]),
                          mi.Float(rng.random(1000)))
    assert np.all(np.array(err) == 0) and np.all(np.array(total) > 0)


def test_voxel_grid_starts_the_descent_at_leaves_and_uses_the_tree_splits():
    from pipeline.render.guided.sdtree.voxels import start_nodes

    rng = np.random.default_rng(31)
    tree = SDTree([-1, 0, 2], [3, 1, 2.5], c=400.0)
    for it in range(3):
        pos = rng.normal([0.0, 0.2, 2.1], 0.2, (30_000, 3))
        tree.record(pos, _unit(rng, pos.shape[0]), np.ones(len(pos)), np.ones(len(pos)))
        tree.refine(it)
    assert 6 < tree.depth <= 18
    bounds, lo, scale, start = start_nodes(tree, 6)
    assert bounds.shape == (3, 65) and start.shape == (64 ** 3,)
    assert np.isneginf(bounds[:, 0]).all() and np.isposinf(bounds[:, -1]).all()
    inner = np.flatnonzero((tree.axis >= 0) & (tree.node_depth < 18))
    for n in inner:  # every split the grid resolves is one of its boundaries, bit for bit
        assert tree.split[n] in bounds[tree.axis[n]]
    assert np.all(tree.axis[start] < 0)  # depth <= 18: every voxel starts at its leaf
    # The voxel's own box lies in its start node's box.
    r = np.arange(64)
    ijk = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    vlo = np.stack([np.where(ijk[:, a] == 0, lo[a], bounds[a][ijk[:, a]]) for a in range(3)], 1)
    assert np.all(tree.node_lo[start] <= vlo + 1e-6)


def test_voxel_grid_falls_back_to_the_plain_descent_on_a_box_of_few_ulps(mi, guide_dr):
    from pipeline.render.guided.sdtree.voxels import start_nodes

    rng = np.random.default_rng(32)
    lo = np.array([3e4, 3e4, 3e4])
    tree = SDTree(lo, lo + 0.05, c=20.0)  # float32 spacing at 3e4 is ~0.002: ~1 ulp a voxel
    for it in range(3):
        pos = lo + rng.random((5_000, 3)) * 0.05
        tree.record(pos, _unit(rng, 5_000), np.ones(5_000), np.ones(5_000))
        tree.refine(it)
    assert tree.n_leaves > 4
    *_, start = start_nodes(tree, 6)
    assert not start.any()  # every voxel starts at the root
    p = (lo + rng.random((20_000, 3)) * 0.05).astype(np.float32)
    g = guide_dr.SDTreeGuideDr(tree)
    np.testing.assert_array_equal(np.array(g.lookup(mi.Point3f(*p.T))), tree.leaf_of(p))
