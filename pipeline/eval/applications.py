"""The biased applications of the reconstructed fields: fast preview and irradiance (paper
section 7.3, Fig. 13 and 15; DESIGN.md sections 7 and 9), each method to a time budget.

- ``ours-preview`` / ``ours-irradiance``: the film's features, Algorithm 2 and the R-network
  with the checkpoint (``adaptive.guide.learn_field``, the chain ``ours`` runs), then rounds
  of the first-vertex gather from the learned RGB field (``render.gather``) for the rest of
  the budget. All of it counts.
- ``oracle-preview`` / ``oracle-irradiance``: the same gather from the GT field (the
  groundtruth stage's ``trace_fields`` at each pixel centre's vertex, in its tile frame)
  averaged on the partition of the first learned field of this scene (``ours``, or either
  learned application; without one, Algorithm 2 runs here): the limit of any reconstruction
  of that partition. The GT and the partition are not timed.
- ``oidn-preview`` / ``oidn-irradiance``: Open Image Denoise (``render.denoise``) with albedo
  and normal buffers on the Monte Carlo image of the same time: the path tracer's, or the
  gather's with every direction traced. The buffers and the filter count.
- ``pt-preview`` / ``mc-irradiance``: those raw Monte Carlo images (the baselines).
- ``ours-*-indirect`` / ``oracle-*-indirect``: the same with fields of indirect light only
  (Algorithm 2's samples and the GT leave out the emission of their first hit), direct light
  by next-event estimation at the vertex: what a tiny bright emitter needs.

Where pyoidn cannot load, the ``oidn`` methods raise ``MethodUnavailable`` with the reason in
one line, and the evaluation goes on without them.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from pipeline.eval.budget import BudgetRun, render_budget
from pipeline.eval.context import EvalContext, Method
from pipeline.seeds import uint32_seed

FIELD_KEY = "applications:field"
"""``EvalContext.shared``: the learned field whose partition the application oracles use."""


class MethodUnavailable(RuntimeError):
    """A method that cannot run on this machine (one line: why)."""


def _mode(application: str) -> str:
    return "radiance" if application == "preview" else "irradiance"


def mc_integrator(ec: EvalContext, application: str) -> Any:
    """The Monte Carlo estimator of an application's image: the evaluation's path tracer for
    the preview, the traced gather for irradiance."""
    if application == "preview":
        return ec.path_integrator()
    from pipeline.render.gather import gather_integrator

    return gather_integrator(ec.max_depth, "irradiance")


class MonteCarlo(Method):
    """``pt-preview`` / ``mc-irradiance``: the raw image of the time budget."""

    def __init__(self, application: str) -> None:
        self.application = application
        self.name = "pt-preview" if application == "preview" else "mc-irradiance"

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        t_start = time.perf_counter()
        return render_budget(ec.mi, ec.scene, mc_integrator(ec, self.application), budget_s,
                             seed, t_start, on_round=on_round)


class Oidn(Method):
    """``oidn-preview`` / ``oidn-irradiance`` (see the module docstring)."""

    unbiased = False

    def __init__(self, application: str) -> None:
        self.application = application
        self.name = f"oidn-{application}"

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        from pipeline.eval.metrics import rmse
        from pipeline.render.denoise import aux_buffers, denoise, oidn_error

        if "oidn:error" not in ec.shared:
            ec.shared["oidn:error"] = oidn_error()
        if ec.shared["oidn:error"]:
            raise MethodUnavailable(ec.shared["oidn:error"])
        t_start = time.perf_counter()
        aux = aux_buffers(ec.mi, ec.scene, ec.settings.oidn_aux_spp, uint32_seed(seed, "aux"))
        t_aux = time.perf_counter() - t_start
        run = render_budget(ec.mi, ec.scene, mc_integrator(ec, self.application), budget_s,
                            seed, t_start, on_round=on_round)
        raw = run.image
        t0 = time.perf_counter()
        albedo = aux.albedo if self.application == "preview" else aux.coverage
        run.final = denoise(raw, albedo, aux.normal)
        run.time_s = time.perf_counter() - t_start
        run.extra = {"aux_s": t_aux, "denoise_s": time.perf_counter() - t0,
                     "aux_spp": ec.settings.oidn_aux_spp}
        ref = ec.shared.get(f"reference:{self.application}")
        if ref is not None:
            run.extra["raw_rmse"] = rmse(raw, ref)
        return run


def gt_grid(ec: EvalContext, field: Any, indirect: bool = False) -> np.ndarray:
    """(N, m, m, 3) the GT field (``indirect``: of indirect light) of every valid pixel of
    ``field`` (its vertices and tile frames), ``oracle_spl`` stratified samples a cell (its
    time goes to ``ec.oracle_s``: not counted)."""
    from pipeline.groundtruth import trace_fields
    from pipeline.render.tracer import IncidentRadianceTracer

    t0 = time.perf_counter()
    rows = np.flatnonzero(field.valid)
    tracer = IncidentRadianceTracer(ec.scene, max(1, ec.max_depth - 1), indirect=indirect)
    f = trace_fields(tracer, field.points[rows], field.shading_normals[rows],
                     field.normals[rows], field.rgb.shape[1], ec.settings.oracle_spl,
                     uint32_seed(ec.seed, "applications-gt"))
    grid = np.zeros_like(field.rgb)
    grid[rows] = f.values
    ec.oracle_s += time.perf_counter() - t0
    return grid


def field_error(field: Any, gt: np.ndarray) -> dict[str, Any]:
    """How far the learned field is from the GT at the same vertices: per valid pixel, the
    ratio of its irradiance (``pi * mean``, luminance) to the GT's, as percentiles, the ratio
    of the means per channel (a colour shift shows there), and the same percentiles for the
    irradiance of Algorithm 2's samples alone (what the network was given)."""
    from pipeline.imaging import LUMINANCE

    v = field.valid
    if not v.any():
        return {}
    e_l = np.pi * field.rgb[v].mean(axis=(1, 2), dtype=np.float64)
    e_g = np.pi * gt[v].mean(axis=(1, 2), dtype=np.float64)
    lum_l, lum_g = e_l @ LUMINANCE, e_g @ LUMINANCE
    lit = lum_g > 1e-3 * max(float(lum_g.max()), 1e-30)

    def pct(x: np.ndarray) -> list[float]:
        return (np.percentile(x, [5, 25, 50, 75, 95]) if x.size else np.ones(5)).tolist()

    out = {"irradiance_ratio_percentiles_5_25_50_75_95": pct(lum_l[lit] / lum_g[lit]),
           "mean_ratio_rgb": (e_l.mean(0) / np.maximum(e_g.mean(0), 1e-30)).tolist(),
           "pixels": int(lit.sum())}
    if field.sample_mean is not None:  # the same samples without the network
        e_s = np.pi * field.sample_mean[v]
        out["samples_irradiance_ratio_percentiles_5_25_50_75_95"] = pct(
            (e_s @ LUMINANCE)[lit] / lum_g[lit])
        out["samples_mean_ratio_rgb"] = (e_s.mean(0) / np.maximum(e_g.mean(0), 1e-30)).tolist()
    return out


