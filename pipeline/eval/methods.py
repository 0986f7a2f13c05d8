"""The methods of an evaluation (DESIGN.md sections 7-9), each rendered to a time budget.

- ``pt``: Mitsuba's C++ ``path`` integrator, NEE on.
- ``oracle-d1`` .. ``oracle-d3``: the ``guided`` integrator with a uniform depth-d partition whose
  leaf values come from a dense pilot of the pixel's first-vertex field (the GT field on that
  partition; its tracing time is not counted): the limit of this estimator for that partition.
- ``samples``: the same with the raw sparse-sample block means of a uniform partition (one pilot
  at ``samples_spl`` samples per block), their tracing time counted: the no-learning baseline.
- ``sdtree``: practical path guiding (``pipeline.eval.sdtree``), training counted.

The oracles and ``samples`` use the guide target and per-pixel selection probability of
``pilot``, made and used as a ``GuideConfig`` says (target, frame, alpha bounds, the gate; name
tokens override it per method), and the ``gate`` that renders with ``path`` where the guide
promises no gain at its cost. The SD-tree has its own, learned online. Each method also gives,
for one chosen pixel, its guiding density over the pixel's square (u rows, v columns).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pipeline.directions.square import square_to_local
from pipeline.eval.budget import BudgetRun, render_budget, render_image
from pipeline.eval.metrics import EPSILON, luminance_variance
from pipeline.eval.pilot import FRAMES, TARGETS, PilotGuide, pilot_guides
from pipeline.seeds import uint32_seed

ORACLE_DEPTHS = (1, 2, 3)
SQUARE_RES = 64


@dataclass(frozen=True)
class GuideConfig:
    """How a pilot-built per-pixel guide is made and used (DESIGN.md section 7)."""

    target: str = "T"
    """"T": the part of L_i that NEE does not sample well; "L": the full L_i."""
    frame: str = "vertex"
    """The square's frame: "pixel" (the pixel centre's vertex), "vertex" (each path's own vertex
    where it agrees with the pixel centre's, else no guiding) or "tile"."""
    alpha_max: float = 0.8
    """Largest selection probability."""
    alpha_z: float = 0.0
    """Shrinkage of the selection probability toward 0 (``pilot.choose_alpha``'s ``z``)."""
    gate: bool = True
    """Render with Mitsuba's ``path`` when the guide's predicted variance ratio times its
    measured cost per sample does not promise a gain (``gate``)."""

    @property
    def pilot_frame(self) -> str:
        """The frame the pilot traces in: the "vertex" frame uses the "pixel" frame's pilot."""
        return "pixel" if self.frame == "vertex" else self.frame

    def with_tokens(self, tokens: list[str]) -> GuideConfig:
        """This configuration with a method name's suffix tokens applied: "T"/"L", a frame,
        "aNN" (alpha_max NN %), "zX" (alpha_z X), "gate"/"nogate". ValueError if unknown."""
        cfg = self
        for t in tokens:
            if t in TARGETS:
                cfg = replace(cfg, target=t)
            elif t in FRAMES:
                cfg = replace(cfg, frame=t)
            elif t in ("gate", "nogate"):
                cfg = replace(cfg, gate=t == "gate")
            elif t[:1] == "a" and t[1:].isdigit() and 0 <= int(t[1:]) < 100:
                cfg = replace(cfg, alpha_max=int(t[1:]) / 100)
            elif t[:1] == "z" and _is_number(t[1:]) and float(t[1:]) >= 0:
                cfg = replace(cfg, alpha_z=float(t[1:]))
            else:
                raise ValueError(t)
        return cfg


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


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
    guide: GuideConfig = GuideConfig()
    """The default guide configuration of the oracles and ``samples``."""
    tile: int = 8
    """Tile side in pixels of the oracles' tile frames (``oracle-dD-tile``)."""
    pt_variance: np.ndarray | None = None
    """(P,) the path tracer's luminance variance per sample of each pixel, from the reference's
    rounds (given to the oracles' gate, as their GT is)."""
    ref_luminance: np.ndarray | None = None
    """(P,) the reference's luminance."""
    _oracle: dict[tuple, dict[int, PilotGuide]] = field(default_factory=dict)
    oracle_s: float = 0.0

    @property
    def size(self) -> tuple[int, int]:
        w, h = self.scene.sensors()[0].film().size()
        return int(w), int(h)

    def pilot(self, cfg: GuideConfig, depths: list[int], spl: int, seed: int) -> dict[int,
                                                                                  PilotGuide]:
        """Pilot guides of ``depths`` made as ``cfg`` says (``GuideConfig.pilot_frame``)."""
        guides = pilot_guides(self.mi, self.scene, depths, spl, self.max_depth, seed,
                              cfg.alpha_max, target=cfg.target, frame=cfg.pilot_frame,
                              tile=self.tile, alpha_z=cfg.alpha_z)
        return {d: replace(g, frame=cfg.frame) for d, g in guides.items()}

    def oracle_guides(self, cfg: GuideConfig) -> dict[int, PilotGuide]:
        """The dense-pilot guides of every oracle depth for one configuration, made once."""
        key = (cfg.target, cfg.pilot_frame, cfg.alpha_max, cfg.alpha_z)
        if key not in self._oracle:
            t0 = time.perf_counter()
            self._oracle[key] = self.pilot(cfg, list(ORACLE_DEPTHS), self.oracle_spl,
                                           uint32_seed(self.seed, "oracle"))
            self.oracle_s += time.perf_counter() - t0
        return {d: replace(g, frame=cfg.frame) for d, g in self._oracle[key].items()}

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


def guided_integrator(ec: EvalContext, guide: PilotGuide) -> Any:
    """The ``guided`` integrator of a pilot guide, at the evaluation's depth."""
    from pipeline.directions.guiding_dr import LeafDistributionDr
    from pipeline.eval.guided import PixelGuide, register

    register()
    integrator = ec.mi.load_dict({"type": "guided", "max_depth": ec.max_depth})
    dist = LeafDistributionDr.from_values(guide.hierarchy, guide.values, guide.floor)
    integrator.set_guide(PixelGuide.from_numpy(dist, guide.normals, guide.alpha,
                                               guide.width, guide.height,
                                               vertex_frame=guide.frame == "vertex"))
    return integrator


def predicted_variance_ratio(guide: PilotGuide, v_pt: np.ndarray, ref_l: np.ndarray) -> float:
    """The guided estimator's rMSE over path's at equal spp, as the pilot predicts it.

    With ``v_pt`` the path tracer's variance per sample of each pixel (luminance) and the
    pilot's ``v0 = var_bsdf``, ``v1 = var_guided`` of its first bounce, guiding removes the
    share ``min(v0, v_pt) / v_pt`` of pt's variance by the pilot's factor ``1 - v1 / v0``:

        v_g = v_pt - min(v0, v_pt) * (1 - v1 / v0)
        ratio = sum w v_g / sum w v_pt,   w = 1 / (ref^2 + 0.01)  (as the rMSE weighs pixels)

    A pixel whose alpha is 0 keeps ``v_pt``; a pilot that saw more variance than pt's rounds
    (a rare path at the pixel centre's vertex) scales pt's variance, it does not replace it."""
    wt = np.where(guide.valid, 1.0 / (np.square(ref_l) + EPSILON), 0.0)
    v0, v1 = guide.var_bsdf, guide.var_guided
    keep = np.where(v0 > 0, v1 / np.where(v0 > 0, v0, 1.0), 1.0)
    v_g = v_pt - np.minimum(v0, v_pt) * (1.0 - keep)
    return float((wt * v_g).sum() / max((wt * v_pt).sum(), 1e-300))


def gate(ec: EvalContext, guide: PilotGuide, build: Any, given: bool = False,
         rounds: int = 4) -> tuple[Any, dict[str, Any], list[tuple[int, np.ndarray]]]:
    """The integrator to render with: ``build()`` (the guided one) if guiding promises a gain
    at its cost, else Mitsuba's ``path``; the decision, and the probe images it rendered.

    A guide cannot help where its alpha is 0 everywhere, or where its predicted variance ratio
    (``predicted_variance_ratio``) is at least 1: then ``path`` goes on without building the
    guided integrator. Otherwise both render ``rounds`` short probe rounds, timed (the guided
    one after a compile), and guiding goes on where ``predicted * cost < 1`` (``cost``: its
    time per sample over path's). The probe images are unbiased samples of the pixels, kept by
    the caller (the guided probe's only if it guides: a guide that loses may have the heavier
    tail). ``v_pt`` comes from the reference when ``given`` (an oracle: the GT is given)
    and ``ec`` has it, else from the path probe's rounds. All of it counts in the method's time.
    """
    path = ec.mi.load_dict({"type": "path", "max_depth": ec.max_depth})
    if not np.any(guide.alpha > 0):
        return path, {"gate": "path", "gate_reason": "alpha is 0 everywhere"}, []
    w, h = ec.size
    spp = max(2, -(-(1 << 19) // (w * h * rounds)))  # about 2^19 paths a round

    def probe(integ: Any, name: str) -> tuple[float, list[np.ndarray]]:
        t0 = time.perf_counter()
        imgs = [render_image(ec.mi, ec.scene, integ, spp,
                             uint32_seed(ec.seed, "gate", name, k, guide.depth))
                for k in range(rounds)]
        return time.perf_counter() - t0, imgs

    prior: list[tuple[int, np.ndarray]] = []
    t_path = None
    if given and ec.pt_variance is not None:
        v_pt, ref_l, source = ec.pt_variance, ec.ref_luminance, "reference"
    else:
        t_path, imgs = probe(path, "path")
        prior += [(spp, img) for img in imgs]
        (v_pt, ref_l), source = luminance_variance(np.stack(imgs), spp), "probe"
    predicted = predicted_variance_ratio(guide, v_pt, ref_l)
    decision: dict[str, Any] = {"predicted_variance_ratio": predicted,
                                "gate_variance_from": source}
    if predicted >= 1.0:
        return path, {"gate": "path", "gate_reason": "no gain predicted", **decision}, prior
    integrator = build()
    render_image(ec.mi, ec.scene, integrator, 1, uint32_seed(ec.seed, "gate-warm"))  # compile
    t_guided, guided_imgs = probe(integrator, "guided")
    if t_path is None:
        t_path, imgs = probe(path, "path")
        prior += [(spp, img) for img in imgs]
    cost = t_guided / max(t_path, 1e-9)
    use = predicted * cost < 1.0
    if use:  # the decision depends on the clock, not on these images: dropping them is unbiased
        prior += [(spp, img) for img in guided_imgs]
    return (integrator if use else path), {
        "gate": "guided" if use else "path",
        "gate_reason": "gain beats cost" if use else "cost beats gain", "cost_ratio": cost,
        "gate_probe_spp": sum(n for n, _ in prior), **decision}, prior


def _render_guided(ec: EvalContext, guide: PilotGuide, cfg: GuideConfig, budget_s: float,
                   seed: int, t_start: float, on_round=None, given: bool = False) -> BudgetRun:
    decision: dict[str, Any] = {}
    prior: list[tuple[int, np.ndarray]] = []
    if cfg.gate:
        integrator, decision, prior = gate(ec, guide, lambda: guided_integrator(ec, guide),
                                           given)
    else:
        integrator = guided_integrator(ec, guide)
    run = render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start, on_round=on_round)
    run.prior = prior
    run.extra = {**guide.stats, **decision}
    return run


def _pixel_square(ec: EvalContext, guide: PilotGuide | None) -> np.ndarray | None:
    if guide is None:
        return None
    x, y = ec.pixel
    p = y * guide.width + x
    return guide.square_density(p, SQUARE_RES) if guide.valid[p] else None


class Oracle(Method):
    """``oracle-dD[-TOKEN...]``: the dense pilot's guide of uniform depth D, made and used as
    the evaluation's ``GuideConfig`` with the name's tokens applied (``GuideConfig.with_tokens``,
    e.g. ``oracle-d2-L-tile``, ``oracle-d2-pixel-z0-nogate``)."""

    def __init__(self, depth: int, tokens: list[str] | None = None) -> None:
        self.depth, self.tokens = int(depth), list(tokens or [])
        GuideConfig().with_tokens(self.tokens)  # a ValueError now for an unknown token
        self.name = "-".join([f"oracle-d{self.depth}", *self.tokens])

    def config(self, ec: EvalContext) -> GuideConfig:
        return ec.guide.with_tokens(self.tokens)

    def guide(self, ec: EvalContext) -> PilotGuide:
        return ec.oracle_guides(self.config(ec))[self.depth]

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        guide = self.guide(ec)  # not timed: the GT is given
        run = _render_guided(ec, guide, self.config(ec), budget_s, seed, time.perf_counter(),
                             on_round, given=True)
        run.extra["gt_s_not_counted"] = ec.oracle_s
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self.guide(ec))


class Samples(Method):
    """``samples[-TOKEN...]``: the guide from a sparse pilot, its time counted."""

    def __init__(self, tokens: list[str] | None = None) -> None:
        self.tokens = list(tokens or [])
        GuideConfig().with_tokens(self.tokens)
        self.name = "-".join(["samples", *self.tokens])
        self._last: PilotGuide | None = None

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        cfg = ec.guide.with_tokens(self.tokens)
        guide = ec.pilot(cfg, [ec.samples_depth], ec.samples_spl,
                         uint32_seed(seed, "samples"))[ec.samples_depth]
        self._last = guide
        return _render_guided(ec, guide, cfg, budget_s, seed, t_start, on_round)

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self._last)


def make_method(name: str) -> Method:
    """A method by its report name (see the module docstring)."""
    if name == "pt":
        return PathTracer()
    if name == "samples" or name.startswith("samples-"):
        return Samples(name.split("-")[1:])
    if name.startswith("oracle-d"):
        depth, *tokens = name[8:].split("-")
        if depth.isdigit() and int(depth) in ORACLE_DEPTHS:
            return Oracle(int(depth), tokens)
    if name == "sdtree":
        from pipeline.eval.sdtree.method import SDTreeMethod

        return SDTreeMethod()
    raise ValueError(name)


METHODS = ("pt", "sdtree", "oracle-d1", "oracle-d2", "oracle-d3", "samples")
