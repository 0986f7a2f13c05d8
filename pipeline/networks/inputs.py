"""The R-network's inputs and outputs in network units (paper section 4.1, DESIGN.md section 4).

One definition, used by training (``train_r.examples``) and by whatever runs a trained network
on live sample buffers (``RadianceReconstructor``, the ``net`` of ``reconstruct_hierarchy``):

- **scale**: radiance is divided by a per-tile scale ``s``, the mean luminance of the parent's
  children's sample means over the tile's pixels (inputs only, never the GT, so it is known at
  render time), floored at ``SCALE_FLOOR`` times the brightest sample mean around and at
  ``SCALE_MIN``, so that a scene's normalized inputs do not depend on its overall brightness;
- **G**: the 24 G-buffer channels made scale-free (``geometry``), the 2 radiance gradients in
  units of the pixel's scale, signed-log encoded (``gradient_channels``), then the 6 extended
  channels (normal and position in the tile frame); standardized per channel (``Normalization``);
- **R**: per child ``log1p(mean / s)``, ``log1p(var / s^2)`` and, extended, ``log1p(count)``
  (``encode_children``);
- **output**: the children's values over ``s``, linear; ``decode`` clamps at 0 and multiplies.

Input sets (``INPUTS``): ``paper`` is section 4.1's (26 G channels, 4 per child); ``extended``
adds what the paper's input cannot tell apart (the surface's orientation relative to the tile
frame the directions live in; a variance of 0 at one sample against a noiseless block). The
extended channels come after the paper's, so one prepared file serves both (``select_inputs``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pipeline.imaging import LUMINANCE

G_CHANNELS = 26
"""The paper's geometric channels: 24 from the G-buffer, the 2 radiance gradients."""
R_CHANNELS = 4
"""Per child: mean RGB of its samples and their variance."""
INPUTS = {"paper": (G_CHANNELS, R_CHANNELS), "extended": (G_CHANNELS + 6, R_CHANNELS + 1)}
"""Input set -> (G channels, channels per child)."""
GRADIENTS = slice(24, 26)
"""Where the radiance gradients sit among the G channels."""
TILE_NORMAL = slice(26, 29)
"""Where the pixel's normal in its tile's frame sits among the extended G channels (the
``normals`` that ``reconstruct_hierarchy`` multiplies the children's coverage from)."""
SCALE_MIN = 1e-30
SCALE_FLOOR = 1e-6
_POSITION = ("position",)
_DEPTH_LIKE = ("position_var", "position_dx", "position_dy", "depth", "depth_grad")


def select_inputs(g, r, inputs: str):
    """The channels of input set ``inputs`` from the extended (..., 32, H, W) g and
    (..., 16, 5, H, W) r (numpy arrays or torch tensors)."""
    if inputs not in INPUTS:
        raise ValueError(f"unknown input set {inputs!r} (known: {', '.join(INPUTS)})")
    ng, nr = INPUTS[inputs]
    return g[..., :ng, :, :], r[..., :nr, :, :]


def reference_depth(features: Mapping[str, np.ndarray]) -> float:
    """The crop's mean depth over its valid pixels (1 where there is none)."""
    mask = features["mask"] > 0
    ref = float(features["depth"][mask].mean()) if mask.any() else 1.0
    return ref if np.isfinite(ref) and ref > 0 else 1.0


