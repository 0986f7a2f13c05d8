"""From Algorithm 2's reconstruction to a per-pixel guide of a film (paper section 7; DESIGN.md
section 7).

Each tile's hierarchy and its pixels' reconstructed leaf values (luminance, clipped at 0) are
painted onto the finest uniform grid (depth ``Limits.max_depth``: piecewise constant on the
leaves, so the guide is exactly the learned field), in the tile's frame. The selection
probability of each pixel comes from ``directions.selection.choose_alpha`` on moments estimated
at the pixel centre's vertex from a few BSDF-sampled and guide-sampled directions, with the
learned field as the incident radiance (``field_alpha``): no ray is traced beyond the first
vertex, so it costs what a camera ray costs. The estimate trusts the field; the evaluation's
gate checks the promise against measured probes.

``learn_field`` runs the whole chain on a scene's film (features, Algorithm 2 or uniform blocks,
the R-network), a few tiles at a time: each batch's states are painted into the field and
dropped, so the build's working memory does not grow with the film. It is what the evaluation's
``ours`` and the ``learned_guiding`` plugin both do.
``partition_values`` puts any finest-grid field (e.g. the GT) on the same partition: the oracle
of the learned method.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from pipeline.adaptive.film import FilmTiles
from pipeline.adaptive.state import TileState
from pipeline.directions import blocks as B
from pipeline.directions.guiding import DEFAULT_FLOOR
from pipeline.directions.hierarchy import Hierarchy
from pipeline.imaging import LUMINANCE


@dataclass
class LearnedField:
    """A per-pixel field of a film on each tile's hierarchy, as a finest-grid guide."""

    depth: int
    """The finest depth: ``values`` has 4^depth x 4^depth cells a pixel."""
    values: np.ndarray
    """(N, cells) float32 leaf values painted on the finest grid (``Hierarchy.uniform(depth)``
    leaf order), N = film pixels; 0 where invalid."""
    valid: np.ndarray
    """(N,) bool."""
    normals: np.ndarray
    """(N, 3) float32 the frame of each pixel's square: its tile's normal."""
    leaf_maps: list[np.ndarray]
    """Per tile: (m, m) int64 the leaf index (the state's leaf order) of each finest cell."""
    tile_of_pixel: np.ndarray
    """(N,) int64 (-1: none)."""
    samples: np.ndarray
    """(N,) the samples Algorithm 2 (or the uniform sampler) drew at each pixel."""
    leaves: np.ndarray
    """(T,) leaves per tile."""
    rgb: np.ndarray | None = None
    """(N, m, m, 3) float32 the RGB leaf values on the finest grid (rows u, columns v; the
    fast preview and the irradiance gather from it), m = 4^depth; 0 where invalid."""
    points: np.ndarray | None = None
    """(N, 3) float32 each pixel centre's first vertex (where its field lives)."""
    shading_normals: np.ndarray | None = None
    """(N, 3) float32 the shading normal there."""
    sample_mean: np.ndarray | None = None
    """(N, 3) the mean incident radiance over the square that the samples alone estimate
    (their leaves' means, area-weighted; no network): pi times it is their irradiance."""


def leaf_map(state: TileState, depth: int) -> np.ndarray:
    """(m, m) the index of the leaf (``state.leaf_keys()`` order) covering each cell of the
    uniform depth-``depth`` grid."""
    m = int(B.blocks_per_axis(depth))
    out = np.full((m, m), -1, np.int64)
    d, iu, iv = B.unpack_key(state.leaf_keys())
    for j, (dj, uj, vj) in enumerate(zip(d.tolist(), iu.tolist(), iv.tolist(), strict=True)):
        s = m // int(B.blocks_per_axis(dj))
        out[uj * s:(uj + 1) * s, vj * s:(vj + 1) * s] = j
    return out


