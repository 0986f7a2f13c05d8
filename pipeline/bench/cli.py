"""``python -m pipeline bench <name> ...``: the benchmark subcommands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _report(args: argparse.Namespace, result: dict, line: str) -> int:
    """Print the result as JSON (--json) or as one line."""
    print(json.dumps(result, indent=1) if args.json else line)
    return 0


def _rates(result: dict, rate_key: str, what: str) -> str:
    return (f"{result['scene']}: {what} {result[rate_key] / 1e6:.2f} M paths/s, mitsuba path "
            f"{result['mitsuba_paths_per_s'] / 1e6:.2f} M paths/s, ratio {result['ratio']:.3f}")


def _bench_tracer(args: argparse.Namespace) -> int:
    from pipeline.bench.tracer import bench_tracer

    result = bench_tracer(args.scene, max_depth=args.max_depth, spp=args.spp,
                          repeats=args.repeats, variant=args.variant, seed=args.seed)
    return _report(args, result, _rates(result, "ours_paths_per_s", "ours"))


def _bench_groundtruth(args: argparse.Namespace) -> int:
    from pipeline.bench.groundtruth import bench_groundtruth

    result = bench_groundtruth(args.scene, max_depth=args.max_depth, crop=args.crop,
                               resolution=args.resolution, spc=args.spc, repeats=args.repeats,
                               variant=args.variant, seed=args.seed)
    return _report(args, result, _rates(result, "paths_per_s", "GT tracing"))


def _bench_guided(args: argparse.Namespace) -> int:
    from pipeline.bench.guided import bench_guided

    r = bench_guided(args.scene, max_depth=args.max_depth, spp=args.spp, repeats=args.repeats,
                     variant=args.variant, seed=args.seed, guide=args.guide, width=args.width,
                     checkpoint=args.checkpoint, coherent=not args.coin)
    return _report(args, r, f"{r['scene']}: guided {r['guided_s_per_spp'] * 1e3:.2f} ms/spp, "
                   f"path {r['path_s_per_spp'] * 1e3:.2f} ms/spp, ratio {r['ratio']:.3f}")


def _bench_viewer(args: argparse.Namespace) -> int:
    from pipeline.bench.viewer import bench_viewer

    r = bench_viewer(args.page, args.index)
    return _report(args, r, f"{r['page']}: first image {r['first_image_s']:.3f} s, flip "
                   f"median {r['flip_s_median']:.3f} s (max {r['flip_s_max']:.3f} s) over "
                   f"{r['images']} images, error view {r['error_view_s']:.3f} s")


def _bench_executor(args: argparse.Namespace) -> int:
    from pipeline.bench.executor import bench_executor

    r = bench_executor(args.manifest, args.workers, args.threads, args.repeats, args.address)
    return _report(args, r, f"{r['manifest']} groundtruth, {r['tasks']} tasks, {r['workers']} "
                   f"workers x {r['threads_per_task']} threads: local {r['local_s_median']:.1f} s,"
                   f" ray {r['ray_s_median']:.1f} s (+{r['ray_start_s']:.1f} s start), ratio "
                   f"{r['ratio']:.3f}, identical outputs: {r['identical_outputs']}")


def _bench_gpu_compare(args: argparse.Namespace) -> int:
    from pipeline.bench.gpu_check import compare_runs, table

    rows = compare_runs(args.cpu, args.gpu)
    seconds = json.loads(args.seconds.read_text()) if args.seconds else None
    print(json.dumps({"rows": rows, "seconds": seconds}, indent=1) if args.json
          else table(rows, seconds))
    return 0 if all(r["agree"] for r in rows if r["tolerance"] < 0.1) else 1


def _bench_sdtree(args: argparse.Namespace) -> int:
    from pipeline.bench.sdtree import bench_sdtree, parse_configs

    r = bench_sdtree(args.scene, parse_configs(args.configs), max_depth=args.max_depth,
                     spp=args.spp, repeats=args.repeats, passes=args.passes,
                     variant=args.variant, seed=args.seed)
    line = "; ".join(f"{k}: render {c['render_ratio']:.2f}x, train {c['train_ratio']:.2f}x, "
                     f"relvar {c['relvar_ratio']:.2f}x pt" for k, c in r["configs"].items())
    return _report(args, r, f"{r['scene']}: {line}")


def _bench_unbiasedness(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.bench.unbiasedness import bench_unbiasedness
    from pipeline.errors import InputError
    from pipeline.eval.metrics import parse_unbiasedness_configs

    try:
        tests = parse_unbiasedness_configs(args.tests)
    except ValueError as e:
        raise InputError(f"--tests: {e}") from None

    r = bench_unbiasedness(args.scene, Path(args.out), Path(args.cache), width=args.width,
                           max_depth=args.max_depth, reference_spp=args.reference_spp,
                           seeds=args.seeds, rounds=args.rounds, spp_round=args.spp_round,
                           tests=tests, method=args.method,
                           variant=args.variant, seed=args.seed)
    line = "; ".join(f"{k}: {c['rejected']}/{c['tests']} rejected (level {r['alpha']:g})"
                     for k, c in r["configs"].items())
    return _report(args, r, f"{r['scene']}: {line}")


def _bench_fireflies(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.eval.diagnose import diagnose
    from pipeline.storage import atomic_write_json

    r = diagnose(args.scene, args.method, Path(args.out), Path(args.cache), width=args.width,
                 max_depth=args.max_depth, reference_spp=args.reference_spp, spp=args.spp,
                 renders=args.repeats, seed=args.seed, variant=args.variant)
    atomic_write_json(Path(args.out) / "diagnosis.json", r)
    g, a = r["tail"]["guided"], r["tail"]["alpha0"]
    return _report(args, r, f"{r['scene']}: {args.method} rMSE {r['rmse']['guided']:.3g}, path "
                   f"{r['rmse']['path']:.3g} at {r['spp']} spp; top {g['top']} samples carry "
                   f"{g['top_share']:.0%} of its error (alpha 0: {a['top_share']:.0%})")


def _bench_guides(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.bench.guides import bench_guides

    r = bench_guides(args.scene, [m.strip() for m in args.methods.split(",") if m.strip()],
                     Path(args.out), Path(args.cache), width=args.width,
                     max_depth=args.max_depth, reference_spp=args.reference_spp, spp=args.spp,
                     repeats=args.repeats, oracle_spl=args.oracle_spl, variant=args.variant,
                     seed=args.seed)
    line = "; ".join(f"{k}: rMSE {c['rmse_ratio']:.2f}x, cost {c['cost_ratio']:.2f}x"
                     for k, c in r["configs"].items())
    return _report(args, r, f"{r['scene']}: {line} (path at {r['spp']} spp)")


def _bench_train_r(args: argparse.Namespace) -> int:
    from pipeline.bench.train_r import bench_train_r
    from pipeline.manifest import load_manifest

    r = bench_train_r(load_manifest(args.manifest), steps=args.steps, repeats=args.repeats,
                      threads=args.threads, device=args.device)
    line = "; ".join(f"{k}: train {c['train_pixels_per_s'] / 1e3:.1f} k px/s "
                     f"({c['train_over_inference']:.1f}x inference)"
                     for k, c in r["kinds"].items())
    return _report(args, r, f"{r['manifest']}: {line}")


def _prior(text: str) -> float | str | None:
    """``--prior-samples``: a positive number, ``none``, ``blend`` or ``stored``."""
    if text in ("none", "stored", "blend"):
        return None if text == "none" else text
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, 'none', 'blend' or 'stored', "
                                         f"got {text!r}")
    return v


def _bench_reconstruct(args: argparse.Namespace) -> int:
    from pipeline.bench.reconstruct import bench_reconstruct

    r = bench_reconstruct(args.checkpoint, args.scene, args.out, width=args.width,
                          crops=args.crops, device=args.device,
                          prior_samples=args.prior_samples,
                          gt_samples_per_cell=args.gt_samples_per_cell,
                          untrained=args.untrained)
    def g(x: float | None) -> str:
        return "-" if x is None else f"{x:.3g}"

    line = "; ".join(f"spb {c['spb']} d{c['depth']}: {g(c['network'])} vs raw {g(c['raw'])}, "
                     f"black {g(c['black'])}, energy {g(c['energy_mean'])}" for c in r["rows"])
    return _report(args, r, f"{r['scene']}: {line}; ratio {g(r['ratio'])}, black_ratio "
                   f"{g(r['black_ratio'])}, image_ratio {g(r['image_ratio'])}")


def _bench_adaptive(args: argparse.Namespace) -> int:
    from pipeline.bench.adaptive import bench_adaptive

    r = bench_adaptive(args.checkpoint, args.scene, args.out, width=args.width,
                       crops=args.crops, device=args.device, weights=args.weights)
    rows = r["partitions"]
    line = "; ".join(f"{n}: field {v['field_error']:.3g}, M2 {v['second_moment']:.3g}"
                     for n, v in rows.items())
    ratio = r["ratio"] or r["ratio_all"]
    return _report(args, r, f"{r['scene']}: {line}; ratio field {ratio['field_error']:.3f}"
                            f", M2 {ratio['second_moment']:.3f}; Algorithm 2 "
                            f"{r['seconds_per_megapixel']['total']:.0f} s/MP")


def _bench_learned_cost(args: argparse.Namespace) -> int:
    from pipeline.bench.learned_cost import bench_learned_cost
    from pipeline.errors import InputError

    try:
        widths = [int(w) for w in args.widths.split(",") if w.strip()]
    except ValueError:
        raise InputError(f"--widths {args.widths!r}: expected widths like 64,128,256") from None
    if not widths or min(widths) < 4:
        raise InputError(f"--widths {args.widths!r}: expected widths of at least 4 pixels")
    r = bench_learned_cost(args.scene, widths, checkpoint=args.checkpoint,
                           max_depth=args.max_depth, repeats=args.repeats, seed=args.seed,
                           variant=args.variant, actions_per_step=args.actions_per_step,
                           block_stop=args.block_stop, tile_batch=args.tile_batch,
                           uniform_spb=args.uniform_spb)
    line = "; ".join(f"{x['width']} px: {x['s_per_mp']:.0f} s/MP, {x['rays_per_px']:.0f} rays/px,"
                     f" {x['bytes_per_px'] or 0:.0f} B/px, "
                     + ("no path" if x["ratio"] is None else f"{x['ratio']:.2f}x path")
                     for x in r["widths"])
    return _report(args, r, f"{r['scene']}: {line}")


def _bench_fig10(args: argparse.Namespace) -> int:
    from pipeline.bench.fig10 import bench_fig10

    r = bench_fig10(args.run, actions_per_step=args.actions_per_step,
                    block_stop=args.block_stop, salt=args.salt)
    f, st = r["fig10"], r["stored"]
    line = (f"{r['run']}: adaptive/best field error {f['ratio'].get('field_error', 0):.3f} "
            f"(stored {(st['ratio'] or {}).get('field_error', 0):.3f}), second moment "
            f"{f['ratio'].get('second_moment', 0):.3f} "
            f"(stored {(st['ratio'] or {}).get('second_moment', 0):.3f})")
    return _report(args, r, line)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", required=True, help="Mitsuba 3 XML file or 'cornell-box'")
    p.add_argument("--max-depth", type=int, default=8, help="path depth for both (default 8)")
    p.add_argument("--repeats", type=int, default=5, help="timed repetitions (default 5)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--variant", default="llvm_ad_rgb", choices=("llvm_ad_rgb", "cuda_ad_rgb"))
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _eval_scene_options(p: argparse.ArgumentParser, out: str | None, spp: bool = True) -> None:
    """The options of a benchmark on an ``eval-scene`` scene and its cached reference; ``out``:
    the default output folder (None: required); ``spp``: it renders at one spp (--spp)."""
    _common(p)
    p.add_argument("--out", default=out, required=out is None,
                   help="output folder" + (f" (default {out})" if out else ""))
    p.add_argument("--cache", default="runs/eval-cache", help="reference cache (eval-scene's)")
    p.add_argument("--width", type=int, default=96, help="image width (default 96)")
    p.add_argument("--reference-spp", type=int, default=65536)
    if spp:
        p.add_argument("--spp", type=int, default=256, help="samples per pixel (default 256)")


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
    _common(t)
    t.add_argument("--spp", type=int, default=16, help="rays per pixel for both (default 16)")
    t.set_defaults(bench_func=_bench_tracer)
    g = bsub.add_parser(
        "groundtruth", help="GT field tracing vs Mitsuba's path integrator (paths per second)",
        description="Times the ground-truth field tracing of a central crop (stratified cells in "
                    "tile frames, tracing, reduction) and mi.render with the path integrator at "
                    "the same max depth and about the same number of paths, in the same run.")
    _common(g)
    g.add_argument("--crop", type=int, default=16, help="crop side in pixels (default 16)")
    g.add_argument("--resolution", type=int, default=64, help="GT grid side (default 64)")
    g.add_argument("--spc", type=int, default=1, help="samples per cell (default 1)")
    g.set_defaults(bench_func=_bench_groundtruth)
    q = bsub.add_parser(
        "guided", help="guided integrator vs Mitsuba's path: seconds per sample per pixel",
        description="Renders the scene with the guided integrator (a random depth-2 leaf guide "
                    "at alpha 0.5, or with --guide learned the learned method's own guide and "
                    "selection probability) and with Mitsuba's path integrator at the same "
                    "depth and spp, in the same run; medians over --repeats.")
    _common(q)
    q.add_argument("--spp", type=int, default=64, help="samples per pixel (default 64)")
    q.add_argument("--guide", choices=["random", "learned"], default="random",
                   help="the guide timed (default %(default)s)")
    q.add_argument("--width", type=int, default=None,
                   help="import the scene at this film width (default: its own film)")
    q.add_argument("--checkpoint", default=None,
                   help="checkpoint folder of --guide learned (default: the shipped one)")
    q.add_argument("--coin", action="store_true",
                   help="a coin per sample picks guide or BSDF (default: each pixel's first "
                        "floor(alpha spp) samples take the guide)")
    q.set_defaults(bench_func=_bench_guided)
    s = bsub.add_parser(
        "sdtree", help="sdtree's render and training cost and variance per sample vs path",
        description="Trains an SD-tree per configuration, then times its final render, a "
                    "training pass and Mitsuba's path at the same depth and spp, in turn; the "
                    "timed renders also give each one's relative variance per sample.")
    _common(s)
    s.add_argument("--spp", type=int, default=64, help="samples per pixel (default 64)")
    s.add_argument("--passes", type=int, default=9, help="training passes (default 9)")
    s.add_argument("--configs", default="learned:3",
                   help="ALPHA:DEPTH[:DIRDEPTH[:C]],... (ALPHA 'learned' or fixed; DEPTH "
                   "guide_depth, 0 = all vertices; DIRDEPTH the directional quadtrees' depth, "
                   "default 6; C the spatial split constant, default 4000; default "
                   "%(default)s)")
    s.set_defaults(bench_func=_bench_sdtree, repeats=8)
    u = bsub.add_parser(
        "unbiasedness", help="false-alarm rate of the unbiasedness test: path against path",
        description="Renders Mitsuba's path with --seeds independent seeds (--rounds rounds of "
                    "--spp-round spp each) and runs each configuration of the unbiasedness "
                    "test against the scene's cached reference (as eval-scene makes it); "
                    "an unbiased method is rejected at the test's level.")
    _eval_scene_options(u, "runs/bench-unbiasedness", spp=False)
    u.add_argument("--method", default="pt", help="pt (default) or an oracle, e.g. oracle-d3")
    u.add_argument("--seeds", type=int, default=40, help="independent pt runs (default 40)")
    u.add_argument("--rounds", type=int, default=8, help="rounds per run (default 8)")
    u.add_argument("--spp-round", type=int, default=64, help="spp per round (default 64)")
    u.add_argument("--tests", default="8:rgb,16:lum,16:lum:floor",
                   help="test configurations BLOCK:rgb|lum[:floor],... (default %(default)s)")
    u.set_defaults(bench_func=_bench_unbiasedness)
    f = bsub.add_parser(
        "fireflies", help="where a guided method's excess error comes from (pixels, samples)",
        description="Renders a guided method (an oracle or 'samples') and Mitsuba's path at "
                    "equal spp; writes the per-pixel excess rMSE and alpha images and the "
                    "first-vertex densities of the samples that carry the error, with those of "
                    "the same estimator at alpha 0 (diagnosis.json under --out).")
    _eval_scene_options(f, None)
    f.add_argument("--method", default="oracle-d3", help="guided method (default %(default)s)")
    f.set_defaults(bench_func=_bench_fireflies, repeats=4)
    gd = bsub.add_parser(
        "guides", help="oracle guide configurations against path at equal spp, with their cost",
        description="Renders each oracle configuration (e.g. oracle-d2-pixel-nogate, "
                    "oracle-d2-L-tile-nogate) and Mitsuba's path at equal spp, in turn, "
                    "--repeats times; prints each one's rMSE and cost per sample over path's.")
    _eval_scene_options(gd, "runs/bench-guides")
    gd.add_argument("--methods", required=True, help="comma-separated oracle names")
    gd.add_argument("--oracle-spl", type=int, default=2,
                    help="pilot samples per depth-3 leaf (default 2, as eval-scene)")
    gd.set_defaults(bench_func=_bench_guides, repeats=4)
    tr = bsub.add_parser(
        "train-r", help="R-network training throughput (pixels per second) per network kind",
        description="Adam steps of every network of the manifest's train_r.networks at its "
                    "sizes, against the same network's inference in the same run; medians "
                    "over --repeats groups of --steps steps.")
    tr.add_argument("--manifest", default="manifests/cpu.yaml",
                    help="manifest whose sizes to time (default %(default)s)")
    tr.add_argument("--steps", type=int, default=10, help="steps per timed group (default 10)")
    tr.add_argument("--repeats", type=int, default=5, help="timed groups (default 5)")
    tr.add_argument("--threads", type=int, default=None, help="torch threads (default torch's)")
    tr.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    tr.add_argument("--json", action="store_true", help="print the result as JSON")
    tr.set_defaults(bench_func=_bench_train_r)
    rc = bsub.add_parser(
        "reconstruct", help="Fig. 6-7: a trained R-network on a scene it has never seen",
        description="Traces GT fields (two, of independent seeds) and sparse buffers for a few "
                    "crops of --scene under the checkpoint's dataset settings, reconstructs "
                    "them with the checkpoint and prints per (spb, depth) the noise-corrected "
                    "block error of the network, the raw means, the all-black field and the "
                    "second GT, the energy kept, the image error per samples a pixel, and "
                    "'ratio', 'black_ratio' and 'image_ratio'.")
    rc.add_argument("--checkpoint", required=True, help="a train_r task folder or a shipped "
                    "checkpoint folder (pipeline/models/cpu)")
    rc.add_argument("--scene", required=True, help="Mitsuba 3 XML, legacy 0.6 XML or USD")
    rc.add_argument("--width", type=int, default=128, help="film width (default 128)")
    rc.add_argument("--crops", type=int, default=3, help="crops traced (default 3)")
    rc.add_argument("--out", default="runs/bench-reconstruct", help="work folder (default "
                    "%(default)s)")
    rc.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    rc.add_argument("--prior-samples", type=_prior, default="stored",
                    metavar="N|none|blend|stored",
                    help="refine the network's values: shrink toward the samples with a prior "
                    "worth N samples, none, the stored blend head, or as the checkpoint "
                    "stores (default)")
    rc.add_argument("--gt-samples-per-cell", type=int, default=None, metavar="N",
                    help="GT samples per 256^2 cell (default: the training run's); a denser GT "
                    "puts less of its own noise into both scores")
    rc.add_argument("--untrained", action="store_true",
                    help="score the checkpoint's network freshly initialized (seeded by its "
                    "run's manifest seed) instead of its weights: the start its training "
                    "began from, for the conserving output the geometry filter alone")
    rc.add_argument("--json", action="store_true", help="print the result as JSON")
    rc.set_defaults(bench_func=_bench_reconstruct)
    ad = bsub.add_parser(
        "adaptive", help="Fig. 10: Algorithm 2 against uniform and greedy partitions",
        description="Traces GT fields of a few crops of --scene under the checkpoint's dataset "
                    "settings, runs Algorithm 2 with the checkpoint's Q-network and compares "
                    "its partition with uniform depth-1..D and greedy partitions at the same "
                    "samples, all reconstructed by the R-network it was trained on: field "
                    "error and guiding second moment, 'ratio' adaptive over the best other, "
                    "and the time of Algorithm 2 per megapixel (tracing, Q, R).")
    ad.add_argument("--checkpoint", required=True, help="a train_q task folder")
    ad.add_argument("--scene", required=True, help="Mitsuba 3 XML, legacy 0.6 XML or USD")
    ad.add_argument("--width", type=int, default=64, help="film width (default 64)")
    ad.add_argument("--crops", type=int, default=3, help="crops traced (default 3)")
    ad.add_argument("--out", default="runs/bench-adaptive", help="work folder (default "
                    "%(default)s)")
    ad.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ad.add_argument("--weights", default="final", choices=("final", "pretrained"),
                    help="the Q-network after Algorithm 1 (default) or after the pre-training")
    ad.add_argument("--json", action="store_true", help="print the result as JSON")
    ad.set_defaults(bench_func=_bench_adaptive)
    lc = bsub.add_parser(
        "learned-cost", help="the learned field's cost per film width against Mitsuba's path",
        description="Builds the learned field (features, Algorithm 2, the R-network) of --scene "
                    "at each of --widths with a checkpoint and renders Mitsuba's path at the "
                    "same rays a pixel on the same film in the same run: seconds per part, "
                    "per megapixel, peak memory per pixel, and 'ratio' (the field over path "
                    "at the largest width).")
    lc.add_argument("--scene", required=True, help="Mitsuba 3 XML, legacy 0.6 XML or USD")
    lc.add_argument("--widths", default="64,128,256,512", help="film widths, comma-separated "
                    "(default %(default)s)")
    lc.add_argument("--checkpoint", default=None, help="a checkpoint folder (default: the "
                    "shipped pipeline/models/cpu)")
    lc.add_argument("--max-depth", type=int, default=8, help="path depth (default 8)")
    lc.add_argument("--actions-per-step", type=int, default=None, help="Algorithm 2's actions "
                    "per tile per step (default: the checkpoint's)")
    lc.add_argument("--block-stop", type=float, default=None, help="Algorithm 2's per-block "
                    "stop share (default: the checkpoint's)")
    lc.add_argument("--uniform-spb", type=int, default=None, help="time ours-r-only's field: "
                    "uniform depth-1 blocks of this many samples, no Q-network")
    lc.add_argument("--tile-batch", type=int, default=None, help="tiles in flight at once "
                    "(default 4)")
    lc.add_argument("--repeats", type=int, default=3, help="timed path renders (default 3; 0: "
                    "no path render, a memory check)")
    lc.add_argument("--seed", type=int, default=0)
    lc.add_argument("--variant", default="llvm_ad_rgb", choices=("llvm_ad_rgb", "cuda_ad_rgb"))
    lc.add_argument("--json", action="store_true", help="print the result as JSON")
    lc.set_defaults(bench_func=_bench_learned_cost)
    f10 = bsub.add_parser(
        "fig10", help="train_q's Fig. 10 on a finished run's test split, rerun with this code",
        description="Reruns Algorithm 2 against the uniform and greedy partitions on the test "
                    "crops of a finished run (its Q-network, R-network, crops and seeds) and "
                    "prints the scores beside the ones the run stored.")
    f10.add_argument("--run", required=True, help="a pipeline run folder (runs/<name>)")
    f10.add_argument("--actions-per-step", type=int, default=1, help="actions per tile per "
                     "step (default 1, the paper's rule)")
    f10.add_argument("--block-stop", type=float, default=0.0, help="per-block stop share of "
                     "the pixel's irradiance (default 0: none; paper 2e-4)")
    f10.add_argument("--salt", default="", help="draw the samples with other seeds (the "
                     "noise of the comparison)")
    f10.add_argument("--json", action="store_true", help="print the result as JSON")
    f10.set_defaults(bench_func=_bench_fig10)
    vw = bsub.add_parser(
        "viewer", help="how fast a report's HTML viewer opens and flips, in headless Chromium",
        description="Times a scene's report.html from file:// in headless Chromium: the first "
                    "image shown, every flip to the next image, the error view; with --index, "
                    "an eval stage's index page's load.")
    vw.add_argument("--page", required=True, help="a scene's report.html")
    vw.add_argument("--index", default=None, help="an eval stage's report.html")
    vw.add_argument("--json", action="store_true", help="print the result as JSON")
    vw.set_defaults(bench_func=_bench_viewer)
    ex = bsub.add_parser(
        "executor", help="the Ray executor's overhead over the local one (groundtruth stage)",
        description="Runs a manifest's groundtruth stage with the local executor and with Ray, "
                    "alternating, same workers and threads; prints the ratio of the median wall "
                    "times and whether the outputs are byte-identical.")
    ex.add_argument("--manifest", default="manifests/smoke.yaml", help="the manifest")
    ex.add_argument("--workers", type=int, default=2, help="tasks at once (both executors)")
    ex.add_argument("--threads", type=int, default=None,
                    help="threads per task (default: cores / workers)")
    ex.add_argument("--repeats", type=int, default=3, help="runs of each executor")
    ex.add_argument("--address", default=None, help="a Ray cluster (default: a local instance)")
    ex.add_argument("--json", action="store_true", help="print the result as JSON")
    ex.set_defaults(bench_func=_bench_executor)
    gc = bsub.add_parser(
        "gpu-compare", help="where a CPU and a GPU run of one manifest must agree",
        description="Compares two run folders of the same manifest (llvm_ad_rgb on the CPU, "
                    "cuda_ad_rgb with --device cuda) stage by stage: renders within 2 %%, "
                    "training losses within 25 %%. tools/gpu_check.sh runs both and this. Exit "
                    "1 where a render disagrees.")
    gc.add_argument("--cpu", type=Path, required=True, help="the CPU run folder")
    gc.add_argument("--gpu", type=Path, required=True, help="the GPU run folder")
    gc.add_argument("--seconds", type=Path, default=None,
                    help="JSON {stage: {cpu: s, gpu: s}} of the stages' times, for the table")
    gc.add_argument("--json", action="store_true", help="print the rows as JSON")
    gc.set_defaults(bench_func=_bench_gpu_compare)
