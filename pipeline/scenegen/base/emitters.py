"""Scenes lit by small, bright emitters (requirement group "small-emitter").

A 1 cm sphere light, several tiny coloured lights, a spot light on a stage and a point light in
a slatted lantern. Light sampling must find a tiny target; the incident radiance is a few
near-delta peaks plus a dim indirect background.
"""

from __future__ import annotations

import math

from pipeline.scenegen.base.builder import SceneBuilder
from pipeline.scenegen.base.common import PALETTE, room


def _furniture(b: SceneBuilder, prefix: str, wood: str, cloth: str) -> None:
    """A small table with a stool and a cabinet, shared by the small-light rooms."""
    parts = [((-0.9, 0.70, -0.9), (0.1, 0.74, -0.3))]
    for x in (-0.85, 0.02):
        for z in (-0.85, -0.37):
            parts.append(((x, 0, z), (x + 0.04, 0.70, z + 0.04)))
    b.boxes(f"{prefix}-table", parts, wood)
    b.cylinder(f"{prefix}-stool", (0.6, 0, 0.2), (0.6, 0.45, 0.2), 0.2, cloth, sections=20)
    b.box(f"{prefix}-cabinet", (-1.95, 0, 0.6), (-1.45, 1.2, 1.6), wood)


def tiny_sphere_light(b: SceneBuilder) -> None:
    wall = b.diffuse("ts-wall", (0.72, 0.70, 0.66))
    floor = b.diffuse("ts-floor", (0.40, 0.33, 0.27))
    wood = b.diffuse("ts-wood", (0.50, 0.34, 0.20))
    cloth = b.diffuse("ts-cloth", (0.20, 0.30, 0.50))
    bulb = b.diffuse("ts-bulb-mat", 0.8)
    room(b, "ts", (-2, 0, -2), (2, 2.5, 2), wall, materials={"floor": floor})
    _furniture(b, "ts", wood, cloth)
    b.sphere("ts-vase", (-0.4, 0.86, -0.6), 0.12, cloth)
    # A 1 cm sphere at 1e4 W/m^2/sr (~40 W): the whole room hangs on a tiny target.
    b.sphere("ts-light", (0.2, 1.7, -0.3), 0.01, bulb, emitter=1.0e4)
    b.view((1.7, 1.4, 1.8), (-0.5, 0.9, -0.8), fov=65)


def tiny_lights(b: SceneBuilder) -> None:
    wall = b.diffuse("tl-wall", (0.70, 0.70, 0.70))
    floor = b.diffuse("tl-floor", (0.35, 0.35, 0.38))
    bulb = b.diffuse("tl-bulb-mat", 0.8)
    room(b, "tl", (-2.5, 0, -2.5), (2.5, 2.6, 2.5), wall, materials={"floor": floor})
    # Seven 6 mm coloured lights among pillars and blocks: overlapping coloured shadows.
    mats = [b.diffuse(f"tl-obj-mat-{i}", c) for i, c in enumerate(PALETTE[:4])]
    for i, (x, z) in enumerate([(-1.2, -1.0), (0.3, -1.4), (1.3, 0.2), (-0.6, 0.9)]):
        b.cylinder(f"tl-pillar-{i}", (x, 0, z), (x, 1.2 + 0.3 * i, z), 0.15, mats[i],
                   sections=16)
    b.box_rotated("tl-block", (0.1, 0.25, 0.0), (0.6, 0.5, 0.6), 30, mats[2])
    colours = [(1.0, 0.45, 0.15), (0.3, 0.5, 1.0), (1.0, 0.9, 0.7), (0.4, 1.0, 0.4),
               (1.0, 0.3, 0.6), (0.9, 0.9, 1.0), (1.0, 0.7, 0.3)]
    spots = [(-1.8, 0.4, -1.8), (-0.5, 1.6, -0.4), (0.8, 0.9, -1.0), (1.9, 2.3, 1.6),
             (-1.0, 0.3, 1.6), (0.5, 2.0, 1.0), (1.6, 0.6, -2.0)]
    for i, (p, c) in enumerate(zip(spots, colours, strict=True)):
        b.sphere(f"tl-light-{i}", p, 0.006, bulb, emitter=tuple(1.2e4 * v for v in c))
    b.view((2.1, 1.5, 2.2), (-0.6, 0.8, -0.7), fov=70)


def spot_stage(b: SceneBuilder) -> None:
    wall = b.diffuse("ss-wall", (0.30, 0.30, 0.32))
    floor = b.diffuse("ss-floor", (0.25, 0.22, 0.20))
    stone = b.diffuse("ss-stone", (0.75, 0.73, 0.70))
    red = b.plastic("ss-red", (0.6, 0.1, 0.08), alpha=0.2)
    room(b, "ss", (-3, 0, -3), (3, 3, 3), wall, materials={"floor": floor})
    # One spot light onto a pedestal in a dark room: a small pool of direct light and a very
    # dim, bounce-lit surround; the spot itself is a delta light.
    b.box("ss-pedestal", (-0.35, 0, -0.35), (0.35, 0.9, 0.35), stone)
    b.sphere("ss-ball", (-0.05, 1.1, 0.05), 0.2, red)
    b.cylinder("ss-post", (0.18, 0.9, -0.15), (0.18, 1.35, -0.15), 0.06, stone, sections=16)
    b.spot_light((1.6, 2.9, 1.2), (0, 0.9, 0), 60.0, cutoff_angle=22, beam_width=15)
    b.view((2.6, 1.5, 2.4), (0, 0.8, 0), fov=55)


def lantern_slats(b: SceneBuilder) -> None:
    wall = b.diffuse("ls-wall", (0.75, 0.72, 0.66))
    floor = b.diffuse("ls-floor", (0.42, 0.35, 0.28))
    iron = b.diffuse("ls-iron", (0.08, 0.08, 0.08))
    cloth = b.diffuse("ls-cloth", (0.25, 0.35, 0.25))
    room(b, "ls", (-2.5, 0, -2.5), (2.5, 2.6, 2.5), wall, materials={"floor": floor})
    # A point light in a lantern of 12 bars with solid top and bottom plates: light leaves
    # only sideways, in 12 wedges that stripe the walls.
    cy, r, h = 1.5, 0.12, 0.3
    parts = [((-r - 0.02, cy - h / 2 - 0.02, -r - 0.02), (r + 0.02, cy - h / 2, r + 0.02)),
             ((-r - 0.02, cy + h / 2, -r - 0.02), (r + 0.02, cy + h / 2 + 0.02, r + 0.02))]
    b.boxes("ls-plates", parts, iron)
    for i in range(12):
        a = 2 * math.pi * i / 12
        x, z = r * math.cos(a), r * math.sin(a)
        b.cylinder(f"ls-bar-{i}", (x, cy - h / 2, z), (x, cy + h / 2, z), 0.012, iron,
                   sections=6)
    b.cylinder("ls-chain", (0, cy + h / 2 + 0.02, 0), (0, 2.6, 0), 0.008, iron, sections=6)
    b.point_light((0, cy, 0), 8.0)
    b.box("ls-chest", (-2.4, 0, -1.0), (-1.8, 0.5, 0.2), cloth)
    b.sphere("ls-ball", (0.9, 0.3, -0.9), 0.3, wall)
    b.view((2.0, 1.4, 2.2), (-0.5, 1.0, -0.8), fov=70)
