"""Benchmark: guide configurations at equal spp, with their cost per sample (DESIGN.md 7).

Which target (``T`` or ``L``) and frame (pixel, vertex, tile) a guide should have is a question
about the estimator, not the clock: here each configuration's oracle guide (``--methods``,
``oracle-dD-...`` names, rendered without the gate) and Mitsuba's ``path`` render ``--repeats``
independent images of ``--spp`` spp each, in turn, against the scene's cached reference. Per
configuration: the mean rMSE and trimmed rMSE over path's at equal spp, the time per sample over
path's, and their product, the equal-time ratio they predict.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.budget import render_image
from pipeline.eval.metrics import rmse, rmse_trimmed
from pipeline.seeds import uint32_seed


def bench_guides(scene_spec: str, methods: list[str], out: Path, cache: Path | None, *,
                 width: int = 96, max_depth: int = 8, reference_spp: int = 65536,
                 spp: int = 256, repeats: int = 4, oracle_spl: int = 2,
                 variant: str = "llvm_ad_rgb", seed: int = 0) -> dict[str, Any]:
    from pipeline.eval.context import EvalContext
    from pipeline.eval.methods import Oracle
    from pipeline.eval.registry import make_method
    from pipeline.eval.scene_eval import SceneRun, scene_and_reference
    from pipeline.manifest.schema import EvalConfig, RenderConfig
    from pipeline.render.guided.integrator import guided_integrator

    cfg = EvalConfig(width=width, max_depth=max_depth, reference_spp=reference_spp,
                     oracle_spl=oracle_spl)
    run = SceneRun(seed, RenderConfig(variant=variant), progress=False)
    mi, scene, ref_rounds, ref_result = scene_and_reference(scene_spec, out, cfg, run, cache)
    ref = ref_rounds.mean
    h, w = ref.shape[:2]
    ec = EvalContext(mi, scene, max_depth, seed, (w // 2, h // 2), cfg)
    integrators = {"path": mi.load_dict({"type": "path", "max_depth": max_depth})}
    stats: dict[str, Any] = {}
    for name in methods:
        m = make_method(name)
        if not isinstance(m, Oracle):
            raise ValueError(f"--methods: {name} is not an oracle")
        guide = m.guide(ec)
        integrators[name] = guided_integrator(max_depth, guide.pixel_guide())
        stats[name] = {k: guide.stats[k] for k in ("alpha_mean", "alpha_zero_fraction",
                                                     "first_bounce_variance_ratio")}
    times: dict[str, list[float]] = {k: [] for k in integrators}
    errs: dict[str, list[tuple[float, float]]] = {k: [] for k in integrators}
    for integ in integrators.values():
        render_image(mi, scene, integ, 1, seed)  # compile
    for r in range(repeats):  # repeats outside: the machine's load falls on all alike
        for name, integ in integrators.items():
            t0 = time.perf_counter()
            img = render_image(mi, scene, integ, spp, uint32_seed(seed, "bench-guides", name, r))
            times[name].append(time.perf_counter() - t0)
            errs[name].append((rmse(img, ref), rmse_trimmed(img, ref)))
    base_t = statistics.median(times["path"])
    base = np.mean(errs["path"], axis=0)
    configs = {}
    for name in methods:
        e = np.mean(errs[name], axis=0)
        cost = statistics.median(times[name]) / base_t
        configs[name] = {"rmse_ratio": float(e[0] / base[0]),
                         "trimmed_ratio": float(e[1] / base[1]), "cost_ratio": cost,
                         "equal_time_ratio": float(e[0] / base[0] * cost),
                         "equal_time_trimmed_ratio": float(e[1] / base[1] * cost),
                         **stats[name]}
    return {"bench": "guides", "scene": scene_spec, "image": [w, h], "spp": spp,
            "repeats": repeats, "oracle_spl": oracle_spl,
            "path": {"rmse": float(base[0]), "rmse_trimmed": float(base[1]),
                     "s_per_spp": base_t / spp},
            "reference": ref_result.to_json(), "configs": configs}
