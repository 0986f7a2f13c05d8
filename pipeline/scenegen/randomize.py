"""Randomizers: views, lights, materials and textures of a base scene (paper section 6.1).

Each randomizer edits a copy of the scene tree and records every value it drew, so a variant's
metadata says exactly how it differs from its base. A randomizer only touches what the scene has:
no texture is redrawn on an untextured scene (unless ``add_probability`` asks for new ones), and
light randomization scales and moves lights but never removes one. All draws come from the
generator handed in (derived from the manifest seed, the base scene and the variant index).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.manifest.schema import (
    CameraRandomizer,
    LightRandomizer,
    MaterialRandomizer,
    Randomizers,
    TextureRandomizer,
)
from pipeline.scenegen.colour import blackbody_rgb
from pipeline.scenegen.textures import make_texture, write_texture
from pipeline.scenes.model import (
    RGB,
    Plugin,
    SceneDesc,
    Spectrum,
    Transform,
    Vec,
    camera_frame,
    look_at,
    rotate,
    scale,
    translate,
)

CONDUCTORS = ("Au", "Cu", "Al", "Ag", "Cr")
OPAQUE = ("diffuse", "roughplastic", "plastic", "roughconductor", "conductor")
POWER_KEYS = ("radiance", "intensity", "irradiance")


@dataclass(frozen=True)
class SceneFrame:
    """Measurements of the base scene the randomizers scale their steps by."""

    diagonal: float
    """Bounding-box diagonal of the geometry."""
    focus: float
    """Distance from the camera to what it looks at (first hit of the central ray)."""
    up: tuple[float, float, float]
    """The camera's up vector (used as the world up axis)."""


class Record:
    """The values drawn for one variant: a list of (what, value) entries."""

    def __init__(self) -> None:
        self.entries: list[dict[str, Any]] = []

    def add(self, what: str, value: Any) -> None:
        if isinstance(value, np.ndarray):
            value = value.tolist()
        elif isinstance(value, tuple):
            value = list(value)
        self.entries.append({"what": what, "value": value})


def _name(p: Plugin) -> str:
    return p.id or p.type


def _scale_value(v: Any, s: float | np.ndarray) -> Any:
    s = np.asarray(s, dtype=np.float64) * np.ones(3)
    if isinstance(v, RGB):
        return RGB(tuple(float(a * b) for a, b in zip(v.value, s, strict=True)))
    if isinstance(v, Spectrum) and not isinstance(v.value, str):
        return RGB(tuple(float(v.value * b) for b in s))
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return RGB(tuple(float(v * b) for b in s))
    return v  # textured emission: left alone (scaled through `scale` where the plugin has one)


def randomize_camera(scene: SceneDesc, cfg: CameraRandomizer, frame: SceneFrame,
                     rng: np.random.Generator, rec: Record) -> None:
    sensor = scene.sensor()
    if sensor is None or not isinstance(sensor.props.get("to_world"), Transform):
        return
    origin, d, up = camera_frame(sensor.props["to_world"].matrix)
    target = origin + d * frame.focus
    origin = origin + rng.normal(0.0, cfg.position_jitter * frame.focus, 3)
    target = target + rng.normal(0.0, cfg.target_jitter * frame.focus, 3)
    m = look_at(origin, target, up)
    if np.linalg.det(sensor.props["to_world"].matrix[:3, :3]) < 0:
        m[:3, 0] *= -1  # the scene mirrors its camera (legacy `scale x=-1`): keep doing so
    sensor.props["to_world"] = Transform(m)
    rec.add("camera.origin", origin)
    rec.add("camera.target", target)
    if cfg.fov is not None:
        fov = float(rng.uniform(*cfg.fov))
        fov_axis = sensor.props.get("fov_axis", "x")
        if fov_axis != "x":  # convert to the horizontal field of view the manifest gives
            sensor.props["fov_axis"] = "x"
        sensor.props["fov"] = fov
        rec.add("camera.fov", fov)


def _shape_center(shape: Plugin) -> np.ndarray:
    if shape.type == "sphere":
        c = shape.props.get("center")
        return np.array(c.value if isinstance(c, Vec) else (0.0, 0.0, 0.0))
    tw = shape.props.get("to_world")
    return tw.matrix[:3, 3].copy() if isinstance(tw, Transform) else np.zeros(3)


