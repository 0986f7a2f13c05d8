"""``python -m pipeline eval-scene``: one scene, every method, every budget, one report.

Its settings are the manifest's ``eval`` section: one flag per field of ``EvalConfig``, made
from the schema (``manifest.options``), so a flag has the manifest field's default, help and
validation. The rest is what a manifest gives elsewhere: the seed and the variant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.errors import EXIT_OK, InputError
from pipeline.manifest.options import add_section_options, section_from_options
from pipeline.manifest.schema import EvalConfig, RenderConfig


def add_eval_scene_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "eval-scene", help="evaluate guided rendering against baselines on one scene",
        description="Render a cached high-spp reference, then every method at every time "
        "budget; write report.json, report.md, error_vs_time.png, images, error images and "
        "guiding distributions under --out.")
    p.add_argument("--scene", required=True, help="Mitsuba 3 XML, legacy 0.6 XML, USD, or "
                   "'cornell-box'")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--cache", type=Path, default=Path("runs/eval-cache"),
                   help="reference cache folder (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="the root of every random choice "
                   "(a manifest's seed; default %(default)s)")
    add_section_options(p, RenderConfig, exclude=("max_depth", "rays_per_batch"))
    add_section_options(p, EvalConfig, exclude=("scenes",),
                        defaults={"max_depth": RenderConfig().max_depth})
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                   help="torch device of the learned methods' networks (default %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(eval_func=run_eval_scene)
    p = sub.add_parser(
        "report-html", help="(re)write the HTML viewer of eval report folders",
        description="Rewrite report.html and the pixel scripts under view/ of each folder "
        "from its report.json and images/*.exr (a report written before the viewer, or "
        "after it changed); an eval stage folder gets its index page too.")
    p.add_argument("folders", type=Path, nargs="+", help="eval-scene --out folders, or an "
                   "eval stage folder (with summary.json)")
    p.set_defaults(eval_func=run_report_html)


def run_eval_scene(args: argparse.Namespace) -> int:
    from pipeline.eval.scene_eval import SceneRun, evaluate_scene, summary_line

    settings = section_from_options(EvalConfig, args)
    render = section_from_options(RenderConfig, args)
    if args.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise InputError("--device = 'cuda': torch sees no CUDA device")
    run = SceneRun(args.seed, render, progress=not args.no_progress, device=args.device)
    rep = evaluate_scene(args.scene, args.out, settings, run, args.cache)
    print(f"{args.scene}: {summary_line(rep)}")
    failed = [k for k, t in rep.get("unbiasedness", {}).items() if not t.get("passed", True)]
    if failed:
        print(f"unbiasedness test rejected: {', '.join(failed)}")
    print(f"report: {Path(args.out).resolve() / 'report.md'}")
    print(f"viewer: {Path(args.out).resolve() / 'report.html'}")
    return EXIT_OK


def run_report_html(args: argparse.Namespace) -> int:
    from pipeline.eval.report.html import rewrite_pages, write_index_page
    from pipeline.eval.stage import index_scenes

    for folder in args.folders:
        if not (folder / "summary.json").is_file():  # one scene's report folder
            print(rewrite_pages(folder).resolve())
            continue
        scenes = index_scenes(folder)
        for _, sub, _, _ in scenes:
            rewrite_pages(sub)
        title = f"Evaluation: {folder.resolve().parent.name}"
        print(write_index_page(folder, title, scenes).resolve())
    return EXIT_OK
