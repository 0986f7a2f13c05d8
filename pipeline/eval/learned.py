"""The learned methods of an evaluation (paper section 7; DESIGN.md sections 7-8).

- ``ours``: the film's G-buffer features, Algorithm 2 with the checkpoint's Q-network (new
  samples traced on demand), the R-network's reconstruction of every pixel's field on its
  tile's hierarchy, the per-pixel selection probability (``adaptive.guide.field_alpha``), then
  the ``guided`` integrator. All of it counts in its time. The samples Algorithm 2 traces do not
  enter the image: they are incident radiance at each pixel centre's vertex, not estimates of
  the pixel (its footprint and its direct light would be missing).
- ``ours-r-only``: the same with uniform 4 x 4 blocks (depth 1, ``r_only_spb`` samples each)
  and no Q-network: the paper's "using only R-net".
- ``oracle``: the GT field (a dense pilot of the full incident radiance, its time not counted)
  on the partition ``ours`` chose in its last run, with ``ours``'s selection probability: the
  limit of the learned method. Run it after ``ours``; without one, it runs Algorithm 2 itself
  (not timed).

``ours`` gets out of the way three times. It renders with the path tracer, without running
Algorithm 2, when its preprocessing (Algorithm 2, the selection probability, the gate) is
predicted to take more than ``ours_max_fraction`` of the budget (its last measured cost per
pixel on this scene, else the checkpoint card's curve: Algorithm 2's, or for ``ours-r-only``
the uniform blocks'), or, with the gate on, when a cheap probe (``headroom``, measured on the
evaluation's first run of a scene and reused by the others) shows that even a perfect
first-bounce guide, at the least cost of the guided integrator and in the time the field's
predicted cost leaves (a share f of the budget is lost to the render: the guide must keep less
than (1 - f)(1 - ``MIN_HEADROOM``) of the variance times cost), would lower the path tracer's
error at equal time by less than ``MIN_HEADROOM`` (most of the variance can live in later
bounces that a first-bounce guide does not touch; and with NEE on the guided integrator,
Python, costs more per sample than Mitsuba's C++ ``path``); and after Algorithm 2, its gate
renders a few probe rounds with both integrators and guides only where the measured variance
ratio times the cost ratio promises a gain.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.eval.budget import BudgetRun, render_budget
from pipeline.eval.context import EvalContext, Method
from pipeline.eval.methods import _pixel_square, _render_guided
from pipeline.eval.pilot import PilotGuide
from pipeline.seeds import uint32_seed

MIN_HEADROOM = 0.1
"""``ours`` runs Algorithm 2 only where a perfect first-bounce guide, at the guided integrator's
least cost and in the time the field leaves, would lower the path tracer's error at equal time
by at least this share (``headroom``)."""
ALPHA_MAX = 0.5
"""The learned guide's largest selection probability: its field is a prediction, and one-sample
MIS with the BSDF at alpha <= 0.5 is at most twice BSDF sampling's variance wherever it errs."""


def learned_run(ec: EvalContext, seed: int, uniform_spb: int | None = None) -> dict[str, Any]:
    """Algorithm 2 (or, with ``uniform_spb``, uniform depth-1 blocks) and the R-network on the
    film (``adaptive.guide.learn_field``): the ``LearnedField`` and the time of each part."""
    from pipeline.adaptive.guide import learn_field

    field, times = learn_field(ec.mi, ec.scene, ec.learned(), ec.max_depth, seed, uniform_spb)
    return {"field": field, "times": times}


def field_guide(ec: EvalContext, field: Any, values: np.ndarray, alpha: Any, seed: int,
                stats: dict[str, Any]) -> tuple[PilotGuide, Any]:
    """A ``PilotGuide`` (tile frame, finest-grid leaves) of ``values`` with ``alpha``
    (``adaptive.guide.FieldAlpha``; None: estimated from ``values`` now), and the alpha."""
    from pipeline.adaptive.guide import field_alpha
    from pipeline.directions.hierarchy import Hierarchy

    w, h = ec.size
    if alpha is None:
        alpha = field_alpha(ec.mi, ec.scene, values, field.depth, field.normals, field.valid,
                            min(ec.settings.alpha_max, ALPHA_MAX), uint32_seed(seed, "alpha"),
                            max_chain=ec.learned().max_chain)
    a = alpha.alpha[field.valid]
    stats = {**stats, "alpha_mean": float(a.mean()) if a.size else 0.0,
             "alpha_zero_fraction": float((a == 0).mean()) if a.size else 1.0,
             "m2_ratio_median": float(np.median(alpha.gain[field.valid])) if a.size else 1.0,
             "samples_per_pixel": float(field.samples[field.valid].mean()) if a.size else 0.0,
             "leaves_per_tile": float(field.leaves.mean()) if field.leaves.size else 0.0}
    guide = PilotGuide(field.depth, Hierarchy.uniform(field.depth), values, alpha.alpha,
                       field.normals, field.valid, w, h, var_bsdf=alpha.var_bsdf,
                       var_guided=alpha.var_guided, frame="tile", stats=stats)
    return guide, alpha


