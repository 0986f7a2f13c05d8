"""report.html: a static viewer of a scene's report, and the index page of an eval stage run.

The page flips between the reference, every method at every budget and each one's relative error
(keys or tabs), with one zoom and pan shared by all images and a tone-mapping exposure like
tev's; the numbers of the shown image sit beside it, the report's figures below. Nothing is
fetched from the network and no server is needed: the page, its script and style are one file,
and each image's pixels are one script beside it (``view/<key>.js``: float16 RGB, base64).

Why scripts and not PNGs for the pixels: a page opened from ``file://`` may show a PNG beside it
but not read its pixels (the canvas is tainted), and an exposure change or an error map needs the
linear values. The tone map (Reinhard on luminance, sRGB: ``pipeline.imaging.tonemap``) and the
relative error (``pipeline.eval.metrics.relative_error_image``) are the Python ones, redone in the
page. ``write_scene_page`` is called by ``write_report``; ``write_index_page`` by the eval stage;
``python -m pipeline report-html DIR`` rewrites the pages of an existing report folder.
"""

from __future__ import annotations

import base64
import html
import json
import os
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.metrics import EPSILON
from pipeline.eval.report.data import BASELINE, REFERENCE, budget_heads, number
from pipeline.eval.report.figures import ERROR_COLORMAP, ERROR_RANGE, EXR_LAYER
from pipeline.imaging import LUMINANCE, NONFINITE_RGB
from pipeline.storage.atomic import atomic_write_text

VIEW_DIR = "view"
"""Folder of the pixel scripts, beside report.html."""
PAGE = "report.html"


def view_key(name: str, budget_index: int | None = None) -> str:
    """The file stem of an image: ``name`` for the largest budget, ``name.b<k>`` for budget k."""
    return name if budget_index is None else f"{name}.b{budget_index}"


def write_view_data(out_dir: str | Path, key: str, image: np.ndarray) -> Path:
    """``view/<key>.js``: the (H, W, 3) linear image as float16 RGB (non-finite kept: the page
    shows them as the PNGs do), base64, handed to the page's ``IRF_DATA``."""
    arr = np.asarray(image, dtype=np.float32)
    h, w = arr.shape[:2]
    with np.errstate(over="ignore"):
        half = np.ascontiguousarray(arr.astype("<f2"))
    b64 = base64.b64encode(half.tobytes()).decode("ascii")
    path = Path(out_dir) / VIEW_DIR / f"{key}.js"
    atomic_write_text(path, f"IRF_DATA({json.dumps(key)},{w},{h},\"{b64}\");\n")
    return path


def _asset(name: str) -> str:
    return resources.files("pipeline.eval.report").joinpath(name).read_text(encoding="utf-8")


def _colormap_lut(name: str, n: int = 256) -> list[list[int]]:
    import matplotlib

    cmap = matplotlib.colormaps[name]
    return (np.round(cmap(np.linspace(0.0, 1.0, n))[:, :3] * 255).astype(int)).tolist()


def _g(v: Any) -> str:
    x = number(v)
    return "-" if v is None or x != x else f"{x:.3g}"


def _entry_numbers(report: Mapping[str, Any], name: str, entry: Mapping[str, Any],
                   baseline: str) -> list[list[str]]:
    """Label/value rows for one method at one budget: the shown image (repeat 0), the median
    run, the comparison over repeats, the gate, the unbiasedness test."""
    rows: list[list[str]] = []
    reps = entry.get("repeats") or []
    shown = next((r for r in reps if int(r.get("repeat", -1)) == 0), None) or entry
    rows.append(["rMSE (this image)", _g(shown["rmse"])])
    rows.append(["spp (this image)", str(shown["spp"])])
    rows.append(["time (this image)", f"{_g(shown['time_s'])} s"])
    if reps:
        rows.append(["rMSE (median run)", _g(entry["rmse"])])
    c = entry.get("comparison") or {}
    if c.get("repeats", 1) > 1:
        rows.append([f"rMSE mean over {c['repeats']}", _g(c.get("rmse_mean"))])
        if "ratio_of_means" in c:
            lo, hi = (number(x) for x in c["interval"])
            level = round(100 * number(c["level"]))
            rows.append([f"ratio of means to {baseline}",
                         f"{number(c['ratio_of_means']):.3f} [{lo:.3f}, {hi:.3f}] {level} %"])
            rows.append(["verdict", str(c.get("verdict", "-"))])
    base = {number(e["budget_s"]): number(e["rmse"])
            for e in (report["methods"].get(baseline) or [])}
    b = base.get(number(entry["budget_s"]))
    if name != baseline and b and b > 0:
        rows.append([f"rMSE / {baseline} (median runs)", f"{number(entry['rmse']) / b:.3f}"])
    gates = [r["gate"] for r in reps if "gate" in r] or ([entry["gate"]] if "gate" in entry
                                                         else [])
    if gates:
        rows.append(["gate chose (each repeat)", ", ".join(gates)])
        if entry.get("gate_reason"):
            rows.append(["gate (median run)", str(entry["gate_reason"])])
    u = (report.get("unbiasedness") or {}).get(name)
    if u:
        rows.append(["unbiasedness", f"{'passed' if u.get('passed') else 'FAILED'} "
                                     f"(min p {_g(u.get('min_p'))}, level {_g(u.get('level'))})"])
    return rows


