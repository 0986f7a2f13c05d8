"""First-vertex gather: the fast preview and the irradiance image of a per-pixel incident
radiance field (paper sections 6.3 and 7.3, Fig. 15; DESIGN.md section 7), a Mitsuba
integrator registered as ``field_gather``.

Each camera sample follows its delta chain (``firsthit.chain_vertex``) to the first
non-specular vertex ``x`` (``Le_chain``: the emitters and the environment seen on the way).
There one direction ``w`` is drawn by one-sample MIS between the pixel's field (its leaves,
probability ``alpha``) and a lobe: the BSDF in ``"radiance"`` mode, the cosine lobe of the
shading normal in ``"irradiance"`` mode::

    radiance:    L = Le_chain + T_chain * f(w) cos / p_mix * L_i(w)
    irradiance:  E =            T_chain *      cos / p_mix * L_i(w)      (lobe pdf cos / pi)

``L_i(w)`` is the field's value of the pixel's cell that ``w`` falls in (the square of the
pixel's tile frame) where the field covers ``w``, else it is traced (Mitsuba's ``path`` at
``max_depth - 1``): directions below the tile's horizon but above the vertex's surface, and
pixels with no field. In expectation the radiance mode is ``sum over leaves of value *
integral over the leaf of f cos``: the paper's ``f(leaf centre) * value * pi * area`` with
``f`` integrated over each leaf instead of read at its centre. A diffuse vertex gets the same;
a glossy lobe narrower than a leaf keeps its energy but sees the leaf's mean radiance (the
highlight is blurred to the leaf), and a delta lobe (a coating's mirror reflection) reads the
cell it points to. That is where the preview breaks (Fig. 15): the field's resolution, not
the BSDF's.

A field holds only what rays can hit: light from delta emitters (points, spots, a sun) is
added by next-event estimation at ``x`` (only those emitters). A field of *indirect* light
(``FieldLookup.indirect``: its samples left out the emission of their first hit) leaves all
direct light to next-event estimation at ``x``, which a tiny bright emitter needs (a field
built from a few thousand directions misses it or turns it into a firefly); the traced
directions then leave out their first hit's emission too. Without a field the gather
traces every direction and adds next-event estimation of all emitters with the power
heuristic (as Mitsuba's ``path``): the Monte Carlo estimator of the same image
(``mc-irradiance``; in radiance mode, path tracing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import drjit as dr
import mitsuba as mi
import numpy as np

from pipeline.directions.square import INV_PI, local_to_square
from pipeline.jit import aligned
from pipeline.render.guided.integrator import film_pixel, mis_weight
from pipeline.render.tracer import first_hit_emission

NAME = "field_gather"
MODES = ("radiance", "irradiance")
GATHER_ALPHA = 0.5
"""The field's selection probability: one-sample MIS with the lobe at 0.5 is at most twice the
variance of the better of the two (the field for a diffuse vertex, the lobe for a glossy one)."""


@dataclass
class FieldLookup:
    """A per-pixel RGB field on a uniform grid over each pixel's tile square, in Dr.Jit."""

    guide: Any
    """``guided.pixel.PixelGuide``: the leaf distribution (luminance) of each pixel, its tile
    normal and the selection probability (0 where the field is invalid)."""
    rgb: Any
    """mi.Color3f of width * height * m * m cell values, row ``(pixel * m + iu) * m + iv``."""
    m: int
    """Cells per axis of the square."""
    valid: Any
    """mi.Bool per pixel."""
    width: int
    height: int
    indirect: bool = False
    """True: the field holds indirect light only (no emission of the first hit): direct light
    comes from next-event estimation of every emitter at the vertex."""

    @classmethod
    def from_numpy(cls, grid: np.ndarray, normals: np.ndarray, valid: np.ndarray, width: int,
                   height: int, alpha: float = GATHER_ALPHA,
                   indirect: bool = False) -> FieldLookup:
        """``grid`` (P, m, m, 3) cell values (rows u, columns v; clipped at 0, non-finite 0),
        ``normals`` (P, 3) tile normals, ``valid`` (P,); ``indirect``: see the attribute."""
        from pipeline.directions.blocks import blocks_per_axis
        from pipeline.directions.guiding_dr import LeafDistributionDr
        from pipeline.directions.hierarchy import Hierarchy
        from pipeline.imaging import LUMINANCE
        from pipeline.render.guided.pixel import PixelGuide

        p, m = grid.shape[0], grid.shape[1]
        if grid.shape != (p, m, m, 3) or p != width * height:
            raise ValueError(f"grid must be ({width * height}, m, m, 3), got {grid.shape}")
        depth = int(round(np.log(m) / np.log(4)))
        if int(blocks_per_axis(depth)) != m:
            raise ValueError(f"the grid's side {m} is not a power of 4")
        g = np.maximum(np.nan_to_num(np.asarray(grid, np.float32), nan=0.0, posinf=0.0,
                                     neginf=0.0), 0.0)
        ok = np.asarray(valid, bool)
        g[~ok] = 0.0
        h = Hierarchy.uniform(depth)
        _, hu, hv = h.leaves
        lum = g[:, hu, hv] @ LUMINANCE.astype(np.float32)  # (P, leaves) in leaf order
        dist = LeafDistributionDr.from_values(h, lum)
        guide = PixelGuide.from_numpy(dist, normals, np.where(ok, alpha, 0.0), width, height)
        flat = g.reshape(-1, 3)
        rgb = mi.Color3f(*(mi.Float(aligned(flat[:, c])) for c in range(3)))
        return cls(guide, rgb, m, mi.Bool(aligned(ok, np.bool_)), int(width), int(height),
                   bool(indirect))

    def lookup(self, ctx: Any, w: Any, active: Any) -> tuple[Any, Any]:
        """(radiance of the cell of world direction ``w`` in each lane's pixel, covered);
        ``ctx``: the guide's context at the vertex (``guide.at``: the pixel, its tile frame)."""
        pixel, frame, _ = ctx
        local = frame.to_local(w)
        u, v, above = local_to_square(local.x, local.y, local.z)
        covered = active & above & dr.gather(mi.Bool, self.valid, pixel, active)
        m = self.m
        iu = mi.UInt32(dr.clip(dr.floor(u * m), 0, m - 1))
        iv = mi.UInt32(dr.clip(dr.floor(v * m), 0, m - 1))
        value = dr.gather(mi.Color3f, self.rgb, (pixel * m + iu) * m + iv, covered)
        return dr.select(covered, value, 0.0), covered