def randomize_lights(scene: SceneDesc, cfg: LightRandomizer, frame: SceneFrame,
                     rng: np.random.Generator, rec: Record) -> None:
    up = np.asarray(frame.up)
    for k, (emitter, shape) in enumerate(scene.emitters()):
        what = f"light[{k}].{_name(shape) if shape is not None else _name(emitter)}"
        power = 10.0 ** rng.uniform(*cfg.intensity_log10)
        tint = np.ones(3)
        if cfg.temperature_k is not None and emitter.type in ("area", "point", "spot", "constant"):
            kelvin = float(rng.uniform(*cfg.temperature_k))
            tint = np.array(blackbody_rgb(kelvin))
            rec.add(f"{what}.temperature_k", kelvin)
        rec.add(f"{what}.power_scale", power)
        for key in POWER_KEYS:
            if key in emitter.props:
                emitter.props[key] = _scale_value(emitter.props[key], power * tint)
        for key in ("scale", "sun_scale", "sky_scale"):
            if key in emitter.props and isinstance(emitter.props[key], (int, float)):
                emitter.props[key] = float(emitter.props[key]) * power
        if emitter.type in ("sunsky", "sky") and not any(
                k in emitter.props for k in ("scale", "sun_scale", "sky_scale")):
            emitter.props["sun_scale"] = power
            emitter.props["sky_scale"] = power
        step = rng.normal(0.0, cfg.position_jitter * frame.diagonal, 3)
        if shape is not None and shape.type in ("rectangle", "disk", "sphere"):
            if shape.type != "sphere":
                # Flat lights usually sit flush on a ceiling or wall: slide them within their
                # own plane, so a jitter never pushes one through the surface it hangs from.
                tw = shape.props.get("to_world")
                n = tw.matrix[:3, 2] if isinstance(tw, Transform) else np.array([0.0, 0, 1])
                n = n / np.linalg.norm(n)
                step = step - n * np.dot(step, n)
            s = float(rng.uniform(*cfg.size_scale))
            _move_shape(shape, step, s)
            rec.add(f"{what}.offset", step)
            rec.add(f"{what}.size_scale", s)
        elif emitter.type == "point" and isinstance(emitter.props.get("position"), Vec):
            p = np.asarray(emitter.props["position"].value) + step
            emitter.props["position"] = Vec("point", tuple(float(x) for x in p))
            rec.add(f"{what}.offset", step)
        elif emitter.type == "spot" and isinstance(emitter.props.get("to_world"), Transform):
            emitter.props["to_world"] = Transform(translate(tuple(step))
                                                  @ emitter.props["to_world"].matrix)
            rec.add(f"{what}.offset", step)
        if cfg.env_rotation and emitter.type in ("envmap", "sunsky", "sky", "sun"):
            angle = float(rng.uniform(0.0, 360.0))
            _rotate_emitter(emitter, up, angle)
            rec.add(f"{what}.rotation_deg", angle)
        elif emitter.type == "directional" and cfg.sun_rotation_deg > 0:
            angle = float(rng.uniform(-cfg.sun_rotation_deg, cfg.sun_rotation_deg))
            _rotate_emitter(emitter, up, angle)
            rec.add(f"{what}.rotation_deg", angle)


def _move_shape(shape: Plugin, step: np.ndarray, s: float) -> None:
    c = _shape_center(shape)
    if shape.type == "sphere" and "to_world" not in shape.props:
        shape.props["center"] = Vec("point", tuple(float(x) for x in c + step))
        shape.props["radius"] = float(shape.props.get("radius", 1.0)) * s
        return
    tw = shape.props.get("to_world")
    m = tw.matrix if isinstance(tw, Transform) else np.eye(4)
    about = translate(tuple(c + step)) @ scale((s, s, s)) @ translate(tuple(-c))
    shape.props["to_world"] = Transform(about @ m)


def _rotate_emitter(emitter: Plugin, up: np.ndarray, angle: float) -> None:
    r = rotate(tuple(up), angle)
    for key in ("direction", "sun_direction"):
        if isinstance(emitter.props.get(key), Vec):
            v = r[:3, :3] @ np.asarray(emitter.props[key].value)
            emitter.props[key] = Vec("vector", tuple(float(x) for x in v))
            return
    tw = emitter.props.get("to_world")
    m = tw.matrix if isinstance(tw, Transform) else np.eye(4)
    emitter.props["to_world"] = Transform(r @ m)


def _opaque_bsdfs(scene: SceneDesc) -> list[Plugin]:
    """BSDFs to randomize: opaque ones not used by emitting shapes (those stay as lights)."""
    lamp_bsdfs = {id(b) for _, s in scene.emitters() if s is not None
                  for b in [scene.shape_bsdf(s)] if b is not None}
    out: list[Plugin] = []
    for p in scene.root.walk():
        if p.tag != "bsdf" or p.type not in OPAQUE or id(p) in lamp_bsdfs:
            continue
        out.append(p)
    # A material wrapped in twosided/mask: the wrapper may be what the lamp refers to.
    wrapped = {id(c) for w in scene.root.walk() if id(w) in lamp_bsdfs for c in w.children}
    return [p for p in out if id(p) not in wrapped]


def _reflectance_key(b: Plugin) -> str | None:
    for k in ("reflectance", "diffuse_reflectance", "specular_reflectance"):
        if k in b.props:
            return k
    return None


