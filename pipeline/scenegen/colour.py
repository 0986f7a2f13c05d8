"""Colour temperature to linear sRGB: Planck's law through the CIE 1931 2-degree observer.

The colour matching functions are the multi-lobe Gaussian fit of Wyman, Sloan and Shirley (JCGT
2013); the result is normalized to unit luminance (Y = 1), so a tint changes colour, not power.
"""

from __future__ import annotations

import numpy as np

from pipeline.imaging import LUMINANCE

_XYZ_TO_SRGB = np.array([[3.2404542, -1.5371385, -0.4985314],
                         [-0.9692660, 1.8760108, 0.0415560],
                         [0.0556434, -0.2040259, 1.0572252]])


def _g(x: np.ndarray, mu: float, s1: float, s2: float) -> np.ndarray:
    return np.exp(-0.5 * ((x - mu) / np.where(x < mu, s1, s2)) ** 2)


def cie_xyz(lam_nm: np.ndarray) -> np.ndarray:
    """CIE 1931 colour matching functions (N, 3) at wavelengths in nanometres."""
    x = (1.056 * _g(lam_nm, 599.8, 37.9, 31.0) + 0.362 * _g(lam_nm, 442.0, 16.0, 26.7)
         - 0.065 * _g(lam_nm, 501.1, 20.4, 26.2))
    y = 0.821 * _g(lam_nm, 568.8, 46.9, 40.5) + 0.286 * _g(lam_nm, 530.9, 16.3, 31.1)
    z = 1.217 * _g(lam_nm, 437.0, 11.8, 36.0) + 0.681 * _g(lam_nm, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], -1)


def blackbody_rgb(kelvin: float) -> tuple[float, float, float]:
    """Linear sRGB of a blackbody at ``kelvin``, luminance 1, negative lobes clipped."""
    lam = np.linspace(360.0, 830.0, 471)
    m = lam * 1e-9
    h, c, k = 6.62607015e-34, 299792458.0, 1.380649e-23
    planck = 1.0 / (m**5 * np.expm1(h * c / (m * k * float(kelvin))))
    xyz = (cie_xyz(lam) * planck[:, None]).sum(0)
    xyz /= xyz[1]
    rgb = np.maximum(_XYZ_TO_SRGB @ xyz, 0.0)
    lum = rgb @ LUMINANCE
    r, g, b = rgb / lum
    return float(r), float(g), float(b)
