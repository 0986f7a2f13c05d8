"""One scene's evaluation: reference, every method at every budget, the report (DESIGN.md 8).

``evaluate_scene`` is what ``python -m pipeline eval-scene`` and each task of the ``eval`` stage
run. The scene (Mitsuba 3 XML, legacy 0.6 XML, USD, or ``cornell-box``) is imported into
``OUT/scene/`` with its film set to the evaluation resolution and a box reconstruction filter
(each sample lands in its own pixel: the per-pixel guides and the per-pixel statistics of the
tests mean what they say). The budgets run in turn and, inside each budget, the methods in turn,
so the machine's load drifts over all methods alike. Every method's first image at the largest
budget goes into the report; its unbiasedness test pools the rounds of all its repeats there;
each budget's repeats give the comparison with pt (``comparison``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pipeline.errors import InputError
from pipeline.eval.methods import METHODS, EvalContext, GuideConfig, Oracle, make_method
from pipeline.eval.pilot import FRAMES, TARGETS
from pipeline.seeds import uint32_seed

TEST_VARIANTS = "8:rgb,16:lum,16:lum:floor,8:rgb:floor"
"""The unbiasedness test configurations (``metrics.parse_unbiasedness_configs``) each report
also gives, on the same rounds."""


@dataclass
class SceneOptions:
    """Options of one scene's evaluation (defaults sized for a 2-core machine)."""

    width: int = 96
    """Image width; the height keeps the scene film's aspect ratio unless ``height`` is set."""
    height: int | None = None
    max_depth: int = 8
    """Mitsuba's convention (1: emitters seen directly only)."""
    reference_spp: int = 4096
    budgets: tuple[float, ...] = (10.0, 30.0, 60.0)
    methods: tuple[str, ...] = METHODS
    seed: int = 0
    variant: str = "llvm_ad_rgb"
    oracle_spl: int = 2
    samples_depth: int = 2
    samples_spl: int = 2
    guide_target: str = GuideConfig.target
    """What the oracles and ``samples`` guide toward: "T" or "L" (``methods.GuideConfig``)."""
    guide_frame: str = GuideConfig.frame
    """Their guide's frame: "pixel", "vertex" or "tile"."""
    alpha_max: float = GuideConfig.alpha_max
    alpha_z: float = GuideConfig.alpha_z
    """Shrinkage of the selection probability toward 0 (0: the plain argmin)."""
    gate: bool = GuideConfig.gate
    """Render with ``path`` where the guide promises no gain at its measured cost."""
    allow_missing_textures: bool = False
    repeats: int = 5
    """Independent runs of every method at every budget (seeds differ; the reference is one):
    the report's entry is the run with the median rMSE, the others are listed with it, and its
    ``comparison`` gives the mean and median rMSE and the ratio of means to pt with a paired
    bootstrap interval (``comparison``). One run cannot say whether a guide helps."""
    test_block: int = 8
    """Side in pixels of the blocks the unbiasedness test compares."""
    test_alpha: float = 0.01
    """The unbiasedness test's family-wise false-alarm rate."""
    test_luminance: bool = False
    """Test the luminance of each block (one test a block) rather than each channel."""
    test_floor: bool = True
    """Floor the method's standard error at the reference's variance per sample at the method's
    spp (``metrics.unbiasedness_test``'s ``spp``): heavy tails its own rounds missed."""
    progress: bool = True


