"""``python -m pipeline eval-scene``: one scene, every method, every budget, one report."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.errors import EXIT_OK
from pipeline.eval.methods import METHODS


def add_eval_scene_parser(sub: argparse._SubParsersAction) -> None:
    from pipeline.eval.scene_eval import SceneOptions

    d = SceneOptions()
    p = sub.add_parser(
        "eval-scene", help="evaluate guided rendering against baselines on one scene",
        description="Render a cached high-spp reference, then every method at every time "
        "budget; write report.json, report.md, error_vs_time.png, images, error images and "
        "guiding distributions under --out.")
    p.add_argument("--scene", required=True, help="Mitsuba 3 XML, legacy 0.6 XML, USD, or "
                   "'cornell-box'")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--budgets", default=",".join(f"{b:g}" for b in d.budgets),
                   help="time budgets in seconds, comma-separated (default %(default)s)")
    p.add_argument("--methods", default=",".join(d.methods),
                   help="comma-separated, from: " + ", ".join(METHODS) + " (default: all)")
    p.add_argument("--width", type=int, default=d.width, help="image width (default %(default)s;"
                   " the height keeps the scene's aspect unless --height)")
    p.add_argument("--height", type=int, default=None)
    p.add_argument("--max-depth", type=int, default=d.max_depth,
                   help="path depth, Mitsuba's convention (default %(default)s)")
    p.add_argument("--reference-spp", type=int, default=d.reference_spp,
                   help="reference samples per pixel, in 16 rounds (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--repeats", type=int, default=d.repeats,
                   help="independent runs per method and budget; the report gives the mean and "
                   "median rMSE and the ratio of means to pt with a paired bootstrap interval "
                   "(default %(default)s)")
    p.add_argument("--variant", choices=("llvm_ad_rgb", "cuda_ad_rgb"), default=d.variant)
    p.add_argument("--cache", type=Path, default=Path("runs/eval-cache"),
                   help="reference cache folder (default %(default)s)")
    p.add_argument("--oracle-spl", type=int, default=d.oracle_spl,
                   help="oracle pilot samples per depth-3 leaf (default %(default)s)")
    p.add_argument("--samples-depth", type=int, default=d.samples_depth, choices=(1, 2, 3))
    p.add_argument("--samples-spl", type=int, default=d.samples_spl,
                   help="'samples': samples per block (default %(default)s)")
    p.add_argument("--alpha-max", type=float, default=d.alpha_max,
                   help="largest guide selection probability (default %(default)s)")
    p.add_argument("--alpha-z", type=float, default=d.alpha_z,
                   help="shrinkage of the selection probability toward 0: alpha leaves 0 only "
                   "where the pilot's gain exceeds z standard errors (default %(default)s)")
    p.add_argument("--guide-target", choices=("T", "L"), default=d.guide_target,
                   help="what the oracles and 'samples' guide toward (default %(default)s)")
    p.add_argument("--guide-frame", choices=("pixel", "vertex", "tile"), default=d.guide_frame,
                   help="their guide's frame (default %(default)s)")
    p.add_argument("--no-gate", action="store_true",
                   help="guide even where the guide promises no gain at its cost")
    p.add_argument("--test-block", type=int, default=d.test_block,
                   help="pixel block side of the unbiasedness test (default %(default)s)")
    p.add_argument("--no-test-floor", action="store_true",
                   help="the unbiasedness test without the reference's variance as a floor "
                   "under each method's standard error")
    p.add_argument("--allow-missing-textures", action="store_true")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(eval_func=run_eval_scene)


def run_eval_scene(args: argparse.Namespace) -> int:
    from pipeline.eval.scene_eval import (
        SceneOptions,
        evaluate_scene,
        parse_budgets,
        parse_methods,
        summary_line,
    )

    o = SceneOptions(width=args.width, height=args.height, max_depth=args.max_depth,
                     reference_spp=args.reference_spp, budgets=parse_budgets(args.budgets),
                     methods=parse_methods(args.methods), seed=args.seed, variant=args.variant,
                     oracle_spl=args.oracle_spl, samples_depth=args.samples_depth,
                     samples_spl=args.samples_spl, alpha_max=args.alpha_max,
                     alpha_z=args.alpha_z, guide_target=args.guide_target,
                     guide_frame=args.guide_frame, gate=not args.no_gate,
                     test_block=args.test_block, test_floor=not args.no_test_floor,
                     allow_missing_textures=args.allow_missing_textures,
                     repeats=args.repeats, progress=not args.no_progress)
    rep = evaluate_scene(args.scene, args.out, o, args.cache)
    print(f"{args.scene}: {summary_line(rep)}")
    failed = [k for k, t in rep.get("unbiasedness", {}).items() if not t.get("passed", True)]
    if failed:
        print(f"unbiasedness test rejected: {', '.join(failed)}")
    print(f"report: {Path(args.out).resolve() / 'report.md'}")
    return EXIT_OK
