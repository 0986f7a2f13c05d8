"""Every guided method of the harness is unbiased, and the per-pixel selection gets out of the way.

Each method's guide is built the way ``eval-scene`` builds it (``pilot`` guides for the oracle and
``samples``; a briefly trained SD-tree), rendered in independent rounds on small images at high
spp, and compared with Mitsuba's ``path`` by the report's own test
(``metrics.unbiasedness_test``: Welch t over pixel blocks, Sidak level, false-alarm rate 1 %).
Scenes: diffuse, glossy, textured, mirror/glass (Cornell box variants).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.render.cornell import cornell

RES, DEPTH, ROUNDS, SPP = 16, 5, 8, 512


@pytest.fixture(scope="module")
def guided(mi):
    from pipeline.render.guided import integrator

    integrator.register()
    return integrator


def rounds(mi, scene, integrator, seed0: int, k: int = ROUNDS, spp: int = SPP):
    from pipeline.eval.metrics import Rounds

    return Rounds(np.stack([np.asarray(mi.render(scene, integrator=integrator, spp=spp,
                                                 seed=seed0 + i))[..., :3] for i in range(k)]))


def pixel_integrator(mi, guide, alpha=None, vertex=False):
    from pipeline.render.guided.pixel import PixelGuide

    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    a = guide.alpha if alpha is None else np.where(guide.valid, alpha, 0.0)
    integrator.set_guide(PixelGuide.from_numpy(guide.distribution(), guide.normals, a,
                                               guide.width, guide.height, vertex_frame=vertex))
    return integrator


def sdtree_integrator(mi, scene, passes: int = 4, all_vertices: bool = True,
                      learn_alpha: bool = True, guide_depth: int = 3):
    """The sdtree method's integrator after ``passes`` training passes: learned alpha (few
    records suffice here) and ``guide_depth`` as the method's defaults, or Mueller's fixed 0.5."""
    from pipeline.eval.sdtree.method import training_pass
    from pipeline.render.guided.sdtree.direction_guide import SDTreeDirectionGuide
    from pipeline.render.guided.sdtree.guide_dr import SDTreeGuideDr
    from pipeline.render.guided.sdtree.tree import SDTree

    integrator = mi.load_dict({"type": "guided", "max_depth": DEPTH})
    integrator.guide_depth = guide_depth
    tree = SDTree.from_scene(scene, c=200.0, min_alpha_records=16)
    for k in range(passes):
        training_pass(mi, scene, integrator, 1 << k, 100 + k, tree, all_vertices,
                      learn_alpha=learn_alpha)
        tree.refine(k)
        g = SDTreeGuideDr(tree)
        integrator.set_guide(SDTreeDirectionGuide(g, g.alpha if learn_alpha else 0.5,
                                                  all_vertices))
    return integrator, tree


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["diffuse", "glossy", "textured", "mirror"])
def test_guided_methods_are_unbiased(mi, guided, kind):
    from pipeline.eval.metrics import unbiasedness_test
    from pipeline.eval.pilot import pilot_guides

    scene = cornell(mi, kind)
    ref = rounds(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    guides = pilot_guides(mi, scene, [1, 2], 2, DEPTH, seed=5)
    samples = pilot_guides(mi, scene, [2], 1, DEPTH, seed=6)[2]
    sd, tree = sdtree_integrator(mi, scene)
    assert tree.n_leaves > 1  # it did learn a spatial structure
    learned = sd._guide.alpha[sd._guide.tree.trained]
    assert np.any(learned != 0.5)  # and selection probabilities of its own
    sd_all, _ = sdtree_integrator(mi, scene, learn_alpha=False, guide_depth=0)
    sd1, _ = sdtree_integrator(mi, scene, all_vertices=False, learn_alpha=False)
    tiles = pilot_guides(mi, scene, [2], 2, DEPTH, seed=5, target="L", frame="tile", tile=4,
                         alpha_z=2.0)[2]
    methods = {"oracle-d1": pixel_integrator(mi, guides[1]),
               "oracle-d2": pixel_integrator(mi, guides[2]),
               "oracle-d2-vertex": pixel_integrator(mi, guides[2], vertex=True),
               "oracle-d2-L-tile-z2": pixel_integrator(mi, tiles),
               "samples": pixel_integrator(mi, samples), "sdtree": sd,
               "sdtree-all-0.5": sd_all, "sdtree-first": sd1}
    # Several methods tested together: Sidak over the methods too.
    level = 1.0 - 0.99 ** (1 / len(methods))
    for i, (name, integrator) in enumerate(methods.items()):
        r = rounds(mi, scene, integrator, 2000 + 100 * i)
        t = unbiasedness_test(r, ref, block=4, alpha=level)
        assert t["passed"] and t["nonfinite"] == 0, (name, t)
        assert np.all(np.isfinite(r.mean))


@pytest.mark.slow
def test_unbiasedness_test_rejects_a_biased_guided_estimator(mi, guided):
    """Power: NEE weights that ignore the guide's pdf (biased) fail the same test."""
    from pipeline.eval.metrics import unbiasedness_test
    from pipeline.eval.pilot import pilot_guides

    scene = cornell(mi, "biglight")
    ref = rounds(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator = pixel_integrator(mi, pilot_guides(mi, scene, [2], 2, DEPTH, seed=5)[2], 0.5)
    integrator._nee_uses_mixture = False
    r = rounds(mi, scene, integrator, 3000)
    t = unbiasedness_test(r, ref, block=4, alpha=0.01)
    assert not t["passed"], t
    # And with the eval's floor (the reference's variance per sample at the method's spp).
    t = unbiasedness_test(r, ref, block=4, alpha=0.01, spp=(ROUNDS * SPP, ROUNDS * SPP))
    assert not t["passed"], t


def test_selection_gets_out_of_the_way_on_a_polished_floor(mi):
    """Near-specular floor pixels: BSDF sampling already follows the integrand: alpha = 0."""
    from pipeline.eval.pilot import pilot_guides
    from pipeline.render.firsthit import first_hits

    res = 24
    scene = cornell(mi, "polished", res)
    g = pilot_guides(mi, scene, [2], 2, DEPTH, seed=9)[2]
    ys, xs = np.mgrid[0:res, 0:res]
    hits = first_hits(mi, scene, np.stack([xs.ravel() + 0.5, ys.ravel() + 0.5], -1), seed=1)
    floor = hits.valid & (hits.normal[:, 1] > 0.99) & (hits.position[:, 1] < -0.98)
    walls = hits.valid & ~floor
    assert floor.sum() > 20 and walls.sum() > 20
    assert np.mean(g.alpha[floor] == 0) > 0.9, g.alpha[floor]
    assert np.mean(g.alpha[walls] > 0) > 0.5  # diffuse walls do take the guide


def test_selection_off_where_nee_does_all_the_work(mi):
    """max_depth 2 (direct light only) with a small light: the target is what NEE leaves, ~0."""
    from pipeline.eval.pilot import pilot_guides

    scene = cornell(mi, "diffuse", 16)
    direct = pilot_guides(mi, scene, [2], 2, 2, seed=9)[2]
    full = pilot_guides(mi, scene, [2], 2, DEPTH, seed=9)[2]
    assert direct.stats["alpha_mean"] < 0.5 * full.stats["alpha_mean"], (direct.stats,
                                                                          full.stats)


def test_the_gate_sends_a_guide_that_cannot_help_to_path(mi, guided):
    """alpha 0 everywhere: Mitsuba's path, nothing built, nothing probed. A helpful guide
    (diffuse Cornell box, whose variance the first bounce carries) is predicted below 1 from the
    reference's pt variance, and a prediction from the probe's own path rounds agrees with it
    within a factor; a guide predicted to add variance goes to path unbuilt."""
    from dataclasses import replace

    from pipeline.eval.context import EvalContext
    from pipeline.eval.methods import gate
    from pipeline.eval.metrics import luminance_variance
    from pipeline.render.guided.integrator import guided_integrator

    scene = cornell(mi, "diffuse", 16)
    ec = EvalContext(mi, scene, DEPTH, 3, (8, 8))
    guide = ec.oracle_guides(ec.guide)[2]
    built = []

    def build():
        built.append(1)
        return guided_integrator(ec.max_depth, guide.pixel_guide())

    off = replace(guide, alpha=np.zeros_like(guide.alpha))
    integ, why, prior = gate(ec, off, build)
    assert why["gate"] == "path" and prior == [] and not built
    assert type(integ).__name__ != "GuidedIntegrator"
    ref = rounds(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 10, k=8, spp=256)
    ec.pt_variance, ec.ref_luminance = luminance_variance(ref.stacked(), 256)
    integ, why, prior = gate(ec, guide, build, given=True)
    assert why["gate_variance_from"] == "reference" and why["predicted_variance_ratio"] < 0.9
    assert built and "cost_ratio" in why
    assert prior and all(img.shape == (16, 16, 3) for _, img in prior)
    assert why["gate_waste_s"] >= why["gate_build_s"] > 0
    # The measured cost stays with the scene: a later gate whose predicted gain it beats
    # goes to path without building, compiling or probing the guide.
    key = f"gate:cost_ratio:{guide.frame}"
    assert ec.shared[key] == why["cost_ratio"]
    built.clear()
    ec.shared[key] = 1.0 / why["predicted_variance_ratio"] + 0.01  # a slower integrator
    integ, cached, prior = gate(ec, guide, build, given=True)
    assert cached["gate"] == "path" and cached["cost_ratio_cached"] and not built
    assert prior == [] and type(integ).__name__ != "GuidedIntegrator"
    ec.shared[key] = why["cost_ratio"]
    _, probe, _ = gate(ec, guide, build)
    assert probe["gate_variance_from"] == "probe"
    assert 0.5 < probe["predicted_variance_ratio"] / why["predicted_variance_ratio"] < 2.0
    built.clear()
    worse = replace(guide, var_guided=1.2 * guide.var_bsdf)  # a pilot that predicts a loss
    _, why, _ = gate(ec, worse, build, given=True)
    assert why["predicted_variance_ratio"] > 1.0
    assert why["gate"] == "path" and why["gate_reason"] == "no gain predicted" and not built
    # A gain of a few per cent is not worth a build, a compile and guided rounds: path, unbuilt.
    slight = replace(guide, var_guided=0.999 * guide.var_bsdf)
    _, why, _ = gate(ec, slight, build, given=True, budget_s=10.0)
    assert 0.95 <= why["predicted_variance_ratio"] < 1.0, why["predicted_variance_ratio"]
    assert why["gate"] == "path" and why["gate_reason"].startswith("no gain worth a probe")
    assert not built


def test_a_probe_is_worth_its_time_only_where_the_gain_can_repay_it(mi):
    """worth_probing: at the least cost assumed (1, unmeasured) a predicted 0.9 is probed and a
    0.97 is not; once a probe on the scene took 3 s, the same 0.9 is not probed on a 4 s budget
    (the probe would leave a quarter of it) but is on a 100 s one; a measured cost floor of 1.1
    turns 0.9 down (0.99 > 0.95)."""
    from pipeline.eval.context import EvalContext
    from pipeline.eval.methods import MIN_PROBE_GAIN, worth_probing

    ec = EvalContext(mi, cornell(mi, "diffuse", 8), DEPTH, 3, (8, 8))
    assert worth_probing(ec, 0.9, 4.0)[0] and not worth_probing(ec, 0.97, 4.0)[0]
    ec.shared["gate:probe_s"] = 3.0
    ok, why = worth_probing(ec, 0.9, 4.0)
    assert not ok and why["probe_share"] == 0.75
    assert worth_probing(ec, 0.9, 100.0)[0]
    ec.shared["headroom"] = {"cost_floor": 1.1}
    ok, why = worth_probing(ec, 0.9, 100.0)
    assert not ok and why["probe_predicted_keep"] > 1 - MIN_PROBE_GAIN


def test_choose_alpha_on_synthetic_integrands():
    from pipeline.eval.pilot import choose_alpha

    rng = np.random.default_rng(0)
    s = 4096
    q = np.full((3, s), 1.0)
    p_bsdf = np.full((3, s), 1.0)
    peak = rng.random(s) < 0.05
    p_guide = np.where(peak, 19.0, 0.0)[None].repeat(3, 0)
    g = np.stack([np.where(peak, 1.0, 0.0),  # all of it where the guide is: guide
                  np.ones(s),  # follows the BSDF: no guide
                  np.zeros(s)])  # nothing: no guide
    a, gain, *_ = choose_alpha(g, s * q, p_bsdf, p_guide, alpha_max=0.8)
    assert a[0] == pytest.approx(0.8) and gain[0] < 0.3
    assert a[1] == 0.0 and gain[1] == 1.0
    assert a[2] == 0.0
    # A delta lobe carrying most of the second moment: guiding only makes it 1 / (1 - alpha).
    a, *_ = choose_alpha(g[:1], s * q[:1], p_bsdf[:1], p_guide[:1], 0.8, delta=np.array([10.0]))
    assert a[0] < 0.3


def test_shrinkage_keeps_alpha_at_0_unless_the_gain_is_beyond_the_pilot_noise():
    """Two pixels whose pilots both put a lower second moment on the guide: one from a solid
    majority of its samples, one from a single lucky sample. The plain argmin guides both;
    with shrinkage only the first keeps its alpha."""
    from pipeline.eval.pilot import choose_alpha

    rng = np.random.default_rng(3)
    s = 2048
    q = np.ones((2, s))
    p_bsdf = np.ones((2, s))
    peak = rng.random(s) < 0.3
    p_guide = np.stack([np.where(peak, 3.0, 0.1), np.where(np.arange(s) == 0, 50.0, 1.0)])
    g = np.stack([np.where(peak, 1.0, 0.01) * rng.uniform(0.5, 1.5, s),
                  np.where(np.arange(s) == 0, 30.0, 0.0) + rng.uniform(0.9, 1.1, s)])
    plain = choose_alpha(g, s * q, p_bsdf, p_guide, alpha_max=0.8)
    assert plain.alpha[0] > 0.3 and plain.alpha[1] > 0.0
    shrunk = choose_alpha(g, s * q, p_bsdf, p_guide, alpha_max=0.8, z=2.0)
    assert shrunk.alpha[0] > 0.3 and shrunk.alpha[1] == 0.0
    assert shrunk.gain[1] == 1.0 and shrunk.m2[1] == shrunk.m2_0[1]
    np.testing.assert_allclose(shrunk.mean, plain.mean)


def test_pilot_is_finite_on_stiff_scenes(mi):
    """A 1e5 tiny light, a near-black scene and a mirror first hit: values, alpha finite."""
    from pipeline.eval.pilot import pilot_guides

    for kind, change in [("tiny", 1e5), ("dark", 1e-6), ("mirror", None)]:
        d = mi.cornell_box()
        d["sensor"]["film"].update({"width": 12, "height": 12, "rfilter": {"type": "box"}})
        if change is not None:
            t = mi.ScalarTransform4f()
            s = 0.01 if kind == "tiny" else 1.0
            d["light"]["to_world"] = (t.translate([0, 0.99, 0]) @ t.rotate([1, 0, 0], 90)
                                      @ t.scale([0.23 * s, 0.19 * s, 1]))
            d["light"]["emitter"]["radiance"]["value"] = [change] * 3
        else:
            d["back"]["bsdf"] = {"type": "conductor"}
        g = pilot_guides(mi, mi.load_dict(d), [1, 3], 2, DEPTH, seed=2)
        for guide in g.values():
            assert np.all(np.isfinite(guide.values)) and np.all(guide.values >= 0), kind
            assert np.all((guide.alpha >= 0) & (guide.alpha <= 0.8)), kind
            assert guide.valid.sum() > 50, kind
            dist = guide.distribution()
            assert np.all(np.isfinite(dist.probs)), kind


@pytest.mark.slow
def test_sdtree_training_pass_images_are_unbiased(mi, guided):
    """The training passes' images (part of the sdtree image) agree with ``path`` too."""
    from pipeline.eval.metrics import Rounds, unbiasedness_test
    from pipeline.eval.sdtree.method import training_pass

    scene = cornell(mi, "glossy")
    ref = rounds(mi, scene, mi.load_dict({"type": "path", "max_depth": DEPTH}), 1000)
    integrator, tree = sdtree_integrator(mi, scene)
    images = [training_pass(mi, scene, integrator, SPP, 500 + i, tree)[1] for i in range(ROUNDS)]
    assert images[0].shape == (RES, RES, 3)
    t = unbiasedness_test(Rounds(np.stack(images)), ref, block=4, alpha=0.01)
    assert t["passed"], t
