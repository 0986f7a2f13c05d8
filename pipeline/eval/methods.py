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

The registry of methods by name is ``registry.make_method``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.eval.budget import BudgetRun, render_budget, render_image
from pipeline.eval.context import SQUARE_RES, EvalContext, GuideConfig, Method, square_image
from pipeline.eval.metrics import EPSILON, luminance_variance
from pipeline.eval.pilot import PilotGuide
from pipeline.seeds import uint32_seed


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


class PathTracer(Method):
    name = "pt"

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        integrator = ec.path_integrator()
        return render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start,
                             on_round=on_round)

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return bsdf_square_density(ec)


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


def measured_variance_ratio(guided: list[np.ndarray], path: list[np.ndarray],
                            ref_l: np.ndarray | None) -> float:
    """The guided probes' variance over the path probes' (luminance, per pixel, weighted as the
    rMSE weighs pixels: ``1 / (ref^2 + 0.01)``; the probes' own mean where no reference)."""
    vg, _ = luminance_variance(np.stack(guided), 1)
    vp, lp = luminance_variance(np.stack(path), 1)
    ref = lp if ref_l is None else ref_l
    wt = 1.0 / (np.square(ref) + EPSILON)
    return float((wt * vg).sum() / max((wt * vp).sum(), 1e-300))


def timed_rounds(ec: EvalContext, integrator: Any, spp: int, seeds: list[int]
                 ) -> tuple[list[float], list[np.ndarray]]:
    """One render of ``spp`` per seed: each round's time and image."""
    times, imgs = [], []
    for s in seeds:
        t0 = time.perf_counter()
        imgs.append(render_image(ec.mi, ec.scene, integrator, spp, s))
        times.append(time.perf_counter() - t0)
    return times, imgs


MIN_PROBE_GAIN = 0.05
"""The gate builds and probes a guide only where, at the guided integrator's least cost and in
the time its probe leaves of the budget, the predicted variance ratio promises at least this
much less error than ``path``: a probe that says no is time lost (a build, a compile, guided
rounds that enter no image), and a gain of a few per cent cannot repay it."""
COST_PRIOR = 1.0
"""The guided integrator's cost per sample over ``path``'s that the probe decision assumes when
the scene's least cost (``learned.headroom``'s ``cost_floor``) is not measured: ``bench guided``
puts it at 0.98-1.09 on the shared scenes (docs/guided.md)."""


def worth_probing(ec: EvalContext, predicted: float, budget_s: float | None
                  ) -> tuple[bool, dict[str, Any]]:
    """Whether a guide of predicted variance ratio ``predicted`` is worth the gate's probe on a
    budget of ``budget_s``: ``predicted * floor / (1 - share) < 1 - MIN_PROBE_GAIN``, where
    ``floor`` is the scene's least cost of guiding and ``share`` the last probe's time on this
    scene over the budget (0 before the first)."""
    room = ec.shared.get("headroom") or {}
    floor = float(room.get("cost_floor") or COST_PRIOR)
    probe_s = float(ec.shared.get("gate:probe_s", 0.0))
    share = min(probe_s / budget_s, 0.99) if budget_s else 0.0
    keep = predicted * floor / (1.0 - share)
    return keep < 1.0 - MIN_PROBE_GAIN, {"probe_cost_floor": floor, "probe_share": share,
                                         "probe_predicted_keep": keep}


