"""One scene's evaluation: reference, every method at every budget, the report (DESIGN.md 8).

``evaluate_scene`` is what ``python -m pipeline eval-scene`` and each task of the ``eval`` stage
run. The scene (Mitsuba 3 XML, legacy 0.6 XML, USD, or ``cornell-box``) is imported into
``OUT/scene/`` with its film set to the evaluation resolution and a box reconstruction filter
(each sample lands in its own pixel: the per-pixel guides and the per-pixel statistics of the
tests mean what they say). The budgets run in turn and, inside each budget, the methods in turn,
so the machine's load drifts over all methods alike. Every method's first image at the largest
budget goes into the report; its unbiasedness test pools the rounds of all its repeats there;
each budget's repeats give the comparison with pt (``comparison``). The biased applications'
methods (the fast preview and the irradiance image, ``applications``) are measured against
their own reference (the path tracer's for the preview, the irradiance estimator's, rendered
and cached here, for irradiance) and compared with their own Monte Carlo baseline; only the
unbiased ones are tested for bias. A method that cannot run here (``MethodUnavailable``) is
listed with the reason and the others go on.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.eval.applications import MethodUnavailable
from pipeline.eval.context import EvalContext
from pipeline.eval.methods import Oracle
from pipeline.eval.registry import make_method
from pipeline.eval.scene_costs import load_costs, save_costs
from pipeline.manifest.method_names import (
    APPLICATION_BASELINES,
    LEARNED_KINDS,
    parse_method_name,
)
from pipeline.manifest.schema import EvalConfig, RenderConfig
from pipeline.runner.progress import bar
from pipeline.seeds import uint32_seed

TEST_VARIANTS = "8:rgb,16:lum,16:lum:floor,8:rgb:floor"
"""The unbiasedness test configurations (``metrics.parse_unbiasedness_configs``) each report
also gives, on the same rounds."""


@dataclass(frozen=True)
class SceneRun:
    """Where one scene's evaluation draws its numbers from, beyond its settings (the manifest's
    ``eval`` section, ``EvalConfig``): the seed, the render section, and whether it shows
    progress bars."""

    seed: int = 0
    render: RenderConfig = RenderConfig()
    """The variant, and the path depth where ``EvalConfig.max_depth`` is None."""
    progress: bool = True
    device: str = "cpu"
    """The torch device of the learned methods' networks ("cpu" or "cuda")."""


def prepare_scene(spec: str, work: Path, o: EvalConfig) -> tuple[Path | None, list[Path]]:
    """Import ``spec`` into ``work`` at the evaluation resolution -> (scene.xml, asset files).

    Built-in ``cornell-box``: (None, []). An imported scene goes through ``import-scene``'s checks
    (``scenes.checks``) first, so bad input is one InputError naming the file and the field."""
    from pipeline.render.scenes import BUILTIN
    from pipeline.scenes.checks import check_scene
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
    check_scene(desc, str(path))  # the checks of import-scene, before anything is rendered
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


def scene_and_reference(spec: str, out: Path, o: EvalConfig, run: SceneRun, cache: Path | None
                        ) -> tuple[Any, Any, Any, Any]:
    """Import ``spec`` into ``out/scene`` and load it; render or load its cached reference.

    Returns (mi, scene, reference ``metrics.Rounds``, ``report.ReferenceResult``)."""
    from pipeline.eval.reference import reference_key, scene_digest
    from pipeline.render.scenes import load_scene
    from pipeline.render.variant import init_mitsuba

    variant, depth = run.render.variant, o.depth(run.render)
    mi = init_mitsuba(variant, source="--variant")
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
    if o.nee == "off":
        delta = [e for e in scene.emitters() if mi.has_flag(e.flags(), mi.EmitterFlags.Delta)]
        if delta:
            raise InputError(f"{spec}: eval.nee off: the scene has {len(delta)} delta emitter(s) "
                             "(point, spot, directional sun) that only NEE can reach; without "
                             "NEE their light is missing from every method")
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    digest = scene_digest(*key_src)  # hashes the scene's files once, for both keys
    builtin = "-" + spec if xml is None else ""
    key = reference_key(digest, (w, h), o.reference_spp, depth, variant, run.seed) + builtin
    ref, ref_result = cached_reference(mi, scene, o, run, cache, key, "reference")
    # The scene, film, depth, variant and NEE: what the gates' measured costs belong to.
    ref_result.extra["scene_key"] = (reference_key(digest, (w, h), 0, depth, variant, 0)
                                     + builtin + f"-nee-{o.nee}")
    return mi, scene, ref, ref_result


