"""Ground truth correctness: analytic fields, irradiance against cosine sampling, sparse buffers
against the GT, parents drawn from the coarser buffer, nested sample densities, the GT's error per
depth, features through mirror chains and independent of the film resolution."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.frames import to_world
from pipeline.directions.square import square_to_local
from pipeline.groundtruth.buffers import (
    SampleBuffer,
    choose_parents,
    trace_buffer,
    trace_buffers,
)
from pipeline.groundtruth.encoding import decode, encode, pixel_scale
from pipeline.groundtruth.features import G_LAYERS, crop_features
from pipeline.groundtruth.field import (
    LUMINANCE,
    block_means,
    gt_error_by_depth,
    irradiance,
    merge_error_by_depth,
    trace_fields,
)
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
    prev = None
    for depth in (1, 2):
        parents = choose_parents(prev, tiles, 1, depth, 16, 0.25, np.random.default_rng(1))
        buf = trace_buffer(tracer, pts, nrm, frames, tiles, parents, depth, 8, seed=12)
        gt = block_means(f.values @ LUMINANCE.astype(np.float32), depth)  # (P, n, n)
        d, iu, iv = parents[0].T
        cd, ciu, civ = B.children(d, iu, iv)
        ref = gt[:, ciu, civ]  # (P, K, 16)
        diff = buf.mean @ LUMINANCE.astype(np.float32) - ref  # (P, K, 16), independent per pixel
        z = diff.mean(0) / (diff.std(0, ddof=1) / np.sqrt(len(pts)) + 1e-12)
        live = diff.std(0) > 0
        tested += int(live.sum())
        assert two_sided_p(z[live]).min() > sidak(0.01, 2 * 16 * 16), (depth, z)
        # The stored variance is the sample variance of the block's samples.
        assert np.all(np.isfinite(buf.var)) and buf.var.max() > 0
        prev = buf
    assert tested > 100


def _buffer(parents: np.ndarray, lum: np.ndarray, depth: int) -> SampleBuffer:
    """A synthetic buffer of ``parents`` (T, K, 3) whose children have luminance ``lum``
    (P, K, 16) (grey: RGB equal)."""
    mean = np.repeat(lum[..., None], 3, -1).astype(np.float32)
    z = np.zeros(lum.shape, np.float32)
    return SampleBuffer(4, depth, parents.astype(np.int32), mean, z, z.astype(np.uint16), 0)


def _is_child_of_stored(parents: np.ndarray, prev_parents: np.ndarray) -> bool:
    """Every live row of ``parents`` (T, K, 3) is a child of a live row of ``prev_parents``
    of the same tile."""
    for t in range(len(parents)):
        live = parents[t][parents[t, :, 0] >= 0]
        stored = {tuple(r) for r in prev_parents[t] if r[0] >= 0}
        up = np.stack(B.parent(*live.T), -1)
        if not all(tuple(r) in stored for r in up):
            return False
    return True


def test_parent_choice_rule(mi):
    """Parents come from the previous depth's buffer, never the GT: depth 1 is the root; all
    candidates while there are at most parents_per_tile; else drawn (without replacement) among
    the children of the previous buffer's parents, by its sample means."""
    rng = np.random.default_rng(0)
    tiles = np.array([0, 0, 1, 1])
    root = choose_parents(None, tiles, 2, 1, 16, 0.25, rng)
    assert root.shape == (2, 1, 3) and (root == 0).all()
    # Depth 2: the 16 children of the root are all parents (16 <= parents_per_tile).
    lum1 = np.zeros((4, 1, 16))
    lum1[:, 0, 0] = 10.0  # all the depth-1 buffer's energy in block (1, 0, 0)
    everything = choose_parents(_buffer(root, lum1, 1), tiles, 2, 2, 16, 0.25, rng)
    assert everything.shape == (2, 16, 3) and (everything[..., 0] == 1).all()
    assert _is_child_of_stored(everything, root)
    # Fewer allowed: energy only -> only block (1, 0, 0) has weight; the rest is padding.
    few = choose_parents(_buffer(root, lum1, 1), tiles, 2, 2, 6, 0.0, rng)
    assert few.shape == (2, 6, 3)
    assert (few[:, 0] == [1, 0, 0]).all() and (few[:, 1:] == -1).all()
    # Depth 3 from a depth-2 buffer holding 4 parents per tile (one a padding row): the chosen
    # depth-2 parents are children of those, drawn by the buffer's energy.
    prev = np.array([[[1, 0, 0], [1, 2, 3], [1, 3, 1], [-1, -1, -1]],
                     [[1, 1, 1], [1, 0, 2], [1, 3, 3], [1, 2, 0]]])
    lum2 = np.zeros((4, 4, 16))
    lum2[:, 1, :] = 5.0  # the energy: children of (1, 2, 3) in tile 0, of (1, 0, 2) in tile 1
    lum2[:, 3, :] = 1e6  # tile 0's padding row and tile 1's (1, 2, 0)... (tile 0: ignored)
    lum2[2:, 3, :] = 0.0
    d3 = choose_parents(_buffer(prev, lum2, 2), tiles, 2, 3, 8, 0.0, rng)
    assert d3.shape == (2, 8, 3) and (d3[..., 0] == 2).all()
    assert _is_child_of_stored(d3, prev)
    assert all(len({tuple(r) for r in t}) == 8 for t in d3)  # without replacement
    up = np.stack(B.parent(*d3.reshape(-1, 3).T), -1).reshape(2, 8, 3)
    assert (up[0] == [1, 2, 3]).all() and (up[1] == [1, 0, 2]).all()
    # The uniform share reaches every stored parent's children, never a padding row's.
    seen = set()
    for seed in range(20):
        d = choose_parents(_buffer(prev, lum2, 2), tiles, 2, 3, 8, 0.5,
                           np.random.default_rng(seed))
        assert _is_child_of_stored(d, prev)
        seen |= {tuple(r) for r in np.stack(B.parent(*d[0].T), -1)}
    assert seen == {(1, 0, 0), (1, 2, 3), (1, 3, 1)}
    # Deterministic in the generator, and the GT is not an argument at all.
    a = choose_parents(_buffer(prev, lum2, 2), tiles, 2, 3, 8, 0.25, np.random.default_rng(3))
    b = choose_parents(_buffer(prev, lum2, 2), tiles, 2, 3, 8, 0.25, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_nested_spb_levels_are_prefixes(mi, box_pixels):
    """The spb-k buffer is the first k samples of each block of the largest: the spb-1 buffer is
    the first sample of the spb-4 buffer's blocks (a real render of the Cornell box)."""
    scene, pts, nrm = box_pixels
    tracer = IncidentRadianceTracer(scene, max_depth=3)
    # One tile whose frame is 80 degrees from the pixels' mean normal: whole blocks lie below
    # the pixels' surfaces.
    n0 = _unit(nrm.mean(0))
    side = _unit(np.cross(n0, [0.0, 0.0, 1.0] if abs(n0[2]) < 0.9 else [1.0, 0.0, 0.0]))
    tilt = np.radians(80.0)
    frames = np.tile(np.cos(tilt) * n0 + np.sin(tilt) * side, (len(pts), 1)).astype(np.float32)
    tiles = np.zeros(len(pts), np.int32)
    parents = choose_parents(None, tiles, 1, 1, 16, 0.25, np.random.default_rng(0))
    kept = trace_buffers(tracer, pts, nrm, frames, tiles, parents, 1, [1, 2, 4], seed=5,
                         keep_samples=True)
    plain = trace_buffers(tracer, pts, nrm, frames, tiles, parents, 1, [4, 1, 2], seed=5)
    assert [b.spb for b in kept] == [b.spb for b in plain] == [1, 2, 4]
    for a, b in zip(kept, plain, strict=True):  # keeping the samples changes nothing
        for f in ("mean", "var", "count"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    b1, b2, b4 = kept
    x = b4.samples  # (P, 1, 16, 4, 3): every sample of the spb-4 buffer
    assert x.shape == (len(pts), 1, 16, 4, 3) and x.max() > 0
    np.testing.assert_array_equal(b1.mean, x[..., 0, :])
    np.testing.assert_array_equal(b1.samples, x[..., :1, :])
    np.testing.assert_allclose(b2.mean, x[..., :2, :].mean(-2), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(b4.mean, x.mean(-2), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(b2.var, ((x[..., :2, :] - b2.mean[..., None, :]) ** 2).sum(
        (-2, -1)) / 3, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(b4.var, x.var(-2, ddof=1).mean(-1), rtol=1e-4, atol=1e-9)
    assert (b1.var == 0).all() and b4.var.max() > 0
    # Counts: samples above the pixel's surface, nested and at most spb; a block with none has
    # mean 0.
    assert (b1.count <= 1).all() and (b1.count <= b2.count).all()
    assert (b2.count <= b4.count).all()
    assert (b4.count <= 4).all() and (b4.count == 4).any() and (b4.count == 0).any()
    np.testing.assert_array_equal(b4.mean[b4.count == 0], 0.0)
    np.testing.assert_array_equal(b1.mean[b1.count == 0], 0.0)
    # Rays are traced once, for the largest density.
    assert b4.rays == int(b4.count.sum()) and b1.rays == b2.rays == 0


def test_gt_error_by_depth_aggregates_cells():
    """Block errors from independent cell errors: constant fields of known cell error."""
    g = 16  # grid depth 2
    values = np.full((2, g, g, 3), 4.0, np.float32)
    stderr = np.full((2, g, g), 2.0, np.float32)  # r = 50 % per cell
    values[1, :4] = 0.0  # pixel 1: a quarter of its cells black (and error-free)
    stderr[1, :4] = 0.0
    e = gt_error_by_depth(values, stderr, [1, 2, 3])
    assert [e[d]["of_depth"] for d in "123"] == [1, 2, 2]
    # Depth 1: 16 cells per block -> 0.5 / 4; a block of pixel 1's black rows has value 0.
    assert e["1"]["blocks"] == 2 * 16 - 4 and e["1"]["zero_blocks"] == 4
    assert e["1"]["median"] == pytest.approx(0.125) and e["1"]["weighted_mean"] == (
        pytest.approx(0.125))
    # Depth 2 (= cells) and depth 3 (a cell's): 50 %.
    for d in "23":
        assert e[d]["median"] == pytest.approx(0.5) and e[d]["weighted_mean"] == pytest.approx(0.5)
        assert e[d]["blocks"] == 2 * 256 - 64
    merged = merge_error_by_depth([e, e])
    assert merged["1"]["blocks"] == 2 * e["1"]["blocks"]
    assert merged["1"]["weighted_mean"] == pytest.approx(0.125)
    assert merged["2"]["median"] == pytest.approx(0.5, rel=0.06)


@pytest.mark.parametrize("spp", [1, 4])
def test_gradient_features_do_not_depend_on_resolution(mi, spp):
    """The same view at 16 and 32 pixels wide: image gradients per unit of normalized image
    coordinate agree (a 16-px pixel's centre is the corner shared by four 32-px pixels: their
    mean), while per-pixel differences would be twice as large at 16."""
    def scene(width: int):
        return mi.load_dict({
            "type": "scene",
            "sensor": {"type": "perspective", "fov": 20,
                       "to_world": mi.ScalarTransform4f().look_at(
                           origin=[0.4, 0.3, 3], target=[0, 0, 0], up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": width, "height": width}},
            "ball": {"type": "sphere", "bsdf": {"type": "diffuse"}}})

    coarse = crop_features(mi, scene(16), 0, 0, 16, 16, spp, np.random.default_rng(0), 1, 0)
    fine = crop_features(mi, scene(32), 0, 0, 32, 32, spp, np.random.default_rng(1), 1, 0)
    assert coarse.valid.all() and fine.valid.all()  # the sphere fills the view
    inner = (slice(2, -2), slice(2, -2))  # central differences on both
    for name in ("normal_dx", "normal_dy", "position_dx", "position_dy", "depth_grad"):
        a = coarse.layers[name][inner]
        f = fine.layers[name]
        b = f.reshape(16, 2, 16, 2, *f.shape[2:]).mean(axis=(1, 3))[inner]
        rms = np.sqrt((b ** 2).mean())
        assert rms > 0.05, name
        if spp == 1:  # pixel centres only: no noise, agreement to the curvature's second order
            assert np.abs(a - b).max() < 0.01 * np.abs(b).max(), name
        else:  # means over jittered sub-pixel samples: noisy per pixel, unbiased over the view
            assert np.sqrt(((a - b) ** 2).mean()) < 0.25 * rms, name
            bias = np.abs((a - b).reshape(-1, a.shape[-1] if a.ndim == 3 else 1).mean(0)).max()
            assert bias < 0.05 * rms, name  # per-pixel units would be 0.5 (a factor of 2)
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
