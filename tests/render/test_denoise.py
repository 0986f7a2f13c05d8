"""Open Image Denoise: it loads (pyoidn is a dependency), it lowers the error of a noisy image,
and the auxiliary buffers it takes are what they say."""

from __future__ import annotations

import numpy as np


def test_oidn_loads():
    from pipeline.render.denoise import oidn_error

    assert oidn_error() is None


def test_denoise_lowers_the_error_of_a_noisy_smooth_image():
    from pipeline.render.denoise import denoise

    h, w = 48, 64
    yy, xx = np.mgrid[0:h, 0:w] / 64.0
    truth = np.stack([0.2 + xx, 0.3 + 0.5 * yy, 0.5 + 0.2 * xx * yy], -1).astype(np.float32)
    rng = np.random.default_rng(0)
    noisy = truth * rng.exponential(1.0, truth.shape).astype(np.float32)  # MC-like, unbiased
    albedo = np.full_like(truth, 0.8)
    normal = np.zeros_like(truth) + np.float32([0.0, 0.0, 1.0])
    out = denoise(noisy, albedo, normal)
    assert out.shape == truth.shape and out.dtype == np.float32 and np.all(np.isfinite(out))

    def rmse(x):
        return float(np.mean((x - truth) ** 2 / (truth ** 2 + 0.01)))

    assert rmse(out) < 0.3 * rmse(noisy)
    bad = noisy.copy()
    bad[0, 0] = np.nan
    assert np.all(np.isfinite(denoise(bad, albedo, normal)))


def test_aux_buffers_of_the_cornell_box(mi):
    from pipeline.render.denoise import aux_buffers
    from tests.render.cornell import cornell

    aux = aux_buffers(mi, cornell(mi, "cornell", 12), 4, seed=1)
    for a in (aux.albedo, aux.normal, aux.coverage):
        assert a.shape == (12, 12, 3) and np.all(np.isfinite(a))
    assert aux.albedo.min() >= 0 and aux.albedo.max() <= 1
    covered = aux.coverage[..., 0] > 0
    assert covered.mean() > 0.9  # the light alone has no vertex
    assert np.all((aux.coverage >= 0) & (aux.coverage <= 1))
    assert np.allclose(np.linalg.norm(aux.normal[covered], axis=-1), 1, atol=1e-3)
    red = aux.albedo[6, 0]  # the left wall
    assert red[0] > 2 * red[1]