def cached_reference(mi: Any, scene: Any, o: EvalConfig, run: SceneRun, cache: Path | None,
                     key: str, name: str, integrator: Any = None) -> tuple[Any, Any]:
    """A reference at ``reference_spp`` in 16 rounds, rendered by ``integrator`` (None:
    ``path``) or loaded from ``cache`` under ``key``; ``name`` seeds it and labels its progress
    bar. Returns (``metrics.Rounds``, ``report.ReferenceResult``)."""
    from pipeline.eval import metrics, report
    from pipeline.eval.reference import reference_rounds

    t0 = time.perf_counter()
    with bar(run.progress, total=16, desc=name.replace("-", " "), unit="round") as shown:
        rounds, per, cached = reference_rounds(
            mi, scene, o.reference_spp, o.depth(run.render), uint32_seed(run.seed, name), cache,
            key, on_round=lambda k: shown.update(1), integrator=integrator)
        shown.update(16 - shown.n)
    ref = metrics.Rounds(rounds)
    return ref, report.ReferenceResult(
        spp=int(rounds.shape[0] * per), rmse_estimate=metrics.rmse_estimate(ref),
        extra={"rounds": int(rounds.shape[0]), "cached": cached, "cache_key": key,
               "time_s": time.perf_counter() - t0 if not cached else None})


def irradiance_reference(mi: Any, scene: Any, o: EvalConfig, run: SceneRun, cache: Path | None,
                         key: str) -> tuple[Any, Any]:
    """The irradiance reference (``render.gather`` with every direction traced), cached beside
    the path reference of ``key``."""
    from pipeline.render.gather import gather_integrator

    return cached_reference(mi, scene, o, run, cache, key + "-irradiance",
                            "irradiance-reference",
                            gather_integrator(o.depth(run.render), "irradiance"))