def scene_entries(report: Mapping[str, Any], folder: Path) -> list[dict[str, Any]]:
    """Every image the page can show, in tab order: the references, then each method at each
    budget (smallest first); only those whose pixel script exists under ``folder``."""
    budgets = [number(b) for b in report["budgets"]]
    heads = budget_heads(report, budgets)
    apps = report.get("applications") or {}
    ref_of, base_of = {}, {}
    for info in apps.values():
        for n in info["methods"]:
            ref_of[n] = info.get("reference_image", REFERENCE)
            base_of[n] = info.get("baseline", BASELINE)
    ref = report["reference"]
    entries = [{"key": REFERENCE, "label": REFERENCE, "kind": "reference",
                "numbers": [["spp", str(ref["spp"])],
                            ["its own rMSE (estimate)", _g(ref.get("rmse_estimate"))]]}]
    for info in apps.values():
        if info.get("reference_image", REFERENCE) != REFERENCE:
            r = info["reference"]
            entries.append({"key": info["reference_image"], "label": info["reference_image"],
                            "kind": "reference",
                            "numbers": [["spp", str(r["spp"])],
                                        ["its own rMSE (estimate)", _g(r.get("rmse_estimate"))]]})
    # The evaluation's method order (the applications' lists; report.json sorts its keys), the
    # baseline first, so that a page rewritten from report.json has the same tabs.
    listed = [n for info in apps.values() for n in info["methods"]]
    order = list(dict.fromkeys(listed + sorted(report["methods"])))
    order = [n for n in sorted(order, key=lambda n: n != BASELINE) if n in report["methods"]]
    for name in order:
        for e in report["methods"][name]:
            k = budgets.index(number(e["budget_s"]))
            key = view_key(name, None if k == len(budgets) - 1 else k)
            entries.append({"key": key, "label": f"{name} @ {heads[k]}", "kind": "method",
                            "method": name, "budget": heads[k],
                            "reference": ref_of.get(name, REFERENCE),
                            "numbers": _entry_numbers(report, name, e,
                                                      base_of.get(name, BASELINE))})
    return [e for e in entries if (folder / VIEW_DIR / f"{e['key']}.js").is_file()]


def _page(title: str, body: str, data: Mapping[str, Any] | None) -> str:
    script = ""
    if data is not None:
        # "</" inside a JSON string would end the script element.
        blob = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
        script = (f"<script>const IRF_PAGE = {blob};</script>\n"
                  f"<script>\n{_asset('viewer.js')}</script>\n")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
            "<link rel=\"icon\" href=\"data:,\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_asset('viewer.css')}</style>\n"
            f"</head><body>\n{body}\n{script}</body></html>\n")


