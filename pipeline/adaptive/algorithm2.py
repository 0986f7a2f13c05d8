"""Algorithm 2: adaptive sampling of many tiles at once (paper section 6.2; DESIGN.md section 7).

Per tile: the initial state (depth ``initial_depth``, 1 sample per block); the Q-network on
every block; the tile's value of an action on block j is the sum over its live pixels of
``Q_i^j = Q'_i^j * dom(j)``; a max-heap of (value, block, action) per tile. Each step, every
tile that has not stopped pops its most valuable valid action (or its best ``actions_per_step``
on distinct leaves: a batching of the paper's rule, valued by the last step's Q-values), all the
popped actions are traced in one batch (``state.perform``), and only the blocks they changed are
evaluated again (the resampled block, or the 16 new children), in one Q-network call over all
tiles. A tile stops at ``max_actions`` actions, when no valid action has a positive value, or
when all its pixels have stopped; a pixel stops (gets no new samples and no say in the tile's
value) once its best action is worth less than ``stop_fraction`` of its level, in the
Q-network's units (relative squared error, so the level is 1). The paper's per-block form, a
block worth less than 0.02 % of the pixel's estimated irradiance, is ``block_stop``.

Heap entries are lazy: a popped entry whose block is no longer a leaf, or whose value has fallen
since it was pushed (pixels stopped), is dropped or pushed back with its current value.

``adaptive_sampling`` returns the final states (hierarchies and samples), the samples drawn per
pixel, and, given the R-network, its reconstruction of every leaf per pixel, with the time spent
split into tracing, the Q-network and the R-network.
"""

from __future__ import annotations

import heapq
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.adaptive.qfeatures import block_maps, tile_geometry
from pipeline.adaptive.reconstruct import RModel, leaf_values
from pipeline.adaptive.source import SampleSource
from pipeline.adaptive.state import Limits, TileState, initial_states, perform
from pipeline.directions import blocks as B
from pipeline.networks.inputs import G_CHANNELS, Normalization
from pipeline.networks.qnet import decode_q

STOP_FRACTION = 2e-4


@dataclass
class QModel:
    """A Q-network with the normalization of its G inputs."""

    net: torch.nn.Module
    norm: Normalization
    device: str = "cpu"
    max_batch: int = 64
    seconds: float = 0.0

    @torch.no_grad()
    def values(self, tiles, blocks: Sequence[tuple[TileState, int]],
               geometry: dict | None = None) -> list[np.ndarray]:
        """Per (state, leaf): (P, 2) float64 Q-values (resample, refine), not normalized (times
        the block's area).

        The first layer is linear in its inputs, so the share of the tile's 26 G channels (the
        same for every block of the tile) is computed once per tile and kept in ``geometry``
        under ``("conv", id(state))`` until the caller drops it with the tile's G maps; each
        block adds the share of its own 10 channels."""
        geometry = {} if geometry is None else geometry
        first, rest = self.net.body[0], self.net.body[1:]
        w_g, w_b = first.weight[:, :G_CHANNELS], first.weight[:, G_CHANNELS:]
        out: list[np.ndarray] = []
        for lo in range(0, len(blocks), self.max_batch):
            part = blocks[lo:lo + self.max_batch]
            x = torch.from_numpy(block_maps(part, tiles.size))
            for st, _ in part:
                if ("conv", id(st)) not in geometry:
                    if id(st) not in geometry:
                        geometry[id(st)] = tile_geometry(tiles, st, self.norm)
                    g = torch.from_numpy(geometry[id(st)][None]).to(self.device)
                    t0 = time.perf_counter()
                    geometry[("conv", id(st))] = F.conv2d(g, w_g, first.bias,
                                                          padding=first.padding)[0]
                    self.seconds += time.perf_counter() - t0
            t0 = time.perf_counter()
            shared = torch.stack([geometry[("conv", id(st))] for st, _ in part])
            y = shared + F.conv2d(x.to(self.device), w_b, None, padding=first.padding)
            y = decode_q(rest(y)).double()
            if self.device.startswith("cuda"):
                torch.cuda.synchronize()
            self.seconds += time.perf_counter() - t0
            y = y.cpu().numpy().reshape(len(part), 2, -1).transpose(0, 2, 1)
            area = B.block_area(np.array([B.unpack_key(k)[0] for _, k in part]))
            out += list(y * area[:, None, None])
        return out


@dataclass
class AdaptiveResult:
    states: list[TileState]
    trace_seconds: float
    q_seconds: float
    steps: int
    r_seconds: float = 0.0
    """Time of the R-network's reconstruction of the final hierarchies (with ``rmodel``)."""
    reconstruction: list[np.ndarray] | None = field(repr=False, default=None)
    """Per tile: (P, L, 3) the R-network's leaf values, canonical leaf order (with ``rmodel``)."""
    values: list[dict[int, np.ndarray]] = field(repr=False, default_factory=list)
    """Per tile: leaf key -> (P, 2) the last Q-values (the blocks made by a tile's last action
    under ``max_actions`` are not evaluated: nothing would use their values)."""

    @property
    def samples(self) -> np.ndarray:
        """(T, P) every sample drawn at each pixel."""
        return np.stack([st.samples for st in self.states])


def _push(heap: list, st: TileState, q: dict[int, np.ndarray], key: int) -> None:
    ok = st.valid_actions(key)
    live = st.live.astype(np.float64)
    for a in (0, 1):
        if ok[a]:
            heapq.heappush(heap, (-float(live @ q[key][:, a]), key, a))


