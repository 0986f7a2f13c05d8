"""Pilot (not a stage): how much of a field method's error is the pixel footprint.

A per-pixel field lives at the pixel centre's first vertex, while the image averages the whole
footprint: where the footprint spans two surfaces (an edge, a depth step, a shadow boundary on
a silhouette) the centre's field is the wrong one for part of it. For each scene report folder
given, the pixels are split into those whose footprint lies on the centre's surface (4 x 4
sub-pixel rays: all found a vertex, normals within 1e-3 and depths within 2 % of the centre's)
and the others, and each method's rMSE (against its application's reference) is given on both,
and on the one-surface pixels whose centre's vertex has a glossy lobe and those whose has not.
Prints JSON.

    PYTHONPATH=. python tools/pilots/footprint.py runs/applications/eval/*/
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def load(folder: Path, rep: dict):
    """(mi, the report's scene): its imported ``scene/scene.xml``, or the built-in Cornell box
    at the report's resolution with the evaluation's box filter."""
    from pipeline.render.scenes import load_scene
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba("llvm_ad_rgb")
    if (folder / "scene" / "scene.xml").is_file():
        return mi, load_scene(str(folder / "scene" / "scene.xml"))
    d = mi.cornell_box()
    w, h = rep["resolution"]
    d["sensor"]["film"].update({"width": w, "height": h, "rfilter": {"type": "box"}})
    return mi, mi.load_dict(d)


def plane_pixels(mi, scene, sub: int = 4) -> np.ndarray:
    """(H, W) bool: the footprint lies on the centre's surface."""
    from pipeline.render.firsthit import first_hits

    w, h = (int(x) for x in scene.sensors()[0].film().size())
    ys, xs = np.mgrid[0:h, 0:w]
    centre = first_hits(mi, scene, np.stack([xs.ravel(), ys.ravel()], -1) + 0.5, seed=1)
    ys, xs = np.mgrid[0:h * sub, 0:w * sub]
    hits = first_hits(mi, scene, (np.stack([xs.ravel(), ys.ravel()], -1) + 0.5) / sub, seed=2)

    def per_pixel(a: np.ndarray) -> np.ndarray:
        a = a.reshape(h, sub, w, sub, *a.shape[1:])
        return np.moveaxis(a, 2, 1).reshape(h * w, sub * sub, *a.shape[4:])

    n, v, d = per_pixel(hits.normal), per_pixel(hits.valid), per_pixel(hits.depth)
    same_n = np.einsum("pkc,pc->pk", n, centre.normal) > 1 - 1e-3
    same_d = np.abs(d - centre.depth[:, None]) < 0.02 * np.maximum(centre.depth[:, None], 1e-6)
    return (centre.valid & (v & same_n & same_d).all(1)).reshape(h, w)


def glossy_pixels(mi, scene) -> np.ndarray:
    """(H, W) bool: the pixel centre's first non-specular vertex has a glossy lobe."""
    import drjit as dr

    from pipeline.render.firsthit import first_vertex

    w, h = (int(x) for x in scene.sensors()[0].film().size())
    ys, xs = np.mgrid[0:h, 0:w]
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(1, w * h)
    uv = mi.Point2f(mi.Float(((xs.ravel() + 0.5) / w).astype(np.float32)),
                    mi.Float(((ys.ravel() + 0.5) / h).astype(np.float32)))
    fv = first_vertex(mi, scene, uv, sampler)
    glossy = fv.found & mi.has_flag(fv.si.bsdf().flags(), mi.BSDFFlags.Glossy)
    dr.eval(glossy)
    return np.asarray(glossy).astype(bool).reshape(h, w)


def _mean(err: np.ndarray, mask: np.ndarray) -> float | None:
    return float(err[mask].mean()) if mask.any() else None


def split_errors(folder: Path) -> dict:
    from pipeline.eval.metrics import relative_error_image
    from pipeline.storage.exr import read_layer

    rep = json.loads((folder / "report.json").read_text())
    mi, scene = load(folder, rep)
    plane, glossy = plane_pixels(mi, scene), glossy_pixels(mi, scene)
    out = {"scene": rep["scene"], "plane_share": float(plane.mean()),
           "glossy_share": float(glossy.mean()), "methods": {}}
    for info in (rep.get("applications") or {}).values():
        ref = read_layer(folder / "images" / f"{info['reference_image']}.exr", "rgb")
        for name in info["methods"]:
            err = relative_error_image(read_layer(folder / "images" / f"{name}.exr", "rgb"), ref)
            out["methods"][name] = {"plane": _mean(err, plane), "edge": _mean(err, ~plane),
                                    "plane_glossy": _mean(err, plane & glossy),
                                    "plane_not_glossy": _mean(err, plane & ~glossy),
                                    "all": float(err.mean())}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", type=Path, nargs="+", help="eval-scene report folders")
    args = p.parse_args()
    print(json.dumps([split_errors(f) for f in args.folders], indent=1))


if __name__ == "__main__":
    main()
