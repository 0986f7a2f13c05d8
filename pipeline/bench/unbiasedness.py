"""Benchmark: the false-alarm rate of the unbiasedness test, pt against pt (DESIGN.md section 8).

An unbiased method must pass the test with probability ``1 - alpha``. On scenes whose error is
carried by rare, huge samples (caustics, small bright lamps) a t-test of block means can reject
far more often. Here Mitsuba's ``path`` (the reference's own estimator) is rendered with
``--seeds`` independent seeds, ``--rounds`` rounds of ``--spp-round`` spp each, and every
configuration of the test (block size, RGB or luminance, the reference's variance as a floor)
is run on each against the scene's cached reference. Reported per configuration: the
rejections, their fraction with a 95 % Clopper-Pearson interval, and the quantiles of the
family-wise p-values ``1 - (1 - min p)^m``, which are uniform for a test that holds its level.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from pipeline.eval.budget import render_image
from pipeline.eval.metrics import (
    Rounds,
    UnbiasednessConfig,
    unbiasedness_config_name,
    unbiasedness_test,
)
from pipeline.seeds import uint32_seed


def family_p(test: dict[str, Any]) -> float:
    """The family-wise (Sidak-adjusted) p-value of one test result."""
    m = max(int(test["blocks"]), 1)
    return float(-np.expm1(m * np.log1p(-min(float(test["min_p"]), 1.0 - 1e-16))))


def bench_unbiasedness(scene_spec: str, out: Path, cache: Path | None, *, width: int = 96,
                       max_depth: int = 8, reference_spp: int = 65536, seeds: int = 40,
                       rounds: int = 8, spp_round: int = 64,
                       tests: list[UnbiasednessConfig] | None = None,
                       alpha: float = 0.01, method: str = "pt",
                       variant: str = "llvm_ad_rgb", seed: int = 0) -> dict[str, Any]:
    """``method``: "pt", or an oracle of the harness (its guide as ``eval-scene`` makes it,
    rendered without the gate), to tell a bias (rejections that grow with the spp) from a
    heavy tail (rejections that do not)."""
    from pipeline.eval.context import EvalContext
    from pipeline.eval.methods import Oracle
    from pipeline.eval.registry import make_method
    from pipeline.eval.scene_eval import SceneRun, scene_and_reference
    from pipeline.manifest.schema import EvalConfig, RenderConfig
    from pipeline.render.guided.integrator import guided_integrator

    tests = tests or [(8, False, False), (16, True, True)]
    cfg = EvalConfig(width=width, max_depth=max_depth, reference_spp=reference_spp)
    run = SceneRun(seed, RenderConfig(variant=variant), progress=False)
    mi, scene, ref, ref_result = scene_and_reference(scene_spec, out, cfg, run, cache)
    if method == "pt":
        integrator = mi.load_dict({"type": "path", "max_depth": max_depth})
    else:
        m = make_method(method)
        if not isinstance(m, Oracle):
            raise ValueError(f"--method {method}: pt or an oracle")
        w, h = (int(x) for x in scene.sensors()[0].film().size())
        ec = EvalContext(mi, scene, max_depth, seed, (w // 2, h // 2), cfg)
        integrator = guided_integrator(max_depth, m.guide(ec).pixel_guide())
    results: dict[str, list[dict[str, Any]]] = {unbiasedness_config_name(t): [] for t in tests}
    for s in range(seeds):
        imgs = np.stack([render_image(mi, scene, integrator, spp_round,
                                      uint32_seed(seed, "false-alarm", s, k))
                         for k in range(rounds)])
        runs = Rounds(imgs)
        spp = (rounds * spp_round, ref_result.spp)
        for (b, lum, fl), key in zip(tests, results, strict=True):
            results[key].append(unbiasedness_test(runs, ref, b, alpha, luminance=lum,
                                                  spp=spp if fl else None))
    configs = {}
    for key, rs in results.items():
        rejected = sum(not r["passed"] for r in rs)
        lo, hi = stats.binomtest(rejected, len(rs)).proportion_ci(0.95, "exact")
        fp = np.array([family_p(r) for r in rs])
        configs[key] = {"tests": len(rs), "rejected": rejected,
                        "rejection_rate": rejected / len(rs), "rate_ci95": [lo, hi],
                        "blocks": rs[0]["blocks"], "level": rs[0]["level"],
                        "family_p_quantiles": {str(q): float(np.quantile(fp, q))
                                               for q in (0.01, 0.05, 0.1, 0.5)},
                        "family_p_below": {str(t): float(np.mean(fp < t))
                                           for t in (0.01, 0.05, 0.1, 0.5)},
                        "median_min_p": statistics.median(float(r["min_p"]) for r in rs)}
    return {"bench": "unbiasedness", "scene": scene_spec, "method": method, "variant": variant,
            "image": list(ref.shape[1::-1]), "max_depth": max_depth,
            "reference": ref_result.to_json(), "seeds": seeds, "rounds": rounds,
            "spp_round": spp_round, "alpha": alpha, "configs": configs}
