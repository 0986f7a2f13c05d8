"""Pilot fields at the first vertex of every pixel: the guide target and the selection probability.

For each pixel, at the first non-specular vertex of its pixel-centre camera ray (delta chains
followed, ``render.firsthit``), directions are traced on a uniform partition of the pixel's
square (DESIGN.md sections 2-3; frame = the shading normal facing the camera), ``spl`` stratified
samples per finest leaf. Each sample gives, along its direction ``w``:

    L      incident radiance, Mitsuba's path integrator at max_depth - 1 (as the GT field)
    L_dir  the emitted radiance of what ``w`` hits first (area light or environment)
    T(w) = lum(L - L_dir) + lum(L_dir) * w_b(w),   w_b = p_bsdf^2 / (p_bsdf^2 + p_light^2)

``T`` is the guide target (DESIGN.md section 7, "guide what NEE does not sample well"): light
that NEE samples well (a small, visible emitter: large ``p_light``) carries the MIS weight that
BSDF sampling gets for it in the path tracer, which is close to 0, so the guide spends no samples
there; indirect light, and emitters that NEE samples badly (large ones seen at grazing angles,
environment light far from its importance), stay. A leaf's value is the mean of ``T`` over its
samples; coarser uniform partitions average the finer leaves (the same samples, stratified).

**Selection probability, per pixel (DESIGN.md section 7).** With ``g = lum(f cos) T``, the
second moment of the direction-sampling estimator with mixture ``alpha`` is

    M2(alpha) = int g^2 / (alpha p_guide + (1 - alpha) p_bsdf) dw  +  D / (1 - alpha)

(``D``: the second moment of the BSDF's delta lobes, which only BSDF sampling produces). It is
estimated from the ``N_u`` uniform pilot directions (density ``q = cos / pi``) together with
``N_b`` BSDF-sampled ones, combined by the balance heuristic (each sample weighs
``g^2 / (p_mix (N_u q + N_b p_bsdf))``): the uniform pilot alone misses a glossy lobe and would
judge a polished floor by the lobe's tails. ``alpha`` is the minimizer over a grid in
[0, alpha_max]. Glossy lobes (``p_bsdf`` already
proportional to ``g``), light that NEE handles (``T`` small) and pixels with nothing to gain all
give ``alpha = 0``: the guide gets out of the way. The estimate is optimistic when the guide was
built from the same few samples (``samples`` at 1 sample per block); ``alpha_max`` bounds it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from pipeline.directions.blocks import blocks_per_axis
from pipeline.directions.guiding import DEFAULT_FLOOR, LeafDistribution, leaf_probabilities
from pipeline.directions.hierarchy import Hierarchy
from pipeline.directions.selection import choose_alpha
from pipeline.directions.square import local_to_square, square_to_local
from pipeline.eval.metrics import EPSILON
from pipeline.imaging import luminance
from pipeline.manifest.method_names import FRAMES, TARGETS
from pipeline.render.firsthit import first_vertex
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.seeds import uint32_seed

if TYPE_CHECKING:
    from pipeline.render.guided.pixel import PixelGuide



@dataclass
class PilotGuide:
    """A uniform-partition guide for every pixel of a film, with its per-pixel alpha."""

    depth: int
    hierarchy: Hierarchy
    values: np.ndarray
    """(P, leaves) leaf values (guide target means), hierarchy leaf order; 0 where invalid."""
    alpha: np.ndarray
    """(P,) float32 selection probabilities."""
    normals: np.ndarray
    """(P, 3) float32 frame normals (shading normal facing the camera; +z where invalid)."""
    valid: np.ndarray
    """(P,) bool: the pixel has a first non-specular vertex."""
    width: int
    height: int
    floor: float = DEFAULT_FLOOR
    var_bsdf: np.ndarray | None = None
    """(P,) the pilot's variance of the first bounce's direction-sampling estimator with BSDF
    sampling alone (luminance, per sample; 0 where invalid)."""
    var_guided: np.ndarray | None = None
    """(P,) the same at the chosen alpha."""
    frame: str = "pixel"
    """The guide's frame: "pixel" (the pixel centre's vertex), "tile" (``normals`` are tile
    normals) or "vertex" (each path's own first vertex, where its normal agrees with the pixel
    centre's; see ``pipeline.render.guided.pixel.PixelGuide``)."""
    stats: dict[str, Any] = field(default_factory=dict)

    def distribution(self) -> LeafDistribution:
        return LeafDistribution(self.hierarchy, self.values, self.floor)

    def square_density(self, pixel: int, resolution: int = 64) -> np.ndarray:
        """(R, R) density over the pixel's square (u rows, v columns), for the report."""
        dist = LeafDistribution(self.hierarchy, self.values[pixel:pixel + 1], self.floor)
        c = (np.arange(resolution) + 0.5) / resolution
        u, v = np.meshgrid(c, c, indexing="ij")
        return dist.pdf(u.ravel(), v.ravel()).reshape(resolution, resolution)

    def pixel_guide(self) -> PixelGuide:
        """The ``PixelGuide`` the ``guided`` integrator samples (after ``init_mitsuba``)."""
        from pipeline.directions.guiding_dr import LeafDistributionDr
        from pipeline.render.guided.pixel import PixelGuide

        dist = LeafDistributionDr.from_values(self.hierarchy, self.values, self.floor)
        return PixelGuide.from_numpy(dist, self.normals, self.alpha, self.width, self.height,
                                     vertex_frame=self.frame == "vertex")


def _grid_to_leaves(h: Hierarchy, grid: np.ndarray) -> np.ndarray:
    """(C, m, m) block values on a uniform grid -> (C, leaves) in the hierarchy's order."""
    _, iu, iv = h.leaves
    return grid[:, iu, iv]


def _loo_square_density(vals: np.ndarray, h: Hierarchy, t: np.ndarray, s_iu: np.ndarray,
                        s_iv: np.ndarray, m: int, per_leaf: int) -> np.ndarray:
    """Leave-one-out guide density over the square at each pilot sample: (C, S).

    The guide at sample k is rebuilt without sample k (its leaf's mean drops it; a leaf of one
    sample becomes 0), so the second moment of ``choose_alpha`` is not flattered by a guide
    fitted to the very samples that judge it.
    """
    area = 1.0 / (m * m)
    grid = np.zeros((vals.shape[0], m, m))
    _, iu, iv = h.leaves
    grid[:, iu, iv] = np.maximum(np.nan_to_num(vals, nan=0.0, posinf=0.0, neginf=0.0), 0.0)
    v_leaf = grid[:, s_iu, s_iv]  # (C, S): the mean of the sample's leaf
    if per_leaf > 1:
        v_loo = np.maximum((per_leaf * v_leaf - t) / (per_leaf - 1), 0.0)
    else:
        v_loo = np.zeros_like(v_leaf)
    total = grid.sum(axis=(1, 2))[:, None] * area
    total_loo = total - area * v_leaf + area * v_loo
    fl = DEFAULT_FLOOR
    p_leaf = (area * v_loo + fl * total_loo * area) / np.where(total_loo > 0,
                                                               (1 + fl) * total_loo, 1.0)
    return np.where(total_loo > 0, p_leaf, area) / area


def _target(mi: Any, scene: Any, tracer: IncidentRadianceTracer, si: Any, nl: Any, w: Any,
            p_b: Any, active: Any, sampler: Any, target: str = "T") -> Any:
    """The guide target (luminance) of each lane: ``T(w)`` (see the module docstring) or, with
    ``target = "L"``, the full incident radiance ``L_i(w)``."""
    import drjit as dr

    radiance = tracer.radiance(si.p, nl, w, active, sampler)
    if target == "L":
        t = luminance(radiance)
        return dr.select(active & dr.isfinite(t), dr.maximum(t, 0.0), 0.0)
    si2 = scene.ray_intersect(si.spawn_ray(w), active)
    emitter = si2.emitter(scene, active)
    l_dir = dr.select(active & (emitter != None), emitter.eval(si2, active), 0.0)  # noqa: E711
    ds = mi.DirectionSample3f(scene, si=si2, ref=si)
    p_light = dr.select(active, scene.pdf_emitter_direction(si, ds, active), 0.0)
    w_b = dr.square(p_b) / (dr.square(p_b) + dr.square(p_light))
    w_b = dr.select(dr.isfinite(w_b), w_b, 0.0)
    w_b = dr.select(dr.isinf(p_b), 1.0, w_b)  # a delta lobe: only BSDF sampling finds the light
    ind = radiance - l_dir
    t = luminance(ind) + w_b * luminance(l_dir)
    return dr.select(active & dr.isfinite(t), dr.maximum(t, 0.0), 0.0)




def _tile_normals(mi: Any, scene: Any, seed: int, tile: int) -> np.ndarray:
    """(P, 3) the tile normal of each pixel (``directions.frames.tile_frames`` of the pixel
    centres' first-vertex normals)."""
    from pipeline.directions.frames import tile_frames
    from pipeline.render.firsthit import first_hits

    w, h = (int(x) for x in scene.sensors()[0].film().size())
    ys, xs = np.mgrid[0:h, 0:w]
    hits = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), seed)
    part, normals, _ = tile_frames(hits.normal.reshape(h, w, 3), hits.valid.reshape(h, w), tile)
    return normals[part.tile_of_pixels().ravel()]