def randomize_materials(scene: SceneDesc, cfg: MaterialRandomizer, rng: np.random.Generator,
                        rec: Record) -> None:
    lo, hi = cfg.albedo_range
    for b in _opaque_bsdfs(scene):
        what = f"material.{_name(b)}"
        if rng.random() < cfg.swap_probability:
            new = str(rng.choice([t for t in ("diffuse", "roughplastic", "roughconductor")
                                  if t != b.type]))
            _swap(b, new, rng, cfg)
            rec.add(f"{what}.type", new)
        key = _reflectance_key(b)
        v = b.props.get(key) if key else None
        if isinstance(v, (RGB, Spectrum, int, float)) and not isinstance(v, bool):
            base = np.asarray(v.value if isinstance(v, RGB) else [float(
                v.value if isinstance(v, Spectrum) else v)] * 3, dtype=np.float64)
            new_rgb = np.clip(base * np.exp(rng.normal(0.0, cfg.albedo_jitter, 3)), lo, hi)
            b.props[key] = RGB(tuple(float(x) for x in new_rgb))
            rec.add(f"{what}.{key}", new_rgb)
        if b.type.startswith("rough") and "alpha_u" not in b.props:
            alpha = float(math.exp(rng.uniform(math.log(cfg.roughness[0]),
                                               math.log(cfg.roughness[1]))))
            b.props["alpha"] = alpha
            rec.add(f"{what}.alpha", alpha)


def _swap(b: Plugin, new: str, rng: np.random.Generator, cfg: MaterialRandomizer) -> None:
    key = _reflectance_key(b)
    refl = b.props.get(key) if key else RGB((0.5, 0.5, 0.5))
    if b.type.endswith("conductor") and not isinstance(refl, (RGB, Plugin)):
        refl = RGB((0.5, 0.5, 0.5))
    alpha = b.props.get("alpha", float(np.sqrt(cfg.roughness[0] * cfg.roughness[1])))
    b.props.clear()
    b.type = new
    if new == "diffuse":
        b.props["reflectance"] = refl
    elif new == "roughplastic":
        b.props.update({"diffuse_reflectance": refl, "alpha": alpha, "int_ior": 1.49,
                        "distribution": "ggx"})
    else:
        b.props.update({"material": str(rng.choice(CONDUCTORS)), "alpha": alpha,
                        "distribution": "ggx"})


def randomize_textures(scene: SceneDesc, cfg: TextureRandomizer, rng: np.random.Generator,
                       rec: Record, out_dir: Path) -> None:
    """Redraw every bitmap texture a BSDF uses; optionally add textures to plain diffuse ones."""
    k = 0
    targets: list[tuple[Plugin, str]] = []
    plain = {id(b) for b in _opaque_bsdfs(scene) if b.type == "diffuse"}
    for b in scene.root.walk():
        if b.tag != "bsdf":
            continue
        for key, v in b.props.items():
            if isinstance(v, Plugin) and v.tag == "texture" and v.type == "bitmap" and key in (
                    "reflectance", "diffuse_reflectance"):
                targets.append((b, key))
        if (cfg.add_probability > 0 and id(b) in plain
                and isinstance(b.props.get("reflectance"), RGB)
                and rng.random() < cfg.add_probability):
            b.props["reflectance"] = Plugin("texture", "bitmap", props={"filename": ""})
            targets.append((b, "reflectance"))
    for b, key in targets:
        tex: Plugin = b.props[key]
        pattern = str(rng.choice(cfg.patterns))
        name = f"textures/variant_{k:02d}_{pattern}.png"
        k += 1
        write_texture(out_dir / name, make_texture(pattern, rng, cfg.size))
        tex.props = {key2: v for key2, v in tex.props.items() if key2 != "raw"}
        tex.props["filename"] = name
        tex.props.setdefault("filter_type", "bilinear")
        rec.add(f"texture.{_name(b)}.{key}", {"pattern": pattern, "file": name})


def randomize(scene: SceneDesc, cfg: Randomizers, frame: SceneFrame, rng: np.random.Generator,
              out_dir: Path) -> tuple[SceneDesc, Record]:
    """A randomized copy of ``scene`` (textures written under ``out_dir``) and what was drawn."""
    scene = scene.copy()
    rec = Record()
    # A fixed order and one generator: the same (seed, base, variant) gives the same variant.
    if cfg.camera is not None:
        randomize_camera(scene, cfg.camera, frame, rng, rec)
    if cfg.lights is not None:
        randomize_lights(scene, cfg.lights, frame, rng, rec)
    if cfg.materials is not None:
        randomize_materials(scene, cfg.materials, rng, rec)
    if cfg.textures is not None:
        randomize_textures(scene, cfg.textures, rng, rec, out_dir)
    return scene, rec