def check_options(o: SceneOptions) -> None:
    """One-line errors naming the option (exit code 2 at the command line)."""
    if o.width < 4 or (o.height is not None and o.height < 4):
        raise InputError(f"--width/--height: at least 4 pixels, got {o.width} x {o.height}")
    if o.max_depth < 2 and o.max_depth != -1:
        raise InputError(f"--max-depth = {o.max_depth}: the guide needs a bounce (>= 2)")
    if o.guide_target not in TARGETS or o.guide_frame not in FRAMES:
        raise InputError(f"--guide-target/--guide-frame = {o.guide_target}/{o.guide_frame}: "
                         f"expected one of {TARGETS} / {FRAMES}")
    if not (0.0 <= o.alpha_max < 1.0) or not (o.alpha_z >= 0.0):
        raise InputError(f"--alpha-max = {o.alpha_max} (in [0, 1)), --alpha-z = {o.alpha_z} "
                         "(>= 0)")
    if o.test_block < 1:
        raise InputError(f"--test-block = {o.test_block}: at least 1 pixel")
    if o.repeats < 1:
        raise InputError(f"--repeats = {o.repeats}: at least 1")
    if o.reference_spp < 16:
        raise InputError(f"--reference-spp = {o.reference_spp}: at least 16 (16 rounds)")
    if not o.budgets or any(not (b > 0 and math.isfinite(b)) for b in o.budgets):
        raise InputError(f"--budgets = {list(o.budgets)}: positive seconds expected")
    for m in o.methods:
        try:
            make_method(m)
        except ValueError:
            raise InputError(f"--methods: unknown method {m!r} (known: {', '.join(METHODS)})"
                             ) from None
    if len(set(o.methods)) != len(o.methods):
        raise InputError(f"--methods: listed twice in {list(o.methods)}")


def prepare_scene(spec: str, work: Path, o: SceneOptions) -> tuple[Path | None, list[Path]]:
    """Import ``spec`` into ``work`` at the evaluation resolution -> (scene.xml, asset files).

    Built-in ``cornell-box``: (None, [])."""
    from pipeline.render.scenes import BUILTIN
    from pipeline.scenes.importer import gather_assets, load_scene_desc
    from pipeline.scenes.mitsuba_xml import write_xml
    from pipeline.scenes.model import Plugin

    if spec in BUILTIN:
        return None, []
    path = Path(spec)
    if not path.is_file():
        raise InputError(f"{spec}: no such scene file (or built-in: {', '.join(BUILTIN)})")
    work.mkdir(parents=True, exist_ok=True)
    desc, _, _ = load_scene_desc(path, work, o.allow_missing_textures)
    size = desc.film_size() or (768, 576)
    height = o.height or max(4, round(o.width * size[1] / size[0]))
    desc.set_film_size(o.width, height)
    film = desc.sensor().nested("film") if desc.sensor() is not None else None
    if film is None:
        raise InputError(f"{spec}: the scene has no sensor (camera)")
    for key, v in list(film.props.items()):
        if isinstance(v, Plugin) and v.tag == "rfilter":
            del film.props[key]
    film.children = [c for c in film.children if not (isinstance(c, Plugin)
                                                      and c.tag == "rfilter")]
    film.props["rfilter"] = Plugin("rfilter", "box")
    desc = gather_assets(desc, work)
    xml = work / "scene.xml"
    write_xml(desc, xml)
    return xml, desc.assets()


def _choose_pixel(mi: Any, scene: Any, seed: int) -> tuple[int, int]:
    """The valid pixel nearest the image centre (a first non-specular vertex exists)."""
    from pipeline.render.firsthit import first_hits

    w, h = (int(x) for x in scene.sensors()[0].film().size())
    ys, xs = np.mgrid[0:h, 0:w]
    hits = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), seed)
    d = (xs.ravel() - w / 2) ** 2 + (ys.ravel() - h / 2) ** 2
    d = np.where(hits.valid, d, np.inf)
    k = int(np.argmin(d))
    return k % w, k // w