class _FieldBuilder:
    """The arrays of a ``LearnedField`` of a film, painted a tile batch at a time (so the tile
    states of one batch at most are alive at once)."""

    def __init__(self, ft: FilmTiles, depth: int) -> None:
        n = ft.width * ft.height
        self.ft, self.depth = ft, depth
        self.h = Hierarchy.uniform(depth)
        m = int(B.blocks_per_axis(depth))
        self.values = np.zeros((n, self.h.n_leaves), np.float32)
        self.rgb = np.zeros((n, m, m, 3), np.float32)
        self.tile_of = np.full(n, -1, np.int64)
        self.samples = np.zeros(n, np.float32)
        self.sample_mean = np.zeros((n, 3), np.float32)
        self.maps: list[np.ndarray | None] = [None] * ft.inputs.tiles
        self.leaves = np.zeros(ft.inputs.tiles, np.int64)

    def paint(self, states: list[TileState], reconstruction: list[np.ndarray]) -> None:
        _, hu, hv = self.h.leaves
        root = int(B.block_key(0, 0, 0))
        for st, rec in zip(states, reconstruction, strict=True):
            t = st.tile
            lmap = leaf_map(st, self.depth)
            self.maps[t] = lmap
            self.leaves[t] = st.leaf_keys().size
            ok = self.ft.film_index[t] >= 0
            rows = self.ft.film_index[t][ok]
            clean = np.maximum(np.nan_to_num(rec[ok].astype(np.float32), nan=0.0, posinf=0.0,
                                             neginf=0.0), 0.0)  # (p, L, 3)
            self.rgb[rows] = clean[:, lmap]
            self.values[rows] = (clean @ LUMINANCE.astype(np.float32))[:, lmap[hu, hv]]
            if root in st.stats:
                self.sample_mean[rows] = st.stats[root].mean[ok]
            self.tile_of[rows] = t
            self.samples[rows] = st.samples[ok]

    def field(self) -> LearnedField:
        ft, ti = self.ft, self.ft.inputs
        n = ft.width * ft.height
        valid = np.zeros(n, bool)
        valid[ft.film_index[ft.film_index >= 0]] = ti.valid[ft.film_index >= 0]
        self.values[~valid] = 0.0
        self.rgb[~valid] = 0.0
        self.sample_mean[~valid] = 0.0
        normals = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (n, 1))
        normals[self.tile_of >= 0] = ti.frames[self.tile_of[self.tile_of >= 0]]
        m = int(B.blocks_per_axis(self.depth))
        maps = [np.zeros((m, m), np.int64) if x is None else x for x in self.maps]
        return LearnedField(self.depth, self.values, valid, normals, maps, self.tile_of,
                            self.samples, self.leaves, self.rgb, ft.to_film(ti.points),
                            ft.to_film(ti.normals), self.sample_mean)


def learned_field(ft: FilmTiles, states: list[TileState], reconstruction: list[np.ndarray],
                  depth: int) -> LearnedField:
    """The guide of a film from each tile's state and its (P, L, 3) reconstructed leaves."""
    builder = _FieldBuilder(ft, depth)
    builder.paint(states, reconstruction)
    return builder.field()


TILE_BATCH = 4
"""Tiles in flight at once in ``learn_field``: their states (every block's statistics per
pixel) are the build's working memory, so it is bounded by the batch, not the film (4 or 16
took the same time on a 256 x 144 film, docs/algorithm2.md)."""
RAYS_PER_LAUNCH = 1 << 18
"""Lanes a tracer launch holds at most (a step's requests go in launches of this many)."""