def write_scene_page(out_dir: str | Path, report: Mapping[str, Any]) -> Path:
    """report.html of the report folder ``out_dir`` (the dict ``write_report`` writes; the
    pixel scripts already under ``view/``)."""
    out = Path(out_dir)
    entries = scene_entries(report, out)
    figures = report.get("figures") or {}
    plots = figures.get("error_vs_time") or {"render": "error_vs_time.png"}
    extra = [{"title": f"rMSE against time ({app})", "file": f} for app, f in plots.items()]
    extra += [{"title": f"{app}: images and errors", "file": f}
              for app, f in (figures.get("side_by_side") or {}).items()]
    guides = sorted(p.name for p in (out / "guides").glob("*.png"))
    if guides:
        px = report.get("pixel")
        extra += [{"title": f"guide of {Path(g).stem} at pixel {px}", "file": f"guides/{g}"}
                  for g in guides]
    if (out / "ours_partition.png").is_file():
        extra.append({"title": "ours's partition", "file": "ours_partition.png"})
    extra = [f for f in extra if (out / f["file"]).is_file()]
    facts = []
    if "resolution" in report:
        facts.append(f"{report['resolution'][0]} x {report['resolution'][1]} px")
    if "max_depth" in report:
        facts.append(f"max depth {report['max_depth']}")
    if report.get("nee"):
        facts.append(f"NEE {report['nee']}")
    ref = report["reference"]
    facts.append(f"reference {ref['spp']} spp")
    reps = (report.get("options") or {}).get("repeats")
    if reps:
        facts.append(f"{reps} repeats")
    facts.append("budgets " + ", ".join(budget_heads(report, [number(b)
                                                               for b in report["budgets"]])))
    w, h = (report.get("resolution") or [0, 0])
    data = {"scene": report["scene"], "width": w, "height": h, "entries": entries,
            "view_dir": VIEW_DIR, "luminance": [float(x) for x in LUMINANCE],
            "nonfinite_rgb": list(NONFINITE_RGB),
            "error": {"lo": ERROR_RANGE[0], "hi": ERROR_RANGE[1], "epsilon": EPSILON,
                      "colormap": ERROR_COLORMAP, "lut": _colormap_lut(ERROR_COLORMAP)},
            "figures": extra}
    tabs = "".join(f"<button class=\"tab\" data-key=\"{html.escape(e['key'])}\" "
                   f"title=\"key {i + 1 if i < 9 else ''}\">{html.escape(e['label'])}</button>"
                   for i, e in enumerate(entries))
    figs = "".join(f"<figure><img src=\"{html.escape(f['file'])}\" "
                   f"alt=\"{html.escape(f['title'])}\">"
                   f"<figcaption>{html.escape(f['title'])}</figcaption></figure>" for f in extra)
    body = f"""<header><h1>{html.escape(str(report['scene']))}</h1>
<p class="facts">{html.escape(' · '.join(facts))}</p>
<p class="keys">keys: <kbd>&darr;</kbd>/<kbd>&uarr;</kbd> or <kbd>j</kbd>/<kbd>k</kbd> next and
previous image, <kbd>1</kbd>-<kbd>9</kbd> an image, <kbd>x</kbd> relative error,
<kbd>e</kbd>/<kbd>E</kbd> exposure up and down, <kbd>+</kbd>/<kbd>-</kbd> zoom, drag to pan,
wheel to zoom, <kbd>0</kbd> fit. <a href="report.md">report.md</a></p></header>
<nav id="tabs">{tabs}</nav>
<div id="controls"><label>exposure <input id="exposure" type="range" min="-8" max="8" step="0.25"
value="0"> <output id="exposure-value">0</output> stops</label>
<label><input id="error" type="checkbox"> relative error (log {ERROR_RANGE[0]:g} ..
{ERROR_RANGE[1]:g}, {ERROR_COLORMAP})</label> <span id="zoom-value"></span></div>
<main><div id="viewport"><canvas id="view"></canvas></div>
<aside><h2 id="shown-label"></h2><table id="numbers"></table><p id="pixel-value"></p>
<div id="colorbar-box"><canvas id="colorbar" width="256" height="12"></canvas>
<div class="bar-labels"><span>{ERROR_RANGE[0]:g}</span><span>{ERROR_RANGE[1]:g}</span></div></div>
</aside></main>
<canvas id="pixels" hidden></canvas>
<section id="figures">{figs}</section>"""
    path = out / PAGE
    atomic_write_text(path, _page(f"{report['scene']}: report", body, data))
    return path


def write_index_page(root: str | Path, title: str,
                     scenes: Sequence[tuple[str, str | Path, Mapping[str, Any],
                                            Mapping[str, Any]]]) -> Path:
    """report.html of an eval stage run under ``root``: a table per scene (each method's rMSE
    and its ratio to its baseline per budget, the unbiasedness result) linking its page.
    ``scenes``: (task id, report folder, report dict, the scene's entry of the stage's
    summary.json, whose rows the table shows)."""
    root = Path(root)
    parts = [f"<header><h1>{html.escape(title)}</h1><p class=\"facts\">{len(scenes)} scenes; "
             "each links its viewer.</p></header><section id=\"index\">"]
    for tid, folder, rep, summary in scenes:
        link = Path(os.path.relpath(Path(folder) / PAGE, root)).as_posix()
        rows = []
        for name, row in summary["methods"].items():
            cells = "".join(
                f"<td>{_g(r)}" + (f" ({ratio:.2f})" if ratio is not None and name != row["baseline"]
                                  else "") + "</td>"
                for r, ratio in zip(row["rmse"], row["ratio_to_baseline"], strict=True))
            ok = row.get("unbiased")
            ok = "-" if ok is None else ("passed" if ok else "FAILED")
            rows.append(f"<tr><th>{html.escape(name)}</th>{cells}<td>{ok}</td></tr>")
        heads = "".join(f"<th>{html.escape(h)}</th>"
                        for h in budget_heads(rep, [number(b) for b in rep["budgets"]]))
        parts.append(f"<h2><a href=\"{html.escape(link)}\">{html.escape(tid)}</a></h2>"
                     f"<table class=\"summary\"><tr><th>method</th>{heads}<th>unbiased</th></tr>"
                     f"{''.join(rows)}</table>")
    parts.append("</section>")
    path = root / PAGE
    atomic_write_text(path, _page(title, "\n".join(parts), None))
    return path


def rewrite_pages(folder: str | Path) -> Path:
    """Rewrite the pixel scripts and report.html of an existing report folder from its
    report.json and EXR images (a run made before the viewer existed, or after it changed)."""
    from pipeline.errors import InputError
    from pipeline.storage.exr import read_layer

    out = Path(folder)
    rep_path = out / "report.json"
    if not rep_path.is_file():
        raise InputError(f"{rep_path}: no report.json (not an eval report folder)")
    report = json.loads(rep_path.read_text())
    for exr in sorted((out / "images").glob("*.exr")):
        write_view_data(out, exr.stem, read_layer(exr, EXR_LAYER))
    return write_scene_page(out, report)
