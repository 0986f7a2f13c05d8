"""The outputs of one evaluated scene (DESIGN.md section 8): report.json, report.md and figures.

``build_report`` assembles the JSON report of a scene from per-(method, budget) ``MethodResult``s,
the reference's ``ReferenceResult`` and the methods' ``unbiasedness_test`` results::

    {"scene": str, "reference": {"spp": int, "rmse_estimate": float, ...extra},
     "methods": {NAME: [{"time_s", "spp", "rmse", "rmse_trimmed", "budget_s", ...extra}, ...]},
     "unbiasedness": {NAME: <unbiasedness_test dict>}, "budgets": [float, ...] (sorted),
     optional "resolution": [W, H], "max_depth": int, "pixel": [x, y], ...extra}

Each method's list has one entry per budget, sorted by budget. Non-finite floats are written as
the strings "inf", "-inf", "nan" (``float()`` reads them back; the canonical JSON refuses NaN/Inf).

``write_report`` writes, each file atomically, under ``out_dir``:

- ``images/<name>.exr``: float32 RGB, layer "rgb" (channels rgb.R, rgb.G, rgb.B; read back with
  ``pipeline.storage.exr.read_layer(path, "rgb")``). Non-finite pixels are written as 0 (EXR
  writes refuse them) and counted in ``report["figures"]["nonfinite_pixels"]``.
- ``images/<name>.png``: tone-mapped 8-bit sRGB, the same for every method and the reference
  (``images/reference.*``): Reinhard on luminance, ``rgb * 1 / (1 + L)`` (exposure-free,
  nearly linear below 0.1), negative values as 0, clamped to [0, 1], sRGB transfer curve.
- ``errors/<name>.png``: per-pixel rMSE (``relative_error_image``), log scale over the fixed range
  ``ERROR_RANGE`` = 1e-4 .. 1e1 (clamped at both ends), colour map "inferno", native resolution.
- ``guides/<name>.png``: the guide density at the chosen pixel over its tile-frame square
  (rows = u from the top, columns = v from the left), log scale over ``GUIDE_DECADES`` decades
  below the largest density of all methods, colour map "viridis" (zero: the lowest colour),
  upscaled by nearest neighbour to ``GUIDE_PX`` = 256 pixels square (R pixels if R > 256).
- ``error_vs_time.png``: rMSE against measured time, log-log, one curve per method; points with
  an rMSE of inf, NaN or 0 are not plotted and the legend says how many; the reference's own
  rMSE estimate is a dashed line.
- ``report.md``: a one-page summary (equal-time rMSE table with the ratio to ``pt``, spp and
  measured times, unbiasedness results, links to the images).
- ``report.json``: last, so that its presence means the report is complete.

Non-finite pixels are magenta (``NONFINITE_RGB``) in every PNG.
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.eval.metrics import LUMINANCE, json_float, nonfinite_pixels, relative_error_image
from pipeline.storage.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from pipeline.storage.exr import write_exr
from pipeline.storage.images import write_image

BASELINE = "pt"
"""The method the equal-time table gives ratios to."""
REFERENCE = "reference"
"""File name of the reference's images (not allowed as a method name)."""
EXR_LAYER = "rgb"
TONEMAP = "reinhard-luminance, srgb"
ERROR_RANGE = (1e-4, 1e1)
ERROR_COLORMAP = "inferno"
GUIDE_COLORMAP = "viridis"
GUIDE_DECADES = 4
GUIDE_PX = 256
NONFINITE_RGB = (255, 0, 255)

ENTRY_KEYS = ("time_s", "spp", "rmse", "rmse_trimmed", "budget_s")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\Z")


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name) or name == REFERENCE:
        raise ValueError(
            f"method name {name!r} must be letters, digits, '_', '.', '+', '-' (not starting with "
            f"a punctuation mark) and not {REFERENCE!r}"
        )
    return name


