"""``bench learned-cost``: what the learned field costs on a film, against Mitsuba's ``path`` at
the same samples a pixel on the same film, in the same run (DESIGN.md section 7).

Per film width: the scene is imported at that width (``eval.scene_eval.prepare_scene``), the
learned field is built once with the checkpoint (``adaptive.guide.learn_field``: features,
Algorithm 2, the R-network) and its time split into features, tracing, the Q-network, the
R-network and the rest; then ``path`` renders the same film at the field's rays a pixel (rounded
up), same path depth, median of ``repeats`` after one untimed render (``repeats`` 0: none, a
memory check). Peak memory is the growth of the process's peak resident set over the field's
build (``/proc/self/clear_refs`` resets it), per film pixel: ``bytes_per_px``;
``field_bytes_per_px`` is what the finished field keeps. A warm-up build on a small film comes
first; a kernel that Dr.Jit specializes to the scene object (each width is a new scene) is
still compiled once per width, in the field's time, as a render of a new scene pays it.
``ratio``: the field's total over ``path_s`` at the largest width.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

WARMUP_WIDTH = 32


def _field_bytes(field: Any) -> int:
    """The bytes the finished field keeps (its numpy arrays)."""
    total = 0
    for v in vars(field).values():
        if isinstance(v, np.ndarray):
            total += v.nbytes
        elif isinstance(v, list):
            total += sum(x.nbytes for x in v if isinstance(x, np.ndarray))
    return total


def bench_learned_cost(scene_spec: str, widths: list[int], *, checkpoint: str | None = None,
                       max_depth: int = 8, repeats: int = 3, seed: int = 0,
                       variant: str = "llvm_ad_rgb", work: str | Path | None = None,
                       actions_per_step: int | None = None, block_stop: float | None = None,
                       tile_batch: int | None = None,
                       uniform_spb: int | None = None) -> dict[str, Any]:
    """The module docstring's table; ``actions_per_step``, ``block_stop`` (None: the
    checkpoint's) and ``tile_batch`` (None: ``learn_field``'s) change how the field is
    built; ``uniform_spb`` times ``ours-r-only``'s field instead (uniform depth-1 blocks of that
    many samples, no Q-network)."""
    import gc
    from dataclasses import replace

    from pipeline.adaptive.checkpoint import load_checkpoint
    from pipeline.adaptive.guide import learn_field
    from pipeline.eval.scene_eval import prepare_scene
    from pipeline.manifest.schema import EvalConfig
    from pipeline.memory import reset_peak, resident
    from pipeline.render.scenes import load_scene
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba(variant, source="--variant")
    import drjit as dr

    ck = load_checkpoint(checkpoint)
    if actions_per_step is not None:
        ck = replace(ck, actions_per_step=int(actions_per_step))
    if block_stop is not None:
        ck = replace(ck, block_stop=float(block_stop))
    build: dict[str, Any] = {} if tile_batch is None else {"tile_batch": int(tile_batch)}
    if uniform_spb is not None:
        build["uniform_spb"] = int(uniform_spb)
    tmp = tempfile.TemporaryDirectory(prefix="learned-cost-") if work is None else None
    root = Path(tmp.name if tmp else work)

    def scene_at(width: int) -> Any:
        xml, _ = prepare_scene(scene_spec, root / f"w{width}", EvalConfig(width=width))
        if xml is None:  # a built-in scene: square
            return load_scene(scene_spec, resolution=(width, width))
        return load_scene(str(xml))

    warm = min(WARMUP_WIDTH, min(widths))
    learn_field(mi, scene_at(warm), ck, max_depth, seed, **build)  # compiles, once
    rows = []
    for width in widths:
        scene = scene_at(width)
        w, h = (int(x) for x in scene.sensors()[0].film().size())
        gc.collect()
        base = resident()
        peak_ok = reset_peak()
        t0 = time.perf_counter()
        field, times = learn_field(mi, scene, ck, max_depth, seed, **build)
        total = time.perf_counter() - t0
        peak = resident("VmHWM") if peak_ok else 0
        valid = max(int(field.valid.sum()), 1)
        rays_px = times["rays"] / valid
        parts = {"features": times["features_s"], "trace": times["trace_s"],
                 "q": times["q_s"], "r": times["r_s"]}
        parts["other"] = max(total - sum(parts.values()), 0.0)
        spp = max(1, int(np.ceil(rays_px)))
        path = mi.load_dict({"type": "path", "max_depth": max_depth})
        t_path = []
        for k in range(repeats + 1 if repeats > 0 else 0):  # the first compiles
            t1 = time.perf_counter()
            img = mi.render(scene, integrator=path, spp=spp, seed=k)
            dr.eval(img)
            dr.sync_thread()
            if k:
                t_path.append(time.perf_counter() - t1)
        path_s = statistics.median(t_path) if t_path else None
        rows.append({"width": w, "height": h, "pixels": w * h, "valid_pixels": valid,
                     "rays_per_px": rays_px, "samples_per_px":
                     float(field.samples[field.valid].mean()) if field.valid.any() else 0.0,
                     "steps": times.get("steps", 0), **parts,
                     "total_s": total, "s_per_mp": total / (w * h) * 1e6,
                     "peak_rss_mb": peak / 2**20 if peak_ok else None,
                     "bytes_per_px": (peak - base) / (w * h) if peak_ok else None,
                     "field_bytes_per_px": _field_bytes(field) / (w * h),
                     "path_spp": spp, "path_s": path_s, "path_s_all": t_path,
                     "ratio": total / path_s if path_s else None})
        print(f"learned-cost {w} x {h}: field {total:.1f} s, peak "
              f"{rows[-1]['peak_rss_mb'] or 0:.0f} MB, path "
              f"{'-' if path_s is None else f'{path_s:.1f} s'} at {spp} spp",
              file=sys.stderr, flush=True)
        del field
    if tmp is not None:
        tmp.cleanup()
    last = rows[-1]
    return {"bench": "learned-cost", "scene": scene_spec, "checkpoint": str(ck.folder),
            "variant": variant, "max_depth": max_depth, "threads": dr.thread_count(),
            "limits": {"max_depth": ck.limits.max_depth, "max_spb": ck.limits.max_spb,
                       "max_actions": ck.limits.max_actions},
            "uniform_spb": uniform_spb,
            "actions_per_step": ck.actions_per_step, "block_stop": ck.block_stop,
            "tile_batch": times["tile_batch"],
            "widths": rows, "ratio": last["ratio"]}