def _integrator_class() -> type:
    from mitsuba.ad.integrators.common import ADIntegrator

    class FieldGather(ADIntegrator):
        """The first-vertex gather of the module docstring."""

        def __init__(self, props: Any) -> None:
            super().__init__(props)
            self.mode = str(props.get("mode", "radiance"))
            if self.mode not in MODES:
                raise ValueError(f"field_gather: mode {self.mode!r}, expected one of {MODES}")
            self.max_chain = int(props.get("max_chain", 8))
            depth = max(1, int(self.max_depth) - 1) if self.max_depth > 0 else -1
            self._path = mi.load_dict({"type": "path", "max_depth": depth,
                                       "rr_depth": int(self.rr_depth)})
            self._field: FieldLookup | None = None
            self._pixel: Any = None

        def set_field(self, field: FieldLookup | None) -> None:
            """Gather from ``field`` in the following renders (None: trace everything)."""
            self._field = field

        def to_string(self) -> str:
            return (f"FieldGather[mode = {self.mode}, max_depth = {self.max_depth}, "
                    f"field = {self._field is not None}]")

        def sample_rays(self, scene: Any, sensor: Any, sampler: Any) -> Any:
            ray, weight, pos = super().sample_rays(scene, sensor, sampler)
            w, h = (int(v) for v in sensor.film().size())
            f = self._field
            if f is not None and (w, h) != (f.width, f.height):
                raise ValueError(f"the field is {f.width} x {f.height}, the film {w} x {h}")
            self._pixel = film_pixel(pos, w, h)
            return ray, weight, pos

        def sample(self, mode: Any, scene: Any, sampler: Any, ray: Any, δL: Any,
                   state_in: Any, active: Any, **kwargs: Any) -> Any:
            from pipeline.render.firsthit import chain_vertex

            if mode != dr.ADMode.Primal:
                raise NotImplementedError("field_gather renders primal images only")
            f = self._field
            pixel = self._pixel
            if pixel is None or dr.width(pixel) != dr.width(ray.o):
                pixel = mi.UInt32(0)
                f = None  # no film pixels: nothing to look up
            irradiance = self.mode == "irradiance"
            fv = chain_vertex(mi, scene, ray, sampler, self.max_chain, active,
                              environment=not irradiance)
            si, beta, found = fv.si, fv.throughput, fv.found & active
            L = mi.Spectrum(0.0) if irradiance else mi.Spectrum(fv.emitted)
            ctx = mi.BSDFContext()
            bsdf = si.bsdf()
            n = si.sh_frame.n
            n = dr.select(dr.dot(n, si.to_world(si.wi)) < 0, -n, n)

            def lobe(wo: Any, on: Any) -> tuple[Any, Any]:
                """(f cos, pdf) of the lobe at world direction ``wo``."""
                if irradiance:
                    c = dr.maximum(dr.dot(wo, n), 0.0)
                    return mi.Spectrum(dr.select(on, c, 0.0)), dr.select(on, c * INV_PI, 0.0)
                return bsdf.eval_pdf(ctx, si, si.to_local(wo), on)

            alpha = mi.Float(0.0)
            gctx = None
            if f is not None:
                gctx = f.guide.at(si, pixel, found)
                alpha = dr.select(found, f.guide.alpha_at(gctx, found), 0.0)

            # ---- next-event estimation: with a full field, of delta emitters only (the field
            # holds the rest); with an indirect field, of every emitter, with nothing to MIS
            # against (no sampled direction counts emission) ----
            full = f is not None and not f.indirect
            ds, em_w = scene.sample_emitter_direction(si, sampler.next_2d(), True, found)
            on_em = found & (ds.pdf != 0.0)
            if full:
                on_em &= ds.delta
            f_em, p_em = lobe(ds.d, on_em)
            if f is not None:
                mis_em = mi.Float(1.0)
            else:
                mis_em = dr.select(ds.delta, 1.0, mis_weight(ds.pdf, p_em))
            L += dr.select(on_em, beta * mis_em * f_em * em_w, 0.0)

            # ---- the direction: the lobe, or the field's leaves ----
            s_sel = sampler.next_1d()
            s_lobe1, s_lobe2 = sampler.next_1d(), sampler.next_2d()
            if irradiance:
                loc = mi.warp.square_to_cosine_hemisphere(s_lobe2)
                wo = mi.Frame3f(n).to_world(loc)
                weight = mi.Spectrum(dr.select(found & (loc.z > 0), 1.0, 0.0) * dr.pi)
                p_dir = loc.z * INV_PI
                delta = mi.Bool(False)
            else:
                bs, weight = bsdf.sample(ctx, si, s_lobe1, s_lobe2, found)
                wo = si.to_world(bs.wo)
                p_dir = mi.Float(bs.pdf)
                delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            if f is not None:
                guided = found & (alpha > 0.0)
                pick = guided & (s_sel < alpha)
                s_leaf, s_uv = sampler.next_1d(), sampler.next_2d()
                wo = dr.select(pick, f.guide.sample(gctx, s_leaf, s_uv, pick), wo)
                delta &= ~pick
                mixed = guided & ~delta
                fc, pb = lobe(wo, mixed)
                pg = f.guide.pdf(gctx, wo, mixed)
                p_mix = alpha * pg + (1.0 - alpha) * pb
                inv_b = dr.select(alpha < 1.0, dr.rcp(1.0 - alpha), 0.0)
                weight = dr.select(mixed, dr.select(p_mix > 0.0, fc / p_mix, 0.0),
                                   dr.select(guided, weight * inv_b, weight))
                p_dir = dr.select(mixed, p_mix, p_dir)
            go = found & (dr.max(weight) > 0.0)

            # ---- the incident radiance along it: the field, else traced ----
            covered = mi.Bool(False)
            if f is not None:
                value, covered = f.lookup(gctx, wo, go)
                L += dr.select(covered, beta * weight * value, 0.0)
            traced = go & ~covered
            ray2 = mi.RayDifferential3f(si.spawn_ray(wo))
            li, _, _ = self._path.sample(scene, sampler, ray2, None, traced)
            if not full:
                # NEE sampled the emitters at x: the one this direction hits gets its MIS
                # weight without a field, none with an indirect field (the path tracer counted
                # its emission in full).
                le, si2 = first_hit_emission(scene, ray2, traced)
                if f is None:
                    ds2 = mi.DirectionSample3f(scene, si=si2, ref=si)
                    p_l = scene.pdf_emitter_direction(si, ds2, traced & ~delta)
                    w_hit = dr.select(delta, 1.0, mis_weight(p_dir, p_l))
                else:
                    w_hit = mi.Float(0.0)
                li = li - le + w_hit * le
            L += dr.select(traced, beta * weight * li, 0.0)
            return L, active, [], L

    return FieldGather


_REGISTERED: set[str] = set()


def register() -> None:
    """Register ``field_gather`` for the active Mitsuba variant (idempotent)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("set a Mitsuba variant (init_mitsuba) before registering "
                           "'field_gather'")
    if variant in _REGISTERED:
        return
    cls = _integrator_class()
    mi.register_integrator(NAME, lambda props: cls(props))
    _REGISTERED.add(variant)


def gather_integrator(max_depth: int, mode: str, field: FieldLookup | None = None) -> Any:
    """A ``field_gather`` integrator in ``mode`` ("radiance": the preview, "irradiance")
    gathering from ``field`` (None: tracing every direction, the Monte Carlo image)."""
    if mode not in MODES:
        raise ValueError(f"mode {mode!r}, expected one of {MODES}")
    register()
    integrator = mi.load_dict({"type": NAME, "max_depth": int(max_depth), "mode": mode})
    integrator.set_field(field)
    return integrator
