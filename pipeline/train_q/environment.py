"""The Q-learning environment: the adaptive sampler on a groundtruth crop, with rewards from the
R-network's reconstruction against the GT (paper sections 5.1-5.2; DESIGN.md section 6).

The states, the actions and the tracing are the render-time code (``pipeline.adaptive``); new
samples are traced on demand in the crop's own scene. For a block j of a state s:

- ``r(s, a) = E_j(s) - E_j(s')`` (``truth.TileTruth.error``: relative squared error with the GT
  noise removed), where ``E_j(s)`` uses the R-network's values of the leaves inside j:
  j itself, reconstructed with its siblings (the R-network on j's parent), or after a refine its
  16 children (the R-network on j);
- the two-step target ``Q(s, a) = r(s, a) + gamma max_a' r(s', a')``, the second action on the
  same domain B_j: after a resample, resample or refine j again; after a refine, resample all 16
  children or refine all 16 (a' ranges over the actions valid under the limits; none: 0). The
  max is over the tile's sums (the action is the tile's), so every pixel's target uses the same a';
- everything per pixel, and normalized by the block's area: the network regresses
  ``Q' = Q / dom(j)``.

``evaluate`` does this for many (state, block) pairs at once: one tracing batch per step, one
R-network batch per step. ``random_walks`` makes the states of the deterministic pre-training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.adaptive.reconstruct import RModel, reconstruct_nodes
from pipeline.adaptive.source import SampleSource
from pipeline.adaptive.state import REFINE, RESAMPLE, Limits, TileState, initial_states, perform
from pipeline.adaptive.tiles import TileInputs, crop_scene, crop_tiles
from pipeline.adaptive.truth import TileTruth, tile_truth
from pipeline.directions import blocks as B
from pipeline.imaging import LUMINANCE


@dataclass
class Evaluation:
    """Both actions on one block of one state."""

    state: TileState
    key: int
    valid: np.ndarray
    """(2,) bool: resample, refine allowed."""
    reward: np.ndarray
    """(P, 2) r(s, a) per pixel (0 where invalid)."""
    target: np.ndarray
    """(P, 2) the two-step Q(s, a) per pixel (0 where invalid)."""
    noise: np.ndarray
    """(P, 2) the GT-noise standard deviation of r(s, a)."""
    successors: list[TileState | None]
    """s' after each action (None where invalid)."""

    @property
    def area(self) -> float:
        return float(B.block_area(int(B.unpack_key(self.key)[0])))


def _parent_key(key: int) -> int:
    d, iu, iv = (int(x) for x in B.unpack_key(key))
    return int(B.block_key(*B.parent(d, iu, iv)))


def _children(key: int) -> list[int]:
    return [int(k) for k in B.block_key(*B.children(*B.unpack_key(key))).tolist()]