def gate(ec: EvalContext, guide: PilotGuide, build: Any, given: bool = False,
         rounds: int = 4, measured: bool = False, budget_s: float | None = None
         ) -> tuple[Any, dict[str, Any], list[tuple[int, np.ndarray]]]:
    """The integrator to render with: ``build()`` (the guided one) if guiding promises a gain
    at its cost, else Mitsuba's ``path``; the decision, and the probe images it rendered.

    A guide cannot help where its alpha is 0 everywhere, or where its predicted variance ratio
    (``predicted_variance_ratio``) is at least 1, and is not worth a probe where that ratio at
    the scene's least cost, in the time the probe leaves of ``budget_s``, promises less than
    ``MIN_PROBE_GAIN`` (``worth_probing``): then ``path`` goes on without building the
    guided integrator. Otherwise both render ``rounds`` short probe rounds, timed (the guided
    one after a compile), and guiding goes on where ``predicted * cost < 1`` (``cost``: its
    time per sample over path's, each render's fixed cost, from two 1-spp renders, apart).
    The probe images are unbiased samples of the pixels, kept by
    the caller (the guided probe's only if it guides: a guide that loses may have the heavier
    tail). ``v_pt`` comes from the reference when ``given`` (an oracle: the GT is given)
    and ``ec`` has it, else from the path probe's rounds. All of it counts in the method's time.
    The measured cost ratio is kept for the scene (``ec.shared``): a later run whose predicted
    gain it already beats renders with ``path`` at once, with no build, compile or guided probe.
    """
    path = ec.path_integrator()
    if not np.any(guide.alpha > 0):
        return path, {"gate": "path", "gate_reason": "alpha is 0 everywhere"}, []
    w, h = ec.size
    spp = max(2, -(-(1 << 19) // (w * h * rounds)))  # about 2^19 paths a round

    def probe(integ: Any, name: str) -> tuple[float, list[np.ndarray]]:
        # The median round times the rounds: a compile (a new kernel) or a hiccup of the shared
        # machine in one round does not decide the cost.
        times, imgs = timed_rounds(ec, integ, spp, [uint32_seed(ec.seed, "gate", name, k,
                                                                guide.depth)
                                                    for k in range(rounds)])
        return float(np.median(times)) * rounds, imgs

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
    worth, why = worth_probing(ec, predicted, budget_s)
    decision.update(why)
    if not worth:
        return path, {"gate": "path", "gate_reason": f"no gain worth a probe: predicted "
                      f"{predicted:.2f} x cost {why['probe_cost_floor']:.2f} at least, in "
                      f"{1 - why['probe_share']:.0%} of the budget",
                      "gate_probe_spp": sum(n for n, _ in prior), **decision}, prior
    # The cost ratio is the integrator's and the scene's, not the run's: once measured on this
    # scene it decides a losing guide without building, compiling and probing it again.
    cost_key = f"gate:cost_ratio:{guide.frame}"
    known = ec.shared.get(cost_key)
    if known is not None and predicted * known >= 1.0:
        return path, {"gate": "path", "gate_reason": "cost beats gain (this scene's measured "
                      "cost)", "cost_ratio": known, "cost_ratio_cached": True,
                      "gate_probe_spp": sum(n for n, _ in prior), **decision}, prior
    t0 = time.perf_counter()
    integrator = build()
    render_image(ec.mi, ec.scene, integrator, 1, uint32_seed(ec.seed, "gate-warm"))  # compile
    t_build = time.perf_counter() - t0
    t_guided, guided_imgs = probe(integrator, "guided")
    if t_path is None:
        t_path, imgs = probe(path, "path")
        prior += [(spp, img) for img in imgs]
    # The cost per sample, a render's fixed cost apart (recording the Python integrator: about
    # 0.1 s, most of a small probe round; the budget's rounds are long and pay it once each):
    # the fastest of two 1-spp renders of each is that fixed cost.
    t0 = time.perf_counter()
    fixed = {name: min(timed_rounds(ec, integ, 1, [uint32_seed(ec.seed, "gate-fixed", name, k)
                                                   for k in range(2)])[0])
             for name, integ in (("guided", integrator), ("path", path))}
    t_fixed = time.perf_counter() - t0
    per_g = max(t_guided / rounds - fixed["guided"], 0.05 * t_guided / rounds)
    per_p = max(t_path / rounds - fixed["path"], 0.05 * t_path / rounds)
    cost = per_g / max(per_p, 1e-9)
    ec.shared[cost_key] = cost
    # What a probe costs on this scene: the next decision weighs its gain against it.
    ec.shared["gate:probe_s"] = t_build + t_guided + t_fixed
    use = predicted * cost < 1.0
    if measured:
        # A guide whose promise rests on its own field: the probes judge it. The decision then
        # depends on the probe images, so none of them enters the image.
        path_imgs = [img for _, img in prior[-rounds:]]
        ratio = measured_variance_ratio(guided_imgs, path_imgs, ec.ref_luminance)
        decision["measured_variance_ratio"] = ratio
        use = use and ratio * cost < 1.0
        prior = []
    elif use:  # the decision depends on the clock, not on these images: dropping them is unbiased
        prior += [(spp, img) for img in guided_imgs]
    decision.update({"gate_build_s": t_build, "gate_probe_path_s": t_path,
                     "gate_probe_guided_s": t_guided, "gate_fixed_s": fixed,
                     "cost_ratio_probe_rounds": t_guided / max(t_path, 1e-9),
                     # What went into no image: the guided integrator's build and compile,
                     # and its probes where they are dropped.
                     "gate_waste_s": t_build + t_fixed
                     + (0.0 if use and not measured else t_guided)
                     + (t_path if measured else 0.0)})
    return (integrator if use else path), {
        "gate": "guided" if use else "path",
        "gate_reason": "gain beats cost" if use else "cost beats gain", "cost_ratio": cost,
        "gate_probe_spp": sum(n for n, _ in prior), **decision}, prior


def _guided(ec: EvalContext, guide: PilotGuide) -> Any:
    """The ``guided`` integrator of a pilot guide, at the evaluation's depth."""
    return ec.guided_integrator(guide.pixel_guide())


def _render_guided(ec: EvalContext, guide: PilotGuide, cfg: GuideConfig, budget_s: float,
                   seed: int, t_start: float, on_round=None, given: bool = False,
                   measured: bool = False) -> BudgetRun:
    decision: dict[str, Any] = {}
    prior: list[tuple[int, np.ndarray]] = []
    if cfg.gate:
        integrator, decision, prior = gate(ec, guide, lambda: _guided(ec, guide), given,
                                           measured=measured, budget_s=budget_s)
    else:
        integrator = _guided(ec, guide)
    run = render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start, on_round=on_round)
    run.prior += prior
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

    def guide(self, ec: EvalContext, seed: int) -> PilotGuide:
        """The sparse pilot's guide (``samples_depth``, ``samples_spl``), traced now."""
        depth = ec.settings.samples_depth
        return ec.pilot(ec.guide.with_tokens(self.tokens), [depth], ec.settings.samples_spl,
                        uint32_seed(seed, "samples"))[depth]

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        guide = self._last = self.guide(ec, seed)
        return _render_guided(ec, guide, ec.guide.with_tokens(self.tokens), budget_s, seed,
                              t_start, on_round)

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self._last)
