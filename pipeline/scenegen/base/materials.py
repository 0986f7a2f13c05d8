"""Glossy, textured and specular scenes (requirement groups "glossy", "textured", "specular").

A glossy corridor, a room of procedural textures, rough and smooth metals, a mirror that is the
only way light reaches an alcove, glass objects casting caustics and a room seen through a glass
window. Low-roughness BSDFs make the useful directions narrow; delta BSDFs hide light from
next-event estimation entirely.
"""

from __future__ import annotations

from pipeline.scenegen.base.builder import SceneBuilder, sky_gradient
from pipeline.scenegen.base.common import ground, room


def glossy_corridor(b: SceneBuilder) -> None:
    floor = b.plastic("gc-floor", 0.06, alpha=0.04)
    wall = b.plastic("gc-wall", (0.60, 0.58, 0.55), alpha=0.15)
    ceiling = b.diffuse("gc-ceiling", 0.75)
    panel = b.conductor("gc-panel", "Al", alpha=0.08)
    lamp = b.diffuse("gc-lamp-mat", 0.8)
    # A 2 m wide, 14 m long corridor: a near-mirror floor and glossy walls reflect four ceiling
    # panels, so most light arrives along a few narrow lobes.
    room(b, "gc", (-1, 0, -12), (1, 2.6, 2), wall, materials={"floor": floor, "ceiling": ceiling})
    for i, z in enumerate((-1.0, -4.0, -7.0, -10.0)):
        b.rectangle(f"gc-light-{i}", (0, 2.595, z), (0, -1, 0), (0.5, 1.2), lamp, up=(0, 0, 1),
                    emitter=8.0)
        b.box(f"gc-panel-{i}", (-1.0, 0.3, z - 0.9), (-0.97, 2.0, z + 0.9), panel)
    b.sphere("gc-ball", (0.3, 0.4, -9.0), 0.4, b.plastic("gc-ball-mat", (0.6, 0.1, 0.1), 0.05))
    b.view((0.2, 1.6, 1.5), (0, 1.1, -12), fov=60)


def textured_room(b: SceneBuilder) -> None:
    floor = b.diffuse("tr-floor", b.texture("checker", 256))
    bricks = b.diffuse("tr-bricks", b.texture("bricks", 256))
    wood = b.diffuse("tr-wood", b.texture("wood", 256))
    rug = b.diffuse("tr-rug", b.texture("stripes", 256))
    cloth = b.diffuse("tr-cloth", b.texture("noise", 256))
    plaster = b.diffuse("tr-plaster", 0.75)
    lamp = b.diffuse("tr-lamp-mat", 0.8)
    # Every surface carries a procedural texture: the radiance varies with position on scales
    # much finer than the lighting does.
    room(b, "tr", (-2.5, 0, -2.5), (2.5, 2.7, 2.5), bricks,
         materials={"floor": floor, "ceiling": plaster},
         holes={"west": [(-1.0, 0.2, 0.9, 2.0)]})
    b.box("tr-rug-mat", (-1.2, 0, -1.0), (0.8, 0.01, 0.6), rug)
    parts = [((-0.9, 0.72, -0.7), (0.5, 0.76, 0.1))]
    parts += [((x, 0, z), (x + 0.05, 0.72, z + 0.05)) for x in (-0.85, 0.4) for z in (-0.65, 0.0)]
    b.boxes("tr-table", parts, wood, uv_scale=2.0)
    b.boxes("tr-sofa", [((1.5, 0, -2.4), (2.4, 0.42, 0.4)), ((2.1, 0.42, -2.4), (2.4, 0.85, 0.4))],
            cloth)
    b.rectangle("tr-light", (0.3, 2.695, 0.3), (0, -1, 0), (0.8, 0.8), lamp, emitter=10.0)
    b.sun((1.0, -0.7, 0.3), 6.0)
    b.sky(0.5)
    b.view((2.2, 1.6, 2.2), (-0.8, 0.8, -0.8), fov=70)


def metal_objects(b: SceneBuilder) -> None:
    floor = b.diffuse("mo-floor", b.texture("noise", 256))
    wall = b.diffuse("mo-wall", (0.65, 0.65, 0.65))
    lamp = b.diffuse("mo-lamp-mat", 0.8)
    room(b, "mo", (-3, 0, -3), (3, 3, 3), wall, materials={"floor": floor})
    # Metals from mirror-smooth to rough: reflections of the light, the walls and each other.
    b.sphere("mo-gold", (-0.9, 0.4, 0.0), 0.4, b.conductor("mo-au", "Au", alpha=0.05))
    b.sphere("mo-copper", (0.1, 0.3, -0.7), 0.3, b.conductor("mo-cu", "Cu", alpha=0.2))
    b.sphere("mo-mirror-ball", (0.6, 0.35, 0.4), 0.35, b.conductor("mo-ag", "Ag", alpha=0.0))
    b.box_rotated("mo-chrome", (-0.3, 0.25, 1.0), (0.5, 0.5, 0.5), 35,
                  b.conductor("mo-cr", "Cr", alpha=0.1))
    b.cylinder("mo-can", (1.4, 0, -0.8), (1.4, 0.9, -0.8), 0.22, b.conductor("mo-al", "Al", 0.3),
               sections=32)
    b.rectangle("mo-light", (0.5, 2.995, 1.0), (0, -1, 0), (1.0, 1.0), lamp, emitter=12.0)
    b.view((2.4, 1.4, 2.6), (-0.2, 0.4, -0.1), fov=50)


