"""A tile's state and the two actions on a block (paper section 5.1; DESIGN.md sections 3 and 6).

The state of a tile is its hierarchy (``directions.Hierarchy``), the samples in every leaf (per
pixel: their sum, sum of squares, how many were drawn and how many were above the pixel's
surface) and, kept up to date from them, every block's statistics per pixel: the mean RGB
radiance, the sample variance averaged over RGB, the samples traced and drawn. An internal block's
are the area-weighted combination of its 16 children's (the law of total variance for the
variance), what uniform samples over the block would estimate - the R^j features the networks
were trained on. A leaf's mean divides by the samples drawn (those below the surface are zeros).

Actions on a leaf j with ``spb`` samples per block:

- **resample**: ``spb`` more samples in j (its samples double; the ones it has are kept);
- **refine**: j becomes internal and each of its 16 children gets ``spb`` new samples.

Limits (``Limits``, from the manifest's ``hierarchy``): depth <= max_depth, at most
max_samples_per_block samples per block, at most max_actions actions per tile. Pixels can be
stopped (``live``): they get no new samples; a child made by refining at a stopped pixel inherits
its parent's mean and variance with no samples of its own.

Every action of a step, over all tiles, is traced in one batch (``perform``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.adaptive.source import Request, SampleSource, Sums
from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy
from pipeline.imaging import LUMINANCE

RESAMPLE, REFINE = 0, 1
BLOCK_STOP_SAMPLES = 4
"""The samples a block holds at a pixel before ``block_stop`` may stop it there."""
ACTIONS = ("resample", "refine")


@dataclass(frozen=True)
class Limits:
    max_depth: int = 5
    max_spb: int = 16
    max_actions: int = 100

    @classmethod
    def from_manifest(cls, hierarchy) -> Limits:
        return cls(hierarchy.max_depth, hierarchy.max_samples_per_block, hierarchy.max_actions)


@dataclass
class Stats:
    """One block's statistics per pixel (P = the tile's pixels)."""

    mean: np.ndarray
    """(P, 3) float64 mean RGB radiance."""
    var: np.ndarray
    """(P,) sample variance averaged over RGB (0 with fewer than 2 samples)."""
    count: np.ndarray
    """(P,) samples traced (above the pixel's surface)."""
    drawn: np.ndarray
    """(P,) samples drawn."""


class TileState:
    """The state of one tile (module docstring)."""

    def __init__(self, tile: int, pixels: int, valid: np.ndarray, limits: Limits) -> None:
        self.tile, self.pixels, self.limits = tile, pixels, limits
        self.valid = np.asarray(valid, bool)
        self.live = self.valid.copy()
        self.block_stop = 0.0
        """A block gets no new samples at a pixel whose estimated irradiance it carries less
        than this share of (``share``; 0: none)."""
        self.hierarchy = Hierarchy()
        self.spb: dict[int, int] = {}
        self._sum: dict[int, np.ndarray] = {}
        self._sq: dict[int, np.ndarray] = {}
        self._drawn: dict[int, np.ndarray] = {}
        self._count: dict[int, np.ndarray] = {}
        self._prior: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.stats: dict[int, Stats] = {}
        self.actions = 0
        self.samples = np.zeros(pixels)
        """(P,) every sample drawn at each pixel, those of refined leaves included."""
        self.history: list[tuple[int, int]] = []
        """(leaf key, action) in the order taken."""

    def copy(self) -> TileState:
        """An independent state with the same samples (block arrays are shared, never
        modified in place)."""
        st = TileState.__new__(TileState)
        st.__dict__.update(self.__dict__)
        for name in ("spb", "_sum", "_sq", "_drawn", "_count", "_prior", "stats"):
            setattr(st, name, dict(getattr(self, name)))
        st.hierarchy = self.hierarchy.copy()
        st.live = self.live.copy()
        st.history = list(self.history)
        return st

    # queries -----------------------------------------------------------------------------------
    def leaf_keys(self) -> np.ndarray:
        return B.block_key(*self.hierarchy.leaves)

    def valid_actions(self, key: int) -> tuple[bool, bool]:
        """(resample allowed, refine allowed) for leaf ``key`` under the limits."""
        d = int(B.unpack_key(key)[0])
        return 2 * self.spb[key] <= self.limits.max_spb, d < self.limits.max_depth

    def parent_stats(self, key: int) -> Stats:
        d, iu, iv = (int(x) for x in B.unpack_key(key))
        pd, pu, pv = B.parent(d, iu, iv)
        return self.stats[int(B.block_key(pd, pu, pv))]

    def children_stats(self, key: int) -> Stats:
        """The 16 children of internal block ``key`` stacked: mean (P, 16, 3), others (P, 16)."""
        kids = [self.stats[int(k)] for k in _child_keys(key)]
        return Stats(np.stack([k.mean for k in kids], 1), np.stack([k.var for k in kids], 1),
                     np.stack([k.count for k in kids], 1), np.stack([k.drawn for k in kids], 1))

    def share(self, key: int) -> np.ndarray:
        """(P,) the share of each pixel's estimated irradiance block ``key`` carries: its mean
        luminance times its area over the whole square's (directions are uniform over the
        square, so area-weighted means are irradiance up to pi)."""
        d = int(B.unpack_key(key)[0])
        own = np.maximum(self.stats[key].mean @ LUMINANCE, 0.0) * float(B.block_area(d))
        root = np.maximum(self.stats[0].mean @ LUMINANCE, 0.0)
        return np.where(root > 0, own / np.maximum(root, 1e-300), 1.0)

    def wants(self, key: int) -> np.ndarray:
        """(P,) bool: the pixels where block ``key`` gets new samples: live, and (with
        ``block_stop``) carrying at least that share of the pixel's irradiance."""
        if self.block_stop <= 0:
            return self.live.copy()
        # A block is judged on at least BLOCK_STOP_SAMPLES samples: one sample that missed a
        # small light says 0, and a rule on that alone would never look there again.
        young = self.stats[key].drawn < BLOCK_STOP_SAMPLES
        return self.live & (young | (self.share(key) >= self.block_stop))

    def max_depth_inside(self, key: int) -> int:
        return self.hierarchy.max_depth_inside(*(int(x) for x in B.unpack_key(key)))

    # updates -----------------------------------------------------------------------------------
    def _add(self, key: int, sums: Sums) -> None:
        if key not in self._sum:
            self._sum[key] = np.zeros((self.pixels, 3))
            self._sq[key] = np.zeros((self.pixels, 3))
            self._drawn[key] = np.zeros(self.pixels)
            self._count[key] = np.zeros(self.pixels)
        # New arrays, never in place: copies of a state share the arrays of its blocks.
        self._sum[key] = self._sum[key] + sums.sum
        self._sq[key] = self._sq[key] + sums.sq
        self._drawn[key] = self._drawn[key] + sums.drawn
        self._count[key] = self._count[key] + sums.traced
        self.samples = self.samples + sums.drawn

    def _leaf_stats(self, key: int) -> Stats:
        s, q, n, c = self._sum[key], self._sq[key], self._drawn[key], self._count[key]
        safe = np.maximum(n, 1)
        mean = s / safe[:, None]
        with np.errstate(invalid="ignore"):
            var = np.where(n >= 2, np.maximum(q - s * s / safe[:, None], 0).mean(-1)
                           / np.maximum(n - 1, 1), 0.0)
        if key in self._prior:  # stopped pixels: the parent's statistics, no samples
            pm, pv = self._prior[key]
            mean = np.where((n > 0)[:, None], mean, pm)
            var = np.where(n > 0, var, pv)
        return Stats(mean, var, c.copy(), n.copy())

    def _update_ancestors(self, key: int) -> None:
        d, iu, iv = (int(x) for x in B.unpack_key(key))
        while d > 0:
            d, iu, iv = d - 1, iu // B.SPLIT, iv // B.SPLIT
            pk = int(B.block_key(d, iu, iv))
            self.stats[pk] = _combine(self.children_stats(pk))

    def _set_leaf(self, key: int) -> None:
        self.stats[key] = self._leaf_stats(key)

    def refresh(self) -> None:
        """Every internal block's statistics from the leaves (after building a state)."""
        for d, iu, iv in zip(*(a[::-1] for a in self.hierarchy.internal), strict=True):
            k = int(B.block_key(d, iu, iv))
            self.stats[k] = _combine(self.children_stats(k))


def _child_keys(key: int) -> np.ndarray:
    d, iu, iv = B.unpack_key(key)
    return B.block_key(*B.children(d, iu, iv))


def _combine(kids: Stats) -> Stats:
    """A block from its 16 children (equal areas): mean, total variance, counts."""
    m = kids.mean.mean(1)
    spread = ((kids.mean - m[:, None]) ** 2).mean(-1)
    return Stats(m, (kids.var + spread).mean(1), kids.count.sum(1), kids.drawn.sum(1))


def initial_states(source: SampleSource, limits: Limits, depth: int = 1,
                   spb: int | Sequence[int] = 1, tiles: Sequence[int] | None = None
                   ) -> list[TileState]:
    """Uniform states at ``depth`` with ``spb`` samples in every block (one value, or one per
    tile), for the tiles ``tiles`` (default: all) of the source, traced in one batch."""
    ti = source.tiles
    tiles = list(range(ti.tiles)) if tiles is None else list(tiles)
    spbs = [int(spb)] * len(tiles) if np.isscalar(spb) else [int(s) for s in spb]
    states, requests, where = [], [], []
    for t, s in zip(tiles, spbs, strict=True):
        st = TileState(t, ti.pixels, ti.valid[t], limits)
        st.hierarchy = Hierarchy.uniform(depth)
        for k in st.leaf_keys().tolist():
            d, iu, iv = (int(x) for x in B.unpack_key(k))
            st.spb[k] = s
            requests.append(Request(t, d, iu, iv, st.live, s))
            where.append((st, k))
        states.append(st)
    for (st, k), sums in zip(where, source.trace(requests), strict=True):
        st._add(k, sums)
        st._set_leaf(k)
    for st in states:
        st.refresh()
    return states


def perform(actions: Sequence[tuple[TileState, int, int]], source: SampleSource) -> None:
    """Take every (state, leaf key, action) at once: one tracing batch for all of them. A state
    may take several actions, on distinct leaves (none inside another's children)."""
    requests, where = [], []
    for st, key, action in actions:
        d, iu, iv = (int(x) for x in B.unpack_key(key))
        s = st.spb[key]
        ok_resample, ok_refine = st.valid_actions(key)
        if action == RESAMPLE:
            if not ok_resample:
                raise ValueError(f"tile {st.tile}: block {(d, iu, iv)} has {s} samples per "
                                 f"block; doubling passes the limit {st.limits.max_spb}")
            requests.append(Request(st.tile, d, iu, iv, st.wants(key), s))
            where.append((st, key))
        elif action == REFINE:
            if not ok_refine:
                raise ValueError(f"tile {st.tile}: block {(d, iu, iv)} is at the maximum depth "
                                 f"{st.limits.max_depth}")
            parent = st.stats[key]
            mask = st.wants(key)
            st.hierarchy.refine(d, iu, iv)
            for ck in _child_keys(key).tolist():
                cd, cu, cv = (int(x) for x in B.unpack_key(ck))
                st.spb[ck] = s
                st._prior[ck] = (parent.mean, parent.var)
                requests.append(Request(st.tile, cd, cu, cv, mask, s))
                where.append((st, ck))
            for dct in (st._sum, st._sq, st._drawn, st._count, st._prior):
                dct.pop(key, None)
            del st.spb[key]
        else:
            raise ValueError(f"unknown action {action!r}")
        st.actions += 1
        st.history.append((key, action))
    for (st, k), sums in zip(where, source.trace(requests), strict=True):
        st._add(k, sums)
        st._set_leaf(k)
    for st, key, action in actions:
        if action == RESAMPLE:
            st.spb[key] *= 2
            st._update_ancestors(key)
        else:
            st._update_ancestors(int(_child_keys(key)[0]))
