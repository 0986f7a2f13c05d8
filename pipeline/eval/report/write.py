"""``write_report``: every file of a scene's report, each written atomically, under one folder.

- ``images/<name>.exr`` (the largest budget; ``images/<name>.b<k>.exr`` budget k's, the first
  repeat's): float32 RGB, layer "rgb" (channels rgb.R, rgb.G, rgb.B; read back with
  ``pipeline.storage.exr.read_layer(path, "rgb")``). Non-finite pixels are written as 0 (EXR
  writes refuse them) and counted in ``report["figures"]["nonfinite_pixels"]``.
- ``images/<name>.png``: tone-mapped 8-bit sRGB (``pipeline.imaging.tonemap``), the same for
  every method and the reference (``images/reference.*``).
- ``errors/<name>.png``, ``guides/<name>.png``, ``error_vs_time.png``: the figures (``figures``);
  with applications, ``error_vs_time_<application>.png`` and ``side_by_side_<application>.png``
  (each method's image over its false-colour error, beside the application's reference).
- ``report.md``: the summary (``markdown``).
- ``report.html`` and ``view/<name>[.b<k>].js``: the viewer and each image's pixels for it
  (``html``), every budget's image of a method beside the largest's.
- ``report.json``: last, so that its presence means the report is complete.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.metrics import nonfinite_pixels, relative_error_image
from pipeline.eval.report.data import REFERENCE, check_name
from pipeline.eval.report.figures import (
    ERROR_COLORMAP,
    ERROR_RANGE,
    EXR_LAYER,
    GUIDE_COLORMAP,
    GUIDE_PX,
    TONEMAP,
    error_vs_time,
    false_colour,
    guide_image,
    guide_range,
    side_by_side,
)
from pipeline.eval.report.html import view_key, write_scene_page, write_view_data
from pipeline.eval.report.markdown import markdown
from pipeline.imaging import NONFINITE_RGB, tonemap
from pipeline.storage.atomic import atomic_write_json, atomic_write_text
from pipeline.storage.exr import write_exr
from pipeline.storage.images import write_image


def _rgb(name: str, image: Any) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.size == 0:
        raise ValueError(f"image {name!r}: expected (H, W, 3), got shape {arr.shape}")
    return arr


def write_report(out_dir: str | Path, report: Mapping[str, Any], images: Mapping[str, np.ndarray],
                 reference: np.ndarray, guide_squares: Mapping[str, np.ndarray],
                 pixel: tuple[int, int], references: Mapping[str, np.ndarray] | None = None,
                 image_reference: Mapping[str, str] | None = None,
                 budget_images: Mapping[str, Mapping[int, np.ndarray]] | None = None
                 ) -> dict[str, Any]:
    """Write the report of one scene under ``out_dir`` (files in the module docstring).

    ``images``: name -> (H, W, 3) final image of the method; ``reference``: (H, W, 3), finite;
    ``guide_squares``: name -> (R, R) non-negative density at ``pixel`` = (x, y). Everything is
    checked before anything is written. Returns the dict written to report.json: ``report`` with
    "pixel" and "figures" (colour scales, non-finite pixel counts) added.

    ``references``: further reference images by name (e.g. "reference-irradiance"), written
    as the reference is; ``image_reference``: method name -> the reference its error image is
    against (default ``reference``). ``budget_images``: name -> budget index -> the method's
    image at that smaller budget (``images/<name>.b<index>.exr``; ``images`` holds the largest
    budget's). With ``report["applications"]``, each application gets
    its own ``error_vs_time`` plot (``error_vs_time_<application>.png``; the renders keep
    ``error_vs_time.png``).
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
        check_name(name)
        if _rgb(name, image).shape != reference.shape:
            raise ValueError(f"image {name!r} has shape {np.shape(image)}, the reference "
                             f"{reference.shape}")
    all_refs = {REFERENCE: reference}
    for name, img in (references or {}).items():
        arr = _rgb(name, img)
        if arr.shape != reference.shape or not np.all(np.isfinite(arr)):
            raise ValueError(f"reference {name!r} must be finite and shaped as the reference")
        all_refs[name] = arr
    against = {name: (image_reference or {}).get(name, REFERENCE) for name in images}
    for name, ref_name in against.items():
        if ref_name not in all_refs:
            raise ValueError(f"image {name!r}: no reference {ref_name!r}")
    earlier: dict[str, dict[int, np.ndarray]] = {}
    n_budgets = len(report["budgets"])
    for name, by_budget in (budget_images or {}).items():
        if name not in images:
            raise ValueError(f"image {name!r} at a smaller budget, but none at the largest")
        for k, image in by_budget.items():
            if not 0 <= int(k) < n_budgets - 1 or _rgb(name, image).shape != reference.shape:
                raise ValueError(f"image {name!r} at budget index {k}: expected an index below "
                                 f"{n_budgets - 1} and the reference's shape {reference.shape}")
            earlier.setdefault(name, {})[int(k)] = np.asarray(image, dtype=np.float32)
    squares: dict[str, np.ndarray] = {}
    for name, square in guide_squares.items():
        check_name(name)
        sq = np.asarray(square, dtype=np.float64)
        if sq.ndim != 2 or sq.shape[0] != sq.shape[1] or sq.size == 0:
            raise ValueError(f"guide square {name!r}: expected (R, R), got shape {sq.shape}")
        if not np.all(np.isfinite(sq)) or np.any(sq < 0):
            raise ValueError(f"guide square {name!r} has negative or non-finite densities")
        squares[name] = sq
    names = list(report["methods"])
    names += [n for n in list(images) + list(squares) if n not in names]
    names = [n for n in names if n in images or n in squares]

    vrange = guide_range(squares)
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

    def method_image(key: str, arr: np.ndarray) -> None:
        """A method's EXR (non-finite pixels as 0) and the viewer's pixels (kept as they are)."""
        write_exr(out / "images" / f"{key}.exr",
                  {EXR_LAYER: np.where(np.isfinite(arr), arr, np.float32(0.0))})
        write_view_data(out, key, arr)

    ref_shown = {ref_name: tonemap(ref_img) for ref_name, ref_img in all_refs.items()}
    for ref_name, ref_img in all_refs.items():
        write_exr(out / "images" / f"{ref_name}.exr", {EXR_LAYER: ref_img.astype(np.float32)})
        write_image(out / "images" / f"{ref_name}.png", ref_shown[ref_name])
        write_view_data(out, ref_name, ref_img)
    shown: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # name -> (tone-mapped, error)
    for name, image in images.items():
        arr = np.asarray(image, dtype=np.float32)
        method_image(name, arr)
        err = relative_error_image(arr, all_refs[against[name]])
        shown[name] = (tonemap(arr), false_colour(err, *ERROR_RANGE, ERROR_COLORMAP))
        write_image(out / "images" / f"{name}.png", shown[name][0])
        write_image(out / "errors" / f"{name}.png", shown[name][1])
    for name, by_budget in earlier.items():
        for k, arr in by_budget.items():
            method_image(view_key(name, k), arr)
    for name, sq in squares.items():
        write_image(out / "guides" / f"{name}.png", guide_image(sq, vrange))
    apps = report.get("applications") or {}
    if apps:
        written["figures"]["error_vs_time"] = {}
        written["figures"]["side_by_side"] = {}
        for app, info in apps.items():
            file = "error_vs_time.png" if app == "render" else f"error_vs_time_{app}.png"
            written["figures"]["error_vs_time"][app] = file
            error_vs_time(out / file, written, info["methods"], app)
            ref_name = info.get("reference_image", REFERENCE)
            cols = [(ref_name, ref_shown[ref_name], None)]
            cols += [(n, *shown[n]) for n in info["methods"] if n in shown]
            file = f"side_by_side_{app}.png"
            written["figures"]["side_by_side"][app] = file
            side_by_side(out / file, f"{report['scene']}: {app}", cols)
    else:
        error_vs_time(out / "error_vs_time.png", written)
    atomic_write_text(out / "report.md",
                      markdown(written, names, set(images), set(squares), nonfinite))
    write_scene_page(out, written)
    atomic_write_json(out / "report.json", written)
    return written
