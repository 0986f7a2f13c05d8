"""``python -m pipeline render``: render a user's scene with the integrator its XML names, the
``learned_guiding`` plugin (``pipeline.plugin``) and ``guided`` registered first.

Writes the image as an OpenEXR file (atomically) and prints one JSON line: the time, the spp and,
for ``learned_guiding``, its preprocessing statistics.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pipeline.errors import EXIT_OK, InputError


def add_render_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="render a scene file with the integrator it names "
                       "(learned_guiding included)",
                       description="Load a Mitsuba 3 scene XML (its <integrator> may be "
                       "learned_guiding), render it and write an EXR.")
    p.add_argument("--scene", type=Path, required=True, help="Mitsuba 3 scene XML")
    p.add_argument("--out", type=Path, required=True, help="output .exr file")
    p.add_argument("--spp", type=int, default=64, help="samples per pixel (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="render seed (default %(default)s)")
    p.add_argument("--variant", default="llvm_ad_rgb", choices=("llvm_ad_rgb", "cuda_ad_rgb"),
                   help="Mitsuba variant (default %(default)s)")
    p.set_defaults(render_func=run_render)


def run_render(args: argparse.Namespace) -> int:
    import numpy as np

    from pipeline.render.variant import init_mitsuba
    from pipeline.storage.exr import write_exr

    if not args.scene.is_file():
        raise InputError(f"{args.scene}: no such scene file")
    if args.spp < 1:
        raise InputError(f"--spp {args.spp}: expected 1 or more")
    mi = init_mitsuba(args.variant, source="--variant")
    from pipeline.plugin import register

    register()
    try:
        scene = mi.load_file(str(args.scene))
    except Exception as e:  # Mitsuba's parser names the file and the line
        raise InputError(f"{args.scene}: {str(e).splitlines()[0] if str(e) else e}") from None
    integrator = scene.integrator()
    t0 = time.perf_counter()
    img = np.array(mi.render(scene, spp=args.spp, seed=args.seed), dtype=np.float32)
    seconds = time.perf_counter() - t0
    write_exr(args.out, {"rgb": img[..., :3]})
    print(json.dumps({"scene": str(args.scene), "out": str(args.out), "spp": args.spp,
                      "seconds": seconds, "integrator": integrator.class_().name()
                      if hasattr(integrator, "class_") else str(type(integrator).__name__),
                      **getattr(integrator, "stats", {})}))
    return EXIT_OK