def scene_and_reference(spec: str, out: Path, o: SceneOptions, cache: Path | None
                        ) -> tuple[Any, Any, Any, Any]:
    """Import ``spec`` into ``out/scene`` and load it; render or load its cached reference.

    Returns (mi, scene, reference ``metrics.Rounds``, ``report.ReferenceResult``)."""
    from pipeline.eval import metrics, report
    from pipeline.eval.reference import reference_key, reference_rounds
    from pipeline.render.scenes import load_scene
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba(o.variant, source="--variant")
    xml, assets = prepare_scene(spec, Path(out) / "scene", o)
    if xml is None:  # the built-in Cornell box, with the same box filter as imported scenes
        d = mi.cornell_box()
        d["sensor"]["film"].update({"width": o.width, "height": o.height or o.width,
                                    "rfilter": {"type": "box"}})
        scene = mi.load_dict(d)
        key_src = (Path(__file__), [])  # built-in: keyed by the name below
    else:
        scene = load_scene(str(xml))
        key_src = (xml, assets)
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    key = reference_key(key_src[0], key_src[1], (w, h), o.reference_spp, o.max_depth,
                        o.variant, o.seed) + ("-" + spec if xml is None else "")
    t0 = time.perf_counter()
    with tqdm(total=16, desc="reference", unit="round", disable=not o.progress) as bar:
        ref_rounds, ref_spp_round, cached = reference_rounds(
            mi, scene, o.reference_spp, o.max_depth, uint32_seed(o.seed, "reference"), cache, key,
            on_round=lambda k: bar.update(1))
        bar.update(16 - bar.n)
    ref = metrics.Rounds(ref_rounds)
    ref_result = report.ReferenceResult(
        spp=int(ref_rounds.shape[0] * ref_spp_round),
        rmse_estimate=metrics.rmse_estimate(ref),
        extra={"rounds": int(ref_rounds.shape[0]), "cached": cached, "cache_key": key,
               "time_s": time.perf_counter() - t0 if not cached else None})
    return mi, scene, ref, ref_result


def evaluate_scene(spec: str, out: Path, o: SceneOptions, cache: Path | None) -> dict[str, Any]:
    """Evaluate every method of ``o`` on scene ``spec``; write the report under ``out``."""
    from pipeline.eval import comparison, metrics, report

    check_options(o)
    out = Path(out)
    mi, scene, ref, ref_result = scene_and_reference(spec, out, o, cache)
    ref_mean = ref.mean
    w, h = (int(x) for x in scene.sensors()[0].film().size())

    pixel = _choose_pixel(mi, scene, o.seed)
    ec = EvalContext(mi, scene, o.max_depth, o.seed, pixel, oracle_spl=o.oracle_spl,
                     samples_depth=o.samples_depth, samples_spl=o.samples_spl,
                     guide=GuideConfig(o.guide_target, o.guide_frame, o.alpha_max, o.alpha_z,
                                       o.gate))
    ec.pt_variance, ec.ref_luminance = metrics.luminance_variance(
        ref.stacked(), ref_result.spp / ref.count)
    methods = [make_method(m) for m in o.methods]
    results, finals, tests, squares = [], {}, {}, {}
    budgets = sorted(float(b) for b in o.budgets)
    oracles = [m for m in methods if isinstance(m, Oracle)]
    with tqdm(total=len(oracles), desc="oracle GT (not timed)",
              disable=not (o.progress and oracles)) as bar:
        for m in oracles:
            m.guide(ec)
            bar.update(1)
    test_rounds: dict[str, list[np.ndarray]] = {m.name: [] for m in methods}
    test_spp = {m.name: 0 for m in methods}
    for bi, budget in enumerate(budgets):
        runs: dict[str, list[report.MethodResult]] = {m.name: [] for m in methods}
        last = bi == len(budgets) - 1
        # Repeats outside, methods inside: the machine's drift falls on every method alike.
        for r in range(o.repeats):
            for m in methods:
                desc = f"{m.name} @ {budget:g}s" + (f" #{r + 1}" if o.repeats > 1 else "")
                seed = uint32_seed(o.seed, "method", m.name, budget, *((r,) if r else ()))
                with tqdm(desc=desc, unit="round", disable=not o.progress) as bar:
                    run = m.run(ec, budget, seed, on_round=lambda k, spp: bar.update(1))
                img = run.image
                err = metrics.rmse(img, ref_mean)
                runs[m.name].append(report.MethodResult(
                    m.name, budget, run.time_s, run.spp, err,
                    metrics.rmse_trimmed(img, ref_mean),
                    # The reference's own noise adds about its rmse_estimate to every method's
                    # rMSE (E (x - ref)^2 = var x + var ref): without it, ratios are not
                    # squeezed to 1.
                    extra={"rmse_excess": max(err - ref_result.rmse_estimate, 0.0),
                           "rounds": len(run.rounds), "spp_round": run.spp_round,
                           "preprocess_s": run.preprocess_s, "repeat": r, **run.extra}))
                if last:
                    # Every repeat's rounds are independent draws of the same unbiased
                    # estimator: the test pools them (more samples see more of a heavy tail).
                    test_rounds[m.name] += run.rounds
                    test_spp[m.name] += run.spp_round * len(run.rounds)
                    if r == 0:
                        finals[m.name] = img
                        sq = m.guide_square(ec)
                        if sq is not None:
                            squares[m.name] = sq
        base = runs.get(report.BASELINE, [])
        for m in methods:
            errs = [x.rmse for x in runs[m.name]]
            res = _median_run(runs[m.name])
            res.extra["comparison"] = (
                comparison.compare_to_baseline(
                    errs, [x.rmse for x in base], seed=uint32_seed(o.seed, "boot"),
                    trimmed=([x.rmse_trimmed for x in runs[m.name]],
                             [x.rmse_trimmed for x in base]))
                if base and m.name != report.BASELINE else comparison.summarize(errs))
            results.append(res)
    variants: dict[str, dict[str, Any]] = {}
    for name, rounds in test_rounds.items():
        if len(rounds) >= 2:
            r = metrics.Rounds(np.stack(rounds))
            spp = (test_spp[name], ref_result.spp)
            tests[name] = metrics.unbiasedness_test(
                r, ref, o.test_block, o.test_alpha, luminance=o.test_luminance,
                spp=spp if o.test_floor else None)
            # The same rounds under the other configurations of the test, for comparison.
            variants[name] = {
                metrics.unbiasedness_config_name((b, lum, fl)):
                metrics.unbiasedness_test(r, ref, b, o.test_alpha, luminance=lum,
                                          spp=spp if fl else None)
                for b, lum, fl in metrics.parse_unbiasedness_configs(TEST_VARIANTS)}
    rep = report.build_report(
        spec, ref_result, results, tests, resolution=(w, h), max_depth=o.max_depth, pixel=pixel,
        extra={"options": {"reference_spp": o.reference_spp, "seed": o.seed,
                           "repeats": o.repeats,
                           "variant": o.variant, "oracle_spl": o.oracle_spl,
                           "samples_depth": o.samples_depth, "samples_spl": o.samples_spl,
                           "guide": {"target": o.guide_target, "frame": o.guide_frame,
                                     "alpha_max": o.alpha_max, "alpha_z": o.alpha_z,
                                     "gate": o.gate},
                           "test": {"block": o.test_block, "luminance": o.test_luminance,
                                    "floor": o.test_floor, "alpha": o.test_alpha}},
               "oracle_gt_s": ec.oracle_s, "unbiasedness_variants": variants})
    return report.write_report(out, rep, finals, ref_mean, squares, pixel)