def learn_field(mi: Any, scene: Any, ck: Any, max_depth: int, seed: int,
                uniform_spb: int | None = None, indirect: bool = False,
                tile_batch: int = TILE_BATCH) -> tuple[LearnedField, dict[str, Any]]:
    """The learned field of ``scene``'s film with checkpoint ``ck``
    (``adaptive.checkpoint.LearnedCheckpoint``): Algorithm 2, or with ``uniform_spb`` uniform
    depth-1 blocks of that many samples, and the R-network, ``tile_batch`` tiles at a time;
    Algorithm 2's actions a step and block stop are the checkpoint's.
    With ``indirect`` the samples leave out the emission of what they hit first
    (``render.tracer``): a field of indirect light. Returns the field and the time of each part
    (call after ``init_mitsuba``)."""
    from pipeline.adaptive.algorithm2 import adaptive_sampling
    from pipeline.adaptive.film import film_tiles
    from pipeline.adaptive.reconstruct import leaf_values
    from pipeline.adaptive.source import SampleSource
    from pipeline.adaptive.state import initial_states
    from pipeline.memory import release
    from pipeline.render.tracer import IncidentRadianceTracer
    from pipeline.seeds import uint32_seed

    t0 = time.perf_counter()
    ft = film_tiles(mi, scene, ck.tile, ck.feature_spp, uint32_seed(seed, "features"),
                    ck.max_chain)
    t_feat = time.perf_counter() - t0
    tracer = IncidentRadianceTracer(scene, max(1, max_depth - 1), RAYS_PER_LAUNCH,
                                    indirect=indirect)
    source = SampleSource(tracer, ft.inputs, uint32_seed(seed, "samples"))
    q0, r0 = ck.qmodel.seconds, ck.rmodel.seconds
    builder = _FieldBuilder(ft, ck.limits.max_depth)
    tiles = [t for t in range(ft.inputs.tiles) if ft.inputs.valid[t].any()]
    steps = 0
    size = max(1, int(tile_batch))
    for lo in range(0, len(tiles), size):
        batch = tiles[lo:lo + size]
        if uniform_spb is None:
            res = adaptive_sampling(source, ck.qmodel, ck.limits, ck.initial_depth,
                                    ck.stop_fraction, batch, rmodel=ck.rmodel,
                                    actions_per_step=ck.actions_per_step,
                                    block_stop=ck.block_stop)
            states, rec = res.states, res.reconstruction
            steps = max(steps, res.steps)
        else:
            limits = replace(ck.limits, max_spb=max(ck.limits.max_spb, uniform_spb))
            states = initial_states(source, limits, 1, uniform_spb, batch)
            rec = leaf_values(ck.rmodel, ft.inputs, states)
        builder.paint(states, rec)
        del states, rec
        release()  # the batch's states are gone: give their pages back
    field = builder.field()
    return field, {"features_s": t_feat, "trace_s": source.seconds,
                   "q_s": ck.qmodel.seconds - q0, "r_s": ck.rmodel.seconds - r0,
                   "steps": steps, "rays": source.rays, "tile_batch": size,
                   "actions_per_step": ck.actions_per_step, "block_stop": ck.block_stop,
                   "total_s": time.perf_counter() - t0}


def partition_values(field: LearnedField, fine: np.ndarray) -> np.ndarray:
    """(N, cells) ``fine`` (N, cells, same grid) averaged over each leaf of the field's
    partition (cells have equal area), painted back on the grid."""
    h = Hierarchy.uniform(field.depth)
    _, hu, hv = h.leaves
    out = np.zeros_like(fine, dtype=np.float64)
    for t, lmap in enumerate(field.leaf_maps):
        rows = np.flatnonzero(field.tile_of_pixel == t)
        if rows.size == 0:
            continue
        cell_leaf = lmap[hu, hv]  # (cells,)
        n_leaves = int(cell_leaf.max()) + 1
        onehot = np.zeros((cell_leaf.size, n_leaves))
        onehot[np.arange(cell_leaf.size), cell_leaf] = 1.0
        means = (fine[rows].astype(np.float64) @ onehot) / onehot.sum(0)
        out[rows] = means[:, cell_leaf]
    return out


def partition_grid(field: LearnedField, grid: np.ndarray) -> np.ndarray:
    """(N, m, m, C) ``grid`` (rows u, columns v, the field's finest grid) averaged over each
    leaf of the field's partition, per channel."""
    h = Hierarchy.uniform(field.depth)
    _, hu, hv = h.leaves
    out = np.empty(grid.shape, np.float32)
    for c in range(grid.shape[3]):
        leafwise = partition_values(field, grid[:, hu, hv, c])
        out[:, hu, hv, c] = leafwise
    return out


def field_pixel_guide(mi: Any, scene: Any, field: LearnedField, alpha_max: float, seed: int,
                      max_chain: int = 8) -> tuple[Any, FieldAlpha]:
    """The ``guided`` integrator's guide of a learned field, as ``ours`` and the plugin render
    with it: the field's leaves in its tiles' frames and its per-pixel selection probability
    (``field_alpha``, at most ``alpha_max``). Returns the ``PixelGuide`` and the alpha."""
    from pipeline.directions.guiding_dr import LeafDistributionDr
    from pipeline.render.guided.pixel import PixelGuide

    width, height = (int(x) for x in scene.sensors()[0].film().size())
    alpha = field_alpha(mi, scene, field.values, field.depth, field.normals, field.valid,
                        alpha_max, seed, max_chain=max_chain)
    dist = LeafDistributionDr.from_values(Hierarchy.uniform(field.depth), field.values,
                                          DEFAULT_FLOOR)
    return PixelGuide.from_numpy(dist, field.normals, alpha.alpha, width, height), alpha


@dataclass
class FieldAlpha:
    """Per pixel: the selection probability and the moments it was chosen from."""

    alpha: np.ndarray
    var_bsdf: np.ndarray
    var_guided: np.ndarray
    gain: np.ndarray


