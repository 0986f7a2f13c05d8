"""Guided unbiased rendering (DESIGN.md section 7): a Mitsuba integrator registered as ``guided``.

Camera paths follow delta chains (vertices whose BSDF has a delta lobe and no smooth one) as
Mitsuba's ``path`` does. At the FIRST vertex whose BSDF has a smooth component (and that is not an
emitter), the next direction is chosen by one-sample MIS between the BSDF and the pixel's guide:

    with probability alpha:  uv ~ guide leaf distribution of the pixel (``LeafDistributionDr``),
                             w = Frame3f(n_tile).to_world(square_to_local(uv))
    otherwise:               w ~ BSDF sampling

    p_guide(w) = p_square(uv(w)) * max(cos_tile(w), 0) / pi          (0 below the tile horizon)
    p_mix(w)   = alpha * p_guide(w) + (1 - alpha) * p_bsdf(w)          (solid angle)
    weight     = f(w) cos(w) / p_mix(w)                                 (0 where p_mix = 0)

``p_guide`` is always evaluated from the direction (square <-> direction round trip), so the same
function of ``w`` serves sampling weights and MIS weights. A BSDF sample from a delta lobe (e.g.
the specular part of smooth plastic) cannot be produced by the guide: its weight is
``bsdf_weight / (1 - alpha)`` and no MIS applies to what it hits. A guide direction below the
shading surface has ``f = 0``: weight 0. Since BSDF sampling is chosen with probability
``1 - alpha > 0`` and covers the BSDF's support, the estimator is unbiased for any alpha < 1.

Next-event estimation runs at every vertex with a smooth BSDF, with the power heuristic
(as Mitsuba's ``path``): ``w_nee = p_light^2 / (p_light^2 + p_dir^2)`` and an emitter hit by a
sampled direction gets ``p_dir^2 / (p_dir^2 + p_light^2)``, where ``p_dir`` is ``p_mix`` at the
guided vertex and ``p_bsdf`` elsewhere. Deeper vertices are ordinary path tracing. With
the ``nee`` property False (``<boolean name="nee" value="false"/>``) there is no next-event
estimation: a sampled direction that hits an emitter gets its full emission (MIS weight 1), the
paper's stress setting. Russian
roulette, ``max_depth`` (-1: infinite; 1: emitters seen directly only) and ``rr_depth`` follow
Mitsuba's ``path`` exactly. Without a guide, or with alpha = 0, this is ``path`` in expectation.

The guide is any object with the ``DirectionGuide`` protocol (``guide``; per-pixel leaf guides,
``pixel.PixelGuide``; the SD-tree's spatial guide, ``sdtree.direction_guide``): ``at(si, pixel)``
gives a per-lane context, ``alpha``, ``sample`` and ``pdf`` (solid angle, world directions) use
it. The selection probability ``alpha`` is per lane: 0 switches the guide off there.

A guide whose ``all_vertices`` is True (the SD-tree, as Mueller et al. use it) is used at every
vertex with a smooth BSDF, not only the first; one whose ``diffuse_only`` is True only where the
BSDF has a diffuse lobe (a radiance-only guide loses to BSDF sampling on glossy lobes, DESIGN.md
section 7, and there it lengthens the tails of caustic paths).

With ``record = True`` (or ``"first"``) the integrator keeps, per camera path, what an online
guide learns from (``self.records`` after ``sample``): the first non-specular vertex, the
direction sampled there, its mixture pdf and the radiance estimate arriving along it,
``L_in = (L_end - L_vertex) / (beta * weight)`` (the MIS-weighted emitter hit and everything
beyond; NEE at the vertex itself is not part of it, so what NEE samples well counts only through
its MIS weight). ``record = "all"`` keeps the same for every vertex of every path
(``max_depth`` entries per path, ``valid`` marks the real ones), and with it what a learned
selection probability needs: ``contrib = L_end - L_vertex``, what the direction sampled at the
vertex added to the pixel's sample, the guide's and the BSDF's pdfs of the direction ``pg``,
``pb``, and flags ``eligible`` (the guide could guide there: ``pg`` is its pdf even where its
alpha is 0), ``glossy`` (the BSDF has a glossy lobe) and ``picked`` (the guide, not the BSDF,
sampled the direction).

Cost: the guided vertex is peeled off the loop and carries the guide's work. In a scene with
delta-only BSDFs a chain can put it deeper: a short loop first follows each path along its
delta vertices (plain path tracing), and the guided vertex comes after it. The loop is Mitsuba's
``path`` body, and guiding costs only at the guided vertex (``bench guided``), unless the guide
is used at every vertex. A per-pixel guide takes each pixel's first ``floor(alpha spp)``
samples (``coherent``; the mixture then uses that share as its alpha: multi-sample MIS with the
balance heuristic, unbiased as the one-sample form is), so that whole SIMD packets take one
technique and skip the other's BSDF call; a BSDF-sampled direction's value is its weight times
its pdf (no second evaluation) unless a scene's blend BSDF returns one component's pdf.

The pixel index of each camera sample is taken from ``sample_rays``: this class overrides it,
computes ``row = y * width + x`` from the discrete film position of each sample (clamped to the
film) and keeps it for the following ``sample()`` call of the same ``render()``.

Usage (after ``init_mitsuba``)::

    from pipeline.render.guided.integrator import guided_integrator
    from pipeline.render.guided.pixel import PixelGuide
    guide = PixelGuide.from_numpy(dist, normals, alpha, width, height)
    integrator = guided_integrator(5, guide)   # registers ``guided``, then mi.load_dict
    image = mi.render(scene, integrator=integrator, spp=64)
"""

