"""The SD-tree of Mueller, Gross & Novak, "Practical Path Guiding for Efficient Light-Transport
Simulation" (EGSR 2017): numpy data structures for building, recording and refining.

* Directions use Mueller's cylindrical, area-preserving map of the sphere to the unit square,
  ``u = (cos_theta + 1) / 2`` (cos_theta = world z), ``v = phi / (2 pi)`` in [0, 1); a density
  over the square is a solid-angle density times 4 pi.
* ``DTree`` is a directional quadtree over that square. Nodes live in flat arrays; node 0 is the
  root; the 4 children of a node are consecutive (quadrant ``q = bu + 2 bv``, ``bu``/``bv`` = upper
  half in u/v). Energy is recorded at the leaves only; subtree sums are computed on demand.
* ``SDTree`` is a binary spatial tree over a box (Mueller: the scene box made a cube); a node
  splits at its middle, the axis cycling x, y, z with depth. Every spatial leaf owns two DTrees:
  ``sampling`` (what the integrator guides with: last pass's recorded energies on last pass's
  structure, exactly Mueller's ``DTreeWrapper``) and ``building`` (what this pass records into).

Every spatial leaf also has a guide selection probability per lobe class (``alpha``, (n_leaves,
2): diffuse only / with a glossy lobe), learned from second-moment estimates at the candidates of
``alpha_grid`` that a pass adds (``record_moments``; ``record_dr`` computes them).

One training pass: ``SDTree.record`` deposits ``radiance / pdf`` samples (or ``record_grids``
the same already binned per cell, and ``record_moments``); ``SDTree.refine(k)`` at the end of
pass k (sec. 5.3 and 5.2 of the paper, in Mueller's order; first every leaf's alpha becomes the
argmin of its moments, ``learned_alpha``, which split children inherit)

1. splits every spatial leaf whose pass sample count exceeds ``c * sqrt(2**k)``; as in Mueller's
   implementation each child inherits a copy of both DTrees and half of the count, and splitting
   recurses while a child's half still exceeds the threshold (``max_spatial_leaves`` caps it);
2. per leaf, the building DTree becomes the sampling DTree, and the new building DTree is the
   structure rebuilt from those energies (``DTree.rebuilt``), with zero energy.

A DTree with zero or non-finite total energy (never recorded, or only zero-radiance samples) is
the uniform distribution. Leaves that were recorded but received no energy have probability 0:
the integrator mixes the guide with BSDF sampling, which covers them. Nothing here is random.
"""

from __future__ import annotations

import heapq

import numpy as np

FOUR_PI = 4.0 * np.pi
ALPHA_GRID = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
"""Candidate selection probabilities of the learned choice (at most 0.8: the BSDF keeps a fifth
of the samples, for the directions the guide gives no probability)."""
N_LOBE_CLASSES = 2
"""Lobe classes of the per-leaf selection probability: 0 diffuse only, 1 with a glossy lobe."""
ONE_MINUS = float(np.nextafter(np.float32(1.0), np.float32(0.0)))
"""Largest float32 below 1 (1 - 2**-24): square coordinates are clamped to [0, ONE_MINUS]."""


