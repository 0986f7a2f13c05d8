"""Read and write Mitsuba 3 XML scenes as ``SceneDesc`` trees (lossless for what Mitsuba 3 loads).

Reading resolves ``<default>``/``$name`` parameters and composes ``<transform>`` operations
(translate, rotate, scale, matrix, lookat) into one matrix, applied in document order as Mitsuba
does. Writing emits one element per property; a transform is written as its matrix.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.scenes.model import (
    RGB,
    Plugin,
    Ref,
    SceneDesc,
    Spectrum,
    Transform,
    Vec,
    look_at,
    rotate,
    scale,
    translate,
)

PLUGIN_TAGS = {"scene", "shape", "bsdf", "emitter", "sensor", "film", "sampler", "texture",
               "rfilter", "integrator", "medium", "phase", "volume"}
_NUM = re.compile(r"[,\s]+")


def _floats(text: str, where: str) -> list[float]:
    try:
        return [float(x) for x in _NUM.split(text.strip()) if x]
    except ValueError:
        raise InputError(f"{where}: expected numbers, got {text!r}") from None


def _triple(el: ET.Element, where: str, default: float = 0.0) -> tuple[float, float, float]:
    if "value" in el.attrib:
        v = _floats(el.attrib["value"], where)
        if len(v) == 1:
            v = v * 3
        if len(v) != 3:
            raise InputError(f"{where}: expected 3 numbers, got {el.attrib['value']!r}")
        return (v[0], v[1], v[2])
    return tuple(float(el.attrib.get(k, default)) for k in "xyz")  # type: ignore[return-value]


def _transform(el: ET.Element, where: str) -> Transform:
    m = np.eye(4)
    for op in el:
        w = f"{where} <{op.tag}>"
        if op.tag == "translate":
            step = translate(_triple(op, w))
        elif op.tag == "scale":
            if "value" in op.attrib:
                step = scale(_triple(op, w))
            else:
                step = scale(tuple(float(op.attrib.get(k, 1.0)) for k in "xyz"))
        elif op.tag == "rotate":
            axis = _triple(op, w) if "value" in op.attrib else tuple(
                float(op.attrib.get(k, 0.0)) for k in "xyz")
            step = rotate(axis, float(op.attrib.get("angle", 0.0)))
        elif op.tag == "matrix":
            v = _floats(op.attrib.get("value", ""), w)
            if len(v) == 16:
                step = np.array(v).reshape(4, 4)
            elif len(v) == 9:
                step = np.eye(4)
                step[:3, :3] = np.array(v).reshape(3, 3)
            else:
                raise InputError(f"{w}: a matrix has 9 or 16 numbers, got {len(v)}")
        elif op.tag == "lookat":
            o, t, u = (np.array(_floats(op.attrib.get(k, d), f"{w} {k}")) for k, d in
                       (("origin", "0 0 0"), ("target", "0 0 1"), ("up", "0 1 0")))
            step = look_at(o, t, u)
        else:
            raise InputError(f"{w}: unknown transform operation")
        m = step @ m
    return Transform(m)


def _value(el: ET.Element, where: str) -> Any:
    tag, val = el.tag, el.attrib.get("value")
    if tag in ("float", "integer", "boolean", "string") and val is None:
        raise InputError(f"{where}: <{tag} name={el.attrib.get('name')!r}> has no value")
    if tag == "float":
        return float(_floats(val, where)[0])
    if tag == "integer":
        try:
            return int(val)
        except ValueError:
            raise InputError(f"{where}: expected an integer, got {val!r}") from None
    if tag == "boolean":
        if val.lower() not in ("true", "false"):
            raise InputError(f"{where}: expected true or false, got {val!r}")
        return val.lower() == "true"
    if tag == "string":
        return val
    if tag == "rgb":
        return RGB(_triple(el, where))
    if tag == "spectrum":
        if val is None:
            raise InputError(f"{where}: <spectrum> needs a value")
        try:
            return Spectrum(float(val))
        except ValueError:
            return Spectrum(val)
    if tag in ("point", "vector"):
        return Vec(tag, _triple(el, where))
    if tag == "transform":
        return _transform(el, where)
    raise InputError(f"{where}: unsupported element <{tag}>")


def _substitute(root: ET.Element, params: dict[str, str]) -> None:
    defaults = {d.attrib["name"]: d.attrib.get("value", "") for d in root.iter("default")}
    defaults.update(params)
    for el in root.iter():
        for k, v in el.attrib.items():
            if "$" in v:
                el.attrib[k] = re.sub(r"\$(\w+)", lambda m: defaults.get(m.group(1), m.group(0)), v)


def _plugin(el: ET.Element, where: str) -> Plugin:
    p = Plugin(el.tag, el.attrib.get("type", "scene" if el.tag == "scene" else ""),
               el.attrib.get("id"))
    if el.tag != "scene" and not p.type:
        raise InputError(f"{where}: <{el.tag}> has no type")
    for child in el:
        w = f"{where} > <{child.tag}>"
        name = child.attrib.get("name")
        if child.tag == "default":
            continue
        if child.tag == "ref":
            ref = Ref(child.attrib.get("id", ""), name)
            if not ref.id:
                raise InputError(f"{w}: <ref> has no id")
            if name and name not in ("bsdf", "emitter"):
                p.props[name] = ref
            else:
                p.children.append(ref)
        elif child.tag in PLUGIN_TAGS:
            sub = _plugin(child, w)
            if name:
                p.props[name] = sub
            else:
                p.children.append(sub)
        else:
            if not name:
                raise InputError(f"{w}: property without a name")
            p.props[name] = _value(child, f"{w} name={name!r}")
    return p


def read_xml(path: str | Path, params: dict[str, str] | None = None) -> SceneDesc:
    """Parse a Mitsuba 3 XML file into a SceneDesc (base_dir = the file's folder)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise InputError(f"{path}: no such scene file") from None
    except ET.ParseError as e:
        raise InputError(f"{path}:{e.position[0]}: XML syntax error: {e.msg}") from None
    if root.tag != "scene":
        raise InputError(f"{path}: the root element is <{root.tag}>, expected <scene>")
    version = root.attrib.get("version", "")
    if not version.startswith("3."):
        raise InputError(f"{path}: scene version {version!r} is not Mitsuba 3 (legacy 0.x "
                         "scenes are translated by 'import-scene')")
    _substitute(root, params or {})
    return SceneDesc(_plugin(root, str(path)), path.parent.resolve())


# writing ------------------------------------------------------------------------------------

def _fmt(x: float) -> str:
    return repr(float(x))


def _prop(parent: ET.Element, name: str, v: Any) -> None:
    if isinstance(v, Plugin):
        el = _plugin_el(v)
        el.set("name", name)
        parent.append(el)
    elif isinstance(v, Ref):
        ET.SubElement(parent, "ref", {"name": name, "id": v.id})
    elif isinstance(v, bool):
        ET.SubElement(parent, "boolean", {"name": name, "value": str(v).lower()})
    elif isinstance(v, (int, np.integer)):
        ET.SubElement(parent, "integer", {"name": name, "value": str(int(v))})
    elif isinstance(v, (float, np.floating)):
        ET.SubElement(parent, "float", {"name": name, "value": _fmt(v)})
    elif isinstance(v, str):
        ET.SubElement(parent, "string", {"name": name, "value": v})
    elif isinstance(v, RGB):
        ET.SubElement(parent, "rgb", {"name": name, "value": ", ".join(map(_fmt, v.value))})
    elif isinstance(v, Spectrum):
        val = v.value if isinstance(v.value, str) else _fmt(v.value)
        ET.SubElement(parent, "spectrum", {"name": name, "value": val})
    elif isinstance(v, Vec):
        ET.SubElement(parent, v.kind, {"name": name, "value": ", ".join(map(_fmt, v.value))})
    elif isinstance(v, Transform):
        t = ET.SubElement(parent, "transform", {"name": name})
        ET.SubElement(t, "matrix", {"value": " ".join(map(_fmt, v.matrix.ravel()))})
    else:
        raise TypeError(f"property {name!r}: cannot write a {type(v).__name__}")


def _plugin_el(p: Plugin) -> ET.Element:
    attrs = {"version": "3.0.0"} if p.tag == "scene" else {"type": p.type}
    if p.id is not None:
        attrs["id"] = p.id
    el = ET.Element(p.tag, attrs)
    for name, v in p.props.items():
        _prop(el, name, v)
    for c in p.children:
        if isinstance(c, Ref):
            ET.SubElement(el, "ref", {"id": c.id} | ({"name": c.name} if c.name else {}))
        else:
            el.append(_plugin_el(c))
    return el


def to_xml_string(scene: SceneDesc) -> str:
    el = _plugin_el(scene.root)
    ET.indent(el, space="  ")
    return ET.tostring(el, encoding="unicode") + "\n"


def write_xml(scene: SceneDesc, path: str | Path) -> None:
    """Write the tree as Mitsuba 3 XML (atomically); file names stay relative to ``path``'s folder,
    so ``scene.base_dir`` should be that folder."""
    from pipeline.storage import atomic_write_text

    atomic_write_text(path, to_xml_string(scene))