def pilot_guides(mi: Any, scene: Any, depths: list[int], spl: int, max_depth: int, seed: int,
                 alpha_max: float = 0.8, bsdf_samples: int = 32, rays_per_batch: int = 1 << 20,
                 max_chain: int = 8, target: str = "T", frame: str = "pixel", tile: int = 8,
                 alpha_z: float = 0.0, tile_normals: np.ndarray | None = None
                 ) -> dict[int, PilotGuide]:
    """Guides of uniform depth ``d`` for each ``d`` in ``depths`` from one pilot of ``spl``
    stratified samples per leaf of the finest depth, plus ``bsdf_samples`` BSDF-sampled
    directions per pixel (they judge the selection probability only), for every pixel.

    ``target``: "T" (what NEE does not sample well) or "L" (the full incident radiance).
    ``frame``: the square's frame, "pixel" or "vertex" (the pixel centre vertex's normal) or
    "tile" (the mean normal of ``tile`` x ``tile`` pixels, as the groundtruth stage stores).
    ``alpha_z``: the shrinkage of ``choose_alpha`` (0: the plain argmin). ``tile_normals``
    (P, 3): the frame "tile"'s normal of each pixel, given (another method's tiles)."""
    import drjit as dr

    if target not in TARGETS or frame not in FRAMES:
        raise ValueError(f"target {target!r} / frame {frame!r}: expected {TARGETS} / {FRAMES}")

    t0 = time.perf_counter()
    sensor = scene.sensors()[0]
    width, height = (int(x) for x in sensor.film().size())
    p_total = width * height
    d_max = max(depths)
    n = int(blocks_per_axis(d_max))
    per_pixel = n * n * spl
    nb = max(1, int(bsdf_samples))
    chunk = max(1, rays_per_batch // (per_pixel + nb))
    tracer = IncidentRadianceTracer(scene, max(1, max_depth - 1), rays_per_batch)
    hier = {d: Hierarchy.uniform(d) for d in depths}
    values = {d: np.zeros((p_total, hier[d].n_leaves)) for d in depths}
    alpha = {d: np.zeros(p_total, np.float32) for d in depths}
    gain = {d: np.ones(p_total) for d in depths}
    var0 = {d: np.zeros(p_total) for d in depths}  # variance per sample, BSDF sampling
    var1 = {d: np.zeros(p_total) for d in depths}  # the same at the chosen alpha
    w_rel = np.zeros(p_total)  # as the rMSE weighs the pixel (its own estimate as reference)
    groups = np.repeat([0, 1], [per_pixel, nb])
    normals = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (p_total, 1))
    tile_n = None
    if frame == "tile":
        tile_n = (np.asarray(tile_normals, np.float32) if tile_normals is not None
                  else _tile_normals(mi, scene, seed, tile))
    valid = np.zeros(p_total, bool)
    ctx = mi.BSDFContext()
    rays = 0
    for k, start in enumerate(range(0, p_total, chunk)):
        c = min(chunk, p_total - start)
        # ---- the first vertex of each pixel (pixel-centre ray) ----
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(uint32_seed(seed, "pilot-vertex", k), c)
        pix = np.arange(start, start + c)
        fuv = mi.Point2f(mi.Float(((pix % width) + 0.5) / width),
                         mi.Float(((pix // width) + 0.5) / height))
        fv = first_vertex(mi, scene, fuv, sampler, max_chain)
        nrm = mi.Vector3f(fv.si.sh_frame.n)
        nrm = dr.select(dr.dot(nrm, fv.si.to_world(fv.si.wi)) < 0, -nrm, nrm)
        if tile_n is None:
            nfr = nrm
        else:
            tn = tile_n[start:start + c]
            nfr = mi.Vector3f(*(mi.Float(np.ascontiguousarray(tn[:, k])) for k in range(3)))
        dr.eval(fv.si, nrm, nfr, fv.found)
        # ---- per-lane pilot directions ----
        lanes = c * per_pixel
        idx = dr.arange(mi.UInt32, lanes)
        lane_pix = idx // per_pixel
        cell = (idx % per_pixel) // spl
        si = dr.gather(mi.SurfaceInteraction3f, fv.si, lane_pix)
        nl = dr.gather(mi.Vector3f, nrm, lane_pix)
        nf = dr.gather(mi.Vector3f, nfr, lane_pix)
        found = dr.gather(mi.Bool, fv.found, lane_pix)
        sampler.seed(uint32_seed(seed, "pilot-dirs", k), lanes)
        xi = sampler.next_2d()
        u = (mi.Float(cell // n) + xi.x) / n
        v = (mi.Float(cell % n) + xi.y) / n
        w = mi.Frame3f(nf).to_world(mi.Vector3f(*square_to_local(u, v)))
        cos_n = dr.dot(w, nl)
        # A tile frame's square reaches below the pixel's own surface: zero integrand there.
        active = found & (cos_n > 0)
        bsdf = si.bsdf()
        wl = si.to_local(w)
        f, p_b = bsdf.eval_pdf(ctx, si, wl, active)
        f_lum = dr.select(active, luminance(f), 0.0)
        t_lum = _target(mi, scene, tracer, si, nl, w, p_b, active, sampler, target)
        q = dr.select(active, dr.dot(w, nf) / dr.pi, 0.0)
        dr.eval(t_lum, f_lum, p_b, q, dr.count(active))
        rays += int(dr.count(active)[0])
        # ---- BSDF-sampled lanes: what the BSDF lobe sees (a glossy lobe the uniform pilot
        # misses), for the second moment only ----
        lanes_b = c * nb
        pix_b = dr.arange(mi.UInt32, lanes_b) // nb
        si_b = dr.gather(mi.SurfaceInteraction3f, fv.si, pix_b)
        nl_b = dr.gather(mi.Vector3f, nrm, pix_b)
        nf_b = dr.gather(mi.Vector3f, nfr, pix_b)
        found_b = dr.gather(mi.Bool, fv.found, pix_b)
        sampler.seed(uint32_seed(seed, "pilot-bsdf", k), lanes_b)
        bsdf_b = si_b.bsdf()
        bs, bw = bsdf_b.sample(ctx, si_b, sampler.next_1d(), sampler.next_2d(), found_b)
        wb = si_b.to_world(bs.wo)
        ok_b = found_b & (bs.pdf > 0) & (dr.max(bw) > 0)
        is_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
        smooth_b = ok_b & ~is_delta
        fb, pbb = bsdf_b.eval_pdf(ctx, si_b, bs.wo, smooth_b)
        fb_lum = dr.select(smooth_b, luminance(fb), 0.0)
        bw_lum = dr.select(ok_b & is_delta, luminance(bw), 0.0)
        tb = _target(mi, scene, tracer, si_b, nl_b, wb, dr.select(is_delta, dr.inf, pbb),
                     ok_b, sampler, target)
        loc_b = mi.Frame3f(nf_b).to_local(wb)
        ub, vb, above = local_to_square(loc_b.x, loc_b.y, loc_b.z)
        qb = dr.select(smooth_b & above, loc_b.z / dr.pi, 0.0)
        dr.eval(fb_lum, bw_lum, tb, pbb, qb, ub, vb, dr.count(ok_b))
        rays += int(dr.count(ok_b)[0])
        tb_np = np.asarray(tb, np.float64).reshape(c, nb)
        gb_np = np.asarray(fb_lum, np.float64).reshape(c, nb) * tb_np
        delta_np = ((np.asarray(bw_lum, np.float64).reshape(c, nb) * tb_np) ** 2).sum(1) / nb
        pbb_np = np.asarray(pbb, np.float64).reshape(c, nb)
        qb_np = np.asarray(qb, np.float64).reshape(c, nb)
        ub_np = np.asarray(ub, np.float64).reshape(c, nb)
        vb_np = np.asarray(vb, np.float64).reshape(c, nb)
        t_np = np.asarray(t_lum, np.float64).reshape(c, n, n, spl)
        g_np = (np.asarray(f_lum, np.float64) * np.asarray(t_lum, np.float64)).reshape(c, -1)
        pb_np = np.asarray(p_b, np.float64).reshape(c, -1)
        q_np = np.asarray(q, np.float64).reshape(c, -1)
        ok = np.asarray(fv.found).astype(bool)
        valid[start:start + c] = ok
        nn = np.stack([np.asarray(nfr[i]) for i in range(3)], -1)
        normals[start:start + c] = np.where(ok[:, None], nn, normals[start:start + c])
        leaf_fine = t_np.mean(axis=3)  # (c, n, n)
        s_cell = (np.arange(per_pixel) // spl)
        s_iu, s_iv = s_cell // n, s_cell % n
        for d in depths:
            m = int(blocks_per_axis(d))
            f_ = n // m
            grid = leaf_fine.reshape(c, m, f_, m, f_).mean(axis=(2, 4))
            vals = _grid_to_leaves(hier[d], grid)
            vals[~ok] = 0.0
            values[d][start:start + c] = vals
            p_sq = _loo_square_density(vals, hier[d], t_np.reshape(c, -1), s_iu // f_,
                                       s_iv // f_, m, f_ * f_ * spl)
            probs = leaf_probabilities(vals, np.full(vals.shape[1], 1.0 / (m * m)), DEFAULT_FLOOR)
            grid_p = np.zeros((c, m, m))
            _, iu, iv = hier[d].leaves
            grid_p[:, iu, iv] = probs
            bu = np.minimum((ub_np * m).astype(np.int64), m - 1)
            bv = np.minimum((vb_np * m).astype(np.int64), m - 1)
            pg_b = np.take_along_axis(grid_p.reshape(c, -1), bu * m + bv, axis=1) * (m * m)
            choice = choose_alpha(
                np.concatenate([g_np, gb_np], 1),
                np.concatenate([per_pixel * q_np + nb * pb_np, per_pixel * qb_np + nb * pbb_np],
                               1),
                np.concatenate([pb_np, pbb_np], 1),
                np.concatenate([p_sq * q_np, pg_b * qb_np], 1), alpha_max, delta_np,
                z=alpha_z, groups=groups)
            alpha[d][start:start + c] = np.where(ok, choice.alpha, 0.0)
            gain[d][start:start + c] = np.where(ok, choice.gain, 1.0)
            mu2 = np.square(choice.mean)
            var0[d][start:start + c] = np.where(ok, np.maximum(choice.m2_0 - mu2, 0.0), 0.0)
            var1[d][start:start + c] = np.where(ok, np.maximum(choice.m2 - mu2, 0.0), 0.0)
            w_rel[start:start + c] = np.where(ok, 1.0 / (mu2 + EPSILON), 0.0)
    elapsed = time.perf_counter() - t0
    out = {}
    for d in depths:
        a = alpha[d][valid]
        stats = {"pilot_depth": d_max, "samples_per_leaf": spl, "rays": rays,
                 "target": target, "frame": frame,
                 "pilot_s": elapsed, "alpha_mean": float(a.mean()) if a.size else 0.0,
                 "alpha_zero_fraction": float((a == 0).mean()) if a.size else 1.0,
                 "m2_ratio_median": float(np.median(gain[d][valid])) if a.size else 1.0,
                 "alpha_z": alpha_z,
                 # The rMSE the pilot predicts for the guided first bounce, over BSDF sampling's
                 # (NEE and pixel-footprint noise, unchanged by guiding, are left out of both).
                 "first_bounce_variance_ratio": float((w_rel * var1[d]).sum()
                                                      / (w_rel * var0[d]).sum())
                 if (w_rel * var0[d]).sum() > 0 else 1.0}
        out[d] = PilotGuide(d, hier[d], values[d], alpha[d], normals, valid, width, height,
                            var_bsdf=var0[d], var_guided=var1[d], frame=frame, stats=stats)
    return out
