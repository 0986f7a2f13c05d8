"""Benchmark: cost per sample of the ``guided`` integrator against Mitsuba's ``path``.

Both render the same scene at the same max depth and spp in the same run (medians over
alternating repetitions after a warm-up). The guide is a uniform depth-2 hierarchy (256 leaves)
with random leaf values, tile normals from the first hits and alpha = 0.5: the per-sample work of
guiding (leaf search, point location, the mixture pdf at NEE and emitter hits) is all there.
Goal: ``ratio = guided_s_per_spp / path_s_per_spp <= 1.2``.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from pipeline.bench.timing import alternate
from pipeline.directions.guiding import LeafDistribution
from pipeline.directions.hierarchy import Hierarchy
from pipeline.render.scenes import load_scene
from pipeline.render.variant import init_mitsuba
from pipeline.seeds import task_rng


def bench_guided(scene_spec: str, max_depth: int = 8, spp: int = 16, repeats: int = 5,
                 variant: str = "llvm_ad_rgb", seed: int = 0) -> dict[str, Any]:
    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    from pipeline.render.firsthit import first_hits
    from pipeline.render.guided.integrator import register
    from pipeline.render.guided.pixel import PixelGuide

    register()
    scene = load_scene(scene_spec)
    width, height = (int(x) for x in scene.sensors()[0].film().size())
    rng = task_rng(seed, "bench", "guided")
    h = Hierarchy.uniform(2)
    dist = LeafDistribution(h, rng.lognormal(0.0, 2.0, size=(width * height, h.n_leaves)))
    ys, xs = np.mgrid[0:height, 0:width]
    film = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1)
    hits = first_hits(mi, scene, film, seed=seed)
    normals = np.where(hits.valid[:, None], hits.normal, np.array([0.0, 0.0, 1.0], np.float32))
    guided = mi.load_dict({"type": "guided", "max_depth": max_depth})
    guided.set_guide(PixelGuide.from_numpy(dist, normals, 0.5, width, height))
    path = mi.load_dict({"type": "path", "max_depth": max_depth})

    def timed(integrator: Any) -> Any:
        def run(k: int) -> float:
            t0 = time.perf_counter()
            img = np.asarray(mi.render(scene, integrator=integrator, spp=spp, seed=k))
            dr.sync_thread()
            if not np.all(np.isfinite(img)):
                raise RuntimeError("non-finite pixels in the benchmark render")
            return time.perf_counter() - t0
        return run

    t_guided, t_path = alternate(timed(guided), timed(path), repeats)
    g, p = statistics.median(t_guided) / spp, statistics.median(t_path) / spp
    return {"bench": "guided", "scene": scene_spec, "variant": variant, "max_depth": max_depth,
            "spp": spp, "image": [width, height], "leaves": h.n_leaves, "alpha": 0.5,
            "threads": dr.thread_count(), "guided_s": t_guided, "path_s": t_path,
            "guided_s_per_spp": g, "path_s_per_spp": p, "ratio": g / p}