def headroom(ec: EvalContext, seed: int, rounds: int = 4) -> dict[str, Any]:
    """What any first-bounce guide could gain here, and what guiding costs, measured cheaply.

    The path tracer's variance per pixel from ``rounds`` probe renders, and the first bounce's
    share of it from a coarse pilot (16 uniform and 16 BSDF directions a pixel): ``best_ratio``
    is the variance ratio a perfect guide would reach (``methods.predicted_variance_ratio`` with
    no variance left at the first bounce). ``cost_floor`` is the ``guided`` integrator's time
    per sample without a guide over the path tracer's (median rounds): what any guide costs at
    least. Every probe image is an unbiased path tracer's: all are kept in the image."""
    from pipeline.eval.budget import render_image
    from pipeline.eval.methods import predicted_variance_ratio, timed_rounds
    from pipeline.eval.metrics import luminance_variance
    from pipeline.eval.pilot import pilot_guides

    t0 = time.perf_counter()
    w, h = ec.size
    spp = max(2, -(-(1 << 18) // (w * h * rounds)))
    path, unguided = ec.path_integrator(), ec.guided_integrator(None)
    render_image(ec.mi, ec.scene, unguided, 1, uint32_seed(seed, "headroom-warm"))  # compile

    seeds = [uint32_seed(seed, "headroom", k) for k in range(rounds + 2)]
    t_path, imgs = timed_rounds(ec, path, spp, seeds[:rounds])
    t_guided, g_imgs = timed_rounds(ec, unguided, spp, seeds[rounds:])
    v_pt, ref_l = luminance_variance(np.stack(imgs), spp)
    pilot = pilot_guides(ec.mi, ec.scene, [1], 1, ec.max_depth, uint32_seed(seed, "headroom"),
                         0.0, bsdf_samples=16, target="L")[1]
    pilot.var_guided = np.zeros_like(pilot.var_bsdf)
    best = predicted_variance_ratio(pilot, v_pt, ref_l)
    cost = float(np.median(t_guided) / max(np.median(t_path), 1e-9))
    return {"best_ratio": best, "cost_floor": cost,
            "prior": [(spp, img) for img in imgs + g_imgs],
            "seconds": time.perf_counter() - t0}


class Ours(Method):
    """``ours`` and ``ours-r-only`` (see the module docstring)."""

    def __init__(self, r_only: bool = False) -> None:
        self.r_only = r_only
        self.name = "ours-r-only" if r_only else "ours"
        self.field_kind = "uniform blocks" if r_only else "Algorithm 2"
        self._last: PilotGuide | None = None

    def _predicted_s(self, ec: EvalContext) -> float:
        ck = ec.learned()
        w, h = ec.size
        measured = ec.shared.get(f"{self.name}:seconds_per_pixel")
        # This scene's own last run, once there is one; before it, the card's measured curve
        # (its compiles paid once a process, as here).
        if measured is not None:
            return measured * w * h
        return ck.predicted_seconds(w * h, ec.settings.r_only_spb if self.r_only else None)

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        predicted = self._predicted_s(ec)
        limit = ec.settings.ours_max_fraction * budget_s
        if predicted > limit:
            run = render_budget(ec.mi, ec.scene, ec.path_integrator(), budget_s, seed, t_start,
                                on_round=on_round)
            run.extra = {"gate": "path", "gate_reason": f"{self.field_kind} predicted "
                         f"{predicted:.3g} s > {limit:.3g} s", "learned_predicted_s": predicted,
                         "learned_field": "not built"}
            return run
        # Without the gate (``--no-gate``) no measured cost decides: the headroom is not probed.
        # With it, a scene's headroom is measured once an evaluation: later runs (repeats,
        # budgets) decide from it without probing again.
        if not ec.guide.gate:
            room = {"best_ratio": None, "cost_floor": None, "prior": [], "seconds": 0.0}
        elif "headroom" in ec.shared:
            room = {**ec.shared["headroom"], "prior": [], "seconds": 0.0, "cached": True}
        else:
            room = ec.shared["headroom"] = headroom(ec, seed)
        # The field's predicted time is lost to the render: a perfect guide must pay it back.
        after = 1.0 - min(predicted / budget_s, 0.99)
        if ec.guide.gate and (room["best_ratio"] * room["cost_floor"] / after
                              > 1.0 - MIN_HEADROOM):
            run = render_budget(ec.mi, ec.scene, ec.path_integrator(), budget_s, seed, t_start,
                                on_round=on_round)
            run.prior += room["prior"]
            run.extra = {"gate": "path", "gate_reason": f"no headroom: a perfect first-bounce "
                         f"guide would keep {room['best_ratio']:.2f} of the variance at "
                         f"{room['cost_floor']:.2f}x the cost, in the {after:.0%} of the budget "
                         f"the field's {predicted:.3g} s leave",
                         "learned_field": "not built",
                         "headroom_best_ratio": room["best_ratio"],
                         "headroom_cost_floor": room["cost_floor"],
                         "headroom_s": room["seconds"],
                         "headroom_cached": bool(room.get("cached")),
                         "learned_predicted_s": predicted}
            return run
        out = learned_run(ec, seed, ec.settings.r_only_spb if self.r_only else None)
        field = out["field"]
        t0 = time.perf_counter()
        guide, alpha = field_guide(ec, field, field.values, None, seed,
                                   {"learned": out["times"], "learned_predicted_s": predicted})
        guide.stats["alpha_s"] = time.perf_counter() - t0
        self._last = guide
        if not self.r_only:
            ec.shared["ours:field"] = field
            ec.shared["ours:alpha"] = alpha
            ec.shared["ours:ran"] = True  # the report draws its partition
        run = _render_guided(ec, guide, ec.guide, budget_s, seed, t_start, on_round,
                             measured=True)
        run.prior += room["prior"]
        run.extra.update({"learned_field": self.field_kind,
                          "headroom_best_ratio": room["best_ratio"],
                          "headroom_cost_floor": room["cost_floor"],
                          "headroom_s": room["seconds"],
                          "headroom_cached": bool(room.get("cached"))})
        # Everything before the first round (Algorithm 2, the alpha, the gate): what the next
        # budget's prediction scales.
        w, h = ec.size
        ec.shared[f"{self.name}:seconds_per_pixel"] = run.preprocess_s / (w * h)
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self._last)


class LearnedOracle(Method):
    """``oracle``: the GT field on the partition of ``ours`` (see the module docstring)."""

    name = "oracle"
    runs_after_ours = True

    def __init__(self) -> None:
        self._last: PilotGuide | None = None

    def gt(self, ec: EvalContext, field: Any) -> np.ndarray:
        """(N, cells) the dense pilot's full incident radiance on the finest grid, in the tile
        frames of ``field``, made once (not timed)."""
        if "oracle:gt" not in ec.shared:
            from pipeline.eval.pilot import pilot_guides

            t0 = time.perf_counter()
            g = pilot_guides(ec.mi, ec.scene, [field.depth], ec.settings.oracle_spl,
                             ec.max_depth, uint32_seed(ec.seed, "oracle-learned"), 0.0,
                             target="L", frame="tile", tile_normals=field.normals)[field.depth]
            ec.shared["oracle:gt"] = g.values
            ec.oracle_s += time.perf_counter() - t0
        return ec.shared["oracle:gt"]

    def guide(self, ec: EvalContext) -> PilotGuide:
        from pipeline.adaptive.guide import partition_values

        if "ours:field" not in ec.shared:  # no ours run yet: Algorithm 2 here, not timed
            out = learned_run(ec, uint32_seed(ec.seed, "oracle-partition"))
            ec.shared["ours:field"] = out["field"]
            ec.shared["ours:alpha"] = field_guide(ec, out["field"], out["field"].values, None,
                                                  ec.seed, {})[1]
        field = ec.shared["ours:field"]
        values = partition_values(field, self.gt(ec, field))
        return field_guide(ec, field, values, ec.shared["ours:alpha"], ec.seed,
                           {"partition_of": "ours"})[0]

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        guide = self._last = self.guide(ec)  # not timed: the GT is given
        run = _render_guided(ec, guide, ec.guide, budget_s, seed, time.perf_counter(),
                             on_round, given=True)
        run.extra["gt_s_not_counted"] = ec.oracle_s
        return run

    def guide_square(self, ec: EvalContext) -> np.ndarray | None:
        return _pixel_square(ec, self._last)