class FieldApplication(Method):
    """``ours-*`` and ``oracle-*`` of an application (see the module docstring)."""

    unbiased = False

    def __init__(self, application: str, oracle: bool = False, indirect: bool = False) -> None:
        self.application = application
        self.oracle = oracle
        self.indirect = indirect
        self.runs_after_ours = oracle
        self.name = "-".join([f"{'oracle' if oracle else 'ours'}-{application}",
                              *(["indirect"] if indirect else [])])
        self._key = FIELD_KEY + (":indirect" if indirect else "")

    def _integrator(self, ec: EvalContext, grid: np.ndarray, field: Any) -> Any:
        from pipeline.render.gather import FieldLookup, gather_integrator

        w, h = ec.size
        lookup = FieldLookup.from_numpy(grid, field.normals, field.valid, w, h,
                                        indirect=self.indirect)
        return gather_integrator(ec.max_depth, _mode(self.application), lookup)

    def run(self, ec: EvalContext, budget_s: float, seed: int, on_round=None) -> BudgetRun:
        from pipeline.adaptive.guide import learn_field, partition_grid

        if self.oracle:  # not timed: the GT and the partition are given
            if self._key not in ec.shared:
                ec.shared[self._key] = learn_field(
                    ec.mi, ec.scene, ec.learned(), ec.max_depth,
                    uint32_seed(ec.seed, "oracle-partition"), indirect=self.indirect)[0]
            field = ec.shared[self._key]
            if self._key + ":gt" not in ec.shared:  # the field is fixed: its GT is made once
                ec.shared[self._key + ":gt"] = gt_grid(ec, field, self.indirect)
            gt = ec.shared[self._key + ":gt"]
            grid = partition_grid(field, gt)
            t_start = time.perf_counter()
            extra: dict[str, Any] = {"gt_s_not_counted": ec.oracle_s, "partition_of": "ours",
                                     "learned_field_vs_gt": field_error(field, gt)}
        else:
            t_start = time.perf_counter()
            field, times = learn_field(ec.mi, ec.scene, ec.learned(), ec.max_depth, seed,
                                       indirect=self.indirect)
            ec.shared.setdefault(self._key, field)
            grid = field.rgb
            extra = {"learned": times}
        integrator = self._integrator(ec, grid, field)
        run = render_budget(ec.mi, ec.scene, integrator, budget_s, seed, t_start,
                            on_round=on_round)
        v = field.valid
        extra.update({"samples_per_pixel": float(field.samples[v].mean()) if v.any() else 0.0,
                      "leaves_per_tile": float(field.leaves.mean()) if field.leaves.size
                      else 0.0})
        run.extra = extra
        return run
