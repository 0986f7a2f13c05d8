"""The first-vertex gather: its Monte Carlo modes agree with Mitsuba's ``path`` (z-tests with
power), and a known field gives the known preview and irradiance exactly."""

from __future__ import annotations

import numpy as np
import pytest

from tests.stats import block_z, block_z_passes

RES, BLOCK = 16, 4


def _renders(mi, scene, integrator, seed0: int, k: int, spp: int) -> np.ndarray:
    return np.stack([np.asarray(mi.render(scene, integrator=integrator, spp=spp,
                                          seed=seed0 + i))[..., :3] for i in range(k)])


def _block_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return block_z(a, b, BLOCK)


def _passes(z: np.ndarray) -> bool:
    return block_z_passes(z)


@pytest.fixture(scope="module")
def scenes(mi):
    from tests.render.cornell import cornell

    return {k: cornell(mi, k, RES) for k in ("cornell", "glossy")}


@pytest.mark.parametrize("kind", ["cornell", "glossy"])
def test_traced_radiance_is_path_tracing(mi, scenes, kind):
    """Without a field the radiance gather is a path tracer (NEE and its MIS at the first
    vertex): unbiased against ``path``; the same test rejects a 3 % error (its power)."""
    from pipeline.render.gather import gather_integrator

    scene = scenes[kind]
    path = mi.load_dict({"type": "path", "max_depth": 5})
    a = _renders(mi, scene, gather_integrator(5, "radiance"), 100, 12, 256)
    b = _renders(mi, scene, path, 500, 12, 256)
    assert _passes(_block_z(a, b))
    assert not _passes(_block_z(a * 1.03, b))


@pytest.mark.parametrize("kind", ["cornell", "glossy"])
def test_an_indirect_field_with_nothing_covered_is_unbiased(mi, scenes, kind):
    """An indirect field that covers nothing: every direction traced without its first hit's
    emission, and next-event estimation of every emitter with weight 1: the split of direct
    and indirect light is exact in expectation (z-test against ``path``, with power)."""
    from pipeline.render.gather import FieldLookup, gather_integrator

    p = RES * RES
    empty = FieldLookup.from_numpy(np.zeros((p, 4, 4, 3)), np.zeros((p, 3)) + [0, 0, 1],
                                   np.zeros(p, bool), RES, RES, indirect=True)
    scene = scenes[kind]
    a = _renders(mi, scene, gather_integrator(5, "radiance", empty), 100, 12, 256)
    b = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": 5}), 500, 12, 256)
    assert _passes(_block_z(a, b))
    assert not _passes(_block_z(a * 1.03, b))


def _sky_scene(mi):
    """A diffuse ground under a constant sky, half of the view the sky itself."""
    t = mi.ScalarTransform4f()
    return mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 50,
                   "to_world": t.look_at(origin=[0, 1, 3], target=[0, 0.8, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": RES, "height": RES,
                            "rfilter": {"type": "box"}}},
        "ground": {"type": "rectangle", "to_world": t.rotate([1, 0, 0], -90).scale(20),
                   "bsdf": {"type": "diffuse"}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [0.5, 0.6, 0.9]}}})


def test_the_preview_sees_the_sky(mi):
    """Pixels that see the environment get its radiance (the camera's own view of the sky),
    unbiased against ``path``."""
    from pipeline.render.gather import gather_integrator

    scene = _sky_scene(mi)
    a = _renders(mi, scene, gather_integrator(4, "radiance"), 100, 8, 64)
    b = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": 4}), 500, 8, 64)
    assert a[:, 0].mean() > 0.4  # the top rows are sky
    assert _passes(_block_z(a, b))


