"""Scenes lit mostly indirectly (requirement group "indirect").

The emitter is seen by few surfaces: light comes through a slit, a half-open door, a small
window or a skylight, out of a lamp shade or a cove, or down a bent tunnel. Most of the image
is carried by paths of two or more bounces, the case path guiding is for.
"""

from __future__ import annotations

from pipeline.scenegen.base.builder import SceneBuilder
from pipeline.scenegen.base.common import ground, room


def slit_room(b: SceneBuilder) -> None:
    wall = b.diffuse("sr-wall", (0.75, 0.73, 0.70))
    floor = b.diffuse("sr-floor", (0.45, 0.40, 0.35))
    dark = b.diffuse("sr-outside", 0.0)
    accent = b.diffuse("sr-accent", (0.2, 0.35, 0.6))
    # A sealed room whose east wall has one 6 cm high slit; a bright panel behind it is the only
    # light, so only a thin band of floor and west wall sees it directly.
    room(b, "sr", (-2, 0, -2), (2, 2.6, 2), wall, materials={"floor": floor},
         holes={"east": [(-1.5, 1.5, 1.90, 1.96)]})
    b.rectangle("sr-panel", (2.7, 2.9, 0), (-1, 0, 0), (4.0, 3.0), dark, emitter=40.0)
    b.box("sr-block", (-1.2, 0, -1.4), (-0.4, 0.8, -0.6), accent)
    b.sphere("sr-ball", (0.6, 0.35, 0.9), 0.35, wall)
    b.view((-1.85, 1.5, 1.85), (1.5, 0.9, -0.8), fov=75)


def half_open_door(b: SceneBuilder) -> None:
    wall = b.diffuse("hod-wall", (0.72, 0.70, 0.66))
    floor = b.diffuse("hod-floor", (0.40, 0.30, 0.22))
    door = b.diffuse("hod-door-mat", (0.55, 0.45, 0.35))
    sofa = b.diffuse("hod-sofa-mat", (0.25, 0.30, 0.45))
    lamp = b.diffuse("hod-lamp-mat", 0.8)
    # Two rooms; the camera's room is lit only through the gap of a door opened ~40 degrees
    # into the bright room next door.
    room(b, "hod", (-4, 0, -2), (4, 2.6, 2), wall, materials={"floor": floor})
    b.wall("hod-partition", (-0.05, 0, -2), (0.05, 2.6, 2), wall,
           holes=[((-1, -1, -0.5), (1, 2.1, 0.4))])
    # Hinged at the doorway's +z edge on the bright side, swung 40 degrees into that room.
    b.box_rotated("hod-door", (0.353, 1.05, 0.043), (0.04, 2.08, 0.88), -40, door)
    b.rectangle("hod-light", (2.0, 2.595, 0), (0, -1, 0), (1.2, 1.2), lamp, emitter=20.0)
    b.boxes("hod-sofa", [((-3.9, 0, -1.9), (-2.0, 0.45, -1.1)),
                         ((-3.9, 0.45, -1.9), (-2.0, 0.9, -1.65))], sofa)
    b.sphere("hod-ball", (-1.2, 0.3, 0.8), 0.3, wall)
    b.view((-3.7, 1.6, 1.7), (0, 1.0, -0.3), fov=65)


def sunlit_opening(b: SceneBuilder) -> None:
    wall = b.diffuse("so-wall", (0.70, 0.70, 0.70))
    earth = b.diffuse("so-ground", (0.35, 0.30, 0.22))
    box = b.diffuse("so-box", (0.6, 0.25, 0.15))
    # A sealed room with a single 40 cm window: the sun draws one small patch on the floor and
    # sky plus sunlit ground outside are seen through the window only.
    ground(b, "so-ground-slab", earth)  # also the room's floor
    room(b, "so", (-2, 0, -2), (2, 2.5, 2), wall, skip=("floor",),
         holes={"west": [(-0.2, 0.2, 1.2, 1.6)]})
    b.box("so-crate", (0.9, 0, -1.6), (1.5, 0.6, -1.0), box)
    b.sphere("so-ball", (-0.8, 0.3, 1.0), 0.3, wall)
    b.sun((1.0, -0.6, 0.15), 8.0)
    b.sky(0.6)
    b.view((1.8, 1.6, 1.7), (-1.0, 0.7, -0.4), fov=70)


