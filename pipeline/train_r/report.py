"""The train_r report: Fig. 7's comparison of the R-networks with the baselines that must lose.

``report.json`` and ``report.md`` give, on the test split at every (samples per block, depth)
that is scored, each network's noise-corrected block error beside the raw sample means, the
all-black field and the second GT (the noise floor), its energy ratio (mean and median over
pixels), and the image error of the integrated field per samples a pixel (``evaluate``); each
network's worst ratios to the raw means and to black, its inference time per megapixel and its
training time; and two plots like Fig. 7: block error against samples per block (one panel per
depth) and image error against samples a pixel.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.storage import atomic_write_bytes, atomic_write_json, atomic_write_text

BASELINES = ("raw", "black", "noise_floor")


def build_report(name: str, metrics: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {"manifest": name,
            "networks": {k: {"rows": m["rows"], "image": m["image"], "ratio": m["ratio"],
                             "black_ratio": m["black_ratio"], "image_ratio": m["image_ratio"],
                             "depths": m.get("depths"),
                             "inference_s_per_megapixel": m.get("inference_s_per_megapixel"),
                             "train_seconds": m["train_seconds"], "steps": m["steps"],
                             "final_loss": m["final_loss"], "device": m.get("device"),
                             "refinement": m.get("refinement", "none")}
                         for k, m in metrics.items()}}


def _g(x: float | None, fmt: str = ".3g") -> str:
    return "-" if x is None else format(x, fmt)


def markdown(rep: dict[str, Any]) -> str:
    lines = [f"# R-networks on the test split: {rep['manifest']}", "",
             "Block error `((x - y)^2 - var_y) / E^2` in luminance, with the GT's own variance "
             "subtracted (the truth scores 0, black about 1 or more), `E` the pixel's GT level; "
             "energy `sum x / sum y` per pixel; the image error of the integrated field against "
             "the pixel's GT irradiance, likewise (`train_r/evaluate.py`).", ""]
    for k, n in rep["networks"].items():
        lines += [f"## {k} (refinement: {n.get('refinement', 'none')})", "",
                  f"Worst network/raw {_g(n['ratio'])}, network/black {_g(n['black_ratio'])}, "
                  f"image network/raw at 64 spp {_g(n['image_ratio'])}.", "",
                  "| spb | depth | network | raw | black | noise floor | energy mean | "
                  "energy median | raw energy mean | pixels |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in n["rows"]:
            lines.append(f"| {r['spb']} | {r['depth']} | {_g(r['network'])} | {_g(r['raw'])} | "
                         f"{_g(r['black'])} | {_g(r['noise_floor'])} | "
                         f"{_g(r['energy_mean'], '.3f')} | {_g(r['energy_median'], '.3f')} | "
                         f"{_g(r['raw_energy_mean'], '.3f')} | {r['pixels']} |")
        lines += ["", "| spp | network | raw | black | noise floor |", "|---:|---:|---:|---:|---:|"]
        for r in n["image"]:
            lines.append(f"| {r['spp']} | {_g(r['network'])} | {_g(r['raw'])} | "
                         f"{_g(r['black'])} | {_g(r['noise_floor'])} |")
        lines.append("")
    lines += ["| network | refinement | inference (s per megapixel) | training (s) | steps "
              "| device |", "|---|---|---:|---:|---:|---|"]
    for k, n in rep["networks"].items():
        lines.append(f"| {k} | {n.get('refinement', 'none')} | "
                     f"{_g(n['inference_s_per_megapixel'])} | "
                     f"{_g(n['train_seconds'], '.0f')} | {n['steps']} | {n['device']} |")
    return "\n".join(lines) + "\n"


def _png(fig: Any) -> bytes:
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _positive(pts: list[tuple[float, float | None]]) -> list[tuple[float, float]]:
    """Noise-corrected errors can be at or below 0 (the truth's): a log axis shows the rest."""
    return [(x, y) for x, y in pts if y is not None and y > 0]


def figures(rep: dict[str, Any]) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nets = rep["networks"]
    first = next(iter(nets.values()))
    depths = sorted({r["depth"] for r in first["rows"]})
    fig, axes = plt.subplots(1, max(len(depths), 1), figsize=(4 * max(len(depths), 1), 3.2),
                             squeeze=False)
    for ax, d in zip(axes[0], depths, strict=False):
        for k, n in nets.items():
            pts = _positive([(r["spb"], r["network"]) for r in n["rows"] if r["depth"] == d])
            if pts:
                ax.plot(*zip(*pts, strict=True), "o-", label=k)
        for b, style in zip(BASELINES, ("k--", "k:", "k-."), strict=True):
            pts = _positive([(r["spb"], r[b]) for r in first["rows"] if r["depth"] == d])
            if pts:
                ax.plot(*zip(*pts, strict=True), style, label=b)
        ax.set(xscale="log", yscale="log", xlabel="samples per block", title=f"depth {d}")
    axes[0][0].set_ylabel("block error")
    axes[0][-1].legend(fontsize=7)
    out = {"error_vs_spp.png": _png(fig)}
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    for k, n in nets.items():
        pts = _positive([(r["spp"], r["network"]) for r in n["image"]])
        if pts:
            ax.plot(*zip(*pts, strict=True), "o-", label=k)
    for b, style in zip(BASELINES, ("k--", "k:", "k-."), strict=True):
        pts = _positive([(r["spp"], r[b]) for r in first["image"]])
        if pts:
            ax.plot(*zip(*pts, strict=True), style, label=b)
    ax.set(xscale="log", yscale="log", xlabel="samples a pixel", ylabel="image error")
    ax.legend(fontsize=7)
    out["image_error_vs_spp.png"] = _png(fig)
    return out


def write_report(root: Path, name: str, metrics: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The report of the networks that finished (none finished: a report that says so)."""
    if not metrics:
        rep: dict[str, Any] = {"manifest": name, "networks": {}}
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
