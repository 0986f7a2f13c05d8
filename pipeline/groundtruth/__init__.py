"""The groundtruth stage (paper sections 3, 4.1, 6.1; DESIGN.md sections 2-4 and 10).

Per scene variant and image crop: G-buffer features at the first non-specular vertex of each
pixel, tile frames, the ground-truth incident radiance field of every valid pixel on a G x G grid
over its tile-frame square, and sparse sample buffers at every (samples per block, depth) pair.
``dataset`` is what later stages read; ``trace_fields`` is what the evaluation's oracles of
the preview and the irradiance trace their GT with.
"""

from pipeline.groundtruth.dataset import (
    Buffer,
    Crop,
    TileFrame,
    crop_splits,
    open_crop,
    split_crops,
)
from pipeline.groundtruth.features import G_LAYERS, crop_features
from pipeline.groundtruth.field import block_means, trace_fields

__all__ = ["G_LAYERS", "Buffer", "Crop", "TileFrame", "block_means", "crop_features",
           "crop_splits", "open_crop", "split_crops", "trace_fields"]