def _pixel_stop(st: TileState, q: dict[int, np.ndarray], fraction: float) -> None:
    """Stop the pixels whose best valid action is worth less than ``fraction``: one masked
    reduction over the tile's leaves."""
    if not q:
        st.live[:] = False
        return
    keys = list(q)
    ok = np.array([st.valid_actions(k) for k in keys], bool)  # (L, 2)
    v = np.stack([q[k] for k in keys])  # (L, P, 2)
    best = np.where(ok[:, None, :], v, -np.inf).max(axis=(0, 2))
    st.live &= best >= fraction


def _pop(heap: list, st: TileState, q: dict[int, np.ndarray], taken: set[int]
         ) -> tuple[int, int, float] | None:
    """The tile's most valuable valid action on a leaf not in ``taken`` (lazy entries: a
    popped entry whose block is no longer a leaf is dropped, one whose value fell since it was
    pushed goes back with its current value)."""
    live = st.live.astype(np.float64)
    skipped = []
    pick = None
    while heap:
        neg, key, a = heapq.heappop(heap)
        if key not in q or not st.valid_actions(key)[a]:
            continue  # no longer a leaf, or the action passed a limit
        if key in taken:
            skipped.append((neg, key, a))  # the same leaf's other action: a later step
            continue
        now = float(live @ q[key][:, a])
        if heap and now < -heap[0][0] - 1e-300 and now < -neg:
            heapq.heappush(heap, (-now, key, a))  # stale: pixels stopped since
            continue
        pick = (key, a, now)
        break
    for e in skipped:
        heapq.heappush(heap, e)
    return pick


def adaptive_sampling(source: SampleSource, qmodel: QModel, limits: Limits,
                      initial_depth: int = 1, stop_fraction: float = STOP_FRACTION,
                      tiles: Sequence[int] | None = None,
                      states: list[TileState] | None = None,
                      rmodel: RModel | None = None, actions_per_step: int = 1,
                      block_stop: float = 0.0) -> AdaptiveResult:
    """Algorithm 2 on the tiles ``tiles`` of ``source`` (default all), or from ``states``;
    with ``rmodel``, the final hierarchies are reconstructed too (``reconstruct.leaf_values``).

    ``actions_per_step``: each tile takes its best k actions on distinct leaves a step, all
    valued by the Q-values of the step before (k = 1 is the paper's rule; a larger k batches
    it into fewer tracer launches). ``block_stop``: a block gets no new samples at a pixel whose
    estimated irradiance it carries less than this share of (``TileState.share``; the paper's
    0.02 %), 0 for none."""
    t_trace0, t_q0 = source.seconds, qmodel.seconds
    ti = source.tiles
    if states is None:
        states = initial_states(source, limits, initial_depth, 1, tiles)
    for st in states:
        st.block_stop = float(block_stop)
    k_max = max(1, int(actions_per_step))
    geometry: dict = {}
    blocks = [(st, int(k)) for st in states for k in st.leaf_keys().tolist()]
    qs: list[dict[int, np.ndarray]] = [{} for _ in states]
    index = {id(st): i for i, st in enumerate(states)}
    for (st, k), v in zip(blocks, qmodel.values(ti, blocks, geometry), strict=True):
        qs[index[id(st)]][k] = v
    heaps: list[list] = [[] for _ in states]
    for i, st in enumerate(states):
        _pixel_stop(st, qs[i], stop_fraction)
        for k in qs[i]:
            _push(heaps[i], st, qs[i], k)
    active = [st.valid.any() for st in states]
    steps = 0
    while True:
        chosen = []
        for i, st in enumerate(states):
            if not active[i]:
                continue
            taken: set[int] = set()
            room = min(k_max, limits.max_actions - st.actions)
            while len(taken) < room and st.live.any():
                pick = _pop(heaps[i], st, qs[i], taken)
                if pick is None or pick[2] <= 0:
                    break
                taken.add(pick[0])
                chosen.append((i, pick[0], pick[1]))
            if not taken:
                active[i] = False
        if not chosen:
            break
        perform([(states[i], k, a) for i, k, a in chosen], source)
        steps += 1
        # Geometry channels hold the radiance gradients of the samples: refresh changed tiles.
        for i, _, _ in chosen:
            geometry.pop(id(states[i]), None)
            geometry.pop(("conv", id(states[i])), None)
        changed = []
        for i, k, a in chosen:
            if a == 1:
                del qs[i][k]
            if states[i].actions >= limits.max_actions:
                active[i] = False  # done: its new blocks' values would never be used
                continue
            if a == 0:
                changed.append((states[i], k))
            else:
                kids = B.block_key(*B.children(*B.unpack_key(k))).tolist()
                changed += [(states[i], int(c)) for c in kids]
        for (st, k), v in zip(changed, qmodel.values(ti, changed, geometry) if changed else [],
                              strict=True):
            i = index[id(st)]
            qs[i][k] = v
        for i in {i for i, _, _ in chosen if active[i]}:
            _pixel_stop(states[i], qs[i], stop_fraction)
        for st, k in changed:
            i = index[id(st)]
            _push(heaps[i], st, qs[i], k)
    rec, r_seconds = None, 0.0
    if rmodel is not None:
        r0 = rmodel.seconds
        rec = leaf_values(rmodel, ti, states)
        r_seconds = rmodel.seconds - r0
    return AdaptiveResult(states, source.seconds - t_trace0, qmodel.seconds - t_q0, steps,
                          r_seconds, rec, values=qs)
