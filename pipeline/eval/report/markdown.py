"""report.md: the one-page summary of a scene's report, from the dict ``write_report`` writes.

An equal-time rMSE table per application (the renders: the ratio to ``BASELINE``; the preview
and the irradiance image: to their own Monte Carlo baselines), with repeats the comparison over them
(mean, median, ratio of means with its paired bootstrap interval) and every run's ratio, the spp
and measured times, what each gated method rendered with, the unbiasedness results, and links
to the images and figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from pipeline.eval.report.data import BASELINE, REFERENCE, budget_heads, number
from pipeline.eval.report.figures import (
    ERROR_COLORMAP,
    ERROR_RANGE,
    GUIDE_COLORMAP,
    GUIDE_DECADES,
    TONEMAP,
)


def _g(v: Any) -> str:
    """A number with 3 significant digits ("inf" for inf; "-" when missing)."""
    return "-" if v is None else f"{number(v):.3g}"


def _repeats_table(cells: Mapping[str, Mapping[float, Mapping[str, Any]]], budgets: list[float],
                   head: str, rule: str, baseline: str = BASELINE) -> list[str]:
    """With repeated runs: each run's rMSE ratio to the baseline's run of the same repeat (run in
    turn with it, so under the same load), per method and budget; [] without repeats."""
    if not any("repeats" in e for row in cells.values() for e in row.values()):
        return []
    base = cells.get(baseline, {})
    lines = ["", "Each cell above is the median-rMSE run. Every run's rMSE ratio to the "
             f"{baseline} run of the same repeat:", "", head, rule]
    for name, row in cells.items():
        if name == baseline:
            continue
        out = []
        for b in budgets:
            runs = row[b].get("repeats") if b in row else None
            pts = {r["repeat"]: number(r["rmse"]) for r in (base.get(b, {}).get("repeats") or [])}
            if not runs or not pts:
                out.append("-")
                continue
            out.append(" / ".join(f"{number(r['rmse']) / pts[r['repeat']]:.2f}"
                                  if pts.get(r["repeat"], 0) > 0 else "-" for r in runs))
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    return lines


def _comparison_table(cells: Mapping[str, Mapping[float, Mapping[str, Any]]],
                      budgets: list[float], head: str, rule: str,
                      baseline: str = BASELINE) -> list[str]:
    """With repeated runs: mean and median rMSE over the repeats, the ratio of means to the
    baseline with its paired bootstrap interval, and whether the difference is resolved."""
    comps = {name: {b: e.get("comparison") for b, e in row.items()} for name, row in cells.items()}
    if not any(c and c.get("repeats", 1) > 1 for row in comps.values() for c in row.values()):
        return []
    lines = ["", f"## Over the repeats: mean rMSE (median), and the ratio of means to {baseline} "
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
                lo, hi = (number(x) for x in c["interval"])
                level = round(100 * number(c["level"]))
                text += (f"; {number(c['ratio_of_means']):.2f} [{lo:.2f}, {hi:.2f}] {level} %: "
                         f"{c['verdict']}")
                if "trimmed_interval" in c:
                    tl, th = (number(x) for x in c["trimmed_interval"])
                    text += (f"; trimmed {number(c['trimmed_ratio_of_means']):.2f} "
                             f"[{tl:.2f}, {th:.2f}]")
                if c.get("repeats_for_15pct"):
                    needs.append(c["repeats_for_15pct"])
            out.append(text)
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    if needs:
        first = (comps.get(baseline) or {}).get(budgets[0])
        n = max(first["repeats"] if first else 0, 1)
        lines += ["", f"With this spread, resolving a 15 % difference takes about "
                  f"{int(np.median(needs))} repeats (median over methods and budgets; "
                  f"{max(needs)} at most); this run has {n}."]
    return lines


def _gate_cell(entry: Mapping[str, Any]) -> str:
    """What a method rendered with over its repeats at one budget: guided or path, how many
    times, why, whether its learned field was built, and for the runs that rendered with path
    the largest share of the budget spent before their first round (the gate's probes)."""
    runs = entry.get("repeats") or [entry]
    gates = [r.get("gate", entry.get("gate")) for r in runs]
    n = len(runs)
    parts = [f"{g} {gates.count(g)}/{n}" for g in ("guided", "path") if gates.count(g)]
    reasons = list(dict.fromkeys(str(r["gate_reason"]) for r in runs if r.get("gate_reason")))
    if not reasons and entry.get("gate_reason"):
        reasons = [f"{entry['gate_reason']} (median run)"]
    text = ", ".join(parts) + (f": {'; '.join(reasons)}" if reasons else "")
    fields = [r.get("learned_field") for r in runs if r.get("learned_field")]
    built = [f for f in fields if f != "not built"]
    if fields:
        text += f"; field built {len(built)}/{n}" + (f" ({built[0]})" if built else "")
    budget = number(entry["budget_s"])
    shares = [number(r["preprocess_s"]) / budget for r, g in zip(runs, gates, strict=True)
              if g == "path" and r.get("preprocess_s") is not None and budget > 0]
    if shares:
        text += f"; path runs spent up to {100 * max(shares):.1f} % of the budget before rendering"
    return text


def _gates_table(cells: Mapping[str, Mapping[float, Mapping[str, Any]]], budgets: list[float],
                 head: str, rule: str) -> list[str]:
    """Per gated method and budget, what it rendered with (``_gate_cell``); [] without gates."""
    gated = {name: row for name, row in cells.items()
             if any("gate" in e or any("gate" in r for r in e.get("repeats") or [])
                    for e in row.values())}
    if not gated:
        return []
    lines = ["", "## What rendered (the gates)", "", head, rule]
    for name, row in gated.items():
        lines.append(f"| {name} | " + " | ".join(_gate_cell(row[b]) if b in row else "-"
                                                 for b in budgets) + " |")
    return lines


def _tables(cells: Mapping[str, Mapping[float, Mapping[str, Any]]], budgets: list[float],
            head: str, rule: str, baseline: str) -> list[str]:
    """The equal-time rMSE table of ``cells`` with ratios to ``baseline``, the comparison over
    the repeats, every run's ratio, and the spp with the measured times."""
    base = cells.get(baseline)
    title = f"rMSE at equal time (ratio to {baseline})" if base else "rMSE at equal time"
    lines = [f"## {title}", "", head, rule]
    for name, row in cells.items():
        out = []
        for b in budgets:
            e = row.get(b)
            if e is None:
                out.append("-")
                continue
            text = _g(e["rmse"])
            pt = number(base[b]["rmse"]) if base and b in base else math.nan
            if math.isfinite(pt) and pt > 0:
                text += f" ({number(e['rmse']) / pt:.3g})"
            out.append(text)
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    lines += _comparison_table(cells, budgets, head, rule, baseline)
    lines += _repeats_table(cells, budgets, head, rule, baseline)
    lines += ["", "## Samples per pixel (measured time)", "", head, rule]
    for name, row in cells.items():
        out = [f"{row[b]['spp']} ({number(row[b]['time_s']):.3g} s)" if b in row else "-"
               for b in budgets]
        lines.append(f"| {name} | " + " | ".join(out) + " |")
    lines += _gates_table(cells, budgets, head, rule)
    return lines + [""]


def markdown(report: Mapping[str, Any], names: list[str], images: set[str],
             guides: set[str], nonfinite: Mapping[str, int]) -> str:
    """report.md of ``report`` (as written, with "figures"); ``names`` in table order, ``images``
    and ``guides`` the names that have them, ``nonfinite`` pixel counts per name."""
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
    lines += [f"- reference: {ref['spp']} spp, its own estimated rMSE {_g(ref['rmse_estimate'])}"]
    lines += [f"- not run: {n}: {why}" for n, why in (report.get("unavailable") or {}).items()]
    lines += [""]
    budgets = [number(b) for b in report["budgets"]]
    cells: dict[str, dict[float, Mapping[str, Any]]] = {
        name: {number(e["budget_s"]): e for e in entries}
        for name, entries in report["methods"].items()
    }
    cal = report.get("budget_spp")
    if cal:
        lines[-1:-1] = [f"- budgets in path-tracer samples: {', '.join(map(str, cal['spp']))} "
                        f"spp, at {_g(cal['s_per_spp'] * 1e3)} ms a sample a pixel (median of "
                        f"{len(cal['round_s'])} warm rounds of {cal['round_spp']} spp)"]
    head = "| method | " + " | ".join(budget_heads(report, budgets)) + " |"
    rule = "|---|" + "---:|" * len(budgets)
    apps = report.get("applications") or {"render": {"baseline": BASELINE,
                                                      "methods": list(cells)}}
    for app, info in apps.items():
        sub = {n: cells[n] for n in info["methods"] if n in cells}
        if app != "render":
            r = info["reference"]
            lines += [f"# {app.capitalize()}", "",
                      f"- reference: {r['spp']} spp of the {app}'s Monte Carlo estimator, "
                      f"its own estimated rMSE {_g(r['rmse_estimate'])}", ""]
        lines += _tables(sub, budgets, head, rule, info["baseline"])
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
    plots = (report.get("figures") or {}).get("error_vs_time") or {"render": "error_vs_time.png"}
    lines += ["", "## Images", ""]
    lines += [f"![rMSE against time ({app})]({file})" for app, file in plots.items()]
    sides = (report.get("figures") or {}).get("side_by_side") or {}
    lines += [f"![{app}: images and errors]({file})" for app, file in sides.items()]
    lines += ["",
              f"Tone mapping: {TONEMAP} (same for all). Relative error: per-pixel rMSE, log scale "
              f"{ERROR_RANGE[0]:g} .. {ERROR_RANGE[1]:g}, {ERROR_COLORMAP}. Guides: density over "
              f"the pixel's tile square (rows u, columns v), log scale over {GUIDE_DECADES} "
              f"decades below the largest, {GUIDE_COLORMAP}. Magenta: non-finite.", "",
              "| | image | relative error | guide |", "|---|---|---|---|",
              f"| {REFERENCE} | [png](images/{REFERENCE}.png) [exr](images/{REFERENCE}.exr) | | |"]
    if "irradiance" in (report.get("applications") or {}):
        ir = f"{REFERENCE}-irradiance"
        lines.append(f"| {ir} | [png](images/{ir}.png) [exr](images/{ir}.exr) | | |")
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
