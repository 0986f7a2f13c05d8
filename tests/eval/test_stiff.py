"""Stiff and extreme cases through the harness's guides: finite, unbiased, rMSE defined.

A tiny 1e5-radiance light (the SPPM "box" kind of scene), a near-black scene, grazing views, a
mirror at the first hit, and a scene with background-only and emitter-only pixels. Each is
rendered by ``pt`` (the reference rounds) and by the oracle-d3 and SD-tree guides, in rounds;
every image must be finite, pass the report's unbiasedness test and have a finite rMSE against
the reference. (Depth-5 leaves with pdf values near 1e6 are in ``tests/render/test_guided.py``.)
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.eval.test_methods import pixel_integrator, rounds, sdtree_integrator

RES, DEPTH = 16, 5


def _box(mi, kind: str):
    d = mi.cornell_box()
    d["sensor"]["film"].update({"width": RES, "height": RES, "rfilter": {"type": "box"}})
    t = mi.ScalarTransform4f()
    if kind == "tiny-light":
        d["light"]["to_world"] = (t.translate([0, 0.99, 0]) @ t.rotate([1, 0, 0], 90)
                                  @ t.scale([0.01, 0.01, 1]))
        d["light"]["emitter"]["radiance"]["value"] = [1e5, 1e5, 1e5]
    elif kind == "near-black":
        d["light"]["emitter"]["radiance"]["value"] = [1e-6, 1e-6, 1e-6]
        for k in ("floor", "ceiling", "back", "red-wall", "green-wall"):
            d[k]["bsdf"] = {"type": "diffuse", "reflectance": 0.02}
    elif kind == "grazing":
        d["sensor"]["to_world"] = t.look_at(origin=[0.0, -0.97, 3.0], target=[0.0, -1.0, -1.0],
                                           up=[0, 1, 0])
    elif kind == "mirror-first":
        d["back"]["bsdf"] = {"type": "conductor"}
        d["floor"]["bsdf"] = {"type": "conductor"}
    return mi.load_dict(d)


def _open(mi):
    """A floor under a constant sky, a lit sphere emitter in view, half of the view empty."""
    t = mi.ScalarTransform4f()
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 50,
                   "to_world": t.look_at(origin=[0, 1.0, 4], target=[0, 0.6, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": RES, "height": RES,
                            "rfilter": {"type": "box"}}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.3, 0.4, 0.6]}},
        "floor": {"type": "rectangle", "to_world": t.rotate([1, 0, 0], -90) @ t.scale(3),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb",
                                                              "value": [0.7, 0.6, 0.5]}}},
        "lamp": {"type": "sphere", "center": [0.4, 0.5, 0], "radius": 0.25,
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [20, 16, 12]}}},
        "ball": {"type": "sphere", "center": [-0.6, 0.4, 0.3], "radius": 0.4,
                 "bsdf": {"type": "roughplastic", "alpha": 0.2}},
    })


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["tiny-light", "near-black", "grazing", "mirror-first", "open"])
def test_stiff_scene(mi, kind):
    from pipeline.eval.metrics import rmse, unbiasedness_test
    from pipeline.eval.pilot import pilot_guides
    from pipeline.render.firsthit import first_hits
    from pipeline.render.guided.integrator import register

    register()
    scene = _open(mi) if kind == "open" else _box(mi, kind)
    if kind == "open":  # the scene has the pixels it is meant to have
        ys, xs = np.mgrid[0:RES, 0:RES]
        h = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), 1)
        assert (~h.valid & (h.emitted.sum(1) > 1.0)).sum() > 0  # emitter-only pixels
        assert (~h.valid & (h.emitted.sum(1) < 1.0)).sum() > 0  # background-only pixels
    ref = rounds(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000, spp=256)
    g = pilot_guides(mi, scene, [3], 1, DEPTH, seed=4)[3]
    assert np.all(np.isfinite(g.values)) and np.all(np.isfinite(g.alpha))
    sd, _ = sdtree_integrator(mi, scene, passes=3)
    level = 1.0 - 0.99 ** 0.5
    for i, integrator in enumerate([pixel_integrator(mi, g), sd]):
        r = rounds(mi, scene, integrator, 2000 + 100 * i, spp=256)
        assert np.all(np.isfinite(r.stacked())), kind
        t = unbiasedness_test(r, ref, block=4, alpha=level)
        assert t["passed"] and t["nonfinite"] == 0, (kind, i, t)
        assert np.isfinite(rmse(r.mean, ref.mean)), kind
