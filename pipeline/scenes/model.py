"""The scene tree: Mitsuba 3's own data model, as plain Python objects.

A scene is a tree of ``Plugin`` nodes (tag ``shape``/``bsdf``/``emitter``/``sensor``/``film``/
``sampler``/``texture``/``rfilter``/``integrator``/..., a plugin ``type``, an optional ``id``) with
named, typed properties and unnamed children (a shape's BSDF and emitter, or ``Ref``s to plugins
declared elsewhere). This is what Mitsuba 3 XML encodes, so reading and writing XML is lossless,
USD stores the same tree beside its own prims, and randomizers edit it in place.

File names in properties (meshes, textures, env maps) are relative to ``SceneDesc.base_dir``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class RGB:
    value: tuple[float, float, float]


@dataclass
class Spectrum:
    """A spectrum property: a uniform value or Mitsuba's ``"wavelength:value, ..."`` string."""

    value: float | str


@dataclass
class Vec:
    kind: str  # "point" or "vector"
    value: tuple[float, float, float]


@dataclass(eq=False)
class Transform:
    """A 4 x 4 affine matrix (``to_world``)."""

    matrix: np.ndarray

    def __post_init__(self) -> None:
        self.matrix = np.asarray(self.matrix, dtype=np.float64).reshape(4, 4)

    @classmethod
    def identity(cls) -> Transform:
        return cls(np.eye(4))


@dataclass
class Ref:
    id: str
    name: str | None = None


Value = Any  # bool | int | float | str | RGB | Spectrum | Vec | Transform | Plugin | Ref


@dataclass(eq=False)
class Plugin:
    """A plugin node; compared by identity (two equal-looking BSDFs are still two BSDFs)."""

    tag: str
    type: str
    id: str | None = None
    props: dict[str, Value] = field(default_factory=dict)
    children: list[Plugin | Ref] = field(default_factory=list)

    def nested(self, tag: str) -> Plugin | None:
        """The first plugin with ``tag`` directly inside this one, named or not (a film, ...)."""
        for v in list(self.props.values()) + list(self.children):
            if isinstance(v, Plugin) and v.tag == tag:
                return v
        return None

    def walk(self) -> Iterator[Plugin]:
        """This plugin and every plugin nested in it (depth first, refs not followed)."""
        yield self
        for v in list(self.props.values()) + list(self.children):
            if isinstance(v, Plugin):
                yield from v.walk()


@dataclass
class SceneDesc:
    """A scene tree plus the folder its relative file names resolve against."""

    root: Plugin
    base_dir: Path

    def copy(self) -> SceneDesc:
        return SceneDesc(copy.deepcopy(self.root), self.base_dir)

    def by_id(self) -> dict[str, Plugin]:
        return {p.id: p for p in self.root.walk() if p.id is not None}

    def resolve(self, v: Plugin | Ref | None) -> Plugin | None:
        if isinstance(v, Ref):
            return self.by_id().get(v.id)
        return v

    def plugins(self, tag: str, type_: str | None = None) -> list[Plugin]:
        return [p for p in self.root.walk()
                if p.tag == tag and (type_ is None or p.type == type_)]

    def shapes(self) -> list[Plugin]:
        return [c for c in self.root.children if isinstance(c, Plugin) and c.tag == "shape"]

    def sensor(self) -> Plugin | None:
        s = self.plugins("sensor")
        return s[0] if s else None

    def film_size(self) -> tuple[int, int] | None:
        sensor = self.sensor()
        film = sensor.nested("film") if sensor is not None else None
        if film is None:
            return None
        return int(film.props.get("width", 768)), int(film.props.get("height", 576))

    def set_film_size(self, width: int, height: int) -> None:
        """Set the first sensor's film to ``width x height`` (crop removed)."""
        sensor = self.sensor()
        if sensor is None:
            return
        film = sensor.nested("film")
        if film is None:
            film = Plugin("film", "hdrfilm")
            sensor.props["film"] = film
        film.props["width"], film.props["height"] = int(width), int(height)
        for k in ("crop_width", "crop_height", "crop_offset_x", "crop_offset_y"):
            film.props.pop(k, None)

    def shape_bsdf(self, shape: Plugin) -> Plugin | None:
        """The BSDF a shape uses (nested or referenced)."""
        for c in shape.children:
            target = self.resolve(c)
            if target is not None and target.tag == "bsdf":
                return target
        return None

    def shape_emitter(self, shape: Plugin) -> Plugin | None:
        for c in shape.children:
            target = self.resolve(c)
            if target is not None and target.tag == "emitter":
                return target
        return None

    def emitters(self) -> list[tuple[Plugin, Plugin | None]]:
        """Every emitter with the shape it sits on (None for environment/point/... lights)."""
        out: list[tuple[Plugin, Plugin | None]] = []
        for c in self.root.children:
            if isinstance(c, Plugin) and c.tag == "emitter":
                out.append((c, None))
            elif isinstance(c, Plugin) and c.tag == "shape":
                e = self.shape_emitter(c)
                if e is not None:
                    out.append((e, c))
        return out

    def filenames(self) -> list[tuple[Plugin, str]]:
        """(plugin, property name) of every file reference (``filename`` string properties)."""
        return [(p, k) for p in self.root.walk() for k, v in p.props.items()
                if k == "filename" and isinstance(v, str)]

    def assets(self) -> list[Path]:
        return sorted({(self.base_dir / p.props[k]).resolve() for p, k in self.filenames()})


