"""Algorithm 2: adaptive sampling of many tiles at once (paper section 6.2; DESIGN.md section 7).

Per tile: the initial state (depth ``initial_depth``, 1 sample per block); the Q-network on
every block; the tile's value of an action on block j is the sum over its live pixels of
``Q_i^j = Q'_i^j * dom(j)``; a max-heap of (value, block, action) per tile. Each step, every
tile that has not stopped pops its most valuable valid action, all the popped actions are traced
in one batch (``state.perform``), and only the blocks they changed are evaluated again (the
resampled block, or the 16 new children), in one Q-network call over all tiles. A tile stops at
``max_actions`` actions, when no valid action has a positive value, or when all its pixels have
stopped; a pixel stops (gets no new samples and no say in the tile's value) once its best action
is worth less than ``stop_fraction`` of its level - the paper's 0.02 % of the estimated
irradiance, in the Q-network's units (relative squared error, so the level is 1).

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

from pipeline.adaptive.qfeatures import block_features
from pipeline.adaptive.reconstruct import RModel, leaf_values
from pipeline.adaptive.source import SampleSource
from pipeline.adaptive.state import Limits, TileState, initial_states, perform
from pipeline.directions import blocks as B
from pipeline.networks.inputs import Normalization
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
        the block's area)."""
        out: list[np.ndarray] = []
        for lo in range(0, len(blocks), self.max_batch):
            part = blocks[lo:lo + self.max_batch]
            x = block_features(tiles, part, self.norm, geometry)
            t0 = time.perf_counter()
            y = decode_q(self.net(x.to(self.device))).double()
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
    """Per tile: leaf key -> (P, 2) the last Q-values."""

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
    """Stop the pixels whose best valid action is worth less than ``fraction``."""
    best = np.full(st.pixels, -np.inf)
    for key, v in q.items():
        ok = st.valid_actions(key)
        for a in (0, 1):
            if ok[a]:
                best = np.maximum(best, v[:, a])
    st.live &= best >= fraction


def adaptive_sampling(source: SampleSource, qmodel: QModel, limits: Limits,
                      initial_depth: int = 1, stop_fraction: float = STOP_FRACTION,
                      tiles: Sequence[int] | None = None,
                      states: list[TileState] | None = None,
                      rmodel: RModel | None = None) -> AdaptiveResult:
    """Algorithm 2 on the tiles ``tiles`` of ``source`` (default all), or from ``states``;
    with ``rmodel``, the final hierarchies are reconstructed too (``reconstruct.leaf_values``)."""
    t_trace0, t_q0 = source.seconds, qmodel.seconds
    ti = source.tiles
    if states is None:
        states = initial_states(source, limits, initial_depth, 1, tiles)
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
            pick = None
            heap = heaps[i]
            live = st.live.astype(np.float64)
            while heap:
                neg, key, a = heapq.heappop(heap)
                if key not in qs[i] or not st.valid_actions(key)[a]:
                    continue  # no longer a leaf, or the action passed a limit
                now = float(live @ qs[i][key][:, a])
                if heap and now < -heap[0][0] - 1e-300 and now < -neg:
                    heapq.heappush(heap, (-now, key, a))  # stale: pixels stopped since
                    continue
                pick = (key, a, now)
                break
            if (pick is None or pick[2] <= 0 or st.actions >= limits.max_actions
                    or not st.live.any()):
                active[i] = False
                continue
            chosen.append((i, pick[0], pick[1]))
        if not chosen:
            break
        perform([(states[i], k, a) for i, k, a in chosen], source)
        steps += 1
        # Geometry channels hold the radiance gradients of the samples: refresh changed tiles.
        for i, _, _ in chosen:
            geometry.pop(id(states[i]), None)
        changed = []
        for i, k, a in chosen:
            if a == 0:
                changed.append((states[i], k))
            else:
                del qs[i][k]
                kids = B.block_key(*B.children(*B.unpack_key(k))).tolist()
                changed += [(states[i], int(c)) for c in kids]
        for (st, k), v in zip(changed, qmodel.values(ti, changed, geometry), strict=True):
            i = index[id(st)]
            qs[i][k] = v
        for i, _, _ in chosen:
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
