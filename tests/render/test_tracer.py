"""The incident radiance tracer: analytic fields, agreement with Mitsuba's path tracer, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions.frames import to_world
from pipeline.directions.square import square_to_local
from pipeline.render.tracer import IncidentRadianceTracer
from tests.stats import sidak, two_sided_p


def _rays(rng, n, radius=0.5):
    p = rng.normal(size=(n, 3))
    p *= radius * rng.random((n, 1)) ** (1 / 3) / np.linalg.norm(p, axis=1, keepdims=True)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    w = to_world(np.stack(square_to_local(rng.random(n), rng.random(n)), -1), nrm)
    return p, nrm, w


def _emitting_sphere(mi, le, albedo):
    return mi.load_dict({
        "type": "scene",
        "sphere": {"type": "sphere", "radius": 1.0, "flip_normals": True,
                   "emitter": {"type": "area", "radiance": {"type": "rgb", "value": le}},
                   "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}}},
    })


def test_inside_uniform_emitting_sphere_is_analytic(mi):
    """Inside a closed sphere emitting Le with albedo rho, L_i = Le * sum_{k<D} rho^k exactly in
    expectation (depth 1: exactly Le on every ray)."""
    le, rho = [1.0, 2.0, 30.0], 0.5
    scene = _emitting_sphere(mi, le, rho)
    p, n, w = _rays(np.random.default_rng(0), 100_000)
    direct = IncidentRadianceTracer(scene, max_depth=1).trace(p, n, w, seed=1)
    assert np.allclose(direct, le, rtol=1e-5)
    values = IncidentRadianceTracer(scene, max_depth=3).trace(p, n, w, seed=2)
    expected = np.array(le) * (1 + rho + rho**2)
    mean = values.mean(0)
    # Mitsuba's own float32 sphere sampling is off by ~1e-3 here (mi.render from a camera inside
    # the same sphere gives 1.75167 for 1.75): far above this estimator's tiny standard error, so
    # the check is a relative tolerance, and depth 2 must not pass for depth 3.
    assert np.allclose(mean, expected, rtol=3e-3), (mean, expected)
    assert not np.allclose(mean, np.array(le) * (1 + rho), rtol=3e-3)


def test_constant_environment_without_occluders(mi):
    scene = mi.load_dict({"type": "scene",
                          "env": {"type": "constant",
                                  "radiance": {"type": "rgb", "value": [0.25, 0.5, 1e5]}}})
    p, n, w = _rays(np.random.default_rng(1), 10_000, radius=10.0)
    values = IncidentRadianceTracer(scene, max_depth=5).trace(p, n, w, seed=3)
    assert np.allclose(values, [0.25, 0.5, 1e5], rtol=1e-5)


def test_seeded_per_batch_and_deterministic(mi):
    scene = _emitting_sphere(mi, [1.0, 1.0, 1.0], 0.7)
    p, n, w = _rays(np.random.default_rng(2), 2500)
    tracer = IncidentRadianceTracer(scene, max_depth=6, rays_per_batch=1000)
    a = tracer.trace(p, n, w, seed=11)
    tracer.trace(p[:7], n[:7], w[:7], seed=99)  # other work in between changes nothing
    b = tracer.trace(p, n, w, seed=11)
    c = tracer.trace(p, n, w, seed=12)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.all(np.isfinite(a))


@pytest.mark.slow
def test_first_bounce_estimate_matches_mitsuba_path_tracer(mi):
    """z-test: pixel means from `emission + albedo * L_i(cosine direction)` with our tracer at depth
    D - 1 equal Mitsuba's `path` renders at depth D, block by block, on the Cornell box."""
    import drjit as dr

    depth, res, spp = 5, 32, 256
    d = mi.cornell_box()
    d["sensor"]["film"].update({"width": res, "height": res, "rfilter": {"type": "box"}})
    scene = mi.load_dict(d)

    # Camera rays through uniform points of each pixel (as the box-filtered render), their hits,
    # normals facing the camera, albedo and emission (all Cornell box surfaces are diffuse).
    sensor = scene.sensors()[0]
    n_rays = res * res * spp
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(5, n_rays)
    idx = dr.arange(mi.UInt32, n_rays) // spp
    pos = mi.Vector2f(mi.Float(idx % res), mi.Float(idx // res))
    ray, _ = sensor.sample_ray(0.0, 0.5, (pos + sampler.next_2d()) / res, mi.Point2f(0.5))
    si = scene.ray_intersect(ray)
    nrm = dr.select(dr.dot(si.sh_frame.n, ray.d) > 0, -si.sh_frame.n, si.sh_frame.n)
    albedo = si.bsdf().eval_diffuse_reflectance(si)
    emitted = dr.select(si.is_valid(), si.emitter(scene).eval(si), 0.0)
    dr.eval(si.p, nrm, albedo, emitted)

    def np3(v):
        return np.stack([np.asarray(v[k]) for k in range(3)], -1)

    albedo, emitted = np3(albedo), np3(emitted)
    points, normals = np3(si.p).astype(np.float32), np3(nrm).astype(np.float32)
    v = np.asarray(si.is_valid()).astype(bool)

    rng = np.random.default_rng(6)
    w = to_world(np.stack(square_to_local(rng.random(n_rays), rng.random(n_rays)), -1),
                 normals.astype(np.float64))
    li = np.zeros((n_rays, 3), np.float32)
    li[v] = IncidentRadianceTracer(scene, max_depth=depth - 1).trace(
        points[v], normals[v], w[v], seed=7)
    ours = np.where(v[:, None], emitted + albedo * li, 0.0)  # (pixels * spp, 3)

    block = 16
    nb = res // block
    pix = np.asarray(idx).astype(np.int64)
    by, bx = (pix // res) // block, (pix % res) // block
    bidx = by * nb + bx
    ours_mean = np.stack([np.bincount(bidx, ours[:, c], nb * nb) for c in range(3)], -1)
    ours_sq = np.stack([np.bincount(bidx, ours[:, c] ** 2, nb * nb) for c in range(3)], -1)
    cnt = np.bincount(bidx, minlength=nb * nb)[:, None]
    ours_mean, ours_var = ours_mean / cnt, ours_sq / cnt - (ours_mean / cnt) ** 2
    ours_se2 = ours_var / cnt

    path = mi.load_dict({"type": "path", "max_depth": depth})
    k = 16
    renders = np.stack([np.asarray(mi.render(scene, integrator=path, spp=64, seed=100 + i))
                        for i in range(k)])  # (k, res, res, 3)
    blocks = renders.reshape(k, nb, block, nb, block, 3).mean(axis=(2, 4)).reshape(k, -1, 3)
    ref_mean, ref_se2 = blocks.mean(0), blocks.var(0, ddof=1) / k

    z = (ours_mean - ref_mean) / np.sqrt(ours_se2 + ref_se2)
    assert np.all(np.isfinite(z))
    assert two_sided_p(z).min() > sidak(0.01, z.size), z


def test_indirect_leaves_out_exactly_the_first_hits_emission(mi):
    """``indirect`` with the same seed: the full radiance minus the emission of the first hit,
    to rounding (no random number is spent on the extra intersection); inside the emitting
    sphere at depth 1 nothing is left, at depth 3 the two reflected orders."""
    le, rho = [1.0, 2.0, 30.0], 0.5
    scene = _emitting_sphere(mi, le, rho)
    p, n, w = _rays(np.random.default_rng(3), 20_000)
    full = IncidentRadianceTracer(scene, max_depth=3).trace(p, n, w, seed=5)
    ind = IncidentRadianceTracer(scene, max_depth=3, indirect=True).trace(p, n, w, seed=5)
    assert np.allclose(full - ind, le, rtol=1e-4, atol=1e-4)
    one = IncidentRadianceTracer(scene, max_depth=1, indirect=True).trace(p, n, w, seed=5)
    assert np.allclose(one, 0.0, atol=1e-4)
    assert np.allclose(ind.mean(0), np.array(le) * (rho + rho ** 2), rtol=0.02)
