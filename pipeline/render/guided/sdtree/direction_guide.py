"""The ``DirectionGuide`` of an SD-tree: what the ``guided`` integrator samples.

The context of a lane is its vertex's spatial leaf and lobe class (diffuse only, or with a glossy
lobe); the selection probability is the tree's per leaf and class (``SDTree.alpha``), and 0 in
leaves whose distribution was not learned. Create after ``mitsuba.set_variant``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.render.guided.sdtree.guide_dr import SDTreeGuideDr
from pipeline.render.guided.sdtree.tree import N_LOBE_CLASSES


class SDTreeDirectionGuide:
    """The ``DirectionGuide`` of an SD-tree: the vertex's spatial leaf and lobe class (diffuse
    only, or with a glossy lobe), whose selection probability is the tree's (``SDTree.alpha``,
    learned per leaf and class, or fixed), 0 in leaves whose distribution was not learned
    (uniform); used at every smooth vertex (``all_vertices``) or at the first one only. The
    context is ``leaf * 2 + class``."""

    per_pixel = False

    def __init__(self, tree: SDTreeGuideDr, alpha: np.ndarray | float, all_vertices: bool = True,
                 diffuse_only: bool = True) -> None:
        import mitsuba as mi

        self.tree = tree
        a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (tree.n_leaves, N_LOBE_CLASSES))
        self.alpha = np.where(tree.trained[:, None], np.clip(a, 0.0, 1.0), 0.0)
        self.all_vertices = bool(all_vertices)
        self.diffuse_only = bool(diffuse_only)
        self.leaf_alpha = mi.Float(self.alpha.astype(np.float32).ravel())

    def at(self, si: Any, pixel: Any, active: Any) -> Any:
        import drjit as dr
        import mitsuba as mi

        glossy = mi.has_flag(si.bsdf().flags(), mi.BSDFFlags.Glossy)
        return self.tree.lookup(si.p, active) * N_LOBE_CLASSES + dr.select(
            glossy, mi.UInt32(1), mi.UInt32(0))

    def alpha_at(self, ctx: Any, active: Any) -> Any:
        import drjit as dr
        import mitsuba as mi

        return dr.gather(mi.Float, self.leaf_alpha, ctx, active)

    def sample(self, ctx: Any, s1: Any, s2: Any, active: Any) -> Any:
        d, _ = self.tree.sample(ctx // N_LOBE_CLASSES, s1, s2, active)
        return d

    def pdf(self, ctx: Any, d: Any, active: Any) -> Any:
        return self.tree.pdf(ctx // N_LOBE_CLASSES, d, active)