def geometry(features: Mapping[str, np.ndarray], layers: Mapping[str, str]) -> np.ndarray:
    """(24, H, W) scale-free G-buffer channels of a crop, in the order of ``layers`` (the
    groundtruth's ``G_LAYERS``): positions about the crop's mean position and, like depths and
    their gradients, over the crop's mean depth; 0 outside the valid pixels."""
    mask = features["mask"] > 0
    ref = reference_depth(features)
    centre = features["position"][mask].mean(0) if mask.any() else np.zeros(3)
    chans = []
    for name in layers:
        a = np.asarray(features[name], np.float64)
        a = a[..., None] if a.ndim == 2 else a
        if name in _POSITION:
            a = (a - centre) / ref
        elif name in _DEPTH_LIKE:
            a = a / (ref ** 2 if name.endswith("_var") else ref)
        chans.append(np.where(mask[..., None], a, 0.0))
    out = np.concatenate(chans, -1).transpose(2, 0, 1)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def gradient_channels(grad, scale):
    """Radiance gradients (..., 2, H, W) in units of the pixel's scale (..., H, W), signed-log
    encoded (numpy or torch)."""
    if isinstance(grad, torch.Tensor):
        s = scale[..., None, :, :]
        g = torch.where(s > 0, grad / torch.where(s > 0, s, torch.ones_like(s)),
                        torch.zeros_like(grad))
        return torch.sign(g) * torch.log1p(g.abs())
    s = np.asarray(scale, np.float64)[..., None, :, :]
    g = np.where(s > 0, grad / np.where(s > 0, s, 1.0), 0.0)
    return np.sign(g) * np.log1p(np.abs(g))


def encode_children(mean, var, count, scale):
    """R features (..., 16, 5) from linear child means (..., 16, 3), variances (..., 16) and
    counts (..., 16), with ``scale`` (...) broadcast over the children (numpy or torch)."""
    if isinstance(mean, torch.Tensor):
        s = scale[..., None, None]
        return torch.cat([torch.log1p(mean.clamp(min=0) / s),
                          torch.log1p(var.clamp(min=0)[..., None] / s ** 2),
                          torch.log1p(count.to(mean.dtype))[..., None]], -1)
    s = np.asarray(scale, np.float64)[..., None, None]
    return np.concatenate([np.log1p(np.maximum(mean, 0) / s),
                           np.log1p(np.maximum(var, 0)[..., None] / s ** 2),
                           np.log1p(np.asarray(count, np.float64))[..., None]], -1)


def child_counts(r: np.ndarray) -> np.ndarray:
    """(..., H, W) float32 the mean samples a child holds, from extended encoded children
    (..., 16, 5, H, W; channel 4 ``log1p(count)``, ``encode_children``)."""
    return np.expm1(np.asarray(r[..., 4, :, :], np.float32)).mean(-3)


def scale_floor(brightest: float) -> float:
    """The floor of every scale, from the brightest sample mean of the crop or image."""
    return max(SCALE_FLOOR * brightest, SCALE_MIN)


@dataclass(frozen=True)
class Normalization:
    """Per-channel standardization of G, measured on the first training crops."""

    mean: np.ndarray
    std: np.ndarray

    def to_json(self) -> dict[str, list[float]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_json(cls, d: dict[str, list[float]]) -> Normalization:
        return cls(np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32))

    def apply(self, g: torch.Tensor) -> torch.Tensor:
        m = torch.as_tensor(self.mean, device=g.device)[None, :, None, None]
        s = torch.as_tensor(self.std, device=g.device)[None, :, None, None]
        return (g - m) / s