def evaluate_scene(spec: str, out: Path, o: EvalConfig, run: SceneRun, cache: Path | None
                   ) -> dict[str, Any]:
    """Evaluate every method of the settings ``o`` on scene ``spec``; write the report under
    ``out``. The settings were validated by the schema (a manifest, or ``eval-scene``'s flags)."""
    from pipeline.eval import comparison, metrics, report

    out = Path(out)
    learned = [m for m in o.methods if parse_method_name(m).kind in LEARNED_KINDS]
    checkpoint = None
    if learned:  # a bad checkpoint is an input error before anything is rendered
        from pipeline.adaptive.checkpoint import load_checkpoint

        checkpoint = load_checkpoint(o.checkpoint, run.device)
    mi, scene, ref, ref_result = scene_and_reference(spec, out, o, run, cache)
    ref_mean = ref.mean
    apps = {parse_method_name(m).application for m in o.methods}
    # Each application's reference: the path tracer's image for renders and previews, the
    # irradiance estimator's for irradiance.
    refs = {"render": (ref, ref_result), "preview": (ref, ref_result)}
    if "irradiance" in apps:
        refs["irradiance"] = irradiance_reference(mi, scene, o, run, cache,
                                                  ref_result.extra["cache_key"])
    ref_means = {app: r.mean for app, (r, _) in refs.items()}
    w, h = (int(x) for x in scene.sensors()[0].film().size())
    seed, depth, progress = run.seed, o.depth(run.render), run.progress

    pixel = _choose_pixel(mi, scene, seed)
    ec = EvalContext(mi, scene, depth, seed, pixel, o)
    scene_key = ref_result.extra.pop("scene_key")
    ec.shared.update(load_costs(cache, scene_key))  # an earlier evaluation's gate measurements
    if checkpoint is not None:
        ec.shared["checkpoint"] = checkpoint
    ec.pt_variance, ec.ref_luminance = metrics.luminance_variance(
        ref.stacked(), ref_result.spp / ref.count)
    for app, mean in ref_means.items():
        ec.shared[f"reference:{app}"] = mean
    methods = [make_method(m) for m in o.methods]
    # ``oracle`` guides on the partition ``ours`` chose in the same repeat: it runs after it.
    methods.sort(key=lambda m: m.runs_after_ours)
    app_of = {m.name: m.application for m in methods}
    unavailable: dict[str, str] = {}
    results, finals, tests, squares = [], {}, {}, {}
    earlier: dict[str, dict[int, np.ndarray]] = {}  # name -> budget index -> repeat 0's image
    spp_cal = None
    if o.budget_spp:  # budgets in path-tracer samples: timed now, on this film, warm
        from pipeline.eval.budget import spp_budgets

        spp_cal = spp_budgets(mi, scene, ec.path_integrator(), o.budget_spp,
                              uint32_seed(seed, "budget-spp"))
        budgets = spp_cal.seconds
    else:
        budgets = sorted(float(b) for b in o.budgets)
    # What a method's seed names its budget by: the N of an spp budget (its seconds are a
    # measurement), else the seconds.
    labels = spp_cal.spp if spp_cal else budgets
    oracles = [m for m in methods if isinstance(m, Oracle)]
    with bar(progress and bool(oracles), total=len(oracles),
             desc="oracle GT (not timed)") as shown:
        for m in oracles:
            m.guide(ec)
            shown.update(1)
    test_rounds: dict[str, list[np.ndarray]] = {m.name: [] for m in methods}
    test_spp = {m.name: 0 for m in methods}
    for bi, budget in enumerate(budgets):
        runs: dict[str, list[report.MethodResult]] = {m.name: [] for m in methods}
        last = bi == len(budgets) - 1
        # Repeats outside, methods inside: the machine's drift falls on every method alike.
        for r in range(o.repeats):
            for m in methods:
                if m.name in unavailable:
                    continue
                at = f"{labels[bi]} spp" if spp_cal else f"{budget:g}s"
                desc = f"{m.name} @ {at}" + (f" #{r + 1}" if o.repeats > 1 else "")
                m_seed = uint32_seed(seed, "method", m.name, labels[bi], *((r,) if r else ()))
                with bar(progress, desc=desc, unit="round") as shown:
                    try:
                        done = m.run(ec, budget, m_seed,
                                     on_round=lambda k, spp: shown.update(1))
                    except MethodUnavailable as e:
                        unavailable[m.name] = str(e)
                        print(f"{spec}: {m.name}: {e}; the other methods go on", file=sys.stderr)
                        continue
                img = done.image
                app_ref = ref_means[app_of[m.name]]
                err = metrics.rmse(img, app_ref)
                runs[m.name].append(report.MethodResult(
                    m.name, budget, done.time_s, done.spp, err,
                    metrics.rmse_trimmed(img, app_ref),
                    # The reference's own noise adds about its rmse_estimate to every method's
                    # rMSE (E (x - ref)^2 = var x + var ref): without it, ratios are not
                    # squeezed to 1.
                    extra={"rmse_excess": max(err - refs[app_of[m.name]][1].rmse_estimate,
                                              0.0),
                           "rounds": len(done.rounds), "spp_round": done.spp_round,
                           "preprocess_s": done.preprocess_s, "repeat": r, **done.extra}))
                if r == 0 and not last:
                    earlier.setdefault(m.name, {})[bi] = img
                if last:
                    # Every repeat's rounds are independent draws of the same unbiased
                    # estimator: the test pools them (more samples see more of a heavy tail).
                    # The biased applications (a field's gather, a denoiser) are not tested.
                    if m.unbiased:
                        test_rounds[m.name] += done.rounds
                        test_spp[m.name] += done.spp_round * len(done.rounds)
                    if r == 0:
                        finals[m.name] = img
                        sq = m.guide_square(ec)
                        if sq is not None:
                            squares[m.name] = sq
        for m in methods:
            if not runs[m.name]:
                continue
            base_name = APPLICATION_BASELINES[app_of[m.name]]
            base = runs.get(base_name, [])
            errs = [x.rmse for x in runs[m.name]]
            res = _median_run(runs[m.name])
            res.extra["comparison"] = (
                comparison.compare_to_baseline(
                    errs, [x.rmse for x in base], seed=uint32_seed(seed, "boot"),
                    trimmed=([x.rmse_trimmed for x in runs[m.name]],
                             [x.rmse_trimmed for x in base]))
                if base and m.name != base_name else comparison.summarize(errs))
            results.append(res)
    save_costs(cache, scene_key, ec.shared)
    variants: dict[str, dict[str, Any]] = {}
    for name, rounds in test_rounds.items():
        if len(rounds) >= 2:
            r = metrics.Rounds(np.stack(rounds))
            app_rounds, app_result = refs[app_of[name]]
            spp = (test_spp[name], app_result.spp)
            tests[name] = metrics.unbiasedness_test(
                r, app_rounds, o.test_block, o.test_alpha, luminance=o.test_luminance,
                spp=spp if o.test_floor else None)
            # The same rounds under the other configurations of the test, for comparison.
            variants[name] = {
                metrics.unbiasedness_config_name((b, lum, fl)):
                metrics.unbiasedness_test(r, app_rounds, b, o.test_alpha, luminance=lum,
                                          spp=spp if fl else None)
                for b, lum, fl in metrics.parse_unbiasedness_configs(TEST_VARIANTS)}
    adequacy = reference_adequacy(ref_result.rmse_estimate,
                                  [x for x in results if app_of[x.name] != "irradiance"],
                                  budgets[-1])
    if not adequacy["adequate"]:
        print(f"{spec}: {adequacy['message']}", file=sys.stderr)
    applications = {}
    for app in sorted({app_of[x.name] for x in results}):
        app_ref = refs[app][1]
        applications[app] = {
            "baseline": APPLICATION_BASELINES[app],
            "methods": [m.name for m in methods if app_of[m.name] == app and runs[m.name]],
            "reference": app_ref.to_json(),
            "reference_image": "reference" if app != "irradiance" else "reference-irradiance",
            "reference_adequacy": reference_adequacy(
                app_ref.rmse_estimate, [x for x in results if app_of[x.name] == app],
                budgets[-1])}
    rep = report.build_report(
        spec, ref_result, results, tests, resolution=(w, h), max_depth=depth, pixel=pixel,
        extra={"options": {"reference_spp": o.reference_spp, "seed": seed,
                           "repeats": o.repeats,
                           "variant": run.render.variant, "oracle_spl": o.oracle_spl,
                           "samples_depth": o.samples_depth, "samples_spl": o.samples_spl,
                           "guide": {"target": o.guide_target, "frame": o.guide_frame,
                                     "alpha_max": o.alpha_max, "alpha_z": o.alpha_z,
                                     "gate": o.gate},
                           "test": {"block": o.test_block, "luminance": o.test_luminance,
                                    "floor": o.test_floor, "alpha": o.test_alpha}},
               "oracle_gt_s": ec.oracle_s, "unbiasedness_variants": variants,
               "nee": o.nee, "reference_adequacy": adequacy,
               "budget_spp": spp_cal.to_json() if spp_cal else None,
               "applications": applications, "unavailable": unavailable})
    extra_refs = {"reference-irradiance": ref_means["irradiance"]} if "irradiance" in refs else {}
    written = report.write_report(out, rep, finals, ref_mean, squares, pixel,
                                  references=extra_refs, budget_images=earlier,
                                  image_reference={n: applications[a]["reference_image"]
                                                   for n, a in app_of.items()
                                                   if a in applications})
    if ec.shared.get("ours:ran"):
        from pipeline.eval.report.partition import write_partition

        write_partition(out / "ours_partition.png", ec.shared["ours:field"], pixel, ec.size,
                        squares)
    return written


