"""The train_r report: Fig. 7's comparison of the R-networks and the raw sample means.

``report.json`` and ``report.md`` give, per network and for the raw means, the block and the
irradiance rMSE on the test split at every (samples per block, depth), each network's ratio to
the raw means, its inference time per megapixel, and its training time; two plots like Fig. 7:
error against samples per block (one panel per depth) and error against inference time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.storage import atomic_write_bytes, atomic_write_json, atomic_write_text

RAW = "raw means"


def _rows(metrics: dict[str, dict[str, Any]]) -> tuple[list[tuple[int, int]], dict]:
    table: dict[str, dict[tuple[int, int], dict[str, float]]] = {}
    for kind, m in metrics.items():
        table[kind] = {(e["spb"], e["depth"]): e for e in m["network"]["errors"]}
    first = next(iter(metrics.values()))
    table[RAW] = {(e["spb"], e["depth"]): e for e in first["raw"]["errors"]}
    keys = sorted({k for t in table.values() for k in t})
    return keys, table


def build_report(name: str, metrics: dict[str, dict[str, Any]]) -> dict[str, Any]:
    keys, table = _rows(metrics)
    rows = []
    for spb, depth in keys:
        raw = table[RAW].get((spb, depth))
        row: dict[str, Any] = {"spb": spb, "depth": depth}
        for kind, t in table.items():
            e = t.get((spb, depth))
            if e is None:
                continue
            row[kind] = {"block_rmse": e["block_rmse"], "irradiance_rmse": e["irradiance_rmse"]}
            if raw is not None and kind != RAW and raw["block_rmse"] > 0:
                row[kind]["block_ratio_to_raw"] = e["block_rmse"] / raw["block_rmse"]
        rows.append(row)
    return {"manifest": name, "rows": rows,
            "networks": {k: {"inference_s_per_megapixel":
                             m["network"].get("inference_s_per_megapixel"),
                             "train_seconds": m["train_seconds"], "steps": m["steps"],
                             "final_loss": m["final_loss"], "device": m.get("device"),
                             "refinement": m.get("refinement", "none")}
                         for k, m in metrics.items()}}


def _seconds(s: float | None) -> str:
    return "-" if s is None else f"{s:.0f}"


def markdown(rep: dict[str, Any]) -> str:
    kinds = list(rep["networks"])
    lines = [f"# R-networks on the test split: {rep['manifest']}", "",
             "Block rMSE against the GT child means (ratio to the raw sample means); "
             "irradiance rMSE below. Errors relative to each pixel's GT level "
             "(`train_r/evaluate.py`).", "",
             "| spb | depth | " + " | ".join([RAW, *kinds]) + " |",
             "|---:|---:|" + "---:|" * (len(kinds) + 1)]
    for r in rep["rows"]:
        cells = [f"{r[RAW]['block_rmse']:.3g}" if RAW in r else "-"]
        for k in kinds:
            e = r.get(k)
            cells.append("-" if e is None else f"{e['block_rmse']:.3g} "
                         f"({e.get('block_ratio_to_raw', float('nan')):.2f})")
        lines.append(f"| {r['spb']} | {r['depth']} | " + " | ".join(cells) + " |")
    lines += ["", "| spb | depth | " + " | ".join([RAW, *kinds]) + " |",
              "|---:|---:|" + "---:|" * (len(kinds) + 1)]
    for r in rep["rows"]:
        cells = [f"{r[k]['irradiance_rmse']:.3g}" if k in r else "-" for k in [RAW, *kinds]]
        lines.append(f"| {r['spb']} | {r['depth']} | " + " | ".join(cells) + " |")
    lines += ["", "| network | refinement | inference (s per megapixel) | training (s) | steps "
              "| device |", "|---|---|---:|---:|---:|---|"]
    for k, n in rep["networks"].items():
        lines.append(f"| {k} | {n.get('refinement', 'none')} | "
                     f"{n['inference_s_per_megapixel']:.3g} | "
                     f"{_seconds(n['train_seconds'])} | {n['steps']} | {n['device']} |")
    return "\n".join(lines) + "\n"


def figures(rep: dict[str, Any]) -> dict[str, bytes]:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = [RAW, *rep["networks"]]
    depths = sorted({r["depth"] for r in rep["rows"]})
    out = {}
    fig, axes = plt.subplots(1, len(depths), figsize=(4 * len(depths), 3.2), squeeze=False)
    for ax, d in zip(axes[0], depths, strict=True):
        rows = [r for r in rep["rows"] if r["depth"] == d]
        for k in kinds:
            pts = [(r["spb"], r[k]["block_rmse"]) for r in rows if k in r]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, "o-" if k != RAW else "k--", label=k)
        ax.set(xscale="log", yscale="log", xlabel="samples per block", title=f"depth {d}")
    axes[0][0].set_ylabel("block rMSE")
    axes[0][-1].legend(fontsize=7)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    out["error_vs_spp.png"] = buf.getvalue()
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for k, n in rep["networks"].items():
        err = [r[k]["block_rmse"] for r in rep["rows"] if k in r]
        ax.plot([n["inference_s_per_megapixel"]], [float(np.mean(err))], "o", label=k)
    raw = [r[RAW]["block_rmse"] for r in rep["rows"] if RAW in r]
    ax.axhline(float(np.mean(raw)), color="k", ls="--", label=RAW)
    ax.set(xscale="log", yscale="log", xlabel="inference time (s per megapixel)",
           ylabel="mean block rMSE")
    ax.legend(fontsize=7)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    out["error_vs_time.png"] = buf.getvalue()
    return out


def write_report(root: Path, name: str, metrics: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The report of the networks that finished (none finished: a report that says so)."""
    if not metrics:
        rep: dict[str, Any] = {"manifest": name, "rows": [], "networks": {}}
        atomic_write_json(root / "report.json", rep)
        atomic_write_text(root / "report.md", f"# R-networks: {name}\n\nNo network finished "
                          "training; see logs/train_r.log.\n")
        return rep
    rep = build_report(name, metrics)
    atomic_write_json(root / "report.json", rep)
    atomic_write_text(root / "report.md", markdown(rep))
    for fname, data in figures(rep).items():
        atomic_write_bytes(root / fname, data)
    return rep