def shaded_lamp(b: SceneBuilder) -> None:
    wall = b.diffuse("sl-wall", (0.75, 0.70, 0.62))
    floor = b.diffuse("sl-floor", (0.35, 0.25, 0.18))
    metal = b.conductor("sl-metal", "Cr", alpha=0.25)
    shade = b.diffuse("sl-shade-mat", (0.85, 0.80, 0.70))
    bulb = b.diffuse("sl-bulb-mat", 0.8)
    fabric = b.diffuse("sl-fabric", (0.45, 0.15, 0.12))
    wood = b.diffuse("sl-wood", (0.45, 0.30, 0.18))
    room(b, "sl", (-2.5, 0, -2.5), (2.5, 2.6, 2.5), wall, materials={"floor": floor})
    x, z = 1.3, -1.3
    b.cylinder("sl-lamp-base", (x, 0, z), (x, 0.03, z), 0.16, metal)
    b.cylinder("sl-lamp-pole", (x, 0.03, z), (x, 1.38, z), 0.012, metal, sections=8)
    # An opaque shade around the bulb: light leaves only up (to the ceiling) and down, so the
    # rest of the room sees the emitter through one or more bounces.
    b.frustum("sl-shade", (x, 1.25, z), 0.26, 0.14, 0.32, shade, sections=32)
    b.sphere("sl-bulb", (x, 1.42, z), 0.04, bulb, emitter=800.0)
    b.boxes("sl-sofa", [((-2.4, 0, -2.4), (0.4, 0.42, -1.6)),
                        ((-2.4, 0.42, -2.4), (0.4, 0.85, -2.15)),
                        ((-2.4, 0.42, -2.4), (-2.15, 0.6, -1.6)),
                        ((0.15, 0.42, -2.4), (0.4, 0.6, -1.6))], fabric)
    b.boxes("sl-table", [((-1.5, 0.36, -1.1), (-0.3, 0.40, -0.5)),
                         ((-1.45, 0, -1.05), (-1.4, 0.36, -1.0)),
                         ((-0.4, 0, -1.05), (-0.35, 0.36, -1.0)),
                         ((-1.45, 0, -0.6), (-1.4, 0.36, -0.55)),
                         ((-0.4, 0, -0.6), (-0.35, 0.36, -0.55))], wood)
    b.view((-2.2, 1.45, 2.2), (0.6, 1.0, -0.8), fov=70)


def cove_light(b: SceneBuilder) -> None:
    wall = b.diffuse("cl-wall", (0.78, 0.78, 0.76))
    floor = b.diffuse("cl-floor", (0.30, 0.28, 0.26))
    strip = b.diffuse("cl-strip-mat", 0.5)
    blue = b.diffuse("cl-blue", (0.15, 0.3, 0.55))
    s, h = 3.0, 3.0
    room(b, "cl", (-s, 0, -s), (s, h, s), wall, materials={"floor": floor})
    # A ledge round the walls 0.5 m under the ceiling with a lip at its inner edge; LED strips
    # on the ledge face the ceiling and are hidden from anywhere below it.
    d, y0, y1, lip = 0.35, 2.45, 2.5, 2.64
    ledge = [((-s, y0, -s), (s, y1, -s + d)), ((-s, y0, s - d), (s, y1, s)),
             ((-s, y0, -s), (-s + d, y1, s)), ((s - d, y0, -s), (s, y1, s))]
    lips = [((-s + d - 0.02, y1, -s + d - 0.02), (s - d + 0.02, lip, -s + d)),
            ((-s + d - 0.02, y1, s - d), (s - d + 0.02, lip, s - d + 0.02)),
            ((-s + d - 0.02, y1, -s + d), (-s + d, lip, s - d)),
            ((s - d, y1, -s + d), (s - d + 0.02, lip, s - d))]
    b.boxes("cl-ledge", ledge + lips, wall)
    c, w, n = s - 0.15, 0.12, 2 * (s - 0.2)
    for i, (cx, cz, sx, sz) in enumerate([(0, -c, n, w), (0, c, n, w), (-c, 0, w, n),
                                           (c, 0, w, n)]):
        b.rectangle(f"cl-strip-{i}", (cx, y1 + 0.005, cz), (0, 1, 0), (sx, sz), strip,
                    up=(0, 0, 1), emitter=5.0)
    b.cylinder("cl-table", (0, 0, 0), (0, 0.7, 0), 0.5, blue, sections=32)
    b.sphere("cl-ball", (0, 0.95, 0), 0.25, wall)
    b.view((-2.5, 1.3, 2.5), (0.8, 1.7, -1.0), fov=75)