REFERENCE_SHARE = 0.1
"""The reference's own rMSE may be at most this share of the smallest method error at the
largest budget; above it, every method measures the reference's noise."""


def reference_adequacy(ref_rmse: float, results: list[Any], budget: float) -> dict[str, Any]:
    """Whether the reference is sized to the budgets: its rMSE estimate against
    ``REFERENCE_SHARE`` of the smallest median rMSE at ``budget``, and the spp it would need
    (the rMSE falls as 1 / sqrt(spp))."""
    errs = [r.rmse for r in results if r.budget_s == budget and r.rmse > 0]
    smallest = min(errs) if errs else 0.0
    limit = REFERENCE_SHARE * smallest
    ok = smallest == 0.0 or ref_rmse <= limit
    factor = (ref_rmse / limit) ** 2 if limit > 0 else 1.0
    out = {"adequate": bool(ok), "reference_rmse": ref_rmse, "smallest_method_rmse": smallest,
           "share": REFERENCE_SHARE, "spp_factor_needed": factor}
    if not ok:
        out["message"] = (f"the reference is too noisy for these budgets: its rMSE "
                          f"{ref_rmse:.3g} is above {REFERENCE_SHARE:g} x the smallest method "
                          f"rMSE {smallest:.3g}; --reference-spp needs about {factor:.0f}x more "
                          "(the rmse_excess column subtracts its noise)")
    return out


GATE_KEYS = ("gate", "gate_reason", "learned_field", "gate_waste_s")
"""What each repeat's entry keeps of its run's gate: the report says per repeat what rendered."""


def _median_run(runs: list[Any]) -> Any:
    """The ``report.MethodResult`` with the median rMSE (the lower middle one of an even count);
    with several runs, every run's (repeat, rMSE, trimmed rMSE, spp, time) is listed in its
    ``repeats``."""
    if len(runs) == 1:
        return runs[0]
    order = sorted(range(len(runs)), key=lambda i: (runs[i].rmse, i))
    mid = runs[order[(len(runs) - 1) // 2]]
    mid.extra["repeats"] = [{"repeat": r.extra["repeat"], "rmse": r.rmse,
                             "rmse_trimmed": r.rmse_trimmed, "spp": r.spp, "time_s": r.time_s,
                             "preprocess_s": r.extra.get("preprocess_s"),
                             **{k: r.extra[k] for k in GATE_KEYS if k in r.extra}}
                            for r in runs]
    return mid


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
