"""The registry of procedural base scenes (``BASE_SCENES``) and ``build_base_scene``.

Each base scene is a deterministic function of a ``SceneBuilder``, chosen to span the light
transport path guiding is meant for: indirect-only lighting, strong occlusion, small bright
emitters, open scenes under a sky, glossy/textured/specular surfaces, and a few easy references.
The themed modules hold the scene functions; this module names, describes and tags them.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError
from pipeline.scenegen.base import easy, emitters, indirect, materials, occlusion, outdoor
from pipeline.scenegen.base.builder import SceneBuilder
from pipeline.scenes.model import SceneDesc

TAGS = ("indirect", "occlusion", "small-emitter", "outdoor", "glossy", "textured", "specular",
        "easy")


@dataclass(frozen=True)
class BaseScene:
    name: str  # kebab-case, e.g. "slit-room"
    description: str  # one line: what it is and what makes it hard for light transport
    tags: tuple[str, ...]  # from TAGS
    build: Callable[[SceneBuilder], None]


_SCENES = [
    # indirect ---------------------------------------------------------------------------------
    BaseScene("slit-room", "Sealed room lit only through a 6 cm wall slit by a bright panel "
              "outside; nearly all of it is lit indirectly.", ("indirect",), indirect.slit_room),
    BaseScene("half-open-door", "Dark room lit through the gap of a half-open door from a bright "
              "room next door; light turns corners.", ("indirect", "occlusion"),
              indirect.half_open_door),
    BaseScene("sunlit-opening", "Sealed room with one 40 cm window to a sunlit outside: a small "
              "sun patch feeds the whole room.", ("indirect", "outdoor"),
              indirect.sunlit_opening),
    BaseScene("shaded-lamp", "Living room lit by a bulb inside an opaque shade; the emitter is "
              "hidden from nearly every surface.", ("indirect", "occlusion"),
              indirect.shaded_lamp),
    BaseScene("cove-light", "Room lit by LED strips on a ledge pointing at the ceiling; every "
              "visible surface is lit via the ceiling.", ("indirect",), indirect.cove_light),
    BaseScene("skylight", "Room lit through a small skylight at the bottom of a light well; a sun "
              "patch and a sky window.", ("indirect", "outdoor"), indirect.skylight),
    BaseScene("cave-tunnel", "L-shaped rock tunnel lit from its sunlit mouth, seen from round the "
              "bend; long multi-bounce paths.", ("indirect", "textured"), indirect.cave_tunnel),
    # occlusion --------------------------------------------------------------------------------
    BaseScene("stairs", "Staircase with thin balusters and a landing under one ceiling light; "
              "sharp contact shadows and a dark underside.", ("occlusion",), occlusion.stairs),
    BaseScene("shelves", "Bookcase packed with books and balls; deep crevices see the light "
              "through narrow gaps only.", ("occlusion",), occlusion.shelves),
    BaseScene("table-chairs", "Dining table with four slatted chairs under a ceiling light; "
              "dozens of thin legs cast contact shadows.", ("occlusion",), occlusion.table_chairs),
    BaseScene("pillar-hall", "Hall with a 4 x 4 pillar grid entered by sunlit doorways; shafts "
              "cut by pillars, the rest bounce-lit.", ("occlusion", "indirect", "outdoor"),
              occlusion.pillar_hall),
    BaseScene("box-clutter", "Heap of rotated boxes wedged into a room corner; deep creases "
              "between boxes and walls.", ("occlusion",), occlusion.box_clutter),
    # small emitters -----------------------------------------------------------------------------
    BaseScene("tiny-sphere-light", "Furnished room lit by one 1 cm sphere light at 1e4 "
              "W/m^2/sr; light sampling must hit a tiny target.", ("small-emitter",),
              emitters.tiny_sphere_light),
    BaseScene("tiny-lights", "Seven 6 mm coloured sphere lights among pillars; overlapping "
              "coloured hard shadows and peaked incident radiance.",
              ("small-emitter", "occlusion"), emitters.tiny_lights),
    BaseScene("spot-stage", "Dark room with one spot light on a pedestal; a small pool of "
              "direct light, the surround lit by bounces.", ("small-emitter", "indirect"),
              emitters.spot_stage),
    BaseScene("lantern-slats", "Point light inside a barred lantern with solid plates; light "
              "leaves in twelve wedges that stripe the room.", ("small-emitter", "occlusion"),
              emitters.lantern_slats),
    # outdoor ------------------------------------------------------------------------------------
    BaseScene("sunny-objects", "Primitives and an arch on a checker ground under sun and sky; "
              "sharp sun shadows, sky-only light under the arch.", ("outdoor", "textured"),
              outdoor.sunny_objects),
    BaseScene("courtyard", "Walled courtyard with a roofed arcade, fountain and tree under a low "
              "sun; the gallery sees bounced light only.", ("outdoor", "occlusion", "textured"),
              outdoor.courtyard),
    BaseScene("street-canyon", "Narrow street between 10-16 m buildings with sills and "
              "balconies; the sun lights only upper facades.", ("outdoor", "occlusion",
                                                                  "indirect"),
              outdoor.street_canyon),
    BaseScene("pergola", "Garden pergola of slats over a bench and table under the sun; a "
              "grid of thin shadow stripes.", ("outdoor", "occlusion", "textured"),
              outdoor.pergola),
    # materials ----------------------------------------------------------------------------------
    BaseScene("glossy-corridor", "Long corridor with a near-mirror floor, glossy walls and metal "
              "panels; light arrives along narrow lobes.", ("glossy",),
              materials.glossy_corridor),
    BaseScene("textured-room", "Room with checker floor, brick walls, wood, striped rug and "
              "noise cloth, lit by a lamp and a window.", ("textured", "indirect"),
              materials.textured_room),
    BaseScene("metal-objects", "Gold, copper, silver, chrome and aluminium objects from smooth to "
              "rough on a textured floor.", ("glossy", "specular", "textured"),
              materials.metal_objects),
    BaseScene("mirror-alcove", "Alcove hidden from a window behind a partition; a wall mirror is "
              "the only direct route for its light.", ("specular", "indirect", "occlusion"),
              materials.mirror_alcove),
    BaseScene("glass-objects", "Glass sphere, block and frosted tumbler on a table under one "
              "light; caustics through two refractions.", ("specular",),
              materials.glass_objects),
    BaseScene("glass-window", "Sealed room lit by the sky through a glazed window only; next-"
              "event estimation cannot see through the glass.", ("specular", "indirect"),
              materials.glass_window),
    # easy ---------------------------------------------------------------------------------------
    BaseScene("box-room", "Cornell-box-like room with coloured walls, two blocks and a "
              "ceiling light; an easy reference.", ("easy",), easy.box_room),
    BaseScene("sphere-on-plane", "Diffuse sphere on a plane under a uniform sky; an easy "
              "reference with one soft contact shadow.", ("easy",), easy.sphere_on_plane),
]

BASE_SCENES: dict[str, BaseScene] = {s.name: s for s in _SCENES}


def build_base_scene(name: str, out_dir: Path, width: int = 64, height: int = 64) -> SceneDesc:
    """Build base scene ``name`` into ``out_dir`` (its meshes and textures are written there).

    The camera's film is ``width`` x ``height``. Use a fresh folder: texture file names are
    numbered by what the folder already holds. Raises InputError for an unknown name.
    """
    scene = BASE_SCENES.get(name)
    if scene is None:
        raise InputError(f"unknown base scene {name!r}; known base scenes: "
                         + ", ".join(BASE_SCENES))
    # A per-scene texture seed (stable: a hash of the name), so scenes that use the same
    # pattern do not all get the same colours.
    builder = SceneBuilder(out_dir, texture_seed=zlib.crc32(name.encode()))
    builder.set_film(width, height)
    scene.build(builder)
    return builder.build()
