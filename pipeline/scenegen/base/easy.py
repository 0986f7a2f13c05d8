"""Easy reference scenes (requirement group "easy"): light reaches most points directly.

A Cornell-box-like room with a ceiling light and a diffuse sphere on a plane under a uniform
sky. They anchor the dataset: a guided and an unguided path tracer should agree quickly here.
"""

from __future__ import annotations

from pipeline.scenegen.base.builder import SceneBuilder
from pipeline.scenegen.base.common import ground, room


def box_room(b: SceneBuilder) -> None:
    white = b.diffuse("cb-white", (0.73, 0.71, 0.68))
    red = b.diffuse("cb-red", (0.63, 0.065, 0.05))
    green = b.diffuse("cb-green", (0.14, 0.45, 0.09))
    light = b.diffuse("cb-light-mat", 0.78)
    # A 2 m box, open towards the camera (+z), like the original.
    room(b, "cb", (-1, 0, -1), (1, 2, 1), white, t=0.05,
         materials={"west": red, "east": green}, skip=("south",))
    b.rectangle("cb-light", (0, 1.995, 0), (0, -1, 0), (0.5, 0.4), light, emitter=(17, 12, 4))
    b.box_rotated("cb-tall", (-0.33, 0.6, -0.3), (0.6, 1.2, 0.6), 18, white)
    b.box_rotated("cb-short", (0.35, 0.3, 0.35), (0.6, 0.6, 0.6), -17, white)
    b.view((0, 1, 3.9), (0, 1, 0), fov=39)


def sphere_on_plane(b: SceneBuilder) -> None:
    grey = b.diffuse("sp-ground-mat", 0.5)
    ball = b.diffuse("sp-ball-mat", (0.7, 0.35, 0.2))
    ground(b, "sp-ground", grey)
    b.sphere("sp-ball", (0, 0.5, 0), 0.5, ball)
    # Uniform sky: the only difficulty is the soft contact shadow under the sphere.
    b.sky(0.8)
    b.view((0, 1.3, 3.2), (0, 0.4, 0), fov=45)
