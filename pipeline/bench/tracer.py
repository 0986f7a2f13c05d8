"""Benchmark: our incident radiance tracer against Mitsuba's own ``path`` integrator.

Both trace the same number of paths per pixel at the same max depth in the same scene and run:
ours from the first non-specular vertices of camera rays through jittered pixel positions
(``render.firsthit``) in cosine-distributed directions (what the ground-truth stage does),
Mitsuba's as ``mi.render`` from the camera. Kernels are compiled in a warm-up round;
the repetitions alternate between the two so drift on a shared machine hits both. Target:
``ratio = ours / mitsuba >= 0.9`` paths per second.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from pipeline.bench.timing import alternate
from pipeline.directions.frames import to_world
from pipeline.directions.square import square_to_local
from pipeline.render.firsthit import first_hits
from pipeline.render.scenes import load_scene
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.render.variant import init_mitsuba
from pipeline.seeds import task_rng, uint32_seed


def cosine_directions(normals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cosine-distributed world directions about each normal (uniform over the square)."""
    u, v = rng.random(len(normals)), rng.random(len(normals))
    local = np.stack(square_to_local(u, v), axis=-1)
    return to_world(local, normals.astype(np.float64)).astype(np.float32)


def bench_tracer(scene_spec: str, max_depth: int = 8, spp: int = 16, repeats: int = 5,
                 variant: str = "llvm_ad_rgb", seed: int = 0) -> dict[str, Any]:
    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    scene = load_scene(scene_spec)
    sensor = scene.sensors()[0]
    width, height = (int(x) for x in sensor.film().crop_size())
    pix = np.repeat(np.arange(width * height), spp)
    jitter = task_rng(seed, "bench", "camera").random((pix.size, 2))
    film = np.stack([pix % width, pix // width], -1) + jitter
    hits = first_hits(mi, scene, film, seed=uint32_seed(seed, "bench", "camera"))
    p, n = hits.position[hits.valid], hits.normal[hits.valid]
    w = cosine_directions(n, task_rng(seed, "bench", "directions"))
    tracer = IncidentRadianceTracer(scene, max_depth)
    path = mi.load_dict({"type": "path", "max_depth": max_depth})

    def run_ours(k: int) -> float:
        t0 = time.perf_counter()
        values = tracer.trace(p, n, w, seed=k)
        t = time.perf_counter() - t0
        if not np.all(np.isfinite(values)):
            raise RuntimeError("the tracer returned non-finite values")
        return t

    def run_mitsuba(k: int) -> float:
        t0 = time.perf_counter()
        img = mi.render(scene, integrator=path, spp=spp, seed=k)
        np.asarray(img)  # forces the kernel to finish, like our numpy output
        dr.sync_thread()
        return time.perf_counter() - t0

    ours, theirs = alternate(run_ours, run_mitsuba, repeats)
    ours_rate = len(p) / statistics.median(ours)
    mi_rate = width * height * spp / statistics.median(theirs)
    return {
        "bench": "tracer",
        "scene": scene_spec,
        "variant": variant,
        "max_depth": max_depth,
        "spp": spp,
        "image": [width, height],
        "threads": dr.thread_count(),
        "ours_rays": int(len(p)),
        "mitsuba_paths": int(width * height * spp),
        "ours_s": ours,
        "mitsuba_s": theirs,
        "ours_paths_per_s": ours_rate,
        "mitsuba_paths_per_s": mi_rate,
        "ratio": ours_rate / mi_rate,
    }
