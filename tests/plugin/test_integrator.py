"""The ``learned_guiding`` plugin: a scene XML names it, it prepares its guide once, and its
images have path's block means (a z-test at fixed seeds)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.stats import block_z, sidak, two_sided_p

RES, BLOCK, DEPTH = 16, 4, 5


@pytest.fixture(scope="module")
def plugin(mi):
    from pipeline.plugin import register

    register()
    return mi


def _stack(mi, scene, integrator, seed0: int, k: int = 16, spp: int = 512) -> np.ndarray:
    return np.stack([np.asarray(mi.render(scene, integrator=integrator, spp=spp, seed=seed0 + i))
                     for i in range(k)])


def _block_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return block_z(a, b, BLOCK)


@pytest.mark.slow
def test_a_scene_xml_names_the_plugin(plugin):
    mi = plugin
    scene = mi.load_string(f"""<scene version="3.0.0">
        <integrator type="learned_guiding"><integer name="max_depth" value="4"/>
            <boolean name="nee" value="false"/><float name="alpha_max" value="0.4"/>
        </integrator>
        <sensor type="perspective"><transform name="to_world">
            <lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
            <film type="hdrfilm"><integer name="width" value="{RES}"/>
            <integer name="height" value="{RES}"/></film></sensor>
        <emitter type="constant"/><shape type="sphere"/>
        <shape type="rectangle"><transform name="to_world"><scale value="4"/>
            <translate z="-1.5"/></transform></shape></scene>""")
    integrator = scene.integrator()
    assert "LearnedGuidingIntegrator" in str(integrator) and "nee = False" in str(integrator)
    img = np.asarray(mi.render(scene, spp=4))
    assert img.shape[:2] == (RES, RES) and np.all(np.isfinite(img)) and img.max() > 0
    stats = dict(integrator.stats)
    assert stats["steps"] > 0 and stats["samples_per_pixel"] > 0
    assert 0 < stats["alpha_mean"] <= 0.4
    mi.render(scene, spp=4)  # the same scene and film: the guide is kept
    assert integrator.stats["preprocess_s"] == stats["preprocess_s"]


@pytest.mark.slow
def test_unbiased_against_path(plugin):
    """Block-wise z-tests on the Cornell box, NEE on and off, against Mitsuba's path."""
    from tests.render.cornell import cornell

    mi = plugin
    scene = cornell(mi, "cornell", RES)
    ref = _stack(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 100)
    zs = []
    for i, nee in enumerate((True, False)):
        integrator = mi.load_dict({"type": "learned_guiding", "max_depth": DEPTH, "nee": nee,
                                   "seed": 3})
        zs.append(_block_z(_stack(mi, scene, integrator, 200 + 100 * i), ref))
        assert integrator.stats["alpha_mean"] > 0  # it guides
    z = np.stack(zs)
    assert np.all(np.isfinite(z)) and two_sided_p(z).min() > sidak(0.01, z.size), \
        np.abs(z).max(axis=1)