def _white_scene(mi):
    """The Cornell box with the surfaces the camera sees turned white Lambertian (albedo 1):
    the radiance they reflect is irradiance / pi."""
    d = mi.cornell_box()
    d["sensor"]["film"].update({"width": RES, "height": RES, "rfilter": {"type": "box"}})
    d["white"] = {"type": "diffuse", "reflectance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
    for name in ("floor", "back", "ceiling", "large-box", "small-box", "red-wall", "green-wall"):
        d[name]["bsdf"] = {"type": "ref", "id": "white"}
    return mi.load_dict(d)


def test_traced_irradiance_is_pi_times_white_radiance(mi):
    """The irradiance gather at a white Lambertian vertex is pi x what ``path`` sees there
    (pixels that see the light directly have no irradiance vertex: left out)."""
    from pipeline.render.firsthit import first_hits
    from pipeline.render.gather import gather_integrator

    scene = _white_scene(mi)
    ys, xs = np.mgrid[0:RES * 4, 0:RES * 4]  # 4 x 4 sub-pixel positions: any sees the light
    hits = first_hits(mi, scene, (np.stack([xs.ravel(), ys.ravel()], -1) + 0.5) / 4, seed=1)
    a = _renders(mi, scene, gather_integrator(5, "irradiance"), 100, 12, 256) / np.pi
    b = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": 5}), 500, 12, 256)
    seen = np.asarray(hits.emitted).max(1).reshape(RES, 4, RES, 4) > 0
    light = seen.any(axis=(1, 3))
    a[:, light], b[:, light] = 0.0, 0.0
    assert _passes(_block_z(a, b))
    assert not _passes(_block_z(a * 1.03, b))


def _constant_field(mi, scene, c: float):
    """A field of constant radiance ``c`` in each pixel centre's own shading frame."""
    from pipeline.render.firsthit import first_hits
    from pipeline.render.gather import FieldLookup

    ys, xs = np.mgrid[0:RES, 0:RES]
    hits = first_hits(mi, scene, np.stack([xs.ravel(), ys.ravel()], -1) + 0.5, seed=1)
    grid = np.full((RES * RES, 4, 4, 3), c, np.float32)
    normals = np.where(hits.valid[:, None], hits.normal, [0.0, 0.0, 1.0])
    return FieldLookup.from_numpy(grid, normals, hits.valid, RES, RES), hits


def test_a_constant_field_gives_pi_c_and_albedo_c(mi, scenes):
    """A constant field ``c`` over the pixel's hemisphere: the irradiance is pi c and a
    diffuse vertex's preview is albedo x c, with no noise (field and cosine lobe sample the
    same density), wherever the pixel's footprint stays on one plane."""
    from pipeline.render.firsthit import first_hits
    from pipeline.render.gather import gather_integrator

    scene, c = scenes["cornell"], 0.7
    field, hits = _constant_field(mi, scene, c)
    # The pixels whose whole footprint (4 x 4 sub-pixel positions) lies on the centre's plane.
    ys, xs = np.mgrid[0:RES * 4, 0:RES * 4]
    sub = first_hits(mi, scene, (np.stack([xs.ravel(), ys.ravel()], -1) + 0.5) / 4, seed=2)
    n_sub = sub.normal.reshape(RES, 4, RES, 4, 3).transpose(0, 2, 1, 3, 4).reshape(-1, 16, 3)
    v_sub = sub.valid.reshape(RES, 4, RES, 4).transpose(0, 2, 1, 3).reshape(-1, 16)
    plane = hits.valid & v_sub.all(1) & (np.einsum("pkc,pc->pk", n_sub, hits.normal)
                                         > 1 - 1e-5).all(1)
    assert plane.sum() > 60
    irr = np.asarray(mi.render(scene, integrator=gather_integrator(5, "irradiance", field),
                               spp=16, seed=3))[..., :3].reshape(-1, 3)
    assert np.abs(irr[plane] / (np.pi * c) - 1.0).max() < 1e-3
    prev = np.asarray(mi.render(scene, integrator=gather_integrator(5, "radiance", field),
                                spp=16, seed=3))[..., :3].reshape(-1, 3)
    assert np.abs(prev[plane] / np.maximum(c * hits.albedo[plane], 1e-6) - 1.0).max() < 1e-3


def test_the_field_must_match_the_film(mi, scenes):
    from pipeline.render.gather import FieldLookup, gather_integrator

    with pytest.raises(ValueError, match="grid must be"):
        FieldLookup.from_numpy(np.zeros((10, 4, 4, 3)), np.zeros((10, 3)) + [0, 0, 1],
                               np.ones(10, bool), RES, RES)
    with pytest.raises(ValueError, match="power of 4"):
        FieldLookup.from_numpy(np.zeros((RES * RES, 3, 3, 3)), np.zeros((RES * RES, 3))
                               + [0, 0, 1], np.ones(RES * RES, bool), RES, RES)
    small = FieldLookup.from_numpy(np.zeros((4, 4, 4, 3)), np.zeros((4, 3)) + [0, 0, 1],
                                   np.ones(4, bool), 2, 2)
    with pytest.raises(Exception) as err:  # Mitsuba wraps the integrator's error
        mi.render(scenes["cornell"], integrator=gather_integrator(5, "irradiance", small),
                  spp=1)
    chain, e = [], err.value
    while e is not None:
        chain.append(str(e))
        e = e.__cause__ or e.__context__
    assert any("the field is 2 x 2" in m for m in chain), chain
    with pytest.raises(ValueError, match="mode"):
        gather_integrator(5, "glossy")
