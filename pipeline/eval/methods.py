"""The methods of an evaluation (issue 5), each rendered to a time budget in the same scene.

- ``pt``: Mitsuba's C++ ``path`` integrator, NEE on.
- ``oracle-d1`` .. ``oracle-d3``: the ``guided`` integrator with a uniform depth-d partition whose
  leaf values come from a dense pilot of the pixel's first-vertex field (the GT field on that
  partition; its tracing time is not counted): the limit of this estimator for that partition.
- ``samples``: the same with the raw sparse-sample block means of a uniform partition (one pilot
  at ``samples_spl`` samples per block), their tracing time counted: the no-learning baseline.
- ``sdtree``: practical path guiding (``pipeline.eval.sdtree``), training counted.

All guided methods use the guide target and per-pixel selection probability of ``pilot`` (the
SD-tree has its own, learned online). Each method also gives, for one chosen pixel, its guiding
density over the pixel's square (u rows, v columns) for the report.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.directions.square import square_to_local
from pipeline.eval.budget import BudgetRun, render_budget
from pipeline.eval.pilot import PilotGuide, pilot_guides
from pipeline.seeds import uint32_seed

ORACLE_DEPTHS = (1, 2, 3)
SQUARE_RES = 64


@dataclass
class EvalContext:
    """What every method of one scene's evaluation shares."""

    mi: Any
    scene: Any
    max_depth: int
    seed: int
    pixel: tuple[int, int]
    """(x, y) of the pixel whose guiding distributions the report shows."""
    oracle_spl: int = 2
    """Pilot samples per depth-3 leaf for the oracles (4096 leaves: 8192 rays per pixel)."""
    samples_depth: int = 2
    samples_spl: int = 2
    alpha_max: float = 0.8
    _oracle: dict[int, PilotGuide] | None = None
    oracle_s: float = 0.0

    @property
    def size(self) -> tuple[int, int]:
        w, h = self.scene.sensors()[0].film().size()
        return int(w), int(h)

    def oracle_guides(self) -> dict[int, PilotGuide]:
        if self._oracle is None:
            t0 = time.perf_counter()
            self._oracle = pilot_guides(self.mi, self.scene, list(ORACLE_DEPTHS), self.oracle_spl,
                                        self.max_depth, uint32_seed(self.seed, "oracle"),
                                        self.alpha_max)
            self.oracle_s = time.perf_counter() - t0
        return self._oracle

    def pixel_frame(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(position, normal, valid) of the chosen pixel's first vertex (pixel centre)."""
        from pipeline.render.firsthit import first_hits

        x, y = self.pixel
        hits = first_hits(self.mi, self.scene, np.array([[x + 0.5, y + 0.5]]), seed=self.seed)
        return hits.position[0], hits.normal[0], bool(hits.valid[0])

    def square_directions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """For the chosen pixel's first vertex: (position, world directions at the centres of an
        R x R grid over its square, their cosines); None if the pixel has no such vertex."""
        from pipeline.directions.frames import to_world

        pos, normal, ok = self.pixel_frame()
        if not ok:
            return None
        c = (np.arange(SQUARE_RES) + 0.5) / SQUARE_RES
        u, v = np.meshgrid(c, c, indexing="ij")
        local = np.stack(square_to_local(u.ravel(), v.ravel()), -1)
        world = to_world(local, np.broadcast_to(normal, local.shape))
        return pos, world, local[:, 2]


def square_image(pdf_solid: Any, cos: np.ndarray) -> np.ndarray:
    """Solid-angle densities at ``square_directions`` -> the (R, R) density over the square."""
    p = np.asarray(pdf_solid, np.float64) * np.pi / np.maximum(cos, 1e-12)
    return p.reshape(SQUARE_RES, SQUARE_RES)


def bsdf_square_density(ec: EvalContext) -> np.ndarray | None:
    """The BSDF sampling density at the chosen pixel, over its square (what ``pt`` samples)."""
    import drjit as dr

    from pipeline.render.firsthit import first_vertex

    mi = ec.mi
    q = ec.square_directions()
    if q is None:
        return None
    _, w, cos = q
    n = len(w)
    x, y = ec.pixel
    width, height = ec.size
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(ec.seed, n)
    fuv = mi.Point2f(mi.Float(np.full(n, (x + 0.5) / width, np.float32)),
                     mi.Float(np.full(n, (y + 0.5) / height, np.float32)))
    fv = first_vertex(mi, ec.scene, fuv, sampler)
    wd = mi.Vector3f(*(mi.Float(np.ascontiguousarray(w[:, k], np.float32)) for k in range(3)))
    pdf = fv.si.bsdf().pdf(mi.BSDFContext(), fv.si, fv.si.to_local(wd), fv.found)
    dr.eval(pdf)
    return square_image(pdf, cos)


class Method:
    name = ""

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        raise NotImplementedError

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return None


class PathTracer(Method):
    name = "pt"

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        integrator = ec.mi.load_dict({"type": "path", "max_depth": ec.max_depth})
        return render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start,
                             on_round=on_round)

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return bsdf_square_density(ec)


def _guided_integrator(ec: EvalContext, guide: PilotGuide) -> Any:
    from pipeline.eval.guided import PixelGuide, register

    register()
    integrator = ec.mi.load_dict({"type": "guided", "max_depth": ec.max_depth})
    integrator.set_guide(PixelGuide.from_numpy(guide.distribution(), guide.normals, guide.alpha,
                                               guide.width, guide.height))
    return integrator


def _pixel_square(ec: EvalContext, guide: PilotGuide | None) -> np.ndarray | None:
    if guide is None:
        return None
    x, y = ec.pixel
    p = y * guide.width + x
    return guide.square_density(p, SQUARE_RES) if guide.valid[p] else None


class Oracle(Method):
    def __init__(self, depth: int) -> None:
        self.depth = int(depth)
        self.name = f"oracle-d{self.depth}"

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        guide = ec.oracle_guides()[self.depth]  # not timed: the GT is given
        t_start = time.perf_counter()
        integrator = _guided_integrator(ec, guide)
        run = render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start,
                            on_round=on_round)
        run.extra = {"gt_s_not_counted": ec.oracle_s, **guide.stats}
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, ec.oracle_guides()[self.depth])


class Samples(Method):
    name = "samples"

    def __init__(self) -> None:
        self._last: PilotGuide | None = None

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        guide = pilot_guides(ec.mi, ec.scene, [ec.samples_depth], ec.samples_spl, ec.max_depth,
                             uint32_seed(seed, "samples"), ec.alpha_max)[ec.samples_depth]
        self._last = guide
        integrator = _guided_integrator(ec, guide)
        run = render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start,
                            on_round=on_round)
        run.extra = dict(guide.stats)
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self._last)


def make_method(name: str) -> Method:
    """A method by its report name (see the module docstring)."""
    if name == "pt":
        return PathTracer()
    if name == "samples":
        return Samples()
    if name.startswith("oracle-d") and name[8:].isdigit() and int(name[8:]) in ORACLE_DEPTHS:
        return Oracle(int(name[8:]))
    if name == "sdtree":
        from pipeline.eval.sdtree.method import SDTreeMethod

        return SDTreeMethod()
    raise ValueError(name)


METHODS = ("pt", "sdtree", "oracle-d1", "oracle-d2", "oracle-d3", "samples")
