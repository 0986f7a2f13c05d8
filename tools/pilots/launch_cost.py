"""What a tracer launch of the learned field costs beside its rays: warm launches of 1,024 to
2^18 lanes of the incident radiance tracer (depth 7) from first hits of a scene at 256 px, in
uniform directions above each hit (``docs/algorithm2.md``). A ``dr.freeze`` of the launch is
tried last: Mitsuba 3.9.1 / Dr.Jit 1.5 refuse to record the path integrator, and the
refusal (a C++ exception) ends the process.
Usage: ``PYTHONPATH=. python tools/pilots/launch_cost.py SCENE``."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(scene_spec: str) -> None:
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba("llvm_ad_rgb", source="x")
    import drjit as dr

    from pipeline.eval.scene_eval import prepare_scene
    from pipeline.jit import aligned
    from pipeline.manifest.schema import EvalConfig
    from pipeline.render.firsthit import first_hits
    from pipeline.render.scenes import load_scene
    from pipeline.render.tracer import IncidentRadianceTracer

    xml, _ = prepare_scene(scene_spec, Path(tempfile.mkdtemp()), EvalConfig(width=256))
    scene = load_scene(str(xml))
    tracer = IncidentRadianceTracer(scene, 7, 1 << 18)
    rng = np.random.default_rng(0)
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    n = 1 << 18
    hits = first_hits(mi, scene, np.stack([rng.uniform(0, w, n), rng.uniform(0, h, n)], -1),
                      seed=1)
    p, nrm = hits.position[hits.valid], hits.normal[hits.valid]
    d = rng.normal(size=p.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where((d * nrm).sum(1, keepdims=True) < 0, -d, d)

    def vec(a, cls):
        a = aligned(np.ascontiguousarray(np.asarray(a, np.float32).T))
        return cls(*(mi.Float(a[k]) for k in range(3)))

    def launch(fn, m: int, k: int) -> float:
        args = vec(p[:m], mi.Point3f), vec(nrm[:m], mi.Vector3f), vec(d[:m], mi.Vector3f)
        t0 = time.perf_counter()
        r = fn(*args, dr.opaque(mi.UInt32, 17 + k))
        dr.eval(r)
        np.asarray(r[0])
        return time.perf_counter() - t0

    def plain(pp, nn, ww, seed):
        tracer.sampler.seed(seed, dr.width(pp))
        return tracer.radiance(pp, nn, ww, True, tracer.sampler)

    for m in (1024, 1 << 14, 1 << 16, min(1 << 18, len(p))):
        ts = [launch(plain, m, k) for k in range(6)][1:]
        print(f"{m} lanes: median {np.median(ts):.4f} s", flush=True)
    try:
        frozen = dr.freeze(plain)
        print(f"frozen: {launch(frozen, 1 << 14, 0):.4f} s")
    except Exception as e:  # the refusal is the finding
        print(f"frozen: refused: {e}")


if __name__ == "__main__":
    main(sys.argv[1])