from __future__ import annotations

from typing import Any

import drjit as dr
import mitsuba as mi

from pipeline.render.guided.guide import DirectionGuide

NAME = "guided"


def mis_weight(pdf_a: Any, pdf_b: Any) -> Any:
    """Power heuristic ``a^2 / (a^2 + b^2)`` (0 where not finite), as Mitsuba's ``path``."""
    a2, b2 = dr.square(pdf_a), dr.square(pdf_b)
    w = a2 / (a2 + b2)
    return dr.select(dr.isfinite(w), w, 0.0)


def film_pixel(pos: Any, width: int, height: int) -> Any:
    """The film pixel ``y * width + x`` (UInt32) of each camera sample's film position ``pos``
    (what ``sample_rays`` returns), clamped to the film."""
    x = mi.UInt32(dr.clip(dr.floor(pos.x), 0, width - 1))
    y = mi.UInt32(dr.clip(dr.floor(pos.y), 0, height - 1))
    return y * width + x


def _integrator_class() -> type:
    """The integrator class for the active variant (Mitsuba's base classes depend on it)."""
    from mitsuba.ad.integrators.common import ADIntegrator

    class GuidedIntegrator(ADIntegrator):
        """Path tracing with NEE and a one-sample MIS guide at the first non-delta vertex."""

        def __init__(self, props: Any) -> None:
            super().__init__(props)
            self._guide: DirectionGuide | None = None
            self._pixel: Any = None
            self._sample_index: Any = None
            self._spp = 1
            self.coherent = True
            """True: a per-pixel guide takes the first ``floor(alpha * spp)`` samples of each
            pixel and the BSDF the rest (see the module docstring); False: a coin per sample."""
            self._nee_uses_mixture = True  # False: a deliberately biased variant (tests only)
            self._mixture_uses_share = True  # False: the same, for coherent picks (tests only)
            self.record: bool | str = False
            self.guide_depth = 0
            """Guide (and, with ``record = "all"``, record) only vertices of depth below this
            (0: every vertex). Deep vertices carry little of the pixel but cost as much."""
            self.records: dict[str, Any] | None = None
            self._call: dict[str, Any] = {}
            self.nee = bool(props.get("nee", True))
            """False: no next-event estimation (emitters are found by sampled directions only)."""

        def set_guide(self, guide: DirectionGuide | None) -> None:
            """Use ``guide`` in the following renders (None: plain path tracing)."""
            self._guide = guide

        def set_pixels(self, pixel: Any) -> None:
            """Film pixel per lane for a ``sample`` call made outside ``render`` (training)."""
            self._pixel = pixel

        def to_string(self) -> str:
            return (f"GuidedIntegrator[max_depth = {self.max_depth}, rr_depth = {self.rr_depth}, "
                    f"nee = {self.nee}, guide = {self._guide is not None}]")

        def sample_rays(self, scene: Any, sensor: Any, sampler: Any) -> Any:
            ray, weight, pos = super().sample_rays(scene, sensor, sampler)
            self._pixel = None
            self._sample_index = None
            g = self._guide
            if g is not None and g.per_pixel:
                w, h = (int(v) for v in sensor.film().size())
                if (w, h) != (g.width, g.height):
                    raise ValueError(f"guide is {g.width} x {g.height}, film is {w} x {h}")
                self._pixel = film_pixel(pos, w, h)
                # ADIntegrator lays a pass out pixel-major: lane = pixel * spp + sample.
                self._spp = int(sampler.sample_count())
                self._sample_index = dr.arange(mi.UInt32, dr.width(pos)) % self._spp
            return ray, weight, pos

        def _weight_is_value(self, scene: Any) -> bool:
            """True if every BSDF of the scene returns, with a sampled direction, the pdf of
            all its lobes and ``weight = value / pdf`` (so ``weight * pdf`` is the value
            ``eval_pdf`` would give); a blend returns its chosen component's."""
            return not any("BlendBSDF" in str(shape.bsdf()) for shape in scene.shapes())

        def _chains_possible(self, scene: Any) -> bool:
            """True if some BSDF of the scene is delta-only (mirrors, smooth glass): then the
            first non-specular vertex can lie deeper than the first hit."""
            for shape in scene.shapes():
                flags = int(shape.bsdf().flags())
                if (flags & int(mi.BSDFFlags.Delta)) and not (flags & int(mi.BSDFFlags.Smooth)):
                    return True
            return False

        def sample(self, mode: Any, scene: Any, sampler: Any, ray: Any, δL: Any, state_in: Any,
                   active: Any, **kwargs: Any) -> Any:
            if mode != dr.ADMode.Primal:
                raise NotImplementedError("the guided integrator renders primal images only")
            g = self._guide
            pixel = self._pixel
            guided = g is not None
            if guided and g.per_pixel:
                guided = pixel is not None and dr.width(pixel) == dr.width(ray.o)
            if pixel is None or dr.width(pixel) != dr.width(ray.o):
                pixel = mi.UInt32(0)
            record_all = self.record == "all"
            record = bool(self.record)
            all_v = guided and bool(getattr(g, "all_vertices", False))
            # The guided vertex is the first hit unless a delta chain comes first: a short
            # pre-loop follows such chains (scenes with delta-only BSDFs), the guided vertex is
            # peeled off, and the loop after it is Mitsuba's path body, at its cost. Only a guide
            # used at every vertex (or records of every vertex) puts its work in the loop.
            deeper = (guided or record) and (all_v or record_all)
            chains = (guided or record) and not deeper and self._chains_possible(scene)
            n_lanes = dr.width(ray.o)
            depth_cap = max(1, int(self.max_depth)) if self.max_depth > 0 else 64
            if self.guide_depth > 0:
                depth_cap = min(depth_cap, int(self.guide_depth))
            index = self._sample_index
            coherent = (guided and self.coherent and g.per_pixel and not all_v
                        and index is not None and dr.width(index) == n_lanes)
            self._call = {"all_vertices": all_v, "record_all": record_all,
                          "coherent": coherent, "sample_index": index, "spp": self._spp,
                          "weight_is_value": self._weight_is_value(scene),
                          "diffuse_only": guided and bool(getattr(g, "diffuse_only", False)),
                          "lane": dr.arange(mi.UInt32, n_lanes), "depth_cap": depth_cap}
            if record_all:
                m = n_lanes * depth_cap
                self._call["buf"] = {
                    "p": dr.zeros(mi.Point3f, m), "wo": dr.zeros(mi.Vector3f, m),
                    "pdf": dr.zeros(mi.Float, m), "L": dr.zeros(mi.Spectrum, m),
                    "beta": dr.zeros(mi.Spectrum, m), "ok": dr.zeros(mi.UInt32, m),
                    "pg": dr.zeros(mi.Float, m), "pb": dr.zeros(mi.Float, m)}
                dr.make_opaque(*self._call["buf"].values())

            state = (
                mi.Ray3f(ray),
                mi.UInt32(0),                              # depth
                mi.Spectrum(0.0),                          # L
                mi.Spectrum(1.0),                          # beta
                mi.Float(1.0),                             # eta
                mi.Bool(active),                           # active
                mi.Bool(False),                            # valid_ray
                mi.Bool(True),                             # on_chain: only delta vertices so far
                dr.zeros(mi.SurfaceInteraction3f),         # prev_si
                mi.Float(1.0),                             # prev_pdf
                mi.Bool(True),                             # prev_delta
                # What an online guide learns from (record = True): see the module docstring.
                mi.Point3f(0.0), mi.Vector3f(0.0), mi.Float(0.0), mi.Spectrum(0.0),
                mi.Spectrum(0.0), mi.Bool(False),
            )
            si = None
            if chains:
                si = scene.ray_intersect(state[0], ray_flags=mi.RayFlags.All, coherent=True,
                                         active=state[5])

                def on_delta(smp: Any, si: Any, *s: Any) -> Any:
                    smooth = mi.has_flag(si.bsdf().flags(), mi.BSDFFlags.Smooth)
                    return s[5] & si.is_valid() & ~smooth

                def along(smp: Any, si: Any, *s: Any) -> tuple:
                    s = self._bounce(scene, smp, pixel, False, False, *s, si=si)
                    return (smp, scene.ray_intersect(s[0], ray_flags=mi.RayFlags.All,
                                                     coherent=False, active=s[5]), *s)

                sampler, si, *state = dr.while_loop(
                    state=(sampler, si, *state), cond=on_delta, body=along,
                    labels=("sampler", "si", "ray", "depth", "L", "beta", "eta", "active",
                            "valid_ray", "on_chain", "prev_si", "prev_pdf", "prev_delta",
                            "rec_p", "rec_wo", "rec_pdf", "rec_L", "rec_beta", "rec_valid"),
                    label="guided-chain", max_iterations=self.max_depth)
                # A lane that Russian roulette or a zero throughput stopped on the chain can
                # carry beta = 0 * inf = NaN; the guided vertex below runs on every lane, and
                # its masked terms (0) times NaN would be NaN.
                state[3] = dr.select(state[5], state[3], 0.0)
            state = self._bounce(scene, sampler, pixel, guided, record, *state, si=si)
            if record_all:
                # The first bounce's scatters make the buffers dirty, and a symbolic loop that
                # scatters into dirty buffers evaluates them first: evaluate the first bounce's
                # state in that same kernel, or the loop's kernel traces the bounce again.
                dr.eval(sampler, *state)

            def body(smp: Any, *s: Any) -> tuple:
                return (smp, *self._bounce(scene, smp, pixel, guided and deeper,
                                           record and deeper, *s))

            # The sampler is loop state: its counter must advance from one bounce to the next.
            sampler, *state = dr.while_loop(
                state=(sampler, *state),
                cond=lambda smp, *s: s[5],
                body=body,
                labels=("sampler", "ray", "depth", "L", "beta", "eta", "active", "valid_ray",
                        "on_chain", "prev_si", "prev_pdf", "prev_delta", "rec_p", "rec_wo",
                        "rec_pdf",
                        "rec_L", "rec_beta", "rec_valid"),
                label="guided",
                max_iterations=self.max_depth,
            )
            L, valid_ray = state[2], state[6]
            rec_L, rec_beta, rec_valid = state[14], state[15], state[16]
            self.records = None
            if record_all:
                b = self._call["buf"]
                # One kernel for the loop, its scatters and L: a gather from an unevaluated L
                # would replay the whole path once per channel (one megakernel each).
                dr.eval(L, valid_ray)
                entry = dr.arange(mi.UInt32, n_lanes * depth_cap)
                l_end = dr.gather(mi.Spectrum, L, entry // depth_cap)
                ok = ((b["ok"] & 1) > 0) & (dr.max(b["beta"]) > 0.0)
                li = dr.select(ok, (l_end - b["L"]) / dr.select(b["beta"] > 0.0, b["beta"], 1.0),
                               0.0)
                self.records = {"p": b["p"], "wo": b["wo"], "pdf": b["pdf"], "li": li,
                                "valid": ok, "contrib": dr.select(ok, l_end - b["L"], 0.0),
                                "pg": b["pg"], "pb": b["pb"],
                                "eligible": (b["ok"] & 2) > 0, "glossy": (b["ok"] & 4) > 0,
                                "picked": (b["ok"] & 8) > 0}
            elif record:
                ok = rec_valid & (dr.max(rec_beta) > 0.0)
                li = dr.select(ok, (L - rec_L) / dr.select(rec_beta > 0.0, rec_beta, 1.0), 0.0)
                self.records = {"p": state[11], "wo": state[12], "pdf": state[13], "li": li,
                                "valid": ok}
            return L, valid_ray, [], L

        def _bounce(self, scene: Any, sampler: Any, pixel: Any, guided: bool, record: bool,
                    ray: Any, depth: Any, L: Any, beta: Any, eta: Any, active: Any,
                    valid_ray: Any, on_chain: Any, prev_si: Any, prev_pdf: Any,
                    prev_delta: Any, rec_p: Any, rec_wo: Any, rec_pdf: Any, rec_L: Any,
                    rec_beta: Any, rec_valid: Any, si: Any = None) -> tuple:
            """One vertex of the path (the body of Mitsuba's ``path`` loop, plus the guide);
            ``si``: the ray's intersection, if already found."""
            g = self._guide
            ctx = mi.BSDFContext()
            if si is None:
                si = scene.ray_intersect(ray, ray_flags=mi.RayFlags.All,
                                         coherent=(depth == 0), active=active)

            # ---- emitter hit by the previous sampled direction (MIS with NEE) ----
            ds = mi.DirectionSample3f(scene, si=si, ref=prev_si)
            if self.nee:
                em_pdf = scene.pdf_emitter_direction(prev_si, ds, active & ~prev_delta)
                mis = mis_weight(prev_pdf, em_pdf)
            else:
                mis = mi.Float(1.0)
            L = L + beta * mis * ds.emitter.eval(si, active & (prev_pdf > 0))

            active_next = active & (depth + 1 < self.max_depth) & si.is_valid()
            bsdf = si.bsdf(ray)
            smooth = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Smooth)
            call = self._call
            first = mi.Bool(False)
            anyv = mi.Bool(False)
            if guided or record:
                no_emitter = si.emitter(scene) == None  # noqa: E711
                anyv = active_next & smooth & no_emitter
                first = on_chain & anyv
            on_chain = on_chain & ~smooth
            where = anyv if call["all_vertices"] else first
            if call["all_vertices"] and self.guide_depth > 0:
                where &= depth < self.guide_depth
            if call["diffuse_only"]:  # purely glossy lobes: BSDF sampling already does better
                where &= mi.has_flag(bsdf.flags(), mi.BSDFFlags.Diffuse)
            g_here = mi.Bool(False)
            a_here = mi.Float(0.0)
            gctx = None
            n_guide = None
            if guided:
                gctx = g.at(si, pixel, where)
                a_here = dr.select(where, g.alpha_at(gctx, where), 0.0)
                if call["coherent"]:
                    # floor(alpha spp) of the pixel's spp samples take the guide: the mixture's
                    # alpha is that share (balance-heuristic multi-sample MIS, unbiased).
                    n_guide = dr.floor(a_here * call["spp"])
                    if self._mixture_uses_share:
                        a_here = n_guide * (1.0 / call["spp"])
                g_here = where & (a_here > 0.0)

            # ---- next-event estimation ----
            active_em = active_next & smooth & self.nee
            ds, em_weight = scene.sample_emitter_direction(si, sampler.next_2d(), True,
                                                           active_em)
            active_em &= ds.pdf != 0.0
            f_em, p_em = bsdf.eval_pdf(ctx, si, si.to_local(ds.d), active_em)
            if guided and self._nee_uses_mixture:
                pg_em = g.pdf(gctx, ds.d, g_here & active_em)
                p_em = dr.select(g_here, a_here * pg_em + (1.0 - a_here) * p_em, p_em)
            mis_em = dr.select(ds.delta, 1.0, mis_weight(ds.pdf, p_em))
            L = L + dr.select(active_em, beta * mis_em * f_em * em_weight, 0.0)

            # ---- direction sampling: BSDF, or the guide/BSDF mixture ----
            s_sel = sampler.next_1d()
            pick = mi.Bool(False)
            if guided:
                if n_guide is not None:
                    pick = g_here & (mi.Float(call["sample_index"]) < n_guide)
                else:
                    pick = g_here & (s_sel < a_here)
            # A lane the guide samples needs no BSDF sample: with coherent picks, whole SIMD
            # packets skip the BSDF's sampling call (and below, its evaluation).
            bs, bsdf_weight = bsdf.sample(ctx, si, sampler.next_1d(), sampler.next_2d(),
                                          active_next & ~pick)
            wo = si.to_world(bs.wo)
            next_pdf = mi.Float(bs.pdf)
            next_delta = mi.has_flag(bs.sampled_type, mi.BSDFFlags.Delta)
            next_eta = mi.Float(bs.eta)
            if guided:
                s_leaf = sampler.next_1d()
                s_uv = sampler.next_2d()
                wo = dr.select(pick, g.sample(gctx, s_leaf, s_uv, pick), wo)
                next_delta &= ~pick
                mixed = g_here & ~next_delta
                if call["weight_is_value"]:
                    # A BSDF-sampled direction has its value already: weight * pdf.
                    f_mix, pb_mix = bsdf.eval_pdf(ctx, si, si.to_local(wo), mixed & pick)
                    f_mix = dr.select(pick, f_mix, bsdf_weight * bs.pdf)
                    pb_mix = dr.select(pick, pb_mix, bs.pdf)
                else:
                    f_mix, pb_mix = bsdf.eval_pdf(ctx, si, si.to_local(wo), mixed)
                pg_mix = g.pdf(gctx, wo, mixed)
                p_mix = a_here * pg_mix + (1.0 - a_here) * pb_mix
                w_mix = dr.select(p_mix > 0.0, f_mix / p_mix, 0.0)
                inv_b = dr.select(a_here < 1.0, dr.rcp(1.0 - a_here), 0.0)
                bsdf_weight = dr.select(mixed, w_mix,
                                        dr.select(g_here, bsdf_weight * inv_b, bsdf_weight))
                next_pdf = dr.select(mixed, p_mix,
                                     dr.select(g_here, (1.0 - a_here) * bs.pdf, next_pdf))
                next_eta = dr.select(pick, 1.0, next_eta)

            if record and call["record_all"]:
                b = call["buf"]
                ok = anyv & ~next_delta
                if self.guide_depth > 0:
                    ok &= depth < self.guide_depth
                idx = call["lane"] * call["depth_cap"] + dr.minimum(depth, call["depth_cap"] - 1)
                dr.scatter(b["p"], si.p, idx, ok)
                dr.scatter(b["wo"], wo, idx, ok)
                dr.scatter(b["pdf"], next_pdf, idx, ok)
                dr.scatter(b["L"], L, idx, ok)
                dr.scatter(b["beta"], beta * bsdf_weight, idx, ok)
                # What a learned selection probability needs: both pdfs of the direction,
                # whether the vertex could be guided, whether its BSDF has a glossy lobe.
                # The guide's pdf is wanted wherever it could guide, also where its alpha is
                # 0 now: a selection probability learned only where it is positive could never
                # leave 0.
                glossy = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Glossy)
                eligible = where if guided else mi.Bool(False)
                flags = (mi.UInt32(1) | dr.select(eligible, mi.UInt32(2), mi.UInt32(0))
                         | dr.select(glossy, mi.UInt32(4), mi.UInt32(0)))
                if guided:
                    flags |= dr.select(pick, mi.UInt32(8), mi.UInt32(0))
                dr.scatter(b["ok"], flags, idx, ok)
                if guided:
                    # Mixed lanes have it already (pg_mix); the others look it up.
                    pg = dr.select(mixed, pg_mix, g.pdf(gctx, wo, where & ok & ~mixed))
                    dr.scatter(b["pg"], pg, idx, ok)
                    dr.scatter(b["pb"], dr.select(mixed, pb_mix, bs.pdf), idx, ok)
                else:
                    dr.scatter(b["pb"], bs.pdf, idx, ok)
            elif record:
                rec_p = dr.select(first, si.p, rec_p)
                rec_wo = dr.select(first, wo, rec_wo)
                rec_pdf = dr.select(first & ~next_delta, next_pdf, rec_pdf)
                rec_L = dr.select(first, L, rec_L)
                rec_beta = dr.select(first, beta * bsdf_weight, rec_beta)
                rec_valid = rec_valid | (first & ~next_delta)

            ray = si.spawn_ray(wo)
            beta = beta * bsdf_weight
            eta = eta * next_eta
            valid_ray = valid_ray | (active & si.is_valid()
                                     & ~mi.has_flag(bs.sampled_type, mi.BSDFFlags.Null))
            prev_si = si
            prev_pdf = next_pdf
            prev_delta = next_delta

            # ---- stopping criterion (as Mitsuba's path) ----
            depth = dr.select(si.is_valid(), depth + 1, depth)
            beta_max = dr.max(mi.unpolarized_spectrum(beta))
            rr_prob = dr.minimum(beta_max * dr.square(eta), 0.95)
            rr_active = depth >= self.rr_depth
            rr_continue = sampler.next_1d() < rr_prob
            beta = dr.select(rr_active, beta * dr.rcp(rr_prob), beta)
            active = active_next & (~rr_active | rr_continue) & (beta_max != 0.0)
            return (ray, depth, L, beta, eta, active, valid_ray, on_chain, prev_si, prev_pdf,
                    prev_delta, rec_p, rec_wo, rec_pdf, rec_L, rec_beta, rec_valid)

    return GuidedIntegrator


_REGISTERED: set[str] = set()


def register() -> None:
    """Register the ``guided`` integrator for the active Mitsuba variant (idempotent)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("set a Mitsuba variant (init_mitsuba) before registering 'guided'")
    if variant in _REGISTERED:
        return
    cls = _integrator_class()
    mi.register_integrator(NAME, lambda props: cls(props))
    _REGISTERED.add(variant)


def guided_integrator(max_depth: int, guide: DirectionGuide | None = None,
                      nee: bool = True) -> Any:
    """A ``guided`` integrator at ``max_depth`` (registered first), guiding with ``guide``
    (None: plain path tracing until ``set_guide``); ``nee`` False: no next-event estimation."""
    register()
    integrator = mi.load_dict({"type": NAME, "max_depth": int(max_depth), "nee": bool(nee)})
    integrator.set_guide(guide)
    return integrator


def _register_if_ready() -> None:
    if mi.variant() is not None:
        register()


_register_if_ready()