class RadianceReconstructor(nn.Module):
    """A trained R-network with its input encoding: linear statistics in, linear values out.

    ``forward(g, stats, wrap)`` takes ``g`` (B, 32, H, W), the extended G channels with the
    radiance gradients (channels 24-25) still linear, and ``stats`` (B, 16, 5, H, W): per child
    the linear mean RGB, variance and sample count (``reconstruct_hierarchy`` with
    ``linear_encode``). Each example's scale is computed from its inputs as in training (the
    mean child luminance over the pixels that have samples), floored at ``floor``. The network
    was trained on its values times the children's covered fractions: pass
    ``normals=g[:, TILE_NORMAL]`` to ``reconstruct_hierarchy`` with it. With a ``blend`` head
    (``networks.blend``, stored with the weights when the checkpoint chose it), pass
    ``refine=rec.refine`` too: it blends the covered values with the samples.
    """

    def __init__(self, net: nn.Module, norm: Normalization, inputs: str = "paper",
                 floor: float = SCALE_MIN, blend: nn.Module | None = None) -> None:
        super().__init__()
        if inputs not in INPUTS:
            raise ValueError(f"unknown input set {inputs!r} (known: {', '.join(INPUTS)})")
        self.net, self.norm, self.inputs, self.floor = net, norm, inputs, floor
        self.blend = blend

    def encoded(self, stats: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """(B, 16, 5, H, W) the children's R features (``encode_children``) at scales ``s``."""
        m = stats.permute(0, 3, 4, 1, 2)  # (B, H, W, 16, 5)
        return encode_children(m[..., :3], m[..., 3], m[..., 4], s).permute(0, 3, 4, 1, 2)

    def scales(self, stats: torch.Tensor, tiles: torch.Tensor | None = None) -> torch.Tensor:
        """(B, H, W) each pixel's scale: the mean over its tile's pixels of the children's mean
        luminance. ``tiles`` (B, H, W) gives each pixel's tile (-1: not counted); without it
        an example is one tile of the pixels that have samples."""
        b, _, _, h, w = stats.shape
        lum = torch.as_tensor(LUMINANCE, dtype=stats.dtype, device=stats.device)
        per_pixel = torch.einsum("bjchw,c->bhw", stats[:, :, :3].clamp(min=0), lum) / 16
        if tiles is None:
            tiles = torch.where((stats[:, :, 4] > 0).any(1), 0, -1)
        n = int(tiles.max()) + 1 if tiles.numel() else 1
        ids = (torch.arange(b, device=stats.device)[:, None, None] * n
               + tiles.clamp(min=0)).flatten()
        ok = (tiles >= 0).flatten()
        sums = torch.zeros(b * n, dtype=stats.dtype, device=stats.device)
        sums.index_add_(0, ids[ok], per_pixel.flatten()[ok])
        cnt = torch.zeros_like(sums).index_add_(0, ids[ok], torch.ones_like(sums[:1])
                                                .expand(int(ok.sum())))
        return (sums / cnt.clamp(min=1))[ids].view(b, h, w).clamp(min=self.floor)

    @property
    def conserving(self) -> bool:
        """The network keeps each parent's energy (``networks.conserve``): it needs the
        children's coverage and the pixels' tiles."""
        return bool(getattr(self.net, "conserving", False))

    def forward(self, g: torch.Tensor, stats: torch.Tensor, wrap: torch.Tensor,
                tiles: torch.Tensor | None = None, coverage: torch.Tensor | None = None
                ) -> torch.Tensor:
        """Linear child values; covered (times ``coverage`` (B, 16, H, W)) where it is given.
        ``tiles`` (B, H, W): each pixel's tile, -1 where it holds no parent (None: one tile);
        a pixel without samples in the parent counts in neither the scale nor the kernel."""
        has = (stats[:, :, 4] > 0).any(1)
        tiles = torch.where(has, 0 if tiles is None else tiles, -1)
        s = self.scales(stats, tiles)
        g = torch.cat([g[:, :GRADIENTS.start], gradient_channels(g[:, GRADIENTS], s),
                       g[:, GRADIENTS.stop:]], 1)
        g, r = select_inputs(g, self.encoded(stats, s), self.inputs)
        out = self.net(self.norm.apply(g), r.contiguous(), wrap, coverage, tiles,
                       stats[:, :, 4].mean(1))
        return out.clamp(min=0) * s[:, None, None]

    def refine(self, values: torch.Tensor, stats: torch.Tensor,
               tiles: torch.Tensor | None = None) -> torch.Tensor:
        """The blend head's ``(1 - w) x + w m`` of linear ``values`` (B, 16, 3, H, W: ``forward``'s
        output times the coverage) with the children's samples ``stats`` (scales and ``tiles``
        as in ``forward``); ``values`` unchanged without a head."""
        if self.blend is None:
            return values
        s = self.scales(stats, tiles)[:, None, None]
        return self.blend(values / s, self.encoded(stats, s[:, 0, 0])) * s


def linear_encode(mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor,
                  tile: torch.Tensor) -> torch.Tensor:
    """``reconstruct_hierarchy``'s encode for a ``RadianceReconstructor``: the linear
    statistics stacked (B, 16, 5, H, W)."""
    return torch.cat([mean, var, count.to(mean.dtype)], 2)