def _json_ready(obj: Any, where: str) -> Any:
    """``obj`` with numpy scalars/arrays and tuples converted and non-finite floats as strings."""
    if obj is None or isinstance(obj, (bool, np.bool_, str)):
        return bool(obj) if isinstance(obj, np.bool_) else obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return json_float(obj)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: key {k!r} is not a string")
            out[k] = _json_ready(v, f"{where}.{k}")
        return out
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_json_ready(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    raise TypeError(f"{where}: a {type(obj).__name__} is not JSON-serializable")


def _num(v: Any) -> float:
    """A report number back as a float ("inf" strings included; anything else is NaN)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


@dataclass
class MethodResult:
    """One method at one time budget."""

    name: str
    budget_s: float  # requested
    time_s: float  # measured: everything the method spent
    spp: int
    rmse: float
    rmse_trimmed: float
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. training passes, alpha statistics

    def to_json(self) -> dict[str, Any]:
        """The report entry (the name is the key it is listed under)."""
        clash = sorted(set(self.extra) & set(ENTRY_KEYS))
        if clash:
            raise ValueError(f"method {self.name!r}: extra keys {clash} clash with the entry's own")
        entry: dict[str, Any] = {
            "time_s": json_float(self.time_s),
            "spp": int(self.spp),
            "rmse": json_float(self.rmse),
            "rmse_trimmed": json_float(self.rmse_trimmed),
            "budget_s": json_float(self.budget_s),
        }
        entry.update(_json_ready(self.extra, f"method {self.name!r} extra"))
        return entry

    @classmethod
    def from_json(cls, name: str, entry: Mapping[str, Any]) -> MethodResult:
        """Inverse of ``to_json`` (non-finite values come back as floats, extras as written)."""
        extra = {k: v for k, v in entry.items() if k not in ENTRY_KEYS}
        return cls(name, _num(entry["budget_s"]), _num(entry["time_s"]), int(entry["spp"]),
                   _num(entry["rmse"]), _num(entry["rmse_trimmed"]), extra)


@dataclass
class ReferenceResult:
    """The reference of a scene: high-spp path tracing, with its own estimated rMSE."""

    spp: int
    rmse_estimate: float
    extra: dict[str, Any] = field(default_factory=dict)  # e.g. rounds, time_s, cache key

    def to_json(self) -> dict[str, Any]:
        clash = sorted(set(self.extra) & {"spp", "rmse_estimate"})
        if clash:
            raise ValueError(f"reference: extra keys {clash} clash with its own")
        out: dict[str, Any] = {"spp": int(self.spp),
                               "rmse_estimate": json_float(self.rmse_estimate)}
        out.update(_json_ready(self.extra, "reference extra"))
        return out


def build_report(scene: str, reference: ReferenceResult, results: Iterable[MethodResult],
                 unbiasedness: Mapping[str, Mapping[str, Any]] | None = None, *,
                 resolution: tuple[int, int] | None = None, max_depth: int | None = None,
                 pixel: tuple[int, int] | None = None,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Assemble the JSON-ready report of one scene (format in the module docstring).

    ``resolution`` is (width, height), ``pixel`` (x, y) = (column, row) of the guide squares.
    Methods are listed in the order they first appear in ``results``, each method's entries by
    budget; two results for the same method and budget are an error.
    """
    methods: dict[str, list[MethodResult]] = {}
    for r in results:
        methods.setdefault(_check_name(r.name), []).append(r)
    budgets: set[float] = set()
    for name, rs in methods.items():
        rs.sort(key=lambda r: r.budget_s)
        seen = [r.budget_s for r in rs]
        if len(set(seen)) != len(seen):
            raise ValueError(f"method {name!r} has more than one result for a budget: {seen}")
        budgets.update(seen)
    report: dict[str, Any] = {
        "scene": str(scene),
        "reference": reference.to_json(),
        "methods": {name: [r.to_json() for r in rs] for name, rs in methods.items()},
        "unbiasedness": _json_ready(dict(unbiasedness or {}), "unbiasedness"),
        "budgets": [json_float(b) for b in sorted(budgets)],
    }
    if resolution is not None:
        report["resolution"] = [int(resolution[0]), int(resolution[1])]
    if max_depth is not None:
        report["max_depth"] = int(max_depth)
    if pixel is not None:
        report["pixel"] = [int(pixel[0]), int(pixel[1])]
    for key, value in (extra or {}).items():
        if key in report:
            raise ValueError(f"report extra key {key!r} clashes with a report key")
        report[key] = _json_ready(value, f"report extra {key}")
    return report


# --- images -------------------------------------------------------------------------------------


def tonemap(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear RGB -> uint8 sRGB: Reinhard on luminance, clamp, sRGB curve.

    Non-finite pixels become ``NONFINITE_RGB``.
    """
    x = np.asarray(image, dtype=np.float64)
    bad = ~np.all(np.isfinite(x), axis=2)
    x = np.where(bad[..., None], 0.0, np.maximum(x, 0.0))
    y = np.clip(x / (1.0 + x @ LUMINANCE)[..., None], 0.0, 1.0)
    srgb = np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1.0 / 2.4) - 0.055)
    out = np.round(srgb * 255.0).astype(np.uint8)
    out[bad] = NONFINITE_RGB
    return out


def false_colour(values: np.ndarray, lo: float, hi: float, cmap: str) -> np.ndarray:
    """(H, W) values -> (H, W, 3) uint8 through ``cmap`` on a log scale clamped to [lo, hi].

    Values <= lo (zero included) get the lowest colour; non-finite ones ``NONFINITE_RGB``.
    """
    v = np.asarray(values, dtype=np.float64)
    bad = ~np.isfinite(v)
    with np.errstate(divide="ignore", invalid="ignore"):
        logv = np.log10(np.clip(np.where(bad, lo, v), lo, hi))
    t = (logv - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
    rgb = colormaps[cmap](t, bytes=True)[..., :3]
    rgb[bad] = NONFINITE_RGB
    return np.ascontiguousarray(rgb)


def _guide_range(squares: Mapping[str, np.ndarray]) -> tuple[float, float] | None:
    top = max((float(s.max(initial=0.0)) for s in squares.values()), default=0.0)
    if top <= 0.0:
        return None
    return top * 10.0**-GUIDE_DECADES, top


def guide_image(square: np.ndarray, vrange: tuple[float, float] | None) -> np.ndarray:
    """(R, R) density -> (P, P, 3) uint8, P = max(GUIDE_PX, R), rows = u, columns = v."""
    r = square.shape[0]
    if vrange is None:
        rgb = false_colour(np.zeros_like(square), 1.0, 10.0, GUIDE_COLORMAP)
    else:
        rgb = false_colour(square, *vrange, GUIDE_COLORMAP)
    px = max(GUIDE_PX, r)
    idx = (np.arange(px) * r) // px
    return np.ascontiguousarray(rgb[idx][:, idx])


def _error_vs_time(path: Path, report: Mapping[str, Any]) -> None:
    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plotted = 0
    for name, entries in report["methods"].items():
        # Over repeats the curve is the mean rMSE (a user's expected error) at the mean time.
        pts = [(_num(e.get("time_s")), _num((e.get("comparison") or {}).get("rmse_mean",
                                                                          e.get("rmse"))))
               for e in entries]
        good = [(t, e) for t, e in pts if math.isfinite(t) and t > 0 and math.isfinite(e) and e > 0]
        left = len(pts) - len(good)
        if not good:
            ax.plot([], [], marker="o", linestyle="none", label=f"{name} (no finite rMSE)")
            continue
        label = name if not left else f"{name} ({left} of {len(pts)} not plotted: rMSE inf/NaN/0)"
        ax.plot([t for t, _ in good], [e for _, e in good], marker="o", label=label)
        plotted += 1
    ref = report.get("reference", {})
    ref_err = _num(ref.get("rmse_estimate"))
    if math.isfinite(ref_err) and ref_err > 0:
        ax.axhline(ref_err, color="gray", linestyle="--",
                   label=f"reference ({ref.get('spp')} spp), its own rMSE")
        plotted += 1
    if not plotted:
        ax.set_xlim(0.1, 10.0)
        ax.set_ylim(1e-4, 1.0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rMSE")
    ax.set_title(f"{report['scene']}: rMSE against time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


# --- report.md ----------------------------------------------------------------------------------


def _g(v: Any) -> str:
    """A number with 3 significant digits ("inf" for inf; "-" when missing)."""
    return "-" if v is None else f"{_num(v):.3g}"


def _repeats_table(cells: Mapping[str, Mapping[float, Mapping[str, Any]]], budgets: list[float],
                   head: str, rule: str) -> list[str]:
    """With repeated runs: each run's rMSE ratio to the baseline's run of the same repeat (run in
    turn with it, so under the same load), per method and budget; [] without repeats."""
    if not any("repeats" in e for row in cells.values() for e in row.values()):
        return []
    base = cells.get(BASELINE, {})
    lines = ["", "Each cell above is the median-rMSE run. Every run's rMSE ratio to the "
             f"{BASELINE} run of the same repeat:", "", head, rule]
    for name, row in cells.items():
        if name == BASELINE:
            continue
        out = []
        for b in budgets:
            runs = row[b].get("repeats") if b in row else None
            pts = {r["repeat"]: _num(r["rmse"]) for r in (base.get(b, {}).get("repeats") or [])}
            if not runs or not pts:
                out.append("-")
                continue
            out.append(" / ".join(f"{_num(r['rmse']) / pts[r['repeat']]:.2f}"
                                  if pts.get(r["repeat"], 0) > 0 else "-" for r in runs))
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    return lines


def _comparison_table(cells: Mapping[str, Mapping[float, Mapping[str, Any]]],
                      budgets: list[float], head: str, rule: str) -> list[str]:
    """With repeated runs: mean and median rMSE over the repeats, the ratio of means to the
    baseline with its paired bootstrap interval, and whether the difference is resolved."""
    comps = {name: {b: e.get("comparison") for b, e in row.items()} for name, row in cells.items()}
    if not any(c and c.get("repeats", 1) > 1 for row in comps.values() for c in row.values()):
        return []
    lines = ["", f"## Over the repeats: mean rMSE (median), and the ratio of means to {BASELINE} "
             "with its paired bootstrap interval", "", head, rule]
    needs = []
    for name, row in comps.items():
        out = []
        for b in budgets:
            c = row.get(b)
            if not c:
                out.append("-")
                continue
            text = f"{_g(c['rmse_mean'])} ({_g(c['rmse_median'])})"
            if "ratio_of_means" in c:
                lo, hi = (_num(x) for x in c["interval"])
                level = round(100 * _num(c["level"]))
                text += (f"; {_num(c['ratio_of_means']):.2f} [{lo:.2f}, {hi:.2f}] {level} %: "
                         f"{c['verdict']}")
                if "trimmed_interval" in c:
                    tl, th = (_num(x) for x in c["trimmed_interval"])
                    text += (f"; trimmed {_num(c['trimmed_ratio_of_means']):.2f} "
                             f"[{tl:.2f}, {th:.2f}]")
                if c.get("repeats_for_15pct"):
                    needs.append(c["repeats_for_15pct"])
            out.append(text)
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    if needs:
        n = max(comps[BASELINE][budgets[0]]["repeats"] if comps.get(BASELINE) else 0, 1)
        lines += ["", f"With this spread, resolving a 15 % difference takes about "
                  f"{int(np.median(needs))} repeats (median over methods and budgets; "
                  f"{max(needs)} at most); this run has {n}."]
    return lines


def _markdown(report: Mapping[str, Any], names: list[str], images: set[str],
              guides: set[str], nonfinite: Mapping[str, int]) -> str:
    ref = report["reference"]
    lines = [f"# {report['scene']}", ""]
    facts = []
    if "resolution" in report:
        facts.append(f"resolution {report['resolution'][0]} x {report['resolution'][1]}")
    if "max_depth" in report:
        facts.append(f"max depth {report['max_depth']}")
    if "pixel" in report:
        facts.append(f"guide pixel (x, y) = ({report['pixel'][0]}, {report['pixel'][1]})")
    if facts:
        lines += ["- " + ", ".join(facts)]
    lines += [f"- reference: {ref['spp']} spp, its own estimated rMSE {_g(ref['rmse_estimate'])}",
              ""]
    budgets = [_num(b) for b in report["budgets"]]
    cells: dict[str, dict[float, Mapping[str, Any]]] = {
        name: {_num(e["budget_s"]): e for e in entries}
        for name, entries in report["methods"].items()
    }
    head = "| method | " + " | ".join(f"{b:g} s" for b in budgets) + " |"
    rule = "|---|" + "---:|" * len(budgets)
    base = cells.get(BASELINE)
    title = f"rMSE at equal time (ratio to {BASELINE})" if base else "rMSE at equal time"
    lines += [f"## {title}", "", head, rule]
    for name, row in cells.items():
        out = []
        for b in budgets:
            e = row.get(b)
            if e is None:
                out.append("-")
                continue
            text = _g(e["rmse"])
            pt = _num(base[b]["rmse"]) if base and b in base else math.nan
            if math.isfinite(pt) and pt > 0:
                text += f" ({_num(e['rmse']) / pt:.3g})"
            out.append(text)
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    lines += _comparison_table(cells, budgets, head, rule)
    lines += _repeats_table(cells, budgets, head, rule)
    lines += ["", "## Samples per pixel (measured time)", "", head, rule]
    for name, row in cells.items():
        out = [f"{row[b]['spp']} ({_num(row[b]['time_s']):.3g} s)" if b in row else "-"
               for b in budgets]
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    unb = report.get("unbiasedness") or {}
    if unb:
        lines += ["", "## Unbiasedness (Welch t over pixel blocks, Sidak family-wise level, the "
                  "rounds of every repeat of the largest budget)", "",
                  "| method | result | min p | level | false alarm rate | block | channels "
                  "| reference floor | tests (skipped) | rounds (method, reference) |",
                  "|---|---|---:|---:|---:|---:|---|---|---:|---|"]
        for name, u in unb.items():
            result = "passed" if u.get("passed") else "**failed**"
            rounds = ", ".join(str(k) for k in u.get("rounds", []))
            floor = "yes" if u.get("reference_floor") else "no"
            lines.append(f"| {name} | {result} | {_g(u.get('min_p'))} | {_g(u.get('level'))} "
                         f"| {_g(u.get('false_alarm_rate'))} | {u.get('block', '-')} "
                         f"| {u.get('channels', 'rgb')} | {floor} "
                         f"| {u.get('blocks', '-')} ({u.get('skipped', '-')}) | {rounds} |")
    lines += ["", "## Images", "", "![rMSE against time](error_vs_time.png)", "",
              f"Tone mapping: {TONEMAP} (same for all). Relative error: per-pixel rMSE, log scale "
              f"{ERROR_RANGE[0]:g} .. {ERROR_RANGE[1]:g}, {ERROR_COLORMAP}. Guides: density over "
              f"the pixel's tile square (rows u, columns v), log scale over {GUIDE_DECADES} "
              f"decades below the largest, {GUIDE_COLORMAP}. Magenta: non-finite.", "",
              "| | image | relative error | guide |", "|---|---|---|---|",
              f"| {REFERENCE} | [png](images/{REFERENCE}.png) [exr](images/{REFERENCE}.exr) | | |"]
    for name in names:
        image = f"[png](images/{name}.png) [exr](images/{name}.exr)" if name in images else ""
        error = f"[png](errors/{name}.png)" if name in images else ""
        guide = f"[png](guides/{name}.png)" if name in guides else ""
        lines.append(f"| {name} | {image} | {error} | {guide} |")
    bad = {n: c for n, c in nonfinite.items() if c}
    if bad:
        lines += ["", "Non-finite pixels (0 in the EXR, magenta in the PNGs): "
                  + ", ".join(f"{n} {c}" for n, c in bad.items())]
    return "\n".join(lines) + "\n"


# --- write_report -------------------------------------------------------------------------------


def _rgb(name: str, image: Any) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.size == 0:
        raise ValueError(f"image {name!r}: expected (H, W, 3), got shape {arr.shape}")
    return arr


def write_report(out_dir: str | Path, report: Mapping[str, Any], images: Mapping[str, np.ndarray],
                 reference: np.ndarray, guide_squares: Mapping[str, np.ndarray],
                 pixel: tuple[int, int]) -> dict[str, Any]:
    """Write the report of one scene under ``out_dir`` (files in the module docstring).

    ``images``: name -> (H, W, 3) final image of the method; ``reference``: (H, W, 3), finite;
    ``guide_squares``: name -> (R, R) non-negative density at ``pixel`` = (x, y). Everything is
    checked before anything is written. Returns the dict written to report.json: ``report`` with
    "pixel" and "figures" (colour scales, non-finite pixel counts) added.
    """
    out = Path(out_dir)
    for key in ("scene", "reference", "methods", "budgets"):
        if key not in report:
            raise ValueError(f"report has no {key!r} (build it with build_report)")
    reference = _rgb(REFERENCE, reference)
    if not np.all(np.isfinite(reference)):
        raise ValueError("the reference image has non-finite values")
    h, w = reference.shape[:2]
    if "resolution" in report and list(report["resolution"]) != [w, h]:
        raise ValueError(f"report resolution {report['resolution']} differs from the reference's "
                         f"{[w, h]} (width, height)")
    px = [int(pixel[0]), int(pixel[1])]
    if not (0 <= px[0] < w and 0 <= px[1] < h):
        raise ValueError(f"pixel (x, y) = {tuple(px)} is outside the {w} x {h} image")
    if "pixel" in report and list(report["pixel"]) != px:
        raise ValueError(f"report pixel {report['pixel']} differs from the pixel given, {px}")
    for name, image in images.items():
        _check_name(name)
        if _rgb(name, image).shape != reference.shape:
            raise ValueError(f"image {name!r} has shape {np.shape(image)}, the reference "
                             f"{reference.shape}")
    squares: dict[str, np.ndarray] = {}
    for name, square in guide_squares.items():
        _check_name(name)
        sq = np.asarray(square, dtype=np.float64)
        if sq.ndim != 2 or sq.shape[0] != sq.shape[1] or sq.size == 0:
            raise ValueError(f"guide square {name!r}: expected (R, R), got shape {sq.shape}")
        if not np.all(np.isfinite(sq)) or np.any(sq < 0):
            raise ValueError(f"guide square {name!r} has negative or non-finite densities")
        squares[name] = sq
    names = list(report["methods"])
    names += [n for n in list(images) + list(squares) if n not in names]
    names = [n for n in names if n in images or n in squares]

    vrange = _guide_range(squares)
    nonfinite = {name: nonfinite_pixels(images[name]) for name in images}
    written = dict(report)
    written["pixel"] = px
    written["figures"] = {
        "tonemap": TONEMAP,
        "exr_layer": EXR_LAYER,
        "error": {"colormap": ERROR_COLORMAP, "range": list(ERROR_RANGE), "scale": "log"},
        "guide": {"colormap": GUIDE_COLORMAP, "scale": "log", "size_px": GUIDE_PX,
                  "range": None if vrange is None else list(vrange)},
        "nonfinite_rgb": list(NONFINITE_RGB),
        "nonfinite_pixels": nonfinite,
    }

    write_exr(out / "images" / f"{REFERENCE}.exr", {EXR_LAYER: reference.astype(np.float32)})
    write_image(out / "images" / f"{REFERENCE}.png", tonemap(reference))
    for name, image in images.items():
        arr = np.asarray(image, dtype=np.float32)
        write_exr(out / "images" / f"{name}.exr",
                  {EXR_LAYER: np.where(np.isfinite(arr), arr, np.float32(0.0))})
        write_image(out / "images" / f"{name}.png", tonemap(arr))
        err = relative_error_image(arr, reference)
        write_image(out / "errors" / f"{name}.png", false_colour(err, *ERROR_RANGE, ERROR_COLORMAP))
    for name, sq in squares.items():
        write_image(out / "guides" / f"{name}.png", guide_image(sq, vrange))
    _error_vs_time(out / "error_vs_time.png", written)
    atomic_write_text(out / "report.md",
                      _markdown(written, names, set(images), set(squares), nonfinite))
    atomic_write_json(out / "report.json", written)
    return written