def dir_to_square(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World unit directions (..., 3) -> (u, v) in [0, 1) (float64; stay < 1 cast to float32)."""
    d = np.asarray(d, dtype=np.float64)
    u = np.clip((d[..., 2] + 1.0) * 0.5, 0.0, ONE_MINUS)
    v = np.arctan2(d[..., 1], d[..., 0]) / (2.0 * np.pi)
    v = np.clip(np.where(v < 0.0, v + 1.0, v), 0.0, ONE_MINUS)
    return u, v


def square_to_dir(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points of the square -> world unit directions (..., 3), float64."""
    z = 2.0 * np.asarray(u, dtype=np.float64) - 1.0
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * np.asarray(v, dtype=np.float64)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


class DTree:
    """Directional quadtree over the square (structure + recorded leaf energies).

    Arrays (one entry per node, node 0 the root): ``child`` (int32 first of 4 consecutive
    children, -1 for a leaf), ``depth`` (int32), ``u0``/``v0``/``size`` (float64, the node's
    square ``[u0, u0 + size) x [v0, v0 + size)``, size = 2**-depth), ``energy`` (float64, nonzero
    at leaves only). ``n_samples`` counts recorded samples, ``total_weight`` sums their weights.
    """

    def __init__(self, child: np.ndarray, depth: np.ndarray, u0: np.ndarray, v0: np.ndarray,
                 energy: np.ndarray | None = None, n_samples: int = 0,
                 total_weight: float = 0.0) -> None:
        self.child = np.asarray(child, dtype=np.int32)
        self.depth = np.asarray(depth, dtype=np.int32)
        self.u0 = np.asarray(u0, dtype=np.float64)
        self.v0 = np.asarray(v0, dtype=np.float64)
        self.size = np.ldexp(1.0, -self.depth)
        n = self.child.shape[0]
        self.energy = (np.zeros(n) if energy is None
                       else np.asarray(energy, dtype=np.float64).copy())
        self.n_samples = int(n_samples)
        self.total_weight = float(total_weight)

    # -- construction ---------------------------------------------------------------------------

    @classmethod
    def uniform(cls, depth: int = 1) -> DTree:
        """Complete quadtree of ``depth`` levels below the root, zero energy (Mueller starts
        with depth 1: a 2 x 2 tree)."""
        return cls(*_grow(lambda d, state: np.full(state.shape, d < depth), np.zeros(1),
                          lambda state, parent, q: state[parent], max(int(depth), 0)))

    def copy(self) -> DTree:
        return DTree(self.child, self.depth, self.u0, self.v0, self.energy, self.n_samples,
                     self.total_weight)

    # -- queries --------------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        return int(self.child.shape[0])

    @property
    def leaves(self) -> np.ndarray:
        """Indices of the leaf nodes."""
        return np.flatnonzero(self.child < 0)

    @property
    def max_depth(self) -> int:
        return int(self.depth.max())

    @property
    def total(self) -> float:
        """Sum of the recorded leaf energies."""
        return float(self.energy[self.child < 0].sum())

    @property
    def is_uniform(self) -> bool:
        """True when the distribution falls back to uniform (zero or non-finite energy)."""
        t = self.total
        return not (np.isfinite(t) and t > 0.0)

    def leaf_of(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Leaf node index (int64) of each point of the square, one descent step per level."""
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        node = np.zeros(u.shape, dtype=np.int64)
        for level in range(self.max_depth):
            c = self.child[node]
            inner = c >= 0
            if not inner.any():
                break
            scale = float(1 << (level + 1))
            bu = np.floor(u * scale).astype(np.int64) & 1
            bv = np.floor(v * scale).astype(np.int64) & 1
            node = np.where(inner, c + bu + 2 * bv, node)
        return node

    def subtree_energy(self) -> np.ndarray:
        """Energy of every node's subtree (float64); element 0 is the total."""
        s = np.where(self.child < 0, self.energy, 0.0)
        # Children always have a larger depth than their parent: sum bottom-up level by level.
        for d in range(self.max_depth - 1, -1, -1):
            inner = np.flatnonzero((self.depth == d) & (self.child >= 0))
            c = self.child[inner].astype(np.int64)
            s[inner] = s[c] + s[c + 1] + s[c + 2] + s[c + 3]
        return s

    def probabilities(self, resolution: int) -> np.ndarray:
        """(resolution, resolution) float64 probabilities of the grid cells ``[iu, iv]``, sum 1.

        A leaf of depth d <= log2(resolution) spreads its probability equally over its cells; a
        finer leaf adds into the one cell containing it. Uniform when ``is_uniform``.
        """
        level = _log2(resolution)
        if self.is_uniform:
            return np.full((resolution, resolution), 1.0 / (resolution * resolution))
        grid = np.zeros((resolution, resolution))
        leaves = self.leaves
        p = self.energy[leaves] / self.total
        for d in np.unique(self.depth[leaves]):
            sel = leaves[self.depth[leaves] == d]
            iu = np.floor(self.u0[sel] * resolution).astype(np.int64)
            iv = np.floor(self.v0[sel] * resolution).astype(np.int64)
            ps = p[self.depth[leaves] == d]
            if d <= level:
                b = 1 << (level - int(d))
                o = np.arange(b)
                grid[iu[:, None, None] + o[None, :, None], iv[:, None, None] + o[None, None, :]] = \
                    (ps / (b * b))[:, None, None]
            else:
                np.add.at(grid, (iu, iv), ps)
        return grid

    # -- recording and refinement ---------------------------------------------------------------

    def record(self, u: np.ndarray, v: np.ndarray, weight: np.ndarray) -> None:
        """Add ``weight`` (finite, >= 0: the caller filters) at the leaves containing (u, v)."""
        weight = np.asarray(weight, dtype=np.float64).ravel()
        leaf = self.leaf_of(np.ravel(u), np.ravel(v))
        self.energy += np.bincount(leaf, weights=weight, minlength=self.n_nodes)
        self.n_samples += int(weight.shape[0])
        self.total_weight += float(weight.sum())

    def record_cells(self, energy: np.ndarray, n_samples: int) -> None:
        """Add a (res, res) grid of energies over the cells ``[iu, iv]`` of the square (``res``
        a power of two with ``4**-depth`` cells no smaller than any leaf: each leaf is a union of
        cells), as ``record`` would add the samples that made it; ``n_samples`` of them."""
        energy = np.asarray(energy, dtype=np.float64)
        res = energy.shape[0]
        if energy.shape != (res, res) or self.max_depth > _log2(res):
            raise ValueError(f"record_cells: grid {energy.shape} finer than the tree's depth "
                             f"{self.max_depth} expected")
        c = (np.arange(res) + 0.5) / res
        leaf = self.leaf_of(*np.meshgrid(c, c, indexing="ij"))
        self.energy += np.bincount(leaf.ravel(), weights=energy.ravel(), minlength=self.n_nodes)
        self.n_samples += int(n_samples)
        self.total_weight += float(energy.sum())

    def rebuilt(self, rho: float = 0.01, max_depth: int = 6) -> DTree:
        """New structure refined from this tree's energies (Mueller 2017, sec. 5.2), zero energy.

        From the root (always split: the coarsest tree is 2 x 2, as Mueller's), a node of depth
        d < ``max_depth`` is split when its energy fraction of the total exceeds ``rho``. A node's
        energy is that of the node with the same square in this tree, or, below one of this
        tree's leaves, the leaf's energy times the area ratio (Mueller's ``reset``): one rebuild
        can refine several levels below an old leaf, and regions without energy coarsen. With no
        usable energy the fraction is the node's area (a complete tree where 4**-d > rho).
        """
        if max_depth < 1:
            raise ValueError(f"max_depth must be >= 1, got {max_depth}")
        sums = self.subtree_energy()
        total = sums[0]
        uniform = not (np.isfinite(total) and total > 0.0)

        # State per new node: (old node whose square contains it, whether the squares coincide).
        def split(d: int, state: np.ndarray) -> np.ndarray:
            old, same = state
            if d == 0:
                return np.ones(old.shape, dtype=bool)
            if uniform:
                return np.full(old.shape, 0.25 ** d > rho)
            area = np.where(same, 1.0, np.ldexp(1.0, 2 * (self.depth[old] - d)))
            return sums[old] * area / total > rho

        def child_state(state: np.ndarray, parent: np.ndarray, q: np.ndarray) -> np.ndarray:
            old, same = state[0][parent], state[1][parent].astype(bool)
            oc = self.child[old]
            descend = same & (oc >= 0)
            return np.stack([np.where(descend, oc + q, old), descend]).astype(np.int64)

        root = np.zeros((2, 1), dtype=np.int64)
        root[1] = 1
        return DTree(*_grow(split, root, child_state, int(max_depth)))


def _log2(resolution: int) -> int:
    level = int(resolution).bit_length() - 1
    if resolution < 1 or (1 << level) != resolution:
        raise ValueError(f"resolution must be a power of two, got {resolution}")
    return level


def _grow(split, state0: np.ndarray, child_state, max_depth: int):
    """Build a quadtree level by level (vectorized over the nodes of a level).

    ``split(d, state) -> bool mask`` decides which nodes of depth d (< max_depth) get children;
    ``child_state(state, parent_rows, q)`` gives the children's state (the last axis of ``state``
    runs over the level's nodes). Returns (child, depth, u0, v0) arrays in level order.
    """
    us, vs, splits = [np.zeros(1)], [np.zeros(1)], []
    state = state0
    for d in range(max_depth + 1):
        n = us[-1].shape[0]
        s = np.asarray(split(d, state), dtype=bool) if d < max_depth else np.zeros(n, bool)
        splits.append(s)
        parent = np.repeat(np.flatnonzero(s), 4)
        if parent.size == 0:
            break
        q = np.tile(np.arange(4), parent.size // 4)
        half = np.ldexp(1.0, -(d + 1))
        us.append(us[-1][parent] + (q & 1) * half)
        vs.append(vs[-1][parent] + (q >> 1) * half)
        state = child_state(state, parent, q)
    sizes = np.array([u.shape[0] for u in us])
    start = np.concatenate([[0], np.cumsum(sizes)])
    child = []
    for d, s in enumerate(splits):
        c = np.full(s.shape[0], -1, dtype=np.int64)
        c[s] = start[d + 1] + 4 * np.arange(int(s.sum()))
        child.append(c)
    depth = np.concatenate([np.full(n, d) for d, n in enumerate(sizes)])
    return np.concatenate(child), depth, np.concatenate(us), np.concatenate(vs)


class SDTree:
    """Spatial binary tree over a box; every leaf owns a sampling and a building DTree.

    Node arrays (one entry per spatial node, node 0 the root): ``axis`` (int32, 0/1/2, -1 for a
    leaf), ``split`` (float32 split coordinate; a point goes to the second child unless
    ``p[axis] < split``, compared in float32), ``child`` (int32 first child, children
    consecutive, -1 for a leaf), ``leaf_id`` (int32, -1 for inner nodes), ``node_lo``/``node_hi``
    (float64 (n, 3) boxes), ``node_depth``. Leaf ``i`` is node ``leaf_node[i]``; leaves are
    numbered in node order after every ``refine``.
    """

    def __init__(self, bbox_min, bbox_max, *, c: float = 12000.0, rho: float = 0.01,
                 max_dir_depth: int = 6, max_spatial_leaves: int = 4096, margin: float = 1e-3,
                 cube: bool = True, alpha: float = 0.5,
                 alpha_grid: tuple[float, ...] | None = None,
                 min_alpha_records: int = 256) -> None:
        lo = np.asarray(bbox_min, dtype=np.float64).reshape(3)
        hi = np.asarray(bbox_max, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
            raise ValueError(f"invalid box {lo} .. {hi}")
        ext = float((hi - lo).max())
        pad = margin * (ext if ext > 0 else 1.0)
        lo, hi = lo - pad, hi + pad
        if cube:  # Mueller: a cube gives nicer (isotropic) subdivisions
            hi = lo + (hi - lo).max()
        self.c = float(c)
        self.rho = float(rho)
        self.max_dir_depth = int(max_dir_depth)
        self.max_spatial_leaves = int(max_spatial_leaves)
        self.n_dropped = 0
        """Samples rejected by ``record`` since construction."""
        self.axis = np.array([-1], dtype=np.int32)
        self.split = np.zeros(1, dtype=np.float32)
        self.child = np.array([-1], dtype=np.int32)
        self.node_lo = lo[None, :].copy()
        self.node_hi = hi[None, :].copy()
        self.node_depth = np.zeros(1, dtype=np.int32)
        self.leaf_id = np.array([0], dtype=np.int32)
        self.leaf_node = np.array([0], dtype=np.int32)
        self.sampling: list[DTree] = [DTree.uniform(1)]
        self.building: list[DTree] = [DTree.uniform(1)]
        self.alpha_grid = np.asarray(ALPHA_GRID if alpha_grid is None else alpha_grid,
                                     dtype=np.float64)
        """Candidate guide selection probabilities of the learned choice (``record_grids``)."""
        self.min_alpha_records = int(min_alpha_records)
        self.alpha = np.full((1, N_LOBE_CLASSES), float(alpha))
        """(n_leaves, 2) guide selection probability per leaf and lobe class (0: diffuse only,
        1: with a glossy lobe); the constructor's ``alpha`` until a pass learns one."""
        self.moments = np.zeros((1, N_LOBE_CLASSES, self.alpha_grid.shape[0]))
        self.moment_counts = np.zeros((1, N_LOBE_CLASSES), dtype=np.int64)

    @classmethod
    def from_scene(cls, scene, **kwargs) -> SDTree:
        """SD-tree over a Mitsuba scene's bounding box."""
        bbox = scene.bbox()
        return cls(np.array(bbox.min, dtype=np.float64), np.array(bbox.max, dtype=np.float64),
                   **kwargs)

    @property
    def n_leaves(self) -> int:
        return int(self.leaf_node.shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self.axis.shape[0])

    @property
    def depth(self) -> int:
        """Deepest spatial node (the number of descent steps of a lookup)."""
        return int(self.node_depth.max())

    def threshold(self, iteration: int) -> float:
        """Mueller's spatial split threshold ``c * sqrt(2**iteration)``."""
        return self.c * float(np.sqrt(2.0 ** int(iteration)))

    def node_of(self, positions: np.ndarray, max_depth: int | None = None) -> np.ndarray:
        """Deepest spatial node (int64) containing each position (N, 3), at most ``max_depth``
        deep (None: the leaf's node).

        Comparisons are float32 like the Dr.Jit lookup (a point on a split plane goes to the upper
        child, NaN too); descending by comparisons routes a point outside the box exactly as
        clamping it into the box would.
        """
        p = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
        rows = np.arange(p.shape[0])
        node = np.zeros(p.shape[0], dtype=np.int64)
        steps = self.depth if max_depth is None else min(self.depth, int(max_depth))
        for _ in range(steps):
            ax = self.axis[node]
            go = ax >= 0
            if max_depth is not None:
                go &= self.node_depth[node] < max_depth
            coord = p[rows, np.maximum(ax, 0)]
            nxt = self.child[node] + np.where(coord < self.split[node], 0, 1)
            node = np.where(go, nxt, node)
        return node

    def leaf_of(self, positions: np.ndarray) -> np.ndarray:
        """Spatial leaf id (int64) of each position (N, 3) (``node_of``)."""
        return self.leaf_id[self.node_of(positions)].astype(np.int64)

    def record(self, positions: np.ndarray, directions: np.ndarray, radiance: np.ndarray,
               pdf: np.ndarray) -> int:
        """Deposit ``radiance / pdf`` of each sample into its leaf's building DTree.

        ``positions``/``directions`` (N, 3) (directions are normalized here), ``radiance`` (N,)
        luminance >= 0, ``pdf`` (N,) solid-angle pdf > 0 of the sampled direction. A sample with
        anything non-finite, negative radiance, pdf <= 0, a zero direction, or a non-finite
        ratio is dropped. Zero-radiance samples count. Returns the number dropped.
        """
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        rad = np.asarray(radiance, dtype=np.float64).ravel()
        pdf = np.asarray(pdf, dtype=np.float64).ravel()
        n = pos.shape[0]
        if not (dirs.shape[0] == rad.shape[0] == pdf.shape[0] == n):
            raise ValueError(f"record: {n} positions, {dirs.shape[0]} directions, "
                             f"{rad.shape[0]} radiance values, {pdf.shape[0]} pdfs")
        with np.errstate(all="ignore"):
            norm = np.sqrt(np.sum(dirs * dirs, axis=1))
            w = rad / pdf
            ok = (np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(dirs), axis=1)
                  & np.isfinite(norm) & (norm > 0) & np.isfinite(rad) & (rad >= 0)
                  & np.isfinite(pdf) & (pdf > 0) & np.isfinite(w))
            dirs = dirs[ok] / norm[ok, None]
        dropped = int(n - ok.sum())
        self.n_dropped += dropped
        leaf = self.leaf_of(pos[ok])
        u, v = dir_to_square(dirs)
        w = w[ok]
        # Group by leaf (one sort), then one vectorized record per leaf that has samples.
        order = np.argsort(leaf, kind="stable")
        counts = np.bincount(leaf, minlength=self.n_leaves)
        start = np.concatenate([[0], np.cumsum(counts)])
        for i in np.flatnonzero(counts):
            sel = order[start[i]:start[i + 1]]
            self.building[i].record(u[sel], v[sel], w[sel])
        return dropped

    def record_moments(self, moments: np.ndarray, counts: np.ndarray) -> None:
        """Add a pass's second-moment estimates (n_leaves, 2, len(alpha_grid)) of the eligible
        vertices' one-sample estimators at each candidate alpha, from ``counts`` (n_leaves, 2)
        eligible records (``record_dr.deposit``)."""
        moments = np.asarray(moments, dtype=np.float64)
        counts = np.asarray(counts).astype(np.int64)
        if moments.shape != self.moments.shape or counts.shape != self.moment_counts.shape:
            raise ValueError(f"record_moments: {moments.shape} and {counts.shape} for "
                             f"{self.moments.shape}")
        self.moments += moments
        self.moment_counts += counts

    def learned_alpha(self) -> np.ndarray:
        """(n_leaves, 2) the argmin over ``alpha_grid`` of the recorded second moments where a
        leaf and class has ``min_alpha_records`` eligible records (ties: the smaller alpha), the
        current alpha elsewhere. A candidate whose moment is not finite (it could not sample
        a direction that carried light) is never chosen."""
        m = np.where(np.isfinite(self.moments), self.moments, np.inf)
        best = self.alpha_grid[np.argmin(m, axis=-1)]
        ok = (self.moment_counts >= self.min_alpha_records) & np.isfinite(m.min(axis=-1))
        return np.where(ok, best, self.alpha)

    def record_grids(self, energy: np.ndarray, counts: np.ndarray, dropped: int = 0) -> None:
        """Deposit a pass's records already binned per leaf (``record_dr.deposit``): ``energy``
        (n_leaves, res, res) sums of ``radiance / pdf`` over the grid cells at res =
        ``2**max_dir_depth``, ``counts`` (n_leaves,) samples per leaf, ``dropped`` rejected
        samples. The same DTree energies as ``record`` of those samples (up to float32 sums)."""
        energy = np.asarray(energy, dtype=np.float64)
        counts = np.asarray(counts).astype(np.int64).ravel()
        res = 1 << self.max_dir_depth
        if energy.shape != (self.n_leaves, res, res) or counts.shape != (self.n_leaves,):
            raise ValueError(f"record_grids: energy {energy.shape}, counts {counts.shape} for "
                             f"{self.n_leaves} leaves at {res} x {res}")
        for i in np.flatnonzero(counts):
            self.building[i].record_cells(energy[i], int(counts[i]))
        self.n_dropped += int(dropped)

    def refine(self, iteration: int) -> None:
        """End of training pass ``iteration``: split spatial leaves, then rebuild the DTrees."""
        thr = self.threshold(iteration)
        axis, split, child = list(self.axis), list(self.split), list(self.child)
        lo, hi, depth = list(self.node_lo), list(self.node_hi), list(self.node_depth)
        trees = {int(nd): (self.sampling[i], self.building[i])
                 for i, nd in enumerate(self.leaf_node)}
        learned = self.learned_alpha()
        alpha = {int(nd): learned[i] for i, nd in enumerate(self.leaf_node)}
        # Most-sampled leaves first, so the leaf cap goes to where the samples are.
        heap = [(-float(b.n_samples), nd) for nd, (_, b) in trees.items() if b.n_samples > thr]
        heapq.heapify(heap)
        n_leaves = len(trees)
        while heap and n_leaves < self.max_spatial_leaves:
            neg, nd = heapq.heappop(heap)
            a = int(depth[nd]) % 3
            mid = np.float32(0.5 * (lo[nd][a] + hi[nd][a]))
            if not (lo[nd][a] < mid < hi[nd][a]):
                continue  # box too thin for float32: cannot split further
            first = len(axis)
            axis[nd], split[nd], child[nd] = a, mid, first
            s, b = trees.pop(nd)
            for k in range(2):
                clo, chi = lo[nd].copy(), hi[nd].copy()
                (chi if k == 0 else clo)[a] = float(mid)
                axis.append(-1)
                split.append(np.float32(0.0))
                child.append(-1)
                lo.append(clo)
                hi.append(chi)
                depth.append(depth[nd] + 1)
                # Mueller: children copy the leaf's DTrees and get half its statistical weight.
                cb = b.copy()
                cb.n_samples = b.n_samples // 2 if k == 0 else b.n_samples - b.n_samples // 2
                trees[first + k] = (s.copy(), cb)
                alpha[first + k] = alpha[nd]
                if -neg / 2 > thr:
                    heapq.heappush(heap, (neg / 2, first + k))
            n_leaves += 1
        self.axis = np.array(axis, dtype=np.int32)
        self.split = np.array(split, dtype=np.float32)
        self.child = np.array(child, dtype=np.int32)
        self.node_lo = np.array(lo, dtype=np.float64)
        self.node_hi = np.array(hi, dtype=np.float64)
        self.node_depth = np.array(depth, dtype=np.int32)
        self.leaf_node = np.flatnonzero(self.axis < 0).astype(np.int32)
        self.leaf_id = np.full(self.n_nodes, -1, dtype=np.int32)
        self.leaf_id[self.leaf_node] = np.arange(self.n_leaves, dtype=np.int32)
        self.alpha = np.stack([alpha[int(nd)] for nd in self.leaf_node])
        self.moments = np.zeros((self.n_leaves, *self.moments.shape[1:]))
        self.moment_counts = np.zeros((self.n_leaves, N_LOBE_CLASSES), dtype=np.int64)
        self.sampling, self.building = [], []
        for nd in self.leaf_node:
            _, b = trees[int(nd)]
            self.sampling.append(b)
            self.building.append(b.rebuilt(self.rho, self.max_dir_depth))

    def to_grids(self, resolution: int | None = None) -> np.ndarray:
        """(n_leaves, res, res) float64 probabilities of each leaf's SAMPLING DTree over the grid
        cells ``[iu, iv]`` of the square (sum 1 per leaf; uniform where nothing was recorded).
        Default resolution ``2**max_dir_depth``."""
        res = 1 << self.max_dir_depth if resolution is None else int(resolution)
        return np.stack([t.probabilities(res) for t in self.sampling])
