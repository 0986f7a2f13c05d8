"""Benchmark: cost per sample of the ``guided`` integrator against Mitsuba's ``path``.

Both render the same scene at the same max depth and spp in the same run (medians over
alternating repetitions after a warm-up). Two guides:

- ``random`` (default): a uniform depth-2 hierarchy (256 leaves) with random leaf values, tile
  normals from the first hits and alpha = 0.5: the per-sample work of guiding (leaf choice,
  point location, the mixture pdf at NEE and emitter hits) is all there.
- ``learned``: the learned method's own guide (``adaptive.guide.field_pixel_guide``): the
  field of a checkpoint built on the scene imported at ``width`` (the evaluation's importer),
  with its per-pixel selection probability, as ``ours`` renders with it. The field's build is
  not timed here (``bench learned-cost`` times it).

Per sample: each timed render of ``spp`` has a 1-spp render beside it, and the cost per sample
is the difference over ``spp - 1`` (a render's fixed cost, recording the Python integrator and
developing the film, apart). ``unguided`` is the ``guided`` integrator without a guide: the
floor any guide pays. ``render_ratio`` compares whole renders of ``spp``.
Goal: ``ratio = guided_s_per_spp / path_s_per_spp <= 1.05``.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.directions.guiding import LeafDistribution
from pipeline.directions.hierarchy import Hierarchy
from pipeline.render.scenes import load_scene
from pipeline.render.variant import init_mitsuba
from pipeline.seeds import task_rng, uint32_seed

GUIDES = ("random", "learned")


def _random_guide(mi: Any, scene: Any, seed: int) -> tuple[Any, dict[str, Any]]:
    from pipeline.render.firsthit import first_hits
    from pipeline.render.guided.pixel import PixelGuide

    width, height = (int(x) for x in scene.sensors()[0].film().size())
    rng = task_rng(seed, "bench", "guided")
    h = Hierarchy.uniform(2)
    dist = LeafDistribution(h, rng.lognormal(0.0, 2.0, size=(width * height, h.n_leaves)))
    ys, xs = np.mgrid[0:height, 0:width]
    film = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1)
    hits = first_hits(mi, scene, film, seed=seed)
    normals = np.where(hits.valid[:, None], hits.normal, np.array([0.0, 0.0, 1.0], np.float32))
    return (PixelGuide.from_numpy(dist, normals, 0.5, width, height),
            {"leaves": h.n_leaves, "alpha_mean": 0.5})


def _learned_guide(mi: Any, scene: Any, checkpoint: str | None, max_depth: int,
                   seed: int) -> tuple[Any, dict[str, Any]]:
    from pipeline.adaptive.checkpoint import load_checkpoint
    from pipeline.adaptive.guide import field_pixel_guide, learn_field
    from pipeline.eval.learned import ALPHA_MAX

    ck = load_checkpoint(checkpoint)
    field, times = learn_field(mi, scene, ck, max_depth, seed)
    guide, alpha = field_pixel_guide(mi, scene, field, ALPHA_MAX, uint32_seed(seed, "alpha"),
                                     ck.max_chain)
    a = alpha.alpha[field.valid]
    return guide, {"leaves": int(Hierarchy.uniform(field.depth).n_leaves),
                   "checkpoint": str(ck.folder), "field_s": times["total_s"],
                   "alpha_mean": float(a.mean()) if a.size else 0.0,
                   "alpha_zero_fraction": float((a == 0).mean()) if a.size else 1.0}


def bench_guided(scene_spec: str, max_depth: int = 8, spp: int = 64, repeats: int = 5,
                 variant: str = "llvm_ad_rgb", seed: int = 0, guide: str = "random",
                 width: int | None = None, checkpoint: str | None = None,
                 coherent: bool = True) -> dict[str, Any]:
    """The module docstring's comparison; ``width`` imports the scene at that film width
    (None: the scene's own film); ``coherent`` False: a coin per sample picks guide or BSDF
    (the integrator's ``coherent``)."""
    if guide not in GUIDES:
        raise ValueError(f"guide must be one of {GUIDES}, got {guide!r}")
    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    from pipeline.render.guided.integrator import register

    register()
    tmp = None
    if width is not None:
        from pipeline.eval.scene_eval import prepare_scene
        from pipeline.manifest.schema import EvalConfig

        tmp = tempfile.TemporaryDirectory(prefix="bench-guided-")
        xml, _ = prepare_scene(scene_spec, Path(tmp.name), EvalConfig(width=int(width)))
        scene = (load_scene(scene_spec, resolution=(int(width), int(width))) if xml is None
                 else load_scene(str(xml)))
    else:
        scene = load_scene(scene_spec)
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    if guide == "random":
        pixel_guide, info = _random_guide(mi, scene, seed)
    else:
        pixel_guide, info = _learned_guide(mi, scene, checkpoint, max_depth, seed)
    guided = mi.load_dict({"type": "guided", "max_depth": max_depth})
    guided.set_guide(pixel_guide)
    guided.coherent = bool(coherent)
    integrators = {"guided": guided,
                   "unguided": mi.load_dict({"type": "guided", "max_depth": max_depth}),
                   "path": mi.load_dict({"type": "path", "max_depth": max_depth})}

    def render(integrator: Any, n: int, k: int) -> float:
        t0 = time.perf_counter()
        img = np.asarray(mi.render(scene, integrator=integrator, spp=n, seed=k))
        dr.sync_thread()
        if not np.all(np.isfinite(img)):
            raise RuntimeError("non-finite pixels in the benchmark render")
        return time.perf_counter() - t0

    for integrator in integrators.values():  # compiles
        render(integrator, 1, 10_000)
        render(integrator, spp, 10_001)
    # Alternating rounds, so drift on the machine hits every integrator alike; a 1-spp render
    # beside each one separates the cost per sample from a render's fixed cost (recording the
    # Python integrator, the film), which a large render pays once.
    times: dict[str, dict[str, list[float]]] = {n: {"one": [], "full": []} for n in integrators}
    for k in range(repeats):
        for name, integrator in integrators.items():
            times[name]["one"].append(render(integrator, 1, 2 * k))
            times[name]["full"].append(render(integrator, spp, 2 * k + 1))
    if tmp is not None:
        tmp.cleanup()
    med = {n: (statistics.median(t["one"]), statistics.median(t["full"]))
           for n, t in times.items()}
    per = {n: max((full - one) / max(spp - 1, 1), 1e-12) for n, (one, full) in med.items()}
    return {"bench": "guided", "scene": scene_spec, "variant": variant, "guide": guide,
            "coherent": bool(coherent), "max_depth": max_depth, "spp": spp, "image": [w, h],
            **info, "threads": dr.thread_count(),
            "guided_s": times["guided"]["full"], "path_s": times["path"]["full"],
            "unguided_s": times["unguided"]["full"],
            "fixed_s": {n: one for n, (one, _) in med.items()},
            "guided_s_per_spp": per["guided"], "path_s_per_spp": per["path"],
            "unguided_s_per_spp": per["unguided"],
            "ratio": per["guided"] / per["path"],
            "unguided_ratio": per["unguided"] / per["path"],
            "render_ratio": med["guided"][1] / med["path"][1]}