def skylight(b: SceneBuilder) -> None:
    wall = b.diffuse("sk-wall", (0.72, 0.72, 0.72))
    floor = b.diffuse("sk-floor", (0.5, 0.42, 0.32))
    red = b.diffuse("sk-red", (0.6, 0.15, 0.1))
    s, h = 2.5, 2.8
    room(b, "sk", (-s, 0, -s), (s, h, s), wall, materials={"floor": floor},
         holes={"ceiling": [(-0.35, 0.35, -0.35, 0.35)]})
    # A 60 cm light well above the hole: the sun reaches the floor only in a small patch.
    r, t, top = 0.35, 0.1, h + 0.1 + 0.6
    b.boxes("sk-well", [((-r - t, h, -r - t), (r + t, top, -r)),
                        ((-r - t, h, r), (r + t, top, r + t)),
                        ((-r - t, h, -r), (-r, top, r)), ((r, h, -r), (r + t, top, r))], wall)
    b.box("sk-cabinet", (-2.4, 0, -2.4), (-1.2, 1.0, -1.9), red)
    b.sphere("sk-ball", (0.9, 0.4, -0.8), 0.4, wall)
    b.sun((0.25, -1.0, 0.15), 7.0)
    b.sky(0.7)
    b.view((2.1, 1.5, 2.1), (-0.3, 1.0, -0.3), fov=75)


def cave_tunnel(b: SceneBuilder) -> None:
    rock = b.diffuse("ct-rock", b.texture("noise", 128))
    earth = b.diffuse("ct-earth", (0.40, 0.35, 0.28))
    # An L-shaped tunnel in a cliff, open to the sunlit outside only at its mouth (z = 0); the
    # camera sits round the bend, where every path to the light needs a bounce or more.
    b.boxes("ct-shell", [((-1.2, -0.2, -6.2), (6.2, 0, 0)),      # floor
                         ((-1.2, 2, -6.2), (6.2, 2.2, 0)),       # roof
                         ((-1.2, 0, -6.2), (-1, 2, 0)),          # A west wall
                         ((1, 0, -3.8), (1.2, 2, 0)),            # A east wall
                         ((-1, 0, -6.2), (6.2, 2, -6)),          # back wall
                         ((1.2, 0, -4), (6.2, 2, -3.8)),         # B south wall
                         ((6, 0, -6), (6.2, 2, -4))], rock, uv_scale=0.5)
    b.wall("ct-cliff", (-20, 0, -0.3), (20, 8, 0), rock, holes=[((-1, 0, -1), (1, 2, 1))],
           uv_scale=0.5)
    b.box("ct-ground", (-30, -0.2, 0), (30, 0, 30), earth)
    b.box("ct-boulder", (3.0, 0, -5.9), (3.6, 0.5, -5.3), rock)
    b.sun((0.25, -0.45, -1.0), 8.0)
    b.sky(0.7)
    b.view((5.6, 1.2, -5.0), (-0.5, 0.9, -5.2), fov=70)