class Environment:
    """One crop's tiles, scene, tracer and truth (call after ``init_mitsuba``)."""

    def __init__(self, mi, crop_folder: str | Path, tile: int, rmodel: RModel,
                 limits: Limits, gamma: float, max_depth: int, rays_per_batch: int,
                 seed: int) -> None:
        from pipeline.groundtruth import open_crop
        from pipeline.render.tracer import IncidentRadianceTracer

        self.crop_folder = Path(crop_folder)
        self.tiles: TileInputs = crop_tiles(crop_folder, tile)
        scene = mi.load_file(str(crop_scene(crop_folder)))
        self.tracer = IncidentRadianceTracer(scene, max(1, max_depth - 1), rays_per_batch)
        self.source = SampleSource(self.tracer, self.tiles, seed)
        crop = open_crop(crop_folder)
        self.truth: list[TileTruth] = [tile_truth(crop, self.tiles.crop_index[t])
                                       for t in range(self.tiles.tiles)]
        gt_depth = self.truth[0].depth
        if limits.max_depth > gt_depth:
            raise ValueError(f"hierarchy.max_depth {limits.max_depth} is finer than the GT "
                             f"(depth {gt_depth}); rewards need GT blocks")
        self.rmodel, self.limits, self.gamma = rmodel, limits, float(gamma)

    def initial(self, tiles: Sequence[int] | None = None, depth: int = 1) -> list[TileState]:
        return initial_states(self.source, self.limits, depth, 1, tiles)

    # errors ------------------------------------------------------------------------------------
    def _block_values(self, items: list[tuple[TileState, list[int]]]
                      ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per (state, blocks): the blocks' keys (K,) and the R-network's luminance (P, K) of
        each, reconstructed with its siblings (the R-network on its parent). Node calls of all
        items batched."""
        nodes: list[tuple[TileState, int]] = []
        slots: list[list[tuple[int, int, int]]] = []  # per item: (node index, slot, block)
        for st, blocks in items:
            entry = []
            need: dict[int, int] = {}
            for blk in blocks:
                par = _parent_key(blk)
                if par not in need:
                    need[par] = len(nodes)
                    nodes.append((st, par))
                entry.append((need[par], _children(par).index(blk), blk))
            slots.append(entry)
        recs = reconstruct_nodes(self.rmodel, self.tiles, nodes) if nodes else []
        return [(np.array([b for _, _, b in entry], np.int64),
                 np.stack([recs[i][:, s] @ LUMINANCE for i, s, _ in entry], 1))
                for entry in slots]

    def _errors(self, items: list[tuple[TileState, list[int]]]) -> list[np.ndarray]:
        """Per (state, blocks): (P,) E of those blocks with the R-network's values."""
        return [self.truth[st.tile].error(keys, vals)
                for (st, _), (keys, vals) in zip(items, self._block_values(items),
                                                 strict=True)]

    # evaluation --------------------------------------------------------------------------------
    def evaluate(self, pairs: Sequence[tuple[TileState, int]],
                 actions: Sequence[int] = (RESAMPLE, REFINE),
                 noise: bool = False) -> list[Evaluation]:
        """Both actions (or ``actions``) on every (state, leaf) pair, with two-step targets."""
        first, first_where = [], []
        for pi, (st, key) in enumerate(pairs):
            ok = st.valid_actions(key)
            for a in actions:
                if ok[a]:
                    s2 = st.copy()
                    first.append((s2, key, a))
                    first_where.append((pi, a))
        perform(first, self.source)
        succ: dict[tuple[int, int], TileState] = {(pi, a): s for (pi, a), (s, _, _) in
                                                  zip(first_where, first, strict=True)}
        second, second_where = [], []
        for (pi, a), s1 in succ.items():
            key = pairs[pi][1]
            if a == RESAMPLE:
                ok = s1.valid_actions(key)
                for a2 in (RESAMPLE, REFINE):
                    if ok[a2]:
                        s3 = s1.copy()
                        second.append([(s3, key, a2)])
                        second_where.append((pi, a, a2))
            else:
                kids = _children(key)
                oks = [s1.valid_actions(k) for k in kids]
                for a2 in (RESAMPLE, REFINE):
                    if all(o[a2] for o in oks):
                        s3 = s1.copy()
                        second.append([(s3, k, a2) for k in kids])
                        second_where.append((pi, a, a2))
        perform([x for group in second for x in group], self.source)

        # E_j before, after one action, after two: blocks of the domain B_j in each state.
        def domain(st: TileState, key: int) -> list[int]:
            return [int(k) for k in st.leaf_keys().tolist()
                    if B.contains(*B.unpack_key(key), *B.unpack_key(k))]

        items = [(st, [key]) for st, key in pairs]
        items += [(s1, domain(s1, pairs[pi][1])) for (pi, a), s1 in succ.items()]
        items += [(g[0][0], domain(g[0][0], pairs[pi][1]))
                  for g, (pi, a, a2) in zip(second, second_where, strict=True)]
        errs = self._errors(items)
        n = len(pairs)
        e0 = errs[:n]
        e1 = dict(zip(succ.keys(), errs[n:n + len(succ)], strict=True))
        e2 = dict(zip(second_where, errs[n + len(succ):], strict=True))
        out = []
        for pi, (st, key) in enumerate(pairs):
            p = st.pixels
            reward = np.zeros((p, 2))
            target = np.zeros((p, 2))
            nz = np.zeros((p, 2))
            valid = np.zeros(2, bool)
            successors: list[TileState | None] = [None, None]
            for a in actions:
                if (pi, a) not in succ:
                    continue
                valid[a] = True
                successors[a] = succ[(pi, a)]
                r = e0[pi] - e1[(pi, a)]
                nexts = [e1[(pi, a)] - e2[w] for w in e2 if w[0] == pi and w[1] == a]
                best = max(nexts, key=lambda x: float(x.sum())) if nexts else np.zeros(p)
                reward[:, a] = r
                target[:, a] = r + self.gamma * best
                if noise:
                    nz[:, a] = self._noise(st, key, succ[(pi, a)])
            out.append(Evaluation(st, key, valid, reward, target, nz, successors))
        return out

    def _noise(self, st: TileState, key: int, s1: TileState) -> np.ndarray:
        dom = [int(k) for k in s1.leaf_keys().tolist()
               if B.contains(*B.unpack_key(key), *B.unpack_key(k))]
        (ka, va), (kb, vb) = self._block_values([(st, [key]), (s1, dom)])
        return self.truth[st.tile].noise(ka, va, kb, vb)

    # states ------------------------------------------------------------------------------------
    def random_walks(self, states: list[TileState], steps: Sequence[int],
                     rng: np.random.Generator, refine_probability: float = 0.5) -> None:
        """Take ``steps[i]`` random valid actions on ``states[i]``, all states stepping together
        (one tracing batch per step)."""
        for k in range(max(steps, default=0)):
            acts = []
            for st, n in zip(states, steps, strict=True):
                if k >= n:
                    continue
                keys = st.leaf_keys()
                ok = np.array([st.valid_actions(int(x)) for x in keys])  # (L, 2)
                if not ok.any():
                    continue
                want = int(rng.random() < refine_probability)
                a = want if ok[:, want].any() else 1 - want
                cand = np.flatnonzero(ok[:, a])
                acts.append((st, int(keys[cand[rng.integers(len(cand))]]), a))
            if acts:
                perform(acts, self.source)
