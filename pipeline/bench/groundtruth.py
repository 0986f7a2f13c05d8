"""Benchmark: ground-truth field tracing against Mitsuba's ``path`` integrator.

Times ``trace_fields`` (stratified directions in tile frames, tracing, reduction to cells) for the
pixels of a crop at the image centre, and ``mi.render`` with ``path`` at the same max depth in the
same run, on about the same number of paths; medians over repetitions that alternate between the
two. Target: ``ratio = paths_per_s / mitsuba_paths_per_s >= 0.85``.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from pipeline.bench.timing import alternate
from pipeline.directions.frames import tile_frames
from pipeline.groundtruth.features import crop_features
from pipeline.groundtruth.field import trace_fields
from pipeline.render.scenes import load_scene
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.render.variant import init_mitsuba
from pipeline.seeds import task_rng


def bench_groundtruth(scene_spec: str, max_depth: int = 8, crop: int = 16,
                      resolution: int = 64, spc: int = 1, repeats: int = 5,
                      variant: str = "llvm_ad_rgb", seed: int = 0,
                      tile: int = 8) -> dict[str, Any]:
    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    scene = load_scene(scene_spec)
    width, height = (int(x) for x in scene.sensors()[0].film().size())
    cs = min(crop, width, height)
    x0, y0 = (width - cs) // 2, (height - cs) // 2
    feats = crop_features(mi, scene, x0, y0, cs, cs, 1, task_rng(seed, "bench", "f"), seed, 8)
    part, normals, _ = tile_frames(feats.layers["normal"], feats.valid, tile)
    vidx = np.flatnonzero(feats.valid.ravel())
    if len(vidx) == 0:
        raise RuntimeError(f"{scene_spec}: no valid pixel in the central {cs} x {cs} crop")
    points, pn = feats.centre.position[vidx], feats.centre.normal[vidx]
    frames = normals[part.tile_of_pixels().ravel()[vidx]]
    tracer = IncidentRadianceTracer(scene, max_depth)
    path = mi.load_dict({"type": "path", "max_depth": max_depth})
    paths = len(vidx) * resolution * resolution * spc
    spp = max(1, round(paths / (width * height)))

    rays = [0]

    def ours(k: int) -> float:
        t0 = time.perf_counter()
        f = trace_fields(tracer, points, pn, frames, resolution, spc, k)
        rays[0] = f.rays
        return time.perf_counter() - t0

    def theirs(k: int) -> float:
        t0 = time.perf_counter()
        np.asarray(mi.render(scene, integrator=path, spp=spp, seed=k))
        dr.sync_thread()
        return time.perf_counter() - t0

    t_ours, t_theirs = alternate(ours, theirs, repeats)
    rate = rays[0] / statistics.median(t_ours)
    mi_rate = width * height * spp / statistics.median(t_theirs)
    return {"bench": "groundtruth", "scene": scene_spec, "variant": variant,
            "max_depth": max_depth, "pixels": int(len(vidx)), "gt_resolution": resolution,
            "samples_per_cell": spc, "rays": int(rays[0]), "mitsuba_spp": spp,
            "threads": dr.thread_count(), "ours_s": t_ours, "mitsuba_s": t_theirs,
            "paths_per_s": rate, "mitsuba_paths_per_s": mi_rate, "ratio": rate / mi_rate}