def field_alpha(mi: Any, scene: Any, values: np.ndarray, depth: int, normals: np.ndarray,
                valid: np.ndarray, alpha_max: float, seed: int, n_bsdf: int = 16,
                n_guide: int = 16, floor: float = DEFAULT_FLOOR,
                max_chain: int = 8) -> FieldAlpha:
    """The per-pixel selection probability of the guide ``values`` (see the module docstring):
    ``n_bsdf`` BSDF-sampled and ``n_guide`` guide-sampled directions a pixel at its centre's
    first vertex, the field's value along each as its incident radiance."""
    import drjit as dr

    from pipeline.directions.guiding_dr import LeafDistributionDr
    from pipeline.directions.selection import choose_alpha
    from pipeline.directions.square import local_to_square
    from pipeline.render.firsthit import first_vertex
    from pipeline.render.guided.pixel import PixelGuide

    width, height = (int(x) for x in scene.sensors()[0].film().size())
    n = width * height
    k = n_bsdf + n_guide
    h = Hierarchy.uniform(depth)
    dist = LeafDistributionDr.from_values(h, values, floor)
    guide = PixelGuide.from_numpy(dist, normals, 1.0, width, height)
    m = int(B.blocks_per_axis(depth))
    lane_pix = np.repeat(np.arange(n), k)
    lanes = n * k
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, lanes)
    fuv = mi.Point2f(mi.Float(((lane_pix % width) + 0.5) / width),
                     mi.Float(((lane_pix // width) + 0.5) / height))
    fv = first_vertex(mi, scene, fuv, sampler, max_chain)
    si, ok = fv.si, fv.found
    bsdf = si.bsdf()
    ctx = mi.BSDFContext()
    pixel = mi.UInt32(lane_pix.astype(np.uint32))
    is_guide = mi.Bool(np.tile(np.arange(k) >= n_bsdf, n))
    gctx = guide.at(si, pixel, ok)
    bs, bw = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(), ok)
    wo_b = si.to_world(bs.wo)
    wo_g = guide.sample(gctx, sampler.next_1d(), sampler.next_2d(), ok & is_guide)
    wo = dr.select(is_guide, wo_g, wo_b)
    delta = ~is_guide & mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
    f, p_b = bsdf.eval_pdf(ctx, si, si.to_local(wo), ok & ~delta)
    p_g = guide.pdf(gctx, wo, ok)
    local = mi.Frame3f(dr.gather(mi.Vector3f, guide.normals, pixel)).to_local(wo)
    u, v, in_sq = local_to_square(local.x, local.y, local.z)
    dr.eval(f, p_b, p_g, u, v, in_sq, bw, delta, ok)
    lum = LUMINANCE.astype(np.float64)
    f_l = np.stack([np.asarray(f[c], np.float64) for c in range(3)], -1) @ lum
    w_l = np.stack([np.asarray(bw[c], np.float64) for c in range(3)], -1) @ lum
    cu = np.clip((np.asarray(u) * m).astype(np.int64), 0, m - 1)
    cv = np.clip((np.asarray(v) * m).astype(np.int64), 0, m - 1)
    grid = np.full((m, m), -1, np.int64)
    _, hu, hv = h.leaves
    grid[hu, hv] = np.arange(h.n_leaves)
    radiance = np.where(np.asarray(in_sq), values[lane_pix, grid[cu, cv]], 0.0)
    found = np.asarray(ok).astype(bool)
    dl = np.asarray(delta).astype(bool) & found
    g = np.where(found & ~dl, np.maximum(f_l, 0.0) * radiance, 0.0).reshape(n, k)
    pb = np.nan_to_num(np.asarray(p_b, np.float64)).reshape(n, k)
    pg = np.nan_to_num(np.asarray(p_g, np.float64)).reshape(n, k)
    denom = n_guide * pg + n_bsdf * pb
    d2 = np.where(dl, np.square(w_l * radiance), 0.0).reshape(n, k)[:, :n_bsdf].mean(1)
    groups = np.repeat([0, 1], [n_bsdf, n_guide])
    choice = choose_alpha(g, denom, pb, pg, alpha_max, d2, groups=groups)
    use = valid & found.reshape(n, k)[:, 0]
    mu2 = np.square(choice.mean)
    return FieldAlpha(np.where(use, choice.alpha, 0.0).astype(np.float32),
                      np.where(use, np.maximum(choice.m2_0 - mu2, 0.0), 0.0),
                      np.where(use, np.maximum(choice.m2 - mu2, 0.0), 0.0),
                      np.where(use, choice.gain, 1.0))
