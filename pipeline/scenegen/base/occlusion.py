"""Scenes with strong occlusion and contact shadows (requirement group "occlusion").

Stairs with balusters, a bookcase full of objects, a table with chairs (many thin legs), a hall
of pillars lit through doorways, and a clutter of boxes in a corner: visibility changes fast,
so the incident radiance at a point is a patchwork of occluded and lit directions.
"""

from __future__ import annotations

from pipeline.scenegen.base.builder import SceneBuilder, Vec3
from pipeline.scenegen.base.common import PALETTE, ground, room


def stairs(b: SceneBuilder) -> None:
    wall = b.diffuse("st-wall", (0.72, 0.72, 0.70))
    floor = b.diffuse("st-floor", (0.42, 0.36, 0.30))
    step_mat = b.diffuse("st-step-mat", (0.55, 0.50, 0.45))
    metal = b.conductor("st-metal", "Cr", alpha=0.3)
    lamp = b.diffuse("st-lamp-mat", 0.8)
    room(b, "st", (-2, 0, -3), (2, 4, 3), wall, materials={"floor": floor})
    # 12 solid steps up to a landing along the east wall; the balusters and the space under
    # the landing give sharp, thin shadows.
    rise, run, n, x0, x1, z_start = 0.2, 0.28, 12, 0.6, 2.0, 2.2
    steps = [((x0, 0, z_start - (i + 1) * run), (x1, (i + 1) * rise, z_start - i * run))
             for i in range(n)]
    z_land = z_start - n * run
    steps.append(((x0, n * rise - 0.2, -3), (x1, n * rise, z_land)))  # landing slab
    steps.append(((x0, 0, -3), (x0 + 0.15, n * rise - 0.2, -2.85)))  # landing post
    b.boxes("st-steps", steps, step_mat)
    for i in range(n):
        z = z_start - (i + 0.5) * run
        b.cylinder(f"st-baluster-{i}", (x0 + 0.05, (i + 1) * rise, z),
                   (x0 + 0.05, (i + 1) * rise + 0.9, z), 0.015, metal, sections=8)
    b.cylinder("st-rail", (x0 + 0.05, rise + 0.9, z_start - 0.5 * run),
               (x0 + 0.05, n * rise + 0.9, z_land + 0.5 * run), 0.025, metal, sections=12)
    b.box("st-crate", (-1.6, 0, -0.6), (-0.9, 0.7, 0.1), step_mat)
    b.sphere("st-ball", (-0.5, 0.25, 1.4), 0.25, wall)
    b.rectangle("st-light", (-1.0, 3.995, 1.0), (0, -1, 0), (0.8, 0.8), lamp, emitter=15.0)
    b.view((-1.8, 1.6, 2.8), (1.0, 1.2, -0.5), fov=70)


def shelves(b: SceneBuilder) -> None:
    wall = b.diffuse("sh-wall", (0.70, 0.68, 0.64))
    floor = b.diffuse("sh-floor", (0.40, 0.32, 0.25))
    wood = b.diffuse("sh-wood", (0.50, 0.34, 0.20))
    lamp = b.diffuse("sh-lamp-mat", 0.8)
    room(b, "sh", (-2, 0, -2), (2, 2.6, 2), wall, materials={"floor": floor})
    # A bookcase: sides, back, five boards; objects fill the shelves, leaving deep crevices
    # that see the light only through narrow gaps.
    x0, x1, z0, z1, top = -1.0, 1.0, -2.0, -1.65, 2.0
    boards = [0.0, 0.45, 0.9, 1.35, 1.8]
    parts = [((x0, 0, z0), (x0 + 0.03, top, z1)), ((x1 - 0.03, 0, z0), (x1, top, z1)),
             ((x0, 0, z0), (x1, top, z0 + 0.02))]
    parts += [((x0, y, z0), (x1, y + 0.03, z1)) for y in boards]
    b.boxes("sh-case", parts, wood)
    mats = [b.diffuse(f"sh-book-mat-{i}", c) for i, c in enumerate(PALETTE)]
    for s, y in enumerate(boards[:4]):
        y += 0.03
        x, i = x0 + 0.05, 0
        while x < x1 - 0.12:
            k = (s * 5 + i * 3) % len(PALETTE)
            w = 0.03 + 0.01 * ((i * 7 + s) % 4)
            h = 0.22 + 0.04 * ((i * 5 + s * 3) % 4)
            if (i + s) % 9 == 4:  # a gap with a lying object
                b.sphere(f"sh-ball-{s}-{i}", (x + 0.08, y + 0.08, z0 + 0.18), 0.08, mats[k])
                x += 0.18
            else:
                b.box(f"sh-book-{s}-{i}", (x, y, z0 + 0.05), (x + w, y + h, z0 + 0.28), mats[k])
                x += w + 0.004
            i += 1
    b.cylinder("sh-vase", (0.5, 1.83, -1.8), (0.5, 2.1, -1.8), 0.06, mats[1], sections=16)
    b.rectangle("sh-light", (0, 2.595, 0.6), (0, -1, 0), (0.6, 0.6), lamp, emitter=15.0)
    b.view((0.3, 1.3, 1.7), (0, 1.0, -1.8), fov=60)


def _chair(center: Vec3, back_dir: float) -> list[tuple[Vec3, Vec3]]:
    """Seat, four legs and a slatted back; ``back_dir`` (+1/-1) says which z side the back is."""
    cx, _, cz = center
    s, leg = 0.21, 0.03
    parts: list[tuple[Vec3, Vec3]] = [((cx - s, 0.43, cz - s), (cx + s, 0.46, cz + s))]
    for dx in (-1, 1):
        for dz in (-1, 1):
            x, z = cx + dx * (s - leg), cz + dz * (s - leg)
            top = 0.95 if dz == back_dir else 0.43
            parts.append(((x - leg / 2, 0, z - leg / 2), (x + leg / 2, top, z + leg / 2)))
    zb = cz + back_dir * (s - leg)
    for y in (0.62, 0.74, 0.86):
        parts.append(((cx - s + leg, y, zb - 0.01), (cx + s - leg, y + 0.05, zb + 0.01)))
    return parts


