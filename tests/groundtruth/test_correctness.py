"""Ground truth correctness: analytic fields, irradiance against cosine sampling, sparse buffers
against the GT, features through mirror chains, the dataset reader."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions.frames import to_world
from pipeline.directions.square import square_to_local
from pipeline.groundtruth.buffers import choose_parents, trace_buffer
from pipeline.groundtruth.encoding import decode, encode, pixel_scale
from pipeline.groundtruth.features import G_LAYERS, crop_features
from pipeline.groundtruth.field import LUMINANCE, block_means, irradiance, trace_fields
from pipeline.render.tracer import IncidentRadianceTracer
from tests.stats import sidak, two_sided_p


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_constant_sky_without_occluders_is_analytic(mi):
    env = [0.25, 0.5, 2.0]
    scene = mi.load_dict({"type": "scene", "e": {"type": "constant",
                                                  "radiance": {"type": "rgb", "value": env}}})
    tracer = IncidentRadianceTracer(scene, max_depth=4)
    pts = np.zeros((3, 3), np.float32)
    n = np.array([[0, 0, 1], [0, 0, 1], _unit([0.3, 0.2, 1.0])], np.float32)
    f = trace_fields(tracer, pts, n, n, 16, 2, seed=1)
    assert np.allclose(f.values, env, rtol=1e-6) and np.all(f.stderr < 1e-6)
    # Tile frame tilted 60 degrees from the pixel's normal: cells below the pixel are exactly 0.
    frame = np.array([_unit([np.sin(np.pi / 3), 0, np.cos(np.pi / 3)])], np.float32)
    f = trace_fields(tracer, pts[:1], n[:1], frame, 16, 4, seed=2)
    g = 16
    centre = (np.arange(g) + 0.5) / g
    u, v = np.meshgrid(centre, centre, indexing="ij")
    corners = [(u + du / (2 * g), v + dv / (2 * g)) for du in (-1, 1) for dv in (-1, 1)]
    dots = np.stack([to_world(np.stack(square_to_local(a, b), -1), frame[0])[..., 2]
                     for a, b in corners + [(u, v)]])
    below, above = (dots < 0).all(0), (dots > 0).all(0)
    assert below.any() and above.any()
    assert np.all(f.values[0][below] == 0)
    assert np.allclose(f.values[0][above], env, rtol=1e-6)


def test_inside_emitting_sphere_depth_one(mi):
    scene = mi.load_dict({"type": "scene", "s": {
        "type": "sphere", "flip_normals": True, "emitter": {
            "type": "area", "radiance": {"type": "rgb", "value": [3.0, 2.0, 1.0]}}}})
    tracer = IncidentRadianceTracer(scene, max_depth=1)
    n = _unit(np.random.default_rng(0).normal(size=(4, 3))).astype(np.float32)
    f = trace_fields(tracer, np.zeros((4, 3), np.float32), n, n, 8, 1, seed=3)
    assert np.allclose(f.values, [3.0, 2.0, 1.0], rtol=1e-5) and f.stderr is None


@pytest.fixture(scope="module")
def box_pixels(mi):
    """First non-specular vertices of a 12 x 12 crop of the Cornell box (a real scene)."""
    d = mi.cornell_box()
    d["sensor"]["film"].update({"width": 48, "height": 48})
    scene = mi.load_dict(d)
    feats = crop_features(mi, scene, 18, 18, 12, 12, 2, np.random.default_rng(0), 5, 4)
    vidx = np.flatnonzero(feats.valid.ravel())
    return scene, feats.centre.position[vidx], feats.centre.normal[vidx]


@pytest.mark.slow
def test_gt_integrates_to_cosine_sampled_irradiance(mi, box_pixels):
    """pi * mean(field) == irradiance from cosine-sampled L_i (frame = the pixel's normal)."""
    scene, pts, nrm = box_pixels
    tracer = IncidentRadianceTracer(scene, max_depth=4)
    f = trace_fields(tracer, pts, nrm, nrm, 32, 2, seed=7)
    e_gt = irradiance(f.values) @ LUMINANCE
    se_gt = np.pi * np.sqrt((f.stderr.astype(np.float64) ** 2).sum((1, 2))) / 32**4
    rng = np.random.default_rng(8)
    n_cos = 8192
    w = to_world(np.stack(square_to_local(rng.random((len(pts), n_cos)),
                                          rng.random((len(pts), n_cos))), -1),
                 nrm[:, None, :].astype(np.float64))
    li = tracer.trace(np.repeat(pts, n_cos, 0), np.repeat(nrm, n_cos, 0),
                      w.reshape(-1, 3).astype(np.float32), seed=9).reshape(len(pts), n_cos, 3)
    lum = li @ LUMINANCE.astype(np.float32)
    e_cos, se_cos = np.pi * lum.mean(1), np.pi * lum.std(1) / np.sqrt(n_cos)
    z = (e_gt - e_cos) / np.sqrt(se_gt**2 + se_cos**2)
    assert np.all(np.isfinite(z)) and len(z) >= 100
    assert two_sided_p(z).min() > sidak(0.01, len(z) + 1), z
    # All pixels together: sensitive to a small systematic error (a missing bounce, a scale).
    z_all = (e_gt - e_cos).sum() / np.sqrt((se_gt**2 + se_cos**2).sum())
    assert two_sided_p(z_all) > sidak(0.01, len(z) + 1), z_all


@pytest.mark.slow
def test_sparse_block_means_agree_with_gt(mi, box_pixels):
    """Buffer child means equal GT block means within their statistical error, blockwise."""
    scene, pts, nrm = box_pixels
    tracer = IncidentRadianceTracer(scene, max_depth=3)
    frames = np.tile(_unit(nrm.mean(0)), (len(pts), 1)).astype(np.float32)  # one tile
    tiles = np.zeros(len(pts), np.int32)
    f = trace_fields(tracer, pts, nrm, frames, 16, 4, seed=11)
    tested = 0
    for depth in (1, 2):
        parents = choose_parents(f.values, tiles, 1, depth, 16, 0.25, np.random.default_rng(1))
        buf = trace_buffer(tracer, pts, nrm, frames, tiles, parents, depth, 8, seed=12)
        gt = block_means(f.values @ LUMINANCE.astype(np.float32), depth)  # (P, n, n)
        d, iu, iv = parents[0].T
        from pipeline.directions import blocks as B

        cd, ciu, civ = B.children(d, iu, iv)
        ref = gt[:, ciu, civ]  # (P, K, 16)
        diff = buf.mean @ LUMINANCE.astype(np.float32) - ref  # (P, K, 16), independent per pixel
        z = diff.mean(0) / (diff.std(0, ddof=1) / np.sqrt(len(pts)) + 1e-12)
        live = diff.std(0) > 0
        tested += int(live.sum())
        assert two_sided_p(z[live]).min() > sidak(0.01, 2 * 16 * 16), (depth, z)
        # The stored variance is the sample variance of the block's samples.
        assert np.all(np.isfinite(buf.var)) and buf.var.max() > 0
    assert tested > 100


def test_parent_choice_rule(mi):
    rng = np.random.default_rng(0)
    gt = np.zeros((4, 16, 16, 3), np.float32)
    gt[:, :4, :4] = 10.0  # all energy in depth-1 block (0, 0)
    tiles = np.array([0, 0, 1, 1])
    everything = choose_parents(gt, tiles, 2, 2, 16, 0.25, rng)
    assert everything.shape == (2, 16, 3) and (everything[..., 0] == 1).all()
    few = choose_parents(gt, tiles, 2, 3, 6, 0.0, rng)  # depth-2 parents, energy only
    assert few.shape == (2, 6, 3) and (few[..., 0] == 2).all()
    assert np.all(few[..., 1] < 4) and np.all(few[..., 2] < 4)  # inside depth-1 block (0, 0)
    assert all(len({tuple(r) for r in t}) == 6 for t in few)  # without replacement
    root = choose_parents(gt, tiles, 2, 1, 16, 0.25, rng)
    assert root.shape == (2, 1, 3) and (root == 0).all()


def test_features_follow_mirror_chains(mi):
    """Through a mirror, the first non-specular vertex is on the diffuse wall behind the camera."""
    scene = mi.load_dict({
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 20, "to_world": mi.ScalarTransform4f().look_at(
            origin=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": 8, "height": 8}},
        "mirror": {"type": "rectangle", "bsdf": {"type": "conductor"}},
        "wall": {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate(
            [0, 0, 4]).rotate([1, 0, 0], 180).scale(5), "bsdf": {"type": "diffuse"}},
        "light": {"type": "point", "position": [0, 0, 1], "intensity": {"type": "rgb",
                                                                          "value": 1.0}},
    })
    f = crop_features(mi, scene, 0, 0, 8, 8, 2, np.random.default_rng(0), 1, 4)
    assert f.valid.all()
    z = f.layers["position"][..., 2]
    assert np.allclose(z, 4.0, atol=1e-3)  # on the wall, not the mirror at z = 0
    depth = f.layers["depth"]  # 2 to the mirror + 4 back, longer off-axis (fov 20 degrees)
    assert depth.min() > 6.0 - 0.02 and depth.max() < 6.0 / np.cos(np.radians(15))  # near clip
    assert np.allclose(f.layers["normal"][..., 2], -1.0, atol=1e-4)
    assert sum(a.shape[-1] if a.ndim == 3 else 1 for k, a in f.layers.items()
               if k in ("normal", "normal_var", "normal_dx", "normal_dy", "position",
                        "position_var", "position_dx", "position_dy", "depth", "depth_var",
                        "depth_grad")) == sum(len(c) for c in G_LAYERS.values()) == 24
    # With no chain allowed, the mirror pixels have no vertex.
    f0 = crop_features(mi, scene, 0, 0, 8, 8, 2, np.random.default_rng(0), 1, 0)
    assert not f0.valid.any()


def test_encoding_round_trip_range():
    x = np.logspace(-4, 8, 20001, dtype=np.float64)[None]
    s = pixel_scale(np.ones((1, 4)))
    d = decode(encode(x, s, "log-half"), s, "log-half")
    assert np.all(np.isfinite(d)) and np.max(np.abs(d - x) / x) < 0.01
    tiny = np.logspace(-12, -4, 100)[None]
    assert np.max(np.abs(decode(encode(tiny, s, "log-half"), s, "log-half") - tiny)) < 1e-7
    assert np.array_equal(decode(encode(x, s, "float32"), s, "float32"), x.astype(np.float32))
