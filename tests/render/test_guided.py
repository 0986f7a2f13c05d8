"""The guided integrator: unbiased against Mitsuba's ``path`` with bad, good, degenerate guides."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.guiding import LeafDistribution
from pipeline.directions.hierarchy import Hierarchy
from pipeline.directions.square import square_to_local
from tests.stats import block_z, sidak, two_sided_p

RES, BLOCK, DEPTH = 16, 4, 5
RENDERS, SPP = 16, 1024
LIGHT = np.array([0.0, 0.99, 0.01])


@pytest.fixture(scope="module")
def guided(mi):
    """The pixel guide's module, with the ``guided`` integrator registered."""
    from pipeline.render.guided import integrator, pixel

    integrator.register()
    return pixel


def _scene(mi, kind: str):
    from tests.render.cornell import cornell

    return cornell(mi, kind, RES)


def _renders(mi, scene, integrator, seed0: int, k: int = RENDERS, spp: int = SPP) -> np.ndarray:
    return np.stack([np.asarray(mi.render(scene, integrator=integrator, spp=spp, seed=seed0 + i))
                     for i in range(k)])


def _block_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-scores of per-block, per-channel means of two stacks of independent renders."""
    return block_z(a, b, BLOCK)


def _passes(z: np.ndarray, tests: int) -> bool:
    return bool(np.all(np.isfinite(z)) and two_sided_p(z).min() > sidak(0.01, tests))


def _bad_guide(guided, seed: int):
    """Random hierarchy and values, one tilted tile normal for all pixels, random alpha."""
    rng = np.random.default_rng(seed)
    h = Hierarchy.random(rng, max_depth=3, refinements=30)
    values = rng.exponential(size=(RES * RES, h.n_leaves)) * (rng.random(h.n_leaves) < 0.5)
    alpha = np.full(RES * RES, 0.5)
    return guided.PixelGuide.from_numpy(LeafDistribution(h, values), [0.6, -0.3, 0.74], alpha,
                                   RES, RES)


def _good_guide(mi, guided, scene):
    """Tile normal = first-hit normal; leaf values peaked toward the ceiling light."""
    from pipeline.render.firsthit import first_hits

    ys, xs = np.mgrid[0:RES, 0:RES]
    xy = np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1)
    hits = first_hits(mi, scene, xy, seed=3)
    normals = np.where(hits.valid[:, None], hits.normal, [0.0, 0.0, 1.0])
    h = Hierarchy.uniform(2)
    d, iu, iv = h.leaves
    u0, u1, v0, v1 = B.block_bounds(d, iu, iv)
    local = np.stack(square_to_local((u0 + u1) / 2, (v0 + v1) / 2), -1)  # (K, 3)
    p, k = RES * RES, h.n_leaves
    nn = np.repeat(normals, k, axis=0).astype(np.float32)
    ll = np.tile(local, (p, 1)).astype(np.float32)
    w = mi.Frame3f(mi.Vector3f(nn[:, 0], nn[:, 1], nn[:, 2])).to_world(
        mi.Vector3f(ll[:, 0], ll[:, 1], ll[:, 2]))
    w = np.stack([np.asarray(w[i]) for i in range(3)], -1).reshape(p, k, 3)
    to_light = LIGHT - hits.position
    to_light /= np.maximum(np.linalg.norm(to_light, axis=1, keepdims=True), 1e-9)
    values = np.maximum(np.einsum("pkc,pc->pk", w, to_light), 0.0) ** 16
    return guided.PixelGuide.from_numpy(LeafDistribution(h, values), normals, 0.5, RES, RES)


def test_a_scene_xml_can_name_the_integrator(mi, guided):
    scene = mi.load_string("""<scene version="3.0.0">
        <integrator type="guided"><integer name="max_depth" value="4"/></integrator>
        <sensor type="perspective"><transform name="to_world">
            <lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
            <film type="hdrfilm"><integer name="width" value="8"/>
            <integer name="height" value="8"/></film></sensor>
        <emitter type="constant"/><shape type="sphere"/></scene>""")
    assert "GuidedIntegrator" in str(scene.integrator())
    img = np.asarray(mi.render(scene, spp=4))
    assert img.shape[:2] == (8, 8) and np.all(np.isfinite(img)) and img.max() > 0


def test_load_dict_and_properties(mi, guided):
    integrator = mi.load_dict({"type": "guided", "max_depth": 5, "rr_depth": 3})
    assert integrator.max_depth == 5 and integrator.rr_depth == 3
    assert "GuidedIntegrator" in str(integrator)
    scene = _scene(mi, "cornell")
    with pytest.raises(ValueError, match="film"):
        h = Hierarchy.uniform(1)
        integrator.set_guide(guided.PixelGuide.from_numpy(
            LeafDistribution(h, np.ones((4, h.n_leaves))), [0, 0, 1], 0.5, 2, 2))
        integrator.render(scene, spp=1)


@pytest.mark.parametrize("kind", ["cornell", "glossy", "mirror", "biglight"])
def test_unbiased_against_path(mi, guided, kind):
    """Block-wise z-tests: path vs guided with a bad guide, a good guide and alpha = 0."""
    scene = _scene(mi, kind)
    ref = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    good = _good_guide(mi, guided, scene)
    zs = []
    for i, guide in enumerate([_bad_guide(guided, 7), good]):
        integrator.set_guide(guide)
        zs.append(_block_z(_renders(mi, scene, integrator, 2000 + 100 * i), ref))
    good.alpha = mi.Float(np.zeros(RES * RES, np.float32))
    integrator.set_guide(good)
    zs.append(_block_z(_renders(mi, scene, integrator, 3000), ref))
    z = np.stack(zs)
    assert _passes(z, z.size), np.abs(z).max(axis=1)


def test_biased_nee_weight_is_rejected(mi, guided):
    """The test has power: NEE MIS weights that ignore the guide pdf are caught (max |z| ~70
    against a threshold of ~3.7; on the small Cornell light the same bias gives only ~3.8)."""
    scene = _scene(mi, "biglight")
    ref = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    integrator.set_guide(_good_guide(mi, guided, scene))
    integrator._nee_uses_mixture = False
    z = _block_z(_renders(mi, scene, integrator, 4000), ref)
    assert not _passes(z, z.size)


def test_degenerate_guides_finite_and_unbiased(mi, guided):
    """Leaf values all 0, all NaN, or one depth-5 leaf (pdf ~1e6; with floor 0 the other leaves
    have pdf 0): finite images, same block means as path."""
    scene = _scene(mi, "cornell")
    h = Hierarchy.uniform(1)
    for d in range(1, 5):
        h.refine(d, 0, 0)
    assert h.max_depth == 5
    hot = np.zeros(h.n_leaves)
    hot[int(np.flatnonzero(h.leaves[0] == 5)[0])] = 1.0
    p = RES * RES
    cases = [(np.zeros((p, h.n_leaves)), 0.01), (np.full((p, h.n_leaves), np.nan), 0.01),
             (np.tile(hot, (p, 1)), 0.01), (np.tile(hot, (p, 1)), 0.0)]
    assert LeafDistribution(h, hot).pdf(np.array([1e-7]), np.array([1e-7]))[0] > 9e5
    ref = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    zs = []
    for i, (values, floor) in enumerate(cases):
        guide = guided.PixelGuide.from_numpy(LeafDistribution(h, values, floor=floor),
                                        [0.0, 1.0, 0.0], 0.5, RES, RES)
        integrator.set_guide(guide)
        imgs = _renders(mi, scene, integrator, 5000 + 100 * i)
        assert np.all(np.isfinite(imgs)), i
        zs.append(_block_z(imgs, ref))
    z = np.stack(zs)
    assert _passes(z, z.size), np.abs(z).max(axis=1)


@pytest.mark.parametrize("kind", ["cornell", "biglight"])
def test_no_nee_unbiased_against_path(mi, guided, kind):
    """NEE off (every light found by sampled directions, full emission): the same block means
    as path with NEE, unguided and with a bad guide."""
    scene = _scene(mi, kind)
    ref = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH, "nee": False})
    assert "nee = False" in str(integrator)
    zs = [_block_z(_renders(mi, scene, integrator, 6000), ref)]
    integrator.set_guide(_bad_guide(guided, 11))
    zs.append(_block_z(_renders(mi, scene, integrator, 6100), ref))
    z = np.stack(zs)
    assert _passes(z, z.size), np.abs(z).max(axis=1)


def test_no_nee_is_noisier_on_a_small_light(mi, guided):
    """The switch does something: without NEE the Cornell light is found by BSDF samples only,
    and the per-render variance grows (about 2x at these seeds)."""
    scene = _scene(mi, "cornell")
    on = _renders(mi, scene, mi.load_dict({"type": "guided", "max_depth": DEPTH}), 7000, 8, 64)
    off = _renders(mi, scene, mi.load_dict({"type": "guided", "max_depth": DEPTH, "nee": False}),
                   7100, 8, 64)
    assert off.var(0).mean() > 1.5 * on.var(0).mean()


def test_coherent_picks_know_each_lanes_pixel_and_sample(mi, guided):
    """The coherent choice rests on ADIntegrator's layout, lane = pixel * spp + sample."""
    scene = _scene(mi, "cornell")
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    integrator.set_guide(_bad_guide(guided, 3))
    spp = 8
    sensor = scene.sensors()[0]
    sampler, spp = integrator.prepare(sensor, 0, spp, [])
    integrator.sample_rays(scene, sensor, sampler)
    lanes = np.arange(RES * RES * spp)
    assert np.array_equal(np.asarray(integrator._pixel), lanes // spp)
    assert np.array_equal(np.asarray(integrator._sample_index), lanes % spp)


@pytest.mark.parametrize("coherent", [True, False])
def test_coherent_and_coin_picks_at_few_samples(mi, guided, coherent):
    """At 4 spp and alpha 0.45 a pixel's first sample takes the guide (a share of 0.25) or a
    coin does: both unbiased. Mixing with alpha instead of the share the picks realize is
    caught (the test has power)."""
    scene = _scene(mi, "biglight")
    ref = _renders(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    integrator.coherent = coherent
    guide = _good_guide(mi, guided, scene)
    guide.alpha = mi.Float(np.full(RES * RES, 0.45, np.float32))
    integrator.set_guide(guide)
    z = _block_z(_renders(mi, scene, integrator, 8000, k=64, spp=4), ref)
    assert _passes(z, z.size), np.abs(z).max()
    if coherent:
        integrator._mixture_uses_share = False
        z = _block_z(_renders(mi, scene, integrator, 8100, k=64, spp=4), ref)
        assert not _passes(z, z.size), np.abs(z).max()
