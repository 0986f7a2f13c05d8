"""The ``DirectionGuide`` protocol: what the ``guided`` integrator needs of a guide.

A guide gives, per lane, a context at the guided vertex (``at``), a selection probability
(``alpha_at``), and a sampler of world directions with its solid-angle density (``sample``,
``pdf``) that agree exactly, so the integrator's sampling and MIS weights use one density.
``PixelGuide`` (``pixel``) and the SD-tree's guide (``sdtree.direction_guide``) implement it.
"""

from __future__ import annotations

from typing import Any, Protocol


class DirectionGuide(Protocol):
    """What the integrator needs of a guide (all methods trace inside the symbolic loop).

    Optional attributes the integrator reads: ``all_vertices`` (True: guide every vertex with a
    smooth BSDF, not only the first) and ``diffuse_only`` (True: only where the BSDF has a
    diffuse lobe)."""

    per_pixel: bool
    """True: ``at`` needs the film pixel of each lane (and width/height must match the film)."""

    def at(self, si: Any, pixel: Any, active: Any) -> Any:
        """Per-lane context at the guided vertex (e.g. pixel and frame, or a spatial leaf)."""

    def alpha_at(self, ctx: Any, active: Any) -> Any:
        """Guide selection probability in [0, 1) per lane."""

    def sample(self, ctx: Any, s1: Any, s2: Any, active: Any) -> Any:
        """A world direction from one uniform Float and one uniform Point2f."""

    def pdf(self, ctx: Any, d: Any, active: Any) -> Any:
        """Solid-angle density at world direction ``d`` (exactly what ``sample`` realizes)."""