def _median_run(runs: list[Any]) -> Any:
    """The ``report.MethodResult`` with the median rMSE (the lower middle one of an even count);
    with several runs, every run's (repeat, rMSE, trimmed rMSE, spp, time) is listed in its
    ``repeats``."""
    if len(runs) == 1:
        return runs[0]
    order = sorted(range(len(runs)), key=lambda i: (runs[i].rmse, i))
    mid = runs[order[(len(runs) - 1) // 2]]
    mid.extra["repeats"] = [{"repeat": r.extra["repeat"], "rmse": r.rmse,
                             "rmse_trimmed": r.rmse_trimmed, "spp": r.spp, "time_s": r.time_s}
                            for r in runs]
    return mid


def parse_budgets(text: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"--budgets = {text!r}: expected seconds like 10,30,60") from None
    return vals


def parse_methods(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def summary_line(rep: dict[str, Any], names: Sequence[str] | None = None) -> str:
    """'method: rMSE/pt at the largest budget' for a one-line console summary."""
    methods = rep["methods"]
    pt = methods.get("pt", [])
    parts = []
    for name, entries in methods.items():
        if names is not None and name not in names:
            continue
        last = entries[-1]
        r = float(last["rmse"])
        if pt and name != "pt" and float(pt[-1]["rmse"]) > 0:
            parts.append(f"{name} {r:.3g} ({r / float(pt[-1]['rmse']):.2f}x pt)")
        else:
            parts.append(f"{name} {r:.3g}")
    return "; ".join(parts)
