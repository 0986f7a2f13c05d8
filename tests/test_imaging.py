"""The shared colour helpers: luminance, the sRGB curve and the one tone map."""

from __future__ import annotations

import numpy as np

from pipeline.imaging import LUMINANCE, NONFINITE_RGB, auto_exposure, luminance, tonemap


def test_luminance():
    assert abs(LUMINANCE.sum() - 1.0) < 1e-12
    rgb = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]], np.float32)
    y = luminance(rgb)
    assert y.dtype == np.float32 and np.allclose(y, [0.2126, 0.7152, 1.0])
    assert abs(luminance((0.0, 0.0, 2.0)) - 0.1444) < 1e-12  # channel-indexed (Dr.Jit-like)


def test_tonemap():
    x = np.array([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [np.nan, 0.0, 0.0], [-1.0, 1e6, 0.0],
                   [np.inf, 0.0, 0.0], [-np.inf, 1.0, 1.0]]])
    out = tonemap(x)
    assert out.dtype == np.uint8 and out.shape == (1, 6, 3)
    assert tuple(out[0, 0]) == (0, 0, 0)
    assert tuple(out[0, 1]) == (188, 188, 188)  # 1 / (1 + 1) = 0.5 -> sRGB 0.735
    assert tuple(out[0, 2]) == NONFINITE_RGB
    assert tuple(out[0, 3]) == (0, 255, 0)
    assert tuple(out[0, 4]) == NONFINITE_RGB and tuple(out[0, 5]) == NONFINITE_RGB
    assert tuple(tonemap(x, exposure=0.5)[0, 1]) == tuple(tonemap(x * 0.5)[0, 1])


def test_auto_exposure():
    img = np.full((2, 2, 3), 0.36)
    img[0, 0] = np.nan
    assert abs(auto_exposure(img) - 0.5) < 1e-12  # the NaN pixel is left out of the mean
    assert auto_exposure(np.zeros((2, 2, 3))) == 1.0
    assert auto_exposure(np.full((1, 1, 3), np.nan)) == 1.0
