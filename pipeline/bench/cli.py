"""``python -m pipeline bench <name> ...``: the benchmark subcommands."""

from __future__ import annotations

import argparse
import json
import sys


def _bench_tracer(args: argparse.Namespace) -> int:
    from pipeline.bench.tracer import bench_tracer

    result = bench_tracer(args.scene, max_depth=args.max_depth, spp=args.spp,
                          repeats=args.repeats, variant=args.variant, seed=args.seed)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"{result['scene']}: ours {result['ours_paths_per_s'] / 1e6:.2f} M paths/s, "
              f"mitsuba path {result['mitsuba_paths_per_s'] / 1e6:.2f} M paths/s, "
              f"ratio {result['ratio']:.3f}", file=sys.stdout)
    return 0


def add_bench_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks against a reference, JSON output")
    bsub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    t = bsub.add_parser(
        "tracer",
        help="incident radiance tracer vs Mitsuba's path integrator (paths per second)",
        description="Times our incident radiance tracer on cosine-distributed rays leaving the "
                    "first hits of the camera rays, and mi.render with the path integrator at the "
                    "same max depth, in the same run; medians over --repeats.",
    )
    t.add_argument("--scene", required=True, help="Mitsuba 3 XML file or 'cornell-box'")
    t.add_argument("--max-depth", type=int, default=8, help="path depth for both (default 8)")
    t.add_argument("--spp", type=int, default=16, help="rays per pixel for both (default 16)")
    t.add_argument("--repeats", type=int, default=5, help="timed repetitions (default 5)")
    t.add_argument("--seed", type=int, default=0, help="seed of the rays (default 0)")
    t.add_argument("--variant", default="llvm_ad_rgb", choices=("llvm_ad_rgb", "cuda_ad_rgb"))
    t.add_argument("--json", action="store_true", help="print the result as JSON")
    t.set_defaults(bench_func=_bench_tracer)
