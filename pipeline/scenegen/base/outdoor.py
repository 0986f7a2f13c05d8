"""Open scenes under a sky (requirement group "outdoor").

Objects on a ground plane, a courtyard with a covered arcade, a street canyon between tall
buildings and a pergola: a sun (directional, a delta light) plus a sky, with sharp sun shadows,
sky-only regions in shade and, in the canyon and the arcade, mostly bounced light.
"""

from __future__ import annotations

from pipeline.scenegen.base.builder import SceneBuilder, sky_gradient
from pipeline.scenegen.base.common import PALETTE, ground


def sunny_objects(b: SceneBuilder) -> None:
    tiles = b.diffuse("so2-ground", b.texture("checker", 128))
    mats = [b.diffuse(f"so2-mat-{i}", c) for i, c in enumerate(PALETTE[:5])]
    ground(b, "so2-ground-slab", tiles, uv_scale=0.25)
    b.sphere("so2-ball", (0, 0.5, 0), 0.5, mats[0])
    b.box_rotated("so2-cube", (1.3, 0.35, -0.6), (0.7, 0.7, 0.7), 25, mats[1])
    b.cylinder("so2-drum", (-1.2, 0, -0.8), (-1.2, 1.1, -0.8), 0.3, mats[2], sections=32)
    # An arch: light under it comes from the sky at grazing angles only.
    b.boxes("so2-arch", [((-0.6, 0, -2.2), (-0.35, 1.4, -1.9)), ((0.35, 0, -2.2), (0.6, 1.4, -1.9)),
                         ((-0.6, 1.4, -2.2), (0.6, 1.65, -1.9))], mats[3])
    b.sphere("so2-pebble", (0.9, 0.15, 0.9), 0.15, mats[4])
    b.sun((-0.5, -0.8, -0.4), 3.0)
    b.sky(0.3)
    b.view((3.6, 2.0, 4.6), (0, 0.5, -0.4), fov=50)


def courtyard(b: SceneBuilder) -> None:
    stone = b.diffuse("cy-stone", (0.68, 0.62, 0.52))
    paving = b.diffuse("cy-paving", b.texture("bricks", 256))
    bark = b.diffuse("cy-bark", (0.25, 0.18, 0.12))
    leaves = b.diffuse("cy-leaves", (0.12, 0.30, 0.08))
    ground(b, "cy-ground", paving, uv_scale=0.25)
    # A 10 m square court closed by 4 m walls; on the north side an arcade of four openings
    # leads into a roofed gallery that only bounced light and a strip of sky reach.
    h, s, t = 4.0, 5.0, 0.4
    b.box("cy-south", (-s - t, 0, s), (s + t, h, s + t), stone)
    b.box("cy-east", (s, 0, -7.4), (s + t, h, s), stone)
    b.box("cy-west", (-s - t, 0, -7.4), (-s, h, s), stone)
    arches = [((x - 0.7, 0, -6), (x + 0.7, 2.4, -4)) for x in (-3.6, -1.2, 1.2, 3.6)]
    b.wall("cy-arcade", (-s, 0, -s - 0.3), (s, h, -s), stone, holes=arches)
    b.box("cy-gallery-back", (-s, 0, -7.4), (s, h, -7.0), stone)
    b.box("cy-gallery-roof", (-s, 3.0, -7.0), (s, 3.3, -s - 0.3), stone)
    b.cylinder("cy-basin", (0, 0, 0.5), (0, 0.5, 0.5), 1.0, stone, sections=40)
    b.cylinder("cy-spout", (0, 0.5, 0.5), (0, 1.1, 0.5), 0.12, stone, sections=16)
    b.cylinder("cy-trunk", (2.8, 0, -2.6), (2.8, 2.2, -2.6), 0.12, bark, sections=12)
    b.sphere("cy-crown", (2.8, 2.9, -2.6), 1.0, leaves)
    b.sun((-0.6, -0.55, -0.3), 5.0)
    b.sky(0.4)
    b.view((4.2, 1.7, 4.3), (-1.5, 1.3, -3.5), fov=70)


