"""Where a guided method's excess error comes from: pixels, samples and densities.

For one guided method of the harness (an oracle or ``samples``) on one scene, at equal spp:

- ``excess.png``: the per-pixel rMSE of the guided images minus that of Mitsuba's ``path``
  (averaged over ``renders`` independent renders; diverging colours, red = the guide is worse),
  with the share of the total excess carried by the worst 1 % of pixels;
- ``alpha.png``: the per-pixel selection probability;
- the samples that carry the error: every camera path's first-vertex record (``guided``'s
  ``record = "all"``) is scored by what its direction added to the pixel, squared, over the
  pixel's ``ref^2 + 0.01`` (its share of the rMSE). For the largest scores, the guide's and the
  BSDF's pdfs of the sampled direction, the mixture's, which of the two sampled it, and whether
  the path's vertex lies on the surface the pixel's guide was built on. The same for the
  estimator with alpha = 0 (``path`` in expectation) gives the tail to compare with.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.metrics import EPSILON, relative_error_image
from pipeline.imaging import LUMINANCE
from pipeline.seeds import uint32_seed


def _records(mi: Any, scene: Any, integrator: Any, spp: int, seed: int,
             max_lanes: int = 1 << 18) -> dict[str, np.ndarray]:
    """One pass of ``spp`` paths per pixel; the first vertex's record of every path (numpy)."""
    import drjit as dr

    from pipeline.render.camera import pixel_paths

    sensor = scene.sensors()[0]
    w, h = (int(x) for x in sensor.film().size())
    total = w * h * spp
    lanes_max = max(spp, max_lanes // spp * spp)
    integrator.record = "all"
    integrator.guide_depth = 1
    keys = ("contrib", "pg", "pb", "pdf", "valid", "picked", "p")
    out: dict[str, list[np.ndarray]] = {k: [] for k in (*keys, "pixel")}
    for k, start in enumerate(range(0, total, lanes_max)):
        n = min(lanes_max, total - start)
        ray, pix, sampler = pixel_paths(mi, sensor, start, n, spp,
                                        uint32_seed(seed, "diagnose", k))
        integrator.set_pixels(pix)
        integrator.sample(dr.ADMode.Primal, scene, sampler, ray, None, None, mi.Bool(True))
        r = integrator.records
        dr.eval(*(r[key] for key in keys))
        for key in keys:
            v = r[key]
            arr = (np.stack([np.asarray(v[i]) for i in range(3)], -1)
                   if key in ("contrib", "p") else np.asarray(v))
            out[key].append(arr)
        out["pixel"].append(np.asarray(pix))
    integrator.record = False
    return {k: np.concatenate(v) for k, v in out.items()}


def _tail(rec: dict[str, np.ndarray], ref: np.ndarray, alpha: np.ndarray,
          centre: np.ndarray, scale: np.ndarray, top: int) -> dict[str, Any]:
    """Score every sample by its share of the rMSE; describe the ``top`` largest."""
    ref_l = ref.reshape(-1, 3) @ LUMINANCE
    c = rec["contrib"] @ LUMINANCE
    pix = rec["pixel"].astype(np.int64)
    score = np.where(rec["valid"], np.square(c) / (np.square(ref_l[pix]) + EPSILON), 0.0)
    total = float(score.sum())
    order = np.argsort(score)[::-1][:top]
    pg, pb, pdf = rec["pg"][order], rec["pb"][order], rec["pdf"][order]
    far = np.linalg.norm(rec["p"][order] - centre[pix[order]], axis=1) > 0.05 * scale[pix[order]]
    with np.errstate(divide="ignore", invalid="ignore"):
        inflation = np.where(pdf > 0, pb / pdf, np.inf)
        guide_over_bsdf = np.where(pb > 0, pg / pb, np.inf)
    rows = [{"pixel": [int(pix[i] % ref.shape[1]), int(pix[i] // ref.shape[1])],
             "score": float(score[i]), "contrib_over_ref": float(c[i] / (ref_l[pix[i]] + 0.1)),
             "alpha": float(alpha[pix[i]]), "picked_by_guide": bool(rec["picked"][i]),
             "pg": float(pg[j]), "pb": float(pb[j]), "p_mix": float(pdf[j]),
             "other_surface": bool(far[j])} for j, i in enumerate(order[:20])]
    k = max(1, score.size // 10000)
    return {"samples": int(score.size), "score_total": total,
            "share_of_top_0.01pct": float(np.sort(score)[::-1][:k].sum() / total) if total else 0,
            "top": top, "top_share": float(score[order].sum() / total) if total else 0.0,
            "top_picked_by_guide": float(np.mean(rec["picked"][order])),
            "top_alpha_positive": float(np.mean(alpha[pix[order]] > 0)),
            "top_median_inflation_pb_over_pmix": float(np.median(inflation)),
            "top_fraction_guide_below_bsdf": float(np.mean(guide_over_bsdf < 1)),
            "top_other_surface": float(np.mean(far)), "largest": rows}


def diagnose(spec: str, method: str, out: Path, cache: Path | None, *, width: int = 96,
             max_depth: int = 8, reference_spp: int = 65536, spp: int = 256, renders: int = 4,
             top: int = 200, seed: int = 0, variant: str = "llvm_ad_rgb") -> dict[str, Any]:
    """The diagnosis of ``method`` (an oracle or ``samples``) on ``spec``; PNGs under ``out``."""
    from pipeline.eval.budget import render_image
    from pipeline.eval.context import EvalContext
    from pipeline.eval.methods import Oracle, Samples
    from pipeline.eval.registry import make_method
    from pipeline.eval.scene_eval import SceneRun, scene_and_reference
    from pipeline.manifest.schema import EvalConfig, RenderConfig
    from pipeline.render.firsthit import first_hits
    from pipeline.render.guided.integrator import guided_integrator
    from pipeline.storage.images import write_image

    cfg = EvalConfig(width=width, max_depth=max_depth, reference_spp=reference_spp)
    run = SceneRun(seed, RenderConfig(variant=variant), progress=False)
    mi, scene, ref_rounds, ref_result = scene_and_reference(spec, out, cfg, run, cache)
    ref = ref_rounds.mean
    h, w = ref.shape[:2]
    ec = EvalContext(mi, scene, max_depth, seed, (w // 2, h // 2), cfg)
    m = make_method(method)
    if isinstance(m, Oracle):
        guide = m.guide(ec)
    elif isinstance(m, Samples):
        guide = m.guide(ec, seed)
    else:
        raise ValueError(f"{method}: only oracles and 'samples' have a per-pixel guide")
    guided = guided_integrator(max_depth, guide.pixel_guide())
    path = mi.load_dict({"type": "path", "max_depth": max_depth})
    err = {}
    for name, integ in (("guided", guided), ("path", path)):
        err[name] = np.mean([relative_error_image(
            render_image(mi, scene, integ, spp, uint32_seed(seed, "diag-render", name, k)), ref)
            for k in range(renders)], axis=0)
    excess = err["guided"] - err["path"]
    pos = np.sort(np.maximum(excess, 0).ravel())[::-1]
    lim = float(np.quantile(np.abs(excess), 0.99)) or 1e-12
    write_image(Path(out) / "excess.png", _linear_colour((excess / lim + 1) / 2, "RdBu_r"))
    write_image(Path(out) / "alpha.png", _linear_colour(guide.alpha.reshape(h, w), "viridis"))
    ys, xs = np.mgrid[0:h, 0:w]
    hits = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), seed)
    centre, scale = hits.position.astype(np.float64), np.maximum(hits.depth, 1e-6)
    tails = {}
    for name, alpha in (("guided", guide.alpha), ("alpha0", np.zeros_like(guide.alpha))):
        integ = guided_integrator(max_depth, (guide if name == "guided"
                                              else _with_alpha(guide, alpha)).pixel_guide())
        tails[name] = _tail(_records(mi, scene, integ, spp, uint32_seed(seed, "diag", name)),
                            ref, alpha, centre, scale, top)
    return {"scene": spec, "method": method, "image": [w, h], "spp": spp, "renders": renders,
            "rmse": {"guided": float(err["guided"].mean()), "path": float(err["path"].mean())},
            "excess_rmse": float(excess.mean()),
            "excess_share_worst_1pct_pixels": float(pos[:max(1, pos.size // 100)].sum()
                                                    / max(pos.sum(), 1e-30)),
            "alpha_mean": float(guide.alpha[guide.valid].mean()),
            "alpha_zero_fraction": float((guide.alpha[guide.valid] == 0).mean()),
            "tail": tails, "files": ["excess.png", "alpha.png"]}


def _linear_colour(t: np.ndarray, cmap: str) -> np.ndarray:
    """(H, W) values in [0, 1] (clamped) -> (H, W, 3) uint8 through ``cmap``."""
    from matplotlib import colormaps

    return np.ascontiguousarray(colormaps[cmap](np.clip(t, 0.0, 1.0), bytes=True)[..., :3])


def _with_alpha(guide: Any, alpha: np.ndarray) -> Any:
    from dataclasses import replace

    return replace(guide, alpha=alpha.astype(np.float32))