def table_chairs(b: SceneBuilder) -> None:
    wall = b.diffuse("tc-wall", (0.74, 0.72, 0.68))
    floor = b.diffuse("tc-floor", (0.38, 0.28, 0.20))
    wood = b.diffuse("tc-wood", (0.55, 0.38, 0.22))
    chair = b.diffuse("tc-chair-mat", (0.25, 0.22, 0.20))
    lamp = b.diffuse("tc-lamp-mat", 0.8)
    room(b, "tc", (-3, 0, -3), (3, 2.8, 3), wall, materials={"floor": floor})
    # Table and chairs: dozens of thin legs with contact shadows under a single ceiling light.
    parts = [((-0.8, 0.72, -0.45), (0.8, 0.76, 0.45))]
    for x in (-0.72, 0.72):
        for z in (-0.37, 0.37):
            parts.append(((x - 0.03, 0, z - 0.03), (x + 0.03, 0.72, z + 0.03)))
    b.boxes("tc-table", parts, wood)
    for i, (x, z, back) in enumerate([(-0.4, -0.7, -1), (0.4, -0.7, -1), (-0.4, 0.7, 1),
                                      (0.4, 0.7, 1)]):
        b.boxes(f"tc-chair-{i}", _chair((x, 0, z), back), chair)
    b.cylinder("tc-bowl", (0.1, 0.76, 0.05), (0.1, 0.84, 0.05), 0.12, lamp, sections=24)
    b.rectangle("tc-light", (0, 2.795, 0), (0, -1, 0), (0.6, 0.6), lamp, emitter=15.0)
    b.view((2.6, 1.7, 2.4), (0, 0.5, 0), fov=60)


def pillar_hall(b: SceneBuilder) -> None:
    stone = b.diffuse("ph-stone", (0.65, 0.62, 0.56))
    earth = b.diffuse("ph-ground", (0.45, 0.40, 0.33))
    ground(b, "ph-ground-slab", earth)  # also the hall's floor
    # A closed hall entered by three tall doorways on the west side; the sun shafts are cut up
    # by a 4 x 4 grid of pillars, the rest of the hall is lit by bounces.
    doors = [(-3.5, -2.5, 0, 2.8), (-0.5, 0.5, 0, 2.8), (2.5, 3.5, 0, 2.8)]
    room(b, "ph", (-5, 0, -5), (5, 3.5, 5), stone, t=0.3, skip=("floor",),
         holes={"west": doors})
    for i, x in enumerate((-3.0, -1.0, 1.0, 3.0)):
        for j, z in enumerate((-3.0, -1.0, 1.0, 3.0)):
            b.cylinder(f"ph-pillar-{i}-{j}", (x, 0, z), (x, 3.5, z), 0.22, stone, sections=16)
    b.sun((1.0, -0.5, 0.25), 8.0)
    b.sky(0.6)
    b.view((4.5, 1.6, 4.5), (-2.0, 1.0, -1.5), fov=70)


def box_clutter(b: SceneBuilder) -> None:
    wall = b.diffuse("bc-wall", (0.72, 0.72, 0.72))
    floor = b.diffuse("bc-floor", (0.45, 0.42, 0.38))
    lamp = b.diffuse("bc-lamp-mat", 0.8)
    cardboard = [b.diffuse(f"bc-card-{i}", c) for i, c in enumerate(
        [(0.55, 0.42, 0.28), (0.48, 0.36, 0.24), (0.62, 0.50, 0.35), (0.35, 0.30, 0.25)])]
    room(b, "bc", (-2, 0, -2), (2, 2.5, 2), wall, materials={"floor": floor})
    # A heap of boxes wedged into the corner (-2, -2): deep creases between boxes and walls.
    # (centre x, centre z, size x, size y, size z, yaw degrees, bottom y)
    heap = [(-1.6, -1.6, 0.8, 0.6, 0.8, 0, 0.0), (-0.8, -1.65, 0.7, 0.5, 0.7, 8, 0.0),
            (-1.65, -0.85, 0.7, 0.7, 0.6, -5, 0.0), (-1.55, -1.55, 0.6, 0.4, 0.6, 15, 0.6),
            (-0.9, -0.95, 0.5, 0.35, 0.5, 30, 0.0), (-0.2, -1.7, 0.4, 0.3, 0.5, -12, 0.0),
            (-1.7, -0.2, 0.5, 0.45, 0.5, 20, 0.0), (-0.85, -1.6, 0.45, 0.3, 0.45, -20, 0.5),
            (-1.6, -0.9, 0.45, 0.35, 0.4, 40, 0.7), (-1.5, -1.5, 0.35, 0.3, 0.35, -30, 1.0),
            (-0.3, -0.9, 0.3, 0.25, 0.3, 45, 0.0), (-1.0, -0.3, 0.35, 0.2, 0.6, 70, 0.0)]
    for i, (x, z, sx, sy, sz, yaw, y0) in enumerate(heap):
        b.box_rotated(f"bc-box-{i}", (x, y0 + sy / 2, z), (sx, sy, sz), yaw,
                      cardboard[i % len(cardboard)])
    b.rectangle("bc-light", (0.8, 2.495, 0.8), (0, -1, 0), (0.5, 0.5), lamp, emitter=25.0)
    b.view((1.3, 1.4, 1.5), (-1.3, 0.4, -1.3), fov=60)