def mirror_alcove(b: SceneBuilder) -> None:
    wall = b.diffuse("ma-wall", (0.75, 0.74, 0.72))
    floor = b.diffuse("ma-floor", (0.45, 0.40, 0.35))
    glow = b.diffuse("ma-glow-mat", 0.0)
    mirror = b.conductor("ma-mirror-mat", "Ag", alpha=0.0)
    frame = b.diffuse("ma-frame", (0.3, 0.2, 0.12))
    # A window (a bright panel behind a west opening) lights the main room; a partition hides
    # the alcove (x > 0, z < 0.5) from it, and a wall mirror reflects the window into the
    # alcove: there, direct light comes only via a specular bounce.
    room(b, "ma", (-3, 0, -2), (3, 2.6, 2), wall, materials={"floor": floor},
         holes={"west": [(-1.8, -0.3, 0.6, 2.2)]})
    b.rectangle("ma-window", (-3.5, 1.4, -1.05), (1, 0, 0), (3.0, 3.0), glow, emitter=40.0)
    b.box("ma-partition", (-0.05, 0, -2), (0.05, 2.6, 0.5), wall)
    b.box("ma-mirror-frame", (-1.05, 0.55, 1.97), (1.05, 2.25, 2.0), frame)
    b.rectangle("ma-mirror", (0, 1.4, 1.965), (0, 0, -1), (2.0, 1.6), mirror)
    b.box("ma-block", (1.8, 0, -1.6), (2.6, 0.7, -0.8), floor)
    b.sphere("ma-ball", (1.2, 0.3, -0.2), 0.3, wall)
    b.view((0.6, 1.5, 1.6), (3.0, 0.7, -1.2), fov=75)


def glass_objects(b: SceneBuilder) -> None:
    wall = b.diffuse("go-wall", (0.70, 0.70, 0.70))
    floor = b.diffuse("go-floor", (0.35, 0.30, 0.25))
    wood = b.diffuse("go-wood", (0.65, 0.50, 0.35))
    lamp = b.diffuse("go-lamp-mat", 0.8)
    room(b, "go", (-2.5, 0, -2.5), (2.5, 2.6, 2.5), wall, materials={"floor": floor})
    parts = [((-0.8, 0.72, -0.5), (0.8, 0.76, 0.5))]
    parts += [((x, 0, z), (x + 0.05, 0.72, z + 0.05)) for x in (-0.75, 0.7) for z in (-0.45, 0.4)]
    b.boxes("go-table", parts, wood)
    # Glass on a table under one light: caustics on the table are reachable only by BSDF
    # sampling through two refractions.
    glass = b.dielectric("go-glass", 1.5)
    frosted = b.dielectric("go-frosted", 1.5, alpha=0.1)
    b.sphere("go-sphere", (-0.3, 0.94, 0.0), 0.18, glass)
    b.box_rotated("go-block", (0.25, 0.88, -0.2), (0.2, 0.24, 0.2), 25, glass)
    b.cylinder("go-tumbler", (0.35, 0.76, 0.2), (0.35, 1.0, 0.2), 0.07, frosted, sections=32)
    b.rectangle("go-light", (-0.6, 2.595, -0.4), (0, -1, 0), (0.5, 0.5), lamp, emitter=20.0)
    b.view((1.3, 1.4, 1.6), (0, 0.85, 0), fov=50)


def glass_window(b: SceneBuilder) -> None:
    wall = b.diffuse("gw-wall", (0.72, 0.72, 0.70))
    floor = b.diffuse("gw-floor", (0.45, 0.38, 0.30))
    earth = b.diffuse("gw-ground", (0.30, 0.35, 0.20))
    pane = b.dielectric("gw-pane-mat", 1.5)
    blue = b.diffuse("gw-blue", (0.15, 0.25, 0.5))
    ground(b, "gw-ground-slab", earth, top=-0.1)
    # A sealed room whose only opening is glazed: sky light enters only through a delta
    # dielectric, which next-event estimation cannot see through.
    room(b, "gw", (-2, 0, -2), (2, 2.5, 2), wall, materials={"floor": floor},
         holes={"north": [(-1.0, 1.0, 0.9, 2.0)]})
    b.box("gw-pane", (-1.0, 0.9, -2.06), (1.0, 2.0, -2.04), pane)
    b.box("gw-sill", (-1.1, 0.85, -2.2), (1.1, 0.9, -1.85), wall)
    b.box("gw-chest", (-1.8, 0, -0.5), (-1.2, 0.6, 0.5), blue)
    b.sphere("gw-ball", (0.6, 0.35, -0.6), 0.35, wall)
    b.envmap("gw-sky", sky_gradient((0.5, 0.65, 1.0), (1.0, 1.0, 1.0), (0.25, 0.25, 0.22)),
             scale=1.5)
    b.view((1.4, 1.5, 1.8), (-0.3, 1.0, -1.8), fov=70)
