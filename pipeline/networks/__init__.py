"""The R-networks and what runs them, shared by training and evaluation (paper section 4,
DESIGN.md section 5). Depends only on torch, numpy, the manifest schema, ``pipeline.directions``
and ``pipeline.imaging``.

- ``layers``: conv stacks, the wrap-aware direction-space padding, block/grid rearrangements.
- ``rnet``: the four R-network kinds (image-direction of Fig. 5, image, direction,
  direction-image) and ``make_r_network``.
- ``layout``: flat indices of a batch of tiles' block hierarchies.
- ``blockstats``: per-pixel sample statistics (the R^j features) of every block, from the leaves.
- ``hierarchy``: ``reconstruct_hierarchy``, a whole hierarchy per tile, one network call a depth.
- ``inputs``: the input encoding and output decoding shared by training and inference
  (``RadianceReconstructor``: linear sample statistics in, radiance out).
- ``shrink``: the network's values combined with the children's sample means (a prior worth
  ``n0`` samples).
- ``blend``: a learned, input-dependent blend of those values with the samples (``BlendHead``).
- ``io``: save/load of weights and metadata without pickled code (safetensors).
"""

from pipeline.networks.blend import BlendHead
from pipeline.networks.blockstats import ChildStats, LeafSamples, child_stats
from pipeline.networks.hierarchy import Reconstruction, reconstruct_hierarchy
from pipeline.networks.inputs import INPUTS, Normalization, RadianceReconstructor, linear_encode
from pipeline.networks.io import load_blend, load_weights, save_weights
from pipeline.networks.layout import HierarchyLayout
from pipeline.networks.rnet import R_KINDS, RNetwork, make_r_network
from pipeline.networks.shrink import shrink

__all__ = [
    "INPUTS", "R_KINDS", "BlendHead", "ChildStats", "HierarchyLayout", "LeafSamples",
    "Normalization", "RNetwork", "RadianceReconstructor", "Reconstruction", "child_stats",
    "linear_encode", "load_blend", "load_weights", "make_r_network", "reconstruct_hierarchy",
    "save_weights", "shrink",
]
