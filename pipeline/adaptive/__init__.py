"""The adaptive sampler shared by train_q and every renderer (paper sections 5 and 6.2; DESIGN.md
sections 3, 6 and 7).

- ``tiles``: a crop cut into tiles: each pixel's first vertex, its G maps and its tile frame.
- ``source``: new samples traced on demand at the pixels' first vertices (no stored pool).
- ``state``: a tile's state (its hierarchy, the samples of every leaf, every block's statistics)
  and the two actions on a block, **resample** and **refine**.
- ``qfeatures``: the Q-network's inputs [G, R^j, H^j, R^parent(j)] for blocks of tiles.
- ``reconstruct``: the R-network on nodes of tile states (one call for many nodes and tiles).
- ``algorithm2``: Algorithm 2, batched over tiles, with a heap of actions per tile.
- ``truth``: the block error against a GT field, with the GT's own noise removed.
- ``compare``: the partitions of Fig. 10 at equal samples, scored against the GT.
"""

from pipeline.adaptive.source import SampleSource
from pipeline.adaptive.state import ACTIONS, REFINE, RESAMPLE, Limits, TileState
from pipeline.adaptive.tiles import TileInputs, crop_tiles

__all__ = ["ACTIONS", "REFINE", "RESAMPLE", "Limits", "SampleSource", "TileInputs", "TileState",
           "crop_tiles"]
