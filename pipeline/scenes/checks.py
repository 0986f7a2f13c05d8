"""Validation of a scene before any rendering: camera, emitters, files, values.

Each problem is one line naming the file and what is wrong; ``check_scene`` raises the first as an
InputError (exit code 2 at the CLI) and ``scene_problems`` lists them all.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.errors import InputError
from pipeline.scenes.model import RGB, Plugin, SceneDesc, Spectrum

# Properties whose values are physical quantities that must be finite and >= 0.
NONNEGATIVE = {"radiance", "intensity", "irradiance", "scale", "reflectance",
               "diffuse_reflectance", "specular_reflectance", "specular_transmittance",
               "alpha", "alpha_u", "alpha_v", "radius", "sun_scale", "sky_scale", "turbidity"}
TEXTURE_EXTS = {".png", ".jpg", ".jpeg", ".exr", ".hdr", ".tga", ".bmp", ".pfm", ".ppm", ".tif",
                ".tiff"}


def _bad_number(v: object) -> bool:
    vals: list[float] = []
    if isinstance(v, bool):
        return False
    if isinstance(v, (int, float)):
        vals = [float(v)]
    elif isinstance(v, RGB):
        vals = [float(x) for x in v.value]
    elif isinstance(v, Spectrum) and not isinstance(v.value, str):
        vals = [float(v.value)]
    return any(not math.isfinite(x) or x < 0 for x in vals)


def _texture_problem(path: Path) -> str | None:
    import OpenImageIO as oiio

    buf = oiio.ImageBuf(str(path))
    if buf.has_error:
        return f"{path}: cannot read texture: {buf.geterror().strip().splitlines()[0]}"
    px = buf.get_pixels(oiio.FLOAT)
    if px is None:
        return f"{path}: cannot read texture pixels"
    if not np.all(np.isfinite(px)):
        return f"{path}: texture has NaN or infinite values"
    if px.min() < 0:
        return f"{path}: texture has negative values (min {float(px.min()):.3g})"
    return None


def scene_problems(scene: SceneDesc, source: str, check_textures: bool = True) -> list[str]:
    problems: list[str] = []
    if scene.sensor() is None:
        problems.append(f"{source}: the scene has no camera (sensor)")
    if not scene.emitters():
        problems.append(f"{source}: the scene has no emitter")
    for p in scene.root.walk():
        for k, v in p.props.items():
            if k in NONNEGATIVE and _bad_number(v):
                what = p.id or p.type
                problems.append(f"{source}: {p.tag} {what!r}: {k} = {_show(v)} must be finite "
                                "and >= 0")
    for plugin, key in scene.filenames():
        path = scene.base_dir / str(plugin.props[key])
        if not path.is_file():
            problems.append(f"{path}: file not found ({plugin.tag} {plugin.id or plugin.type!r} "
                            f"in {source})")
        elif check_textures and _is_image(plugin, path):
            bad = _texture_problem(path)
            if bad:
                problems.append(bad)
    return problems


def _is_image(plugin: Plugin, path: Path) -> bool:
    return plugin.tag in ("texture", "emitter") and path.suffix.lower() in TEXTURE_EXTS


def _show(v: object) -> str:
    if isinstance(v, RGB):
        return str(list(v.value))
    return repr(v.value) if isinstance(v, Spectrum) else repr(v)


def check_scene(scene: SceneDesc, source: str, check_textures: bool = True) -> None:
    problems = scene_problems(scene, source, check_textures)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(problems[0] + more)