def street_canyon(b: SceneBuilder) -> None:
    asphalt = b.diffuse("sc-asphalt", 0.12)
    curb = b.diffuse("sc-curb", (0.45, 0.45, 0.43))
    facade = [b.diffuse(f"sc-facade-{i}", c) for i, c in enumerate(
        [(0.62, 0.55, 0.45), (0.50, 0.50, 0.52), (0.70, 0.60, 0.50), (0.45, 0.40, 0.36)])]
    frame = b.diffuse("sc-frame", (0.85, 0.85, 0.82))
    ground(b, "sc-road", asphalt)
    b.box("sc-walk-w", (-3.0, 0, -45), (-2.0, 0.15, 25), curb)
    b.box("sc-walk-e", (2.0, 0, -45), (3.0, 0.15, 25), curb)
    # A 4 m street between 10-16 m buildings: the sun reaches only the upper east facades, the
    # street is lit by the sky strip overhead and by bounces off the facades.
    heights = [12.0, 16.0, 10.0, 14.0]
    for side, (x0, x1, face) in enumerate([(-10.0, -3.0, -3.0), (3.0, 10.0, 3.0)]):
        for k in range(4):
            z1 = 25 - 17.5 * k
            z0 = z1 - 17.5
            h = heights[(k + 2 * side) % 4]
            b.box(f"sc-block-{side}-{k}", (x0, 0, z0), (x1, h, z1), facade[(k + side) % 4])
            # Window sills and balconies sticking out of the facade: small overhangs.
            sgn = 1.0 if side == 0 else -1.0
            parts = []
            for f in range(1, int(h // 3)):
                for w in range(5):
                    zc = z0 + 2.0 + 3.4 * w
                    y = 3.0 * f
                    out = 0.9 if (f + w + k) % 5 == 0 else 0.12
                    xa, xb = sorted((face, face + sgn * out))
                    parts.append(((xa, y, zc - 0.7), (xb, y + 0.1, zc + 0.7)))
            b.boxes(f"sc-sills-{side}-{k}", parts, frame)
    b.envmap("sc-sky", sky_gradient((0.25, 0.40, 0.85), (0.85, 0.88, 0.92), (0.2, 0.18, 0.15)),
             scale=0.8)
    b.sun((0.6, -0.6, -0.3), 8.0)
    b.view((-0.5, 1.7, 18.0), (0.4, 5.0, -20.0), fov=60)


def pergola(b: SceneBuilder) -> None:
    grass = b.diffuse("pg-grass", (0.12, 0.25, 0.07))
    wood = b.diffuse("pg-wood", b.texture("wood", 256))
    stone = b.diffuse("pg-stone", (0.6, 0.58, 0.55))
    ground(b, "pg-ground", grass, uv_scale=0.2)
    # Posts, two beams and 14 slats: the sun paints a grid of thin stripes over the furniture.
    w, d, h = 1.5, 1.2, 2.4
    parts = [((x - 0.06, 0, z - 0.06), (x + 0.06, h, z + 0.06)) for x in (-w, w) for z in (-d, d)]
    parts += [((-w - 0.2, h, z - 0.05), (w + 0.2, h + 0.18, z + 0.05)) for z in (-d, d)]
    parts += [((-w - 0.1 + 0.23 * i, h + 0.18, -d - 0.3),
               (-w - 0.05 + 0.23 * i, h + 0.33, d + 0.3)) for i in range(14)]
    b.boxes("pg-frame", parts, wood)
    b.boxes("pg-bench", [((-1.0, 0.42, -0.9), (1.0, 0.47, -0.5)),
                         ((-0.95, 0, -0.85), (-0.85, 0.42, -0.55)),
                         ((0.85, 0, -0.85), (0.95, 0.42, -0.55))], wood)
    b.cylinder("pg-table", (0, 0, 0.3), (0, 0.72, 0.3), 0.45, stone, sections=32)
    b.sphere("pg-ball", (0.1, 0.84, 0.3), 0.12, stone)
    b.sun((-0.3, -0.8, -0.5), 4.0)
    b.sky(0.4)
    b.view((3.5, 1.8, 3.8), (0, 0.7, 0), fov=55)
