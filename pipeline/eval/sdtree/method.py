"""The ``sdtree`` evaluation method: practical path guiding (Mueller et al. 2017), trained online
inside the time budget, guiding the first ``guide_depth`` vertices with a smooth, diffuse BSDF
lobe, with a selection probability learned per spatial leaf. The SD-tree itself (tree, device
tables, recording, the guide the integrator samples) is ``pipeline.render.guided.sdtree``.

Training (Mueller sec. 5): pass k renders ``2^k`` spp with the guide of the previous passes
(pass 0: BSDF sampling only, no guide) through the ``guided`` integrator with
``record = "all"``, bins every recorded vertex's sample (position, direction, its mixture pdf,
the luminance of the radiance arriving along it) into the SD-tree on the device and refines it.
Passes double while the training time plus the next pass (estimated as twice the last; passes
0-2 always run) fits in ``train_fraction`` of the budget; the rest of the budget renders the
final image with the last guide. The training passes' images are kept (Mueller 2017 drops them):
every pass is an unbiased estimate, so the image is the spp-weighted mean of all passes and the
final rounds (fixed weights keep it unbiased; Mueller 2019 weights by estimated variance). All
of it is timed.

Selection probability (DESIGN.md section 7: a guide that cannot help must get out of the way):
per spatial leaf and lobe class (diffuse only / with a glossy lobe, so a glossy floor and the
diffuse wall beside it in one leaf get their own), the argmin over ``tree.alpha_grid``
(0 .. 0.8) of the second moment of the vertex estimator, estimated from the pass's records by
importance weights (``record_dr.deposit``): a record drawn from the mixture ``pdf`` contributes
``c2 * pdf / (a pg + (1 - a) pb)`` for each candidate ``a``, ``c2`` being what its direction
added to the pixel, squared and weighted by ``1 / (estimate^2 + 0.01)`` as the rMSE weighs that
pixel (estimate: the passes' image so far). The guide's pdf is recorded also where its alpha is
0, so a leaf can leave 0. Pass k's records judge pass k's guide and set the alphas of the next
guide (at least 256 records per leaf and class; else 0.5, Mueller's fixed mixture). Alpha is 0
in spatial leaves not trained yet (fewer than 64 records: a uniform sphere would only double the
BSDF weights) and at vertices whose BSDF has no diffuse lobe (rough metal, rough glass: guiding
them made sun caustics through rough glass rarer and heavier, failing the unbiasedness test).

What is smaller than Mueller's: guiding and recording stop at depth ``guide_depth`` = 3 (the
first three vertices; Mueller: all), which kept the variance per sample of all-vertex guiding
while cutting the training passes' cost; no spatial/directional box filtering of the records
(nearest leaf); the spatial split constant ``c`` defaults to 4000 instead of 12000, because our
images have far fewer pixels than Mueller's and so far fewer records per pass. The recorded
radiance is the MIS-weighted estimate along the sampled direction (NEE at the vertex itself
excluded), so light that NEE samples well is partly discounted, as in Mueller's implementation.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.eval.budget import BudgetRun, render_budget, spp_weighted_mean
from pipeline.eval.context import EvalContext, Method, square_image
from pipeline.eval.metrics import EPSILON
from pipeline.imaging import luminance
from pipeline.render.camera import pixel_paths
from pipeline.render.guided.sdtree.direction_guide import SDTreeDirectionGuide
from pipeline.render.guided.sdtree.guide_dr import SDTreeGuideDr, SpatialTreeDr
from pipeline.render.guided.sdtree.record_dr import PassBins
from pipeline.render.guided.sdtree.tree import SDTree
from pipeline.seeds import uint32_seed


def training_pass(mi: Any, scene: Any, integrator: Any, spp: int, seed: int,
                  tree: SDTree, all_vertices: bool = True,
                  max_lanes: int | None = None,
                  learn_alpha: bool = True,
                  pixel_estimate: np.ndarray | None = None,
                  spatial: SpatialTreeDr | None = None) -> tuple[dict[str, int], np.ndarray]:
    """Render ``spp`` camera paths per pixel with ``integrator``, record them (every smooth
    vertex, or the first) into ``tree`` (binned on the device, ``record_dr``); return the counts
    (recorded, dropped) and the pass's image (H, W, 3), pixel = mean of its ``spp`` paths (a box
    filter, as the evaluation's films). ``spatial``: the tree's spatial lookup if one was built
    already (the guide of the last refine has it), else one is built."""
    import drjit as dr

    sensor = scene.sensors()[0]
    w, h = (int(x) for x in sensor.film().size())
    spp = int(spp)
    total = w * h * spp
    if max_lanes is None:
        # Each call traces the integrator anew, and a chunk's vertex records take hundreds of
        # bytes a lane: 2**18 lanes balances the two.
        max_lanes = 1 << 18
    lanes_max = max(spp, max_lanes // spp * spp)  # whole pixels per chunk
    image = np.zeros((w * h, 3), np.float64)
    if spatial is None:
        spatial = SpatialTreeDr(tree)
    est = (np.zeros((w * h, 3)) if pixel_estimate is None
           else np.asarray(pixel_estimate, dtype=np.float64).reshape(w * h, 3))
    wnp = 1.0 / (np.square(np.nan_to_num(est, nan=0.0, posinf=0.0)) + EPSILON)
    weight = mi.Color3f(*(mi.Float(wnp[:, i].astype(np.float32)) for i in range(3)))
    integrator.record = "all" if all_vertices else "first"
    bins = None
    try:
        for k, start in enumerate(range(0, total, lanes_max)):
            n = min(lanes_max, total - start)
            # (Opaque offsets in pixel_paths: otherwise one compile per spp and chunk.)
            ray, pix, sampler = pixel_paths(mi, sensor, start, n, spp,
                                            uint32_seed(seed, "sdtree-pass", k))
            integrator.set_pixels(pix)
            L, _, _, _ = integrator.sample(dr.ADMode.Primal, scene, sampler, ray, None, None,
                                           mi.Bool(True))
            r = integrator.records
            if not all_vertices:  # one kernel for the path, its records and L
                dr.eval(L, *r.values())
            px = dr.block_sum(L, spp) / spp
            selection = None
            if bins is None:
                bins = PassBins(tree, spatial, moments=learn_alpha and "pg" in r)
            if learn_alpha and "pg" in r:
                # What each vertex's direction added to its pixel, squared and weighted as the
                # pixel's relative error (1 / (estimate^2 + EPSILON)) per channel.
                per_lane = dr.width(r["pg"]) // n
                lane_pix = dr.gather(mi.UInt32, pix, dr.arange(mi.UInt32, dr.width(r["pg"]))
                                     // per_lane)
                wpix = dr.gather(mi.Color3f, weight, lane_pix)
                c = r["contrib"]
                c2 = (dr.square(c[0]) * wpix[0] + dr.square(c[1]) * wpix[1]
                      + dr.square(c[2]) * wpix[2]) / 3.0
                selection = {"c2": c2, "pg": r["pg"], "pb": r["pb"],
                             "eligible": r["eligible"], "glossy": r["glossy"]}
            bins.add(r["p"], r["wo"], luminance(r["li"]), r["pdf"], r["valid"], selection)
            p0 = start // spp
            image[p0:p0 + n // spp] = np.stack([np.asarray(px[i]) for i in range(3)], -1)
        recorded, dropped = bins.flush() if bins is not None else (0, 0)
    finally:
        integrator.record = False
        integrator.records = None
        integrator.set_pixels(None)
    return {"recorded": recorded, "dropped": dropped}, image.reshape(h, w, 3).astype(np.float32)


class SDTreeMethod(Method):
    name = "sdtree"

    def __init__(self, alpha: float = 0.5, c: float = 4000.0, rho: float = 0.01,
                 max_dir_depth: int = 6, train_fraction: float = 0.5,
                 max_spatial_leaves: int = 2048, all_vertices: bool = True,
                 learn_alpha: bool = True, guide_depth: int = 3) -> None:
        self.alpha, self.c, self.rho = float(alpha), float(c), float(rho)
        self.learn_alpha = bool(learn_alpha)
        self.guide_depth = int(guide_depth)
        self.all_vertices = bool(all_vertices)
        self.max_dir_depth = int(max_dir_depth)
        self.train_fraction = float(train_fraction)
        self.max_spatial_leaves = int(max_spatial_leaves)
        self._guide: SDTreeGuideDr | None = None

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        mi = ec.mi
        t_start = time.perf_counter()
        integrator = ec.guided_integrator(None)
        integrator.guide_depth = self.guide_depth
        tree = SDTree.from_scene(ec.scene, c=self.c, rho=self.rho,
                                 max_dir_depth=self.max_dir_depth,
                                 max_spatial_leaves=self.max_spatial_leaves, alpha=self.alpha)

        def direction_guide(g: SDTreeGuideDr) -> SDTreeDirectionGuide:
            return SDTreeDirectionGuide(g, g.alpha if self.learn_alpha else self.alpha,
                                        self.all_vertices)

        guide: SDTreeGuideDr | None = None
        dguide: SDTreeDirectionGuide | None = None
        passes: list[dict[str, Any]] = []
        prior: list[tuple[int, np.ndarray]] = []
        t_last = None
        k = 0
        while True:
            t_train = time.perf_counter() - t_start
            # Passes 0-2 (1, 2, 4 spp) always run: their times include compiling the kernels
            # and cannot predict the next pass's.
            if k >= 3 and t_train + 2.0 * t_last > self.train_fraction * budget_s:
                break
            t0 = time.perf_counter()
            integrator.set_guide(dguide)
            # The image so far: the learned alpha weighs pixels as the rMSE does.
            estimate = spp_weighted_mean(prior) if prior else None
            info, image = training_pass(mi, ec.scene, integrator, 1 << k,
                                        uint32_seed(seed, "pass", k), tree, self.all_vertices,
                                        learn_alpha=self.learn_alpha, pixel_estimate=estimate,
                                        spatial=None if guide is None else guide.spatial)
            prior.append((1 << k, image))
            tree.refine(k)
            guide = SDTreeGuideDr(tree)
            dguide = direction_guide(guide)
            t_last = time.perf_counter() - t0
            used = dguide.alpha[guide.trained]
            passes.append({"spp": 1 << k, "s": round(t_last, 3), "spatial_leaves": tree.n_leaves,
                           "alpha_diffuse": round(float(used[:, 0].mean()), 3) if used.size
                           else None,
                           "alpha_glossy": round(float(used[:, 1].mean()), 3) if used.size
                           else None, **info})
            k += 1
        integrator.set_guide(dguide)
        self._guide = guide
        run = render_budget(mi, ec.scene, integrator, budget_s, seed, t_start, on_round=on_round)
        run.prior += prior
        run.extra = {"training_passes": len(passes), "training_spp": sum(p["spp"] for p in passes),
                     "spatial_leaves": tree.n_leaves,
                     "alpha": "learned" if self.learn_alpha else self.alpha,
                     "alpha_diffuse": passes[-1]["alpha_diffuse"],
                     "alpha_glossy": passes[-1]["alpha_glossy"],
                     "all_vertices": self.all_vertices, "guide_depth": self.guide_depth,
                     "passes": passes}
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        """The trained guide's density at the chosen pixel's vertex, over that pixel's square."""
        import drjit as dr

        if self._guide is None:
            return None
        mi = ec.mi
        q = ec.square_directions()
        if q is None:
            return None
        pos, w, cos = q
        n = len(w)
        p = mi.Point3f(*(mi.Float(np.full(n, pos[i], np.float32)) for i in range(3)))
        d = mi.Vector3f(*(mi.Float(np.ascontiguousarray(w[:, i], np.float32)) for i in range(3)))
        pdf = self._guide.pdf(self._guide.lookup(p, True), d, True)
        dr.eval(pdf)
        return square_image(pdf, cos)
