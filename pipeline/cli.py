"""Command-line interface: ``python -m pipeline <command> ...``.

    run       --manifest M   every implemented stage, in order
    <stage>   --manifest M   one stage (as stages arrive: scenegen, groundtruth, ...)
    validate  --manifest M   check a manifest and print it with defaults filled in
    bench     tracer ...     benchmarks that print JSON (see pipeline.bench)
    eval-scene --scene F     one scene: every method at every time budget, one report
    report-html DIR...       rewrite the HTML viewer of eval report folders

Exit codes: 0 success, 1 some tasks failed, 2 bad input (manifest, option, file), 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from pipeline.errors import EXIT_BAD_INPUT, EXIT_OK, EXIT_TASKS_FAILED, InputError
from pipeline.manifest import Manifest, load_manifest
from pipeline.stages import ALIASES, IMPLEMENTED, STAGE_ORDER, implemented_stages


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--manifest", "-m", required=True, help="manifest YAML file")
    p.add_argument("--workers", "-j", type=int, default=None,
                   help="worker processes (default: manifest runner.workers, else the number of "
                        "cores; 0 runs in this process)")
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default: runs/<manifest name>/)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where tasks run: worker processes on this machine (local, the "
                   "default) or Ray tasks (ray: a local Ray instance, or the cluster at "
                   "--address)")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="with --executor ray: the Ray cluster to use (host:6379, ray://host:10001 "
                   "or auto); default: start a local Ray instance")
    p.add_argument("--threads", type=int, default=None, metavar="T",
                   help="Dr.Jit and torch threads of each task (default: cores / workers); "
                   "outputs are byte-identical across executors for the same T")
    p.add_argument("--variant", choices=("llvm_ad_rgb", "cuda_ad_rgb"), default=None,
                   help="Mitsuba variant (default: manifest render.variant)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None,
                   help="torch device of the training stages (default: manifest runner.device)")
    p.add_argument("--train-processes", type=int, default=None, metavar="P",
                   help="data-parallel processes of each training task (torch DDP; default: "
                   "manifest runner.train_processes, 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--limit", type=int, default=None, metavar="N",
                   help="run only the first N tasks of each stage (to measure what a big "
                   "manifest costs)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m pipeline",
        description="Learned path guiding pipeline (Huo et al. 2020): dataset generation, "
                    "training and evaluation as staged, resumable batch jobs.",
        epilog="stages, in order: " + " -> ".join(
            s if s in IMPLEMENTED else f"{s} (not implemented yet)" for s in STAGE_ORDER),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("run", help="run every implemented stage in order")
    _add_run_options(p)
    for name in implemented_stages():
        aliases = [a for a, s in ALIASES.items() if s == name]
        _add_run_options(sub.add_parser(name, aliases=aliases, help=f"run the {name} stage"))
    p = sub.add_parser("import-scene", help="import a Mitsuba 3 XML, legacy 0.6 XML or USD scene",
                       description="Translate a scene into a self-contained folder: scene.xml "
                       "(Mitsuba 3), scene.usda, its assets, import.json with every warning, "
                       "and preview.png.")
    p.add_argument("file", type=Path, help="scene file (.xml or .usd/.usda/.usdc)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--preview-spp", type=int, default=32, help="preview samples per pixel "
                   "(0: no preview; default 32)")
    p.add_argument("--preview-width", type=int, default=320,
                   help="preview width in pixels (height keeps the film's aspect)")
    p.add_argument("--allow-missing-textures", action="store_true",
                   help="legacy scenes: a missing texture file becomes a uniform grey (with a "
                   "warning) instead of an error")
    sub.add_parser("base-scenes", help="list the built-in base scenes with their descriptions")
    p = sub.add_parser("validate", help="validate a manifest and print it with defaults")
    p.add_argument("--manifest", "-m", required=True, help="manifest YAML file")
    p = sub.add_parser("ship-checkpoint", help="make a learned checkpoint folder (R- and "
                       "Q-network, model card) from a pipeline run",
                       description="Copy the R- and Q-network of a run that went through "
                       "train_r and train_q into a checkpoint folder with card.json and "
                       "MODEL_CARD.md (pipeline/models/cpu is the shipped one).")
    p.add_argument("--run", type=Path, default=None, help="the run folder (e.g. runs/cpu); "
                   "without it, --cost and --cost-uniform update the card of the checkpoint "
                   "at --out")
    p.add_argument("--out", type=Path, required=True, help="the checkpoint folder")
    p.add_argument("--seconds-per-pixel", type=float, default=None,
                   help="the measured preprocessing of 'ours' per film pixel, for the card "
                   "(its first guess of the time before a scene has run)")
    p.add_argument("--cost", type=Path, default=None, metavar="JSON",
                   help="a 'bench learned-cost --json' result: its seconds a megapixel per "
                   "film size go on the card, the evaluation's prediction of the field's time")
    p.add_argument("--cost-uniform", type=Path, default=None, metavar="JSON",
                   help="a 'bench learned-cost --uniform-spb N --json' result: the same for "
                   "ours-r-only's field")
    from pipeline.bench.cli import add_bench_parser
    from pipeline.eval.cli import add_eval_scene_parser
    from pipeline.plugin.cli import add_render_parser

    add_bench_parser(sub)
    add_eval_scene_parser(sub)
    add_render_parser(sub)
    return parser


def _effective_manifest(args: argparse.Namespace) -> tuple[Manifest, str]:
    manifest = load_manifest(args.manifest)
    source = f"{args.manifest}: render.variant"
    if args.variant is not None:
        render = manifest.render.model_copy(update={"variant": args.variant})
        manifest = manifest.model_copy(update={"render": render})
        source = "--variant"
    if getattr(args, "train_processes", None) is not None:
        if args.train_processes < 1:
            raise InputError(f"--train-processes = {args.train_processes}: expected 1 or more")
        runner = manifest.runner.model_copy(update={"train_processes": args.train_processes})
        manifest = manifest.model_copy(update={"runner": runner})
    return manifest, source


def _run_stages(args: argparse.Namespace, names: list[str]) -> int:
    from pipeline.render.variant import init_mitsuba, threads_per_worker
    from pipeline.runner import make_executor, run_stage
    from pipeline.runner.stage import load_stage, write_resolved_manifest

    manifest, source = _effective_manifest(args)
    out_root = args.out or Path("runs") / manifest.name
    workers = args.workers if args.workers is not None else manifest.runner.workers
    if workers is not None and workers < 0:
        raise InputError(f"--workers = {workers}: expected 0 or more")
    n = workers if workers else (os.cpu_count() or 1)
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads = {args.threads}: expected 1 or more")
    if args.address is not None and args.executor != "ray":
        raise InputError("--address needs --executor ray")
    init_mitsuba(manifest.render.variant, source=source)  # fail fast, before any work
    device = args.device or manifest.runner.device
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            where = "--device" if args.device else f"{args.manifest}: runner.device"
            raise InputError(f"{where} = 'cuda': torch sees no CUDA device")
    write_resolved_manifest(out_root, manifest.model_copy(
        update={"runner": manifest.runner.model_copy(update={"device": device})}))
    threads = args.threads or threads_per_worker(n)
    executor = make_executor(workers, manifest.runner.tasks_per_worker, kind=args.executor,
                             address=args.address)
    code = EXIT_OK
    try:
        for name in names:
            stage = load_stage(IMPLEMENTED[name])
            # Timed stages (eval) run here, one task at a time with every core, whatever the
            # executor: an equal-time comparison on a node shared with other tasks is noise.
            exclusive = getattr(stage, "exclusive", False)
            report = run_stage(stage, manifest, out_root,
                               make_executor(0, 1) if exclusive else executor,
                               progress=not args.no_progress,
                               threads=os.cpu_count() if exclusive else threads,
                               limit=args.limit, device=device)
            print(f"{name}: {report.ran} ran, {report.skipped} already done, "
                  f"{len(report.failed)} failed ({report.seconds:.1f} s)")
            for tid, err in report.failed.items():
                print(f"  failed {tid}: {err}", file=sys.stderr)
            if report.failed:
                code = EXIT_BAD_INPUT if report.input_errors else EXIT_TASKS_FAILED
    finally:
        executor.close()
    missing = [s for s in STAGE_ORDER if s not in IMPLEMENTED]
    print(f"stages run: {', '.join(names) if names else 'none'}")
    if missing and args.command == "run":
        print(f"stages not implemented yet (not run): {', '.join(missing)}")
    print(f"results: {out_root.resolve() if out_root.exists() else '(nothing written)'}")
    return code


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "validate":
            print(json.dumps(load_manifest(args.manifest).model_dump(mode="json"), indent=1))
            return EXIT_OK
        if args.command == "run":
            return _run_stages(args, implemented_stages())
        if args.command in IMPLEMENTED or args.command in ALIASES:
            return _run_stages(args, [ALIASES.get(args.command, args.command)])
        if args.command == "import-scene":
            from pipeline.scenes.import_cli import run_import

            return run_import(args)
        if args.command == "base-scenes":
            from pipeline.scenegen.base import BASE_SCENES

            for b in BASE_SCENES.values():
                print(f"{b.name:24s} {','.join(b.tags):28s} {b.description}")
            return EXIT_OK
        if args.command == "bench":
            return args.bench_func(args)
        if args.command in ("eval-scene", "report-html"):
            return args.eval_func(args)
        if args.command == "render":
            return args.render_func(args)
        if args.command == "ship-checkpoint":
            from pipeline.adaptive.checkpoint import ship, update_cost_curves

            if args.run is None:
                if args.cost is None and args.cost_uniform is None:
                    raise InputError("ship-checkpoint: give --run, or --cost / --cost-uniform "
                                     "to update the card of the checkpoint at --out")
                command = " ".join(["python -m pipeline ship-checkpoint", "--out", str(args.out)]
                                   + ([f"--cost {args.cost}"] if args.cost else [])
                                   + ([f"--cost-uniform {args.cost_uniform}"]
                                      if args.cost_uniform else []))
                update_cost_curves(args.out, command, args.cost, args.cost_uniform)
                print(f"{args.out}: cost curves updated, model card {args.out / 'MODEL_CARD.md'}")
                return EXIT_OK
            command = " ".join(["python -m pipeline ship-checkpoint", "--run", str(args.run),
                                "--out", str(args.out)]
                               + ([f"--seconds-per-pixel {args.seconds_per_pixel:g}"]
                                  if args.seconds_per_pixel is not None else [])
                               + ([f"--cost {args.cost}"] if args.cost is not None else [])
                               + ([f"--cost-uniform {args.cost_uniform}"]
                                  if args.cost_uniform is not None else []))
            card = ship(args.run, args.out, command, args.seconds_per_pixel, args.cost,
                        args.cost_uniform)
            print(f"{args.out}: {card['size']['bytes'] / 1e6:.2f} MB, model card "
                  f"{args.out / 'MODEL_CARD.md'}")
            return EXIT_OK
        parser.error(f"unknown command {args.command}")
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted: finished tasks are kept; rerun to resume", file=sys.stderr)
        return 130
    return EXIT_OK
