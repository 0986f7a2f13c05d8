"""Loading scenes for the renderer: Mitsuba 3 XML files and built-in test scenes.

Built-in names: ``cornell-box`` (Mitsuba's own ``mi.cornell_box()``). Other formats (legacy 0.6
XML, USD) are translated by the scenegen stage and arrive here as Mitsuba 3 XML.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pipeline.errors import InputError

CORNELL_BOX = "cornell-box"
"""Mitsuba's own Cornell box (``mi.cornell_box()``); the scenegen base scenes use other names."""
BUILTIN = (CORNELL_BOX,)
"""Every built-in scene name ``load_scene`` (and ``eval``) accepts besides a file."""


def load_scene(spec: str, *, resolution: tuple[int, int] | None = None,
               spp: int | None = None) -> Any:
    """Load ``spec`` (a built-in name or a Mitsuba 3 XML path) into a ``mi.Scene``.

    ``resolution`` (width, height) and ``spp`` override the film and sampler of the built-in scenes;
    an XML file is loaded as it is written. Call after ``init_mitsuba``.
    """
    import mitsuba as mi

    if spec == CORNELL_BOX:
        d = mi.cornell_box()
        if resolution is not None:
            d["sensor"]["film"]["width"], d["sensor"]["film"]["height"] = resolution
        if spp is not None:
            d["sensor"]["sampler"]["sample_count"] = spp
        return mi.load_dict(d)
    path = Path(spec)
    if not path.is_file():
        raise InputError(f"{spec}: no such scene file (or built-in scene: {', '.join(BUILTIN)})")
    try:
        scene = mi.load_file(str(path))
    except Exception as e:  # Mitsuba raises RuntimeError with a multi-line parser message
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"{spec}: Mitsuba cannot load this scene: {first}") from None
    if not scene.sensors():
        raise InputError(f"{spec}: the scene has no sensor (camera)")
    return scene