# Transforms ----------------------------------------------------------------------------------

def translate(v: tuple[float, float, float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


def scale(v: tuple[float, float, float]) -> np.ndarray:
    return np.diag([*v, 1.0])


def rotate(axis: tuple[float, float, float], angle_deg: float) -> np.ndarray:
    """Rotation about ``axis`` by ``angle_deg`` degrees (Rodrigues; Mitsuba's convention)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    t = math.radians(angle_deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * (k @ k)
    return m


def look_at(origin, target, up) -> np.ndarray:
    """Mitsuba's ``Transform4f.look_at``: columns (left, up, direction, origin)."""
    o, t, u = (np.asarray(x, dtype=np.float64) for x in (origin, target, up))
    d = t - o
    d /= np.linalg.norm(d)
    left = np.cross(u, d)
    n = np.linalg.norm(left)
    if n < 1e-12:  # up parallel to the view direction: pick any perpendicular
        left = np.cross([1.0, 0, 0] if abs(d[0]) < 0.9 else [0, 1.0, 0], d)
        n = np.linalg.norm(left)
    left /= n
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left, new_up, d, o
    return m


def up_for(d) -> tuple[float, float, float]:
    """An up vector for ``look_at`` that is not parallel to the direction ``d``."""
    d = np.asarray(d, dtype=np.float64)
    return (1.0, 0.0, 0.0) if abs(d[1]) > 0.99 * np.linalg.norm(d) else (0.0, 1.0, 0.0)


def camera_frame(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin, unit direction, unit up) of a Mitsuba camera ``to_world`` matrix."""
    m = np.asarray(m, dtype=np.float64)
    d = m[:3, 2] / np.linalg.norm(m[:3, 2])
    u = m[:3, 1] / np.linalg.norm(m[:3, 1])
    return m[:3, 3].copy(), d, u


# JSON (for USD custom data and metadata) ------------------------------------------------------

def value_to_json(v: Value) -> Any:
    if isinstance(v, Plugin):
        return {"plugin": plugin_to_json(v)}
    if isinstance(v, Ref):
        return {"ref": v.id, "name": v.name}
    if isinstance(v, RGB):
        return {"rgb": [float(x) for x in v.value]}
    if isinstance(v, Spectrum):
        return {"spectrum": v.value}
    if isinstance(v, Vec):
        return {v.kind: [float(x) for x in v.value]}
    if isinstance(v, Transform):
        return {"transform": [float(x) for x in v.matrix.ravel()]}
    if isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, (np.integer, np.floating)):
        return v.item()
    raise TypeError(f"cannot encode a {type(v).__name__}")


def value_from_json(d: Any) -> Value:
    if not isinstance(d, dict):
        return d
    if "plugin" in d:
        return plugin_from_json(d["plugin"])
    if "ref" in d:
        return Ref(d["ref"], d.get("name"))
    if "rgb" in d:
        return RGB(tuple(d["rgb"]))
    if "spectrum" in d:
        return Spectrum(d["spectrum"])
    for kind in ("point", "vector"):
        if kind in d:
            return Vec(kind, tuple(d[kind]))
    if "transform" in d:
        return Transform(np.array(d["transform"]))
    raise ValueError(f"unknown encoded value {d!r}")


def plugin_to_json(p: Plugin) -> dict[str, Any]:
    return {"tag": p.tag, "type": p.type, "id": p.id,
            "props": {k: value_to_json(v) for k, v in p.props.items()},
            "children": [value_to_json(c) for c in p.children]}


def plugin_from_json(d: dict[str, Any]) -> Plugin:
    return Plugin(d["tag"], d["type"], d.get("id"),
                  {k: value_from_json(v) for k, v in d.get("props", {}).items()},
                  [value_from_json(c) for c in d.get("children", [])])
