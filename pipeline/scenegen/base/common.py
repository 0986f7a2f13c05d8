"""Shared pieces of the base scenes: rooms with openings, a colour palette.

Not a requirement group of its own; every themed module builds on these. A room is given by its
*interior* box; its six slabs (floor, ceiling, four walls) lie outside it, so the interior is
exactly the given box and openings are cut through the slabs with ``SceneBuilder.wall``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from pipeline.scenegen.base.builder import SceneBuilder, Vec3

# Muted, plausible albedos (linear RGB); cycled deterministically where a scene needs variety.
PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.63, 0.18, 0.14), (0.15, 0.35, 0.60), (0.70, 0.62, 0.30), (0.22, 0.48, 0.25),
    (0.55, 0.55, 0.55), (0.45, 0.25, 0.50), (0.75, 0.45, 0.20), (0.20, 0.20, 0.22),
)

SIDES = ("floor", "ceiling", "west", "east", "north", "south")
BIG = 1e3  # how far a hole reaches through a slab's thickness (it is clipped to the slab)


def room(b: SceneBuilder, prefix: str, lo: Vec3, hi: Vec3, material: str, *,
         materials: Mapping[str, str] | None = None, t: float = 0.1,
         holes: Mapping[str, Sequence[tuple[float, float, float, float]]] | None = None,
         skip: Sequence[str] = ()) -> None:
    """Six slabs of thickness ``t`` round the interior box ``lo .. hi`` (``prefix-room-<side>``).

    ``holes[side]`` lists openings as ``(u0, u1, v0, v1)`` in the slab's own plane: for
    west/east walls (x = const) u is z and v is y; for north/south walls (z = const) u is x and
    v is y; for floor/ceiling u is x and v is z. ``materials`` overrides ``material`` per side;
    ``skip`` leaves sides out (an open front, a missing roof).
    """
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    slabs = {
        "floor": ((x0 - t, y0 - t, z0 - t), (x1 + t, y0, z1 + t)),
        "ceiling": ((x0 - t, y1, z0 - t), (x1 + t, y1 + t, z1 + t)),
        "west": ((x0 - t, y0, z0 - t), (x0, y1, z1 + t)),
        "east": ((x1, y0, z0 - t), (x1 + t, y1, z1 + t)),
        "north": ((x0, y0, z0 - t), (x1, y1, z0)),
        "south": ((x0, y0, z1), (x1, y1, z1 + t)),
    }
    materials = materials or {}
    holes = holes or {}
    for side in SIDES:
        if side in skip:
            continue
        cut = []
        for u0, u1, v0, v1 in holes.get(side, ()):
            if side in ("west", "east"):
                cut.append(((-BIG, v0, u0), (BIG, v1, u1)))
            elif side in ("north", "south"):
                cut.append(((u0, v0, -BIG), (u1, v1, BIG)))
            else:
                cut.append(((u0, -BIG, v0), (u1, BIG, v1)))
        a, c = slabs[side]
        b.wall(f"{prefix}-room-{side}", a, c, materials.get(side, material), holes=cut)


def ground(b: SceneBuilder, name: str, material: str, half: float = 40.0,
           top: float = 0.0, **kw) -> None:
    """A large square ground slab whose top face is at ``y = top``."""
    b.box(name, (-half, top - 0.2, -half), (half, top, half), material, **kw)
