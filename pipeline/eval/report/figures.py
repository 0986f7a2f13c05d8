"""The figures of a scene's report: false-colour error and guide images, rMSE against time.

- error images: per-pixel rMSE on a log scale over the fixed range ``ERROR_RANGE``, colour map
  ``ERROR_COLORMAP``, native resolution;
- guide images: a guide's density over the chosen pixel's square (rows u, columns v), log scale
  over ``GUIDE_DECADES`` decades below the largest density of all methods, ``GUIDE_COLORMAP``,
  upscaled by nearest neighbour to ``GUIDE_PX`` pixels square;
- ``error_vs_time``: rMSE against measured time, log-log, one curve per method.

Non-finite values are ``NONFINITE_RGB`` (magenta) in every image, as in the tone-mapped ones.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.eval.report.data import number
from pipeline.imaging import NONFINITE_RGB
from pipeline.storage.atomic import atomic_write_bytes

EXR_LAYER = "rgb"
TONEMAP = "reinhard-luminance, srgb"
ERROR_RANGE = (1e-4, 1e1)
ERROR_COLORMAP = "inferno"
GUIDE_COLORMAP = "viridis"
GUIDE_DECADES = 4
GUIDE_PX = 256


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


def guide_range(squares: Mapping[str, np.ndarray]) -> tuple[float, float] | None:
    """The colour scale of the guide images: ``GUIDE_DECADES`` below the largest density of
    all of them (None if all are 0)."""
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


def error_vs_time(path: Path, report: Mapping[str, Any], names: list[str] | None = None,
                  application: str | None = None) -> None:
    """The rMSE-against-time plot of ``report`` (its methods ``names``; None: all) as a PNG at
    ``path``: points with an rMSE of inf, NaN or 0 are not plotted and the legend says how
    many; the reference's own rMSE estimate (``application``'s, if given) is a dashed line."""
    fig = Figure(figsize=(6.4, 4.8), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    plotted = 0
    for name, entries in report["methods"].items():
        if names is not None and name not in names:
            continue
        # Over repeats the curve is the mean rMSE (a user's expected error) at the mean time.
        pts = [(number(e.get("time_s")), number((e.get("comparison") or {}).get("rmse_mean",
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
    if application is not None and application in (report.get("applications") or {}):
        ref = report["applications"][application]["reference"]
    ref_err = number(ref.get("rmse_estimate"))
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
    what = "" if application in (None, "render") else f" ({application})"
    ax.set_title(f"{report['scene']}{what}: rMSE against time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def side_by_side(path: Path, title: str, columns: list[tuple[str, np.ndarray,
                                                            np.ndarray | None]]) -> None:
    """One PNG with a column per ``(label, tone-mapped image, false-colour error or None)``:
    the images on the top row, their errors under them (the reference has none)."""
    n = len(columns)
    h, w = columns[0][1].shape[:2]
    scale = max(1.0, 160.0 / max(w, 1))
    fig = Figure(figsize=(n * w * scale / 100 + 0.2 * n, 2 * h * scale / 100 + 0.9), dpi=100)
    FigureCanvasAgg(fig)
    for j, (label, image, error) in enumerate(columns):
        for i, img in enumerate((image, error)):
            ax = fig.add_subplot(2, n, i * n + j + 1)
            ax.set_axis_off()
            if img is not None:
                ax.imshow(img, interpolation="nearest")
            if i == 0:
                ax.set_title(label, fontsize="small")
    fig.suptitle(f"{title}; bottom: relative error, log {ERROR_RANGE[0]:g} .. "
                 f"{ERROR_RANGE[1]:g}", fontsize="small")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
