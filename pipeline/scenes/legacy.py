"""Translate legacy Mitsuba 0.6 scene XML (``<scene version="0.x.y">``) into Mitsuba 3 XML.

``translate_legacy(path)`` returns the Mitsuba 3 XML text (version 3.0.0, loadable by
``mitsuba.load_file`` with the ``llvm_ad_rgb`` variant), one warning per thing that could not be
carried over exactly (``<file>:<line>: what happened``) and the absolute paths of the files the
translated scene references. File names stay relative to the source scene's folder, as written in
the source, so the XML is meant to be saved next to the source scene (or next to links to its
files). Only ``xml.etree.ElementTree``/``xml.parsers.expat`` and the standard library are used.

Translation rules (0.6 -> Mitsuba 3; each change of meaning or removal is warned about):

- Parameters: ``<default>`` values and ``$name`` references are substituted, then dropped
  (unresolved ``$name``: warned, left in place). ``<include>`` files are inlined.
- Names: camelCase -> snake_case (``toWorld`` -> ``to_world``, ``intIOR`` -> ``int_ior``, ...);
  every property is checked against the Mitsuba 3 plugin's parameters; unknown ones are dropped.
- Colours: ``srgb`` (and ``#rrggbb``) -> linear ``rgb``; one-number ``spectrum`` kept as a uniform
  spectrum, ``wavelength:value`` lists kept; three-number ``spectrum`` -> ``rgb`` (a 3-sample 0.6
  build stored RGB); ``blackbody`` -> ``rgb`` (Mitsuba 3's rgb variants cannot evaluate it).
- Integrators: ``path``/``volpath``/``direct``/``ptracer`` kept (``volpath_simple`` -> volpath);
  ``sppm``, ``bdpt``, ``pssmlt``, ``mlt``, ``erpt``, ``photonmapper``, ``ppm``, ``vpl``, ``ao``, ...
  -> ``path`` (``volpath`` if the scene has media) with the same ``max_depth``; wrappers
  (``irrcache``, ``adaptive``, ``multichannel``) -> their nested integrator.
- BSDFs: ``ward``/``phong`` -> sum of a diffuse and a Beckmann microfacet lobe: ``roughconductor``
  (``material="none"``, tinted) when the diffuse part is 0, ``diffuse`` when the specular part is
  0, ``blendbsdf`` of both when both are constants (the lobe albedos are kept), else
  ``roughplastic`` (``nonlinear`` false); Phong ``alpha = sqrt(2 / (exponent + 2))``.
  ``roughdiffuse`` -> ``diffuse``. ``dielectric``/``conductor``/``plastic`` with ``alpha``/
  ``distribution`` -> rough variants; distributions ``phong``/``as`` -> ``beckmann``.
  ``coating`` over ``diffuse`` -> ``(rough)plastic``, over anything else -> ``blendbsdf`` with a
  mirror weighted by the normal-incidence Fresnel reflectance. ``mixturebsdf`` -> nested
  ``blendbsdf``. Conductors: ``extEta`` folded into ``eta``/``k``; the 0.6 default material ``Cu``
  is made explicit. ``twosided`` around a transmissive BSDF is removed (Mitsuba 3 forbids it).
- Textures: ``bitmap`` ``gamma`` -1/2.2 -> sRGB (``raw`` false), 1 -> ``raw`` true;
  ``filterType`` ``ewa``/``trilinear`` -> ``bilinear``; ``wrapMode(U/V)`` -> ``wrap_mode``
  (``zero``/``one`` -> ``clamp``); ``u/voffset``, ``u/vscale`` -> ``to_uv``; a missing image file
  is an InputError (``missing_textures="grey"``: a uniform grey, warned). ``scale`` texture:
  folded into constants / ``bumpmap`` ``scale``, else dropped.
  ``vertexcolors`` -> ``mesh_attribute``.
- Shapes: ``maxSmoothAngle`` dropped (the file's normals are used; without normals in the file,
  ``face_normals`` when the angle is <= 45 degrees). Unknown shapes (``hair``, ...) dropped.
- Sensors/films: ``perspective`` keeps ``focus_distance`` (Mitsuba 3 accepts it);
  ``thinlens`` without an aperture and ``perspective_rdist`` -> ``perspective``;
  ``telecentric`` -> ``orthographic``; ``banner``, ``attachLog``, film ``gamma`` etc. dropped;
  ``ldrfilm``/``tiledhdrfilm``/``mfilm`` -> ``hdrfilm``; ``halton``/``hammersley``/``sobol``
  -> ``ldsampler``.
- Emitters: renamed properties, ``samplingWeight`` dropped. ``sunsky``/``sun``/``sky`` ->
  Mitsuba 3 ``sunsky`` (time/location/turbidity kept, ``sunRadiusScale`` -> ``sun_aperture``,
  0.6 default albedo 0.15 made explicit, ``to_world`` composed with the y-up -> z-up frame change
  so that the sun lands where 0.6 put it).
- Media: ``sigmaA``/``sigmaS`` -> ``sigma_t``/``albedo``; unknown phase functions -> isotropic.
- Anything else: kept if Mitsuba 3 has the plugin/property, otherwise dropped (BSDFs and textures
  replaced by grey ``diffuse``/uniform so references still resolve); references to dropped
  objects are dropped.
"""

from __future__ import annotations

import copy
import math
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

from pipeline.errors import InputError

__all__ = ["LegacyTranslation", "is_legacy_xml", "translate_legacy"]


@dataclass(frozen=True)
class LegacyTranslation:
    """The result of translating one legacy scene."""

    xml: str  # Mitsuba 3 XML text; file references relative to the source scene's folder
    warnings: list[str]  # one line each: "<file>:<line>: what changed and what was used instead"
    assets: list[Path]  # absolute paths of the files the scene references, deduplicated, sorted


# Mitsuba 3.9.1 parameters of the plugins this module emits (checked with mitsuba.load_dict).
_SHAPE = "to_world flip_normals bsdf interior exterior emitter sensor"
_SENSOR = "to_world shutter_open shutter_close"
_CAMERA = f"{_SENSOR} near_clip far_clip"
_ROUGH = "distribution alpha alpha_u alpha_v sample_visible"
_DIEL = "int_ior ext_ior specular_reflectance specular_transmittance"
_M3: dict[str, dict[str, str]] = {
    "bsdf": {
        "diffuse": "reflectance", "dielectric": _DIEL, "thindielectric": _DIEL,
        "roughdielectric": f"{_DIEL} {_ROUGH}", "conductor": "material eta k specular_reflectance",
        "roughconductor": f"material eta k specular_reflectance {_ROUGH}",
        "plastic": "int_ior ext_ior diffuse_reflectance specular_reflectance nonlinear",
        "roughplastic": "int_ior ext_ior diffuse_reflectance specular_reflectance nonlinear "
                        "distribution alpha sample_visible",
        "twosided": "", "mask": "opacity", "bumpmap": "scale", "normalmap": "normalmap",
        "blendbsdf": "weight", "null": "", "measured": "filename",
    },
    "texture": {
        "bitmap": "filename filter_type wrap_mode raw to_uv format accel",
        "checkerboard": "color0 color1 to_uv", "mesh_attribute": "name scale",
        "uniform": "value", "srgb": "color",
    },
    "shape": {
        "obj": f"{_SHAPE} filename face_normals flip_tex_coords",
        "ply": f"{_SHAPE} filename face_normals flip_tex_coords",
        "serialized": f"{_SHAPE} filename shape_index face_normals",
        "sphere": f"{_SHAPE} center radius", "cylinder": f"{_SHAPE} p0 p1 radius",
        "rectangle": _SHAPE, "cube": _SHAPE, "disk": _SHAPE, "shapegroup": "",
        "instance": "to_world",
    },
    "emitter": {
        "area": "radiance", "point": "position intensity to_world",
        "spot": "intensity cutoff_angle beam_width texture to_world",
        "directional": "direction irradiance to_world", "constant": "radiance",
        "envmap": "filename scale to_world mis_compensation",
        "sunsky": "turbidity albedo latitude longitude timezone year month day hour minute "
                  "second sun_direction sun_scale sky_scale sun_aperture complex_sun to_world",
    },
    "sensor": {
        "perspective": f"{_CAMERA} fov fov_axis focal_length focus_distance "
                       "principal_point_offset_x principal_point_offset_y",
        "thinlens": f"{_CAMERA} fov fov_axis focal_length focus_distance aperture_radius",
        "orthographic": _CAMERA, "radiancemeter": f"{_SENSOR} origin direction",
        "irradiancemeter": "shutter_open shutter_close",
    },
    "film": {
        "hdrfilm": "width height file_format pixel_format component_format crop_offset_x "
                   "crop_offset_y crop_width crop_height sample_border",
    },
    "rfilter": {"box": "", "tent": "radius", "gaussian": "stddev", "mitchell": "B C",
                "catmullrom": "", "lanczos": "lobes"},
    "sampler": {"independent": "sample_count seed", "stratified": "sample_count seed jitter",
                "multijitter": "sample_count seed jitter", "ldsampler": "sample_count seed",
                "orthogonal": "sample_count seed strength jitter"},
    "integrator": {"path": "max_depth rr_depth hide_emitters",
                   "volpath": "max_depth rr_depth hide_emitters",
                   "direct": "emitter_samples bsdf_samples shading_samples hide_emitters",
                   "ptracer": "max_depth rr_depth hide_emitters samples_per_pass"},
    "medium": {"homogeneous": "albedo sigma_t scale sample_emitters",
               "heterogeneous": "albedo sigma_t scale sample_emitters"},
    "phase": {"isotropic": "", "hg": "g", "rayleigh": ""},
    "volume": {"gridvolume": "filename filter_type wrap_mode raw to_world",
               "constvolume": "value to_world"},
}
_ALLOWED = {tag: {t: frozenset(p.split()) for t, p in d.items()} for tag, d in _M3.items()}
_PLUGIN_TAGS = set(_M3) | {"subsurface", "camera", "luminaire"}
_ALIASES = {"camera": "sensor", "luminaire": "emitter"}
_PROPERTY_TAGS = {"integer", "float", "boolean", "string", "rgb", "srgb", "spectrum",
                  "blackbody", "point", "vector", "transform", "animation", "ref"}
# Per-plugin renames beyond camelCase -> snake_case (keyed by the Mitsuba 3 type).
_RENAME = {
    "diffuse": {"diffuseReflectance": "reflectance"},
    "hdrfilm": {"highQualityEdges": "sample_border"},
}
_SPECIAL_NAMES = {"intIOR": "int_ior", "extIOR": "ext_ior", "toUV": "to_uv"}
# Mitsuba's named indices of refraction (the same table in 0.6 and 3).
_IOR = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277,
    "carbon dioxide": 1.00045, "water": 1.333, "acetone": 1.36, "ethanol": 1.361,
    "carbon tetrachloride": 1.461, "glycerol": 1.4729, "benzene": 1.501,
    "silicone oil": 1.52045, "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458,
    "pyrex": 1.47, "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046,
    "sodium chloride": 1.544, "amber": 1.55, "pet": 1.575, "diamond": 2.419,
}
# Conductor presets Mitsuba 3.9.1 knows (0.6 had the same list, plus W_palik).
_MATERIALS = frozenset(
    "a-C Ag Al AlAs AlAs_palik AlSb AlSb_palik Au Be Cr CsI Cu Cu_palik Cu2O Cu2O_palik CuO "
    "CuO_palik d-C d-C_palik Hg Hg_palik HgTe HgTe_palik Ir Ir_palik K K_palik Li Li_palik MgO "
    "MgO_palik Mo Mo_palik Na_palik Nb Nb_palik Ni_palik Rh Rh_palik Se Se_palik SiC SiC_palik "
    "SnTe SnTe_palik Ta Ta_palik Te Te_palik ThF4 ThF4_palik TiC TiC_palik TiN TiN_palik TiO2 "
    "TiO2_palik VC VC_palik V_palik VN VN_palik W none".split())
_PATH_INTEGRATORS = {"path", "volpath", "direct", "ptracer"}
_VOLUMETRIC = {"volpath", "volpath_simple", "bdpt", "mlt", "pssmlt", "erpt", "photonmapper",
               "ppm", "sppm"}
_TRANSMISSIVE = {"dielectric", "roughdielectric", "thindielectric", "null", "mask"}
# 0.6 sunsky local frame is y-up (azimuth from -z towards +x), Mitsuba 3's is z-up (azimuth
# from -x towards -y): this matrix maps Mitsuba 3 local directions onto 0.6 local directions.
_SKY_FRAME = "0 -1 0 0 0 0 1 0 1 0 0 0 0 0 0 1"
_SUN_APERTURE_06 = 0.5358  # 0.6 apparent sun diameter in degrees
_NUM_SPLIT = re.compile(r"[,\s]+")
_PARAM = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")
_LEGACY_VERSION = re.compile(r"0\.\d+\.\d+$")


class _Stop(Exception):
    pass


def _root_start(path: Path) -> tuple[str, dict[str, str]] | None:
    """The root element's tag and attributes, reading no further than its start tag."""
    parser = expat.ParserCreate()
    found: list[tuple[str, dict[str, str]]] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        found.append((tag, attrs))
        raise _Stop

    parser.StartElementHandler = start
    try:
        with open(path, "rb") as f:
            while chunk := f.read(1 << 16):
                parser.Parse(chunk, False)
            parser.Parse(b"", True)
    except _Stop:
        pass
    except (OSError, expat.ExpatError):
        return None
    return found[0] if found else None


def is_legacy_xml(path: Path) -> bool:
    """True when ``path`` is an XML file whose root is ``<scene version="0.x.y">``."""
    root = _root_start(Path(path))
    return (root is not None and root[0] == "scene"
            and bool(_LEGACY_VERSION.match(root[1].get("version", "").strip())))


def translate_legacy(path: Path, missing_textures: str = "error") -> LegacyTranslation:
    """Translate the Mitsuba 0.6 scene ``path`` into Mitsuba 3 XML (see the module docstring).

    Raises InputError when the file cannot be read, is not XML, or is not a legacy scene. A bitmap
    texture whose file is missing is an InputError too, unless ``missing_textures="grey"``: then
    it becomes a uniform grey (1 for an opacity) with a warning.
    """
    if missing_textures not in ("error", "grey"):
        raise ValueError(f"missing_textures must be 'error' or 'grey', got {missing_textures!r}")
    path = Path(path)
    tr = _Translator(path)
    tr.missing_textures = missing_textures
    return tr.run()


# helpers ------------------------------------------------------------------------------------

def _snake(name: str) -> str:
    if name in _SPECIAL_NAMES:
        return _SPECIAL_NAMES[name]
    if not re.search(r"[a-z0-9][A-Z]", name):
        return name
    return re.sub(r"(?<=[a-z0-9])([A-Z]+)", lambda m: "_" + m.group(1).lower(), name)


def _num(v: float) -> str:
    return f"{v:.6g}"


def _floats(text: str) -> list[float] | None:
    try:
        return [float(x) for x in _NUM_SPLIT.split(text.strip()) if x]
    except ValueError:
        return None


def _srgb_to_linear(c: float) -> float:
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def _el(tag: str, name: str | None = None, **attrs: str) -> ET.Element:
    e = ET.Element(tag)
    if name is not None:
        e.set("name", name)
    for k, v in attrs.items():
        e.set(k.rstrip("_"), v)
    return e


def _rgb(name: str | None, c: tuple[float, float, float] | list[float]) -> ET.Element:
    return _el("rgb", name, value=", ".join(_num(x) for x in c))


def _const(e: ET.Element | None) -> tuple[float, float, float] | None:
    """The constant colour of a translated property element, None if it is not constant."""
    if e is None or e.tag not in ("rgb", "spectrum", "float", "integer"):
        return None
    v = _floats(e.get("value", ""))
    if not v or (e.tag == "spectrum" and ":" in e.get("value", "")):
        return None
    if len(v) == 1:
        return (v[0], v[0], v[0])
    return (v[0], v[1], v[2]) if len(v) == 3 else None


def _ior(e: ET.Element | None, default: float) -> float | None:
    if e is None:
        return default
    v = e.get("value", "")
    if e.tag == "string" and v.strip().lower() in _IOR:
        return _IOR[v.strip().lower()]
    f = _floats(v)
    return f[0] if f and len(f) == 1 else None


def _blackbody_rgb(temperature: float, scale: float) -> tuple[float, float, float]:
    """Linear sRGB of a blackbody's spectral radiance (W/(m^2 sr nm)) as 0.6's RGB mode made it:
    XYZ = integral(S * cmf) / integral(ybar), with the Wyman-Sloan-Shirley (2013) CIE fit."""
    def g(lam: float, mu: float, s1: float, s2: float) -> float:
        t = (lam - mu) / (s1 if lam < mu else s2)
        return math.exp(-0.5 * t * t)

    h, c, k = 6.62607015e-34, 2.99792458e8, 1.380649e-23
    xyz, ysum = [0.0, 0.0, 0.0], 0.0
    for lam in range(360, 831):
        xb = 1.056 * g(lam, 599.8, 37.9, 31.0) + 0.362 * g(lam, 442.0, 16.0, 26.7) \
            - 0.065 * g(lam, 501.1, 20.4, 26.2)
        yb = 0.821 * g(lam, 568.8, 46.9, 40.5) + 0.286 * g(lam, 530.9, 16.3, 31.1)
        zb = 1.217 * g(lam, 437.0, 11.8, 36.0) + 0.681 * g(lam, 459.0, 26.0, 13.8)
        m = lam * 1e-9
        arg = h * c / (m * k * max(temperature, 1.0))
        s = 0.0 if arg > 700 else 2 * h * c * c / m ** 5 / math.expm1(arg) * 1e-9
        xyz[0] += s * xb
        xyz[1] += s * yb
        xyz[2] += s * zb
        ysum += yb
    x, y, z = (scale * v / ysum for v in xyz)
    return (3.2404542 * x - 1.5371385 * y - 0.4985314 * z,
            -0.9692660 * x + 1.8760108 * y + 0.0415560 * z,
            0.0556434 * x - 0.2040259 * y + 1.0572252 * z)


def _mesh_has_normals(path: Path, kind: str, index: int) -> bool | None:
    """Whether a mesh file stores vertex normals (None: cannot tell)."""
    try:
        if kind == "serialized":
            data = path.read_bytes()
            version = struct.unpack("<H", data[2:4])[0]
            count = struct.unpack("<I", data[-4:])[0]
            size, code = (8, "Q") if version >= 4 else (4, "I")
            offsets = struct.unpack(f"<{count}{code}", data[-4 - size * count:-4])
            start = offsets[index] + 4
            head = zlib.decompressobj().decompress(data[start:start + 4096], 4)
            return bool(struct.unpack("<I", head[:4])[0] & 1)
        if kind == "obj":
            with open(path, "rb") as f:
                return any(line.startswith(b"vn ") for line in f)
        if kind == "ply":
            with open(path, "rb") as f:
                for line in f:
                    if line.strip() == b"end_header":
                        return False
                    if line.split()[-1:] == [b"nx"]:
                        return True
    except (OSError, struct.error, zlib.error, IndexError, ValueError):
        return None
    return None


# parsing ------------------------------------------------------------------------------------

def _parse(path: Path, label: str) -> tuple[ET.Element, dict[ET.Element, int]]:
    """Parse ``path`` into elements, recording each element's line number."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(f"{label}: cannot read the scene file: {e.strerror or e}") from None
    parser = expat.ParserCreate()
    lines: dict[ET.Element, int] = {}
    stack: list[ET.Element] = []
    roots: list[ET.Element] = []

    def start(tag: str, attrs: dict[str, str]) -> None:
        e = ET.Element(tag, attrs)
        lines[e] = parser.CurrentLineNumber
        if stack:
            stack[-1].append(e)
        else:
            roots.append(e)
        stack.append(e)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        parser.Parse(data, True)
    except expat.ExpatError as e:
        raise InputError(f"{label}:{e.lineno}: XML syntax error: "
                         f"{expat.ErrorString(e.code)} (column {e.offset + 1})") from None
    return roots[0], lines


# translation --------------------------------------------------------------------------------

class _P:
    """A 0.6 plugin being translated: its translated children, looked up by 0.6 name."""

    def __init__(self, tr: _Translator, el: ET.Element):
        self.tr, self.el = tr, el
        self.tag = _ALIASES.get(el.tag, el.tag)
        self.src_type = el.get("type", "")
        self.type = self.src_type
        self.id = el.get("id")
        # [0.6 name or None, translated element, source element or None]
        self.items: list[list] = []
        for child in el:
            for out in tr.node(child):
                self.items.append([child.get("name"), out, child])

    def label(self) -> str:
        return f"{self.tag} '{self.src_type}'" + (f" (id '{self.id}')" if self.id else "")

    def warn(self, msg: str, src: ET.Element | None = None) -> None:
        self.tr.warn(src if src is not None else self.el, msg)

    def find(self, name: str) -> list | None:
        for item in self.items:
            if item[0] == name:
                return item
        return None

    def pop(self, name: str) -> ET.Element | None:
        item = self.find(name)
        if item is None:
            return None
        self.items.remove(item)
        return item[1]

    def pop_item(self, name: str) -> list | None:
        item = self.find(name)
        if item is not None:
            self.items.remove(item)
        return item

    def has(self, name: str) -> bool:
        return self.find(name) is not None

    def line_of(self, name: str) -> ET.Element:
        item = self.find(name)
        return item[2] if item is not None and item[2] is not None else self.el

    def put(self, name: str, out: ET.Element) -> None:
        """Add a property that is already in Mitsuba 3 form (its name is final)."""
        self.items.append([None, _renamed(out, name), None])

    def add(self, out: ET.Element) -> None:
        self.items.append([None, out, None])

    def unnamed(self, tag: str | None = None) -> list[ET.Element]:
        return [i[1] for i in self.items
                if i[0] is None and "name" not in i[1].attrib and (tag is None or
                                                                    self.tr.kind(i[1]) == tag)]

    def number(self, name: str, default: float | None) -> float | None:
        """Pop a constant number (None: absent and no default, or not a constant: warned)."""
        item = self.pop_item(name)
        if item is None:
            return default
        c = _const(item[1])
        if c is None or len(set(c)) != 1:
            self.warn(f"{self.label()}: '{name}' must be a constant number here; "
                      f"{default if default is not None else 'the default'} used", item[2])
            return default
        return c[0]

    def build(self) -> ET.Element:
        allowed = _ALLOWED[self.tag][self.type]
        nest = _nestable(self.tag, self.type)
        renames = _RENAME.get(self.type, {})
        out = ET.Element(self.tag, {"type": self.type})
        if self.id:
            out.set("id", self.id)
        what = self.label() if self.type == self.src_type else f"{self.label()} -> '{self.type}'"
        for name, child, src in self.items:
            kind = self.tr.kind(child)
            if name is None and "name" not in child.attrib:
                if kind in nest or kind == "ref":
                    out.append(child)
                else:
                    self.warn(f"{what}: nested <{child.tag} type=\"{child.get('type')}\"> "
                              f"dropped: Mitsuba 3 '{self.type}' takes no nested {kind}", src)
                continue
            if name is None:  # added by a handler, already in Mitsuba 3 form
                out.append(child)
                continue
            new = renames.get(name, _snake(name))
            if new not in allowed and kind not in nest:
                value = child.get("value")
                shown = f" (= {value})" if value is not None and len(value) < 40 else ""
                self.warn(f"{what}: <{src.tag if src is not None else child.tag} "
                          f"name=\"{name}\">{shown} dropped: Mitsuba 3 '{self.type}' has no "
                          "such parameter", src)
                continue
            child.set("name", new)
            if new == "filename" and child.tag == "string":
                where = src if src is not None else self.el
                if "\\" in child.get("value", ""):
                    fixed = child.get("value", "").replace("\\", "/")
                    self.warn(f"file name '{child.get('value')}' written as '{fixed}'", where)
                    child.set("value", fixed)
                self.tr.asset(child.get("value", ""), where)
            out.append(child)
        return out


def _nestable(tag: str, type_: str) -> set[str]:
    """Kinds of objects the Mitsuba 3 plugin takes as nested, unnamed children."""
    if tag == "shape":
        return {"shape"} if type_ in ("shapegroup", "instance") else \
            {"bsdf", "emitter", "sensor", "medium"}
    if tag == "bsdf":
        return {"bsdf", "texture"} if type_ in ("bumpmap", "normalmap") else \
            {"bsdf"} if type_ in ("twosided", "mask", "blendbsdf") else set()
    return {"sensor": {"film", "sampler"}, "film": {"rfilter"}, "medium": {"phase"}}.get(tag, set())


class _Translator:
    def __init__(self, path: Path):
        self.path = path
        self.base = path.resolve().parent
        self.warnings: list[tuple[int, int, int, str]] = []  # (file, line, order, text)
        self.file_order: dict[str, int] = {path.name: 0}
        self.assets: set[Path] = set()
        self.lines: dict[ET.Element, int] = {}
        self.files: dict[ET.Element, str] = {}
        self.defined: dict[str, ET.Element] = {}  # translated objects by id
        self.dropped: set[str] = set()
        self.has_media = False
        self.search: list[Path] = []
        self.params: dict[str, str] = {}
        self.missing_textures = "error"

    # bookkeeping -------------------------------------------------------------------------

    def where(self, el: ET.Element) -> str:
        return f"{self.files.get(el, self.path.name)}:{self.lines.get(el, 0)}"

    def warn(self, el: ET.Element, msg: str) -> None:
        file = self.files.get(el, self.path.name)
        order = self.file_order.setdefault(file, len(self.file_order))
        self.warnings.append((order, self.lines.get(el, 0), len(self.warnings),
                              f"{self.where(el)}: {msg}"))

    def kind(self, e: ET.Element) -> str:
        """The plugin kind of a translated element (refs are resolved)."""
        if e.tag == "ref":
            target = self.defined.get(e.get("id", ""))
            return target.tag if target is not None else "ref"
        return e.tag

    def resolve(self, name: str) -> Path:
        p = Path(name.replace("\\", "/"))
        if p.is_absolute():
            return p
        for d in [self.base, *self.search]:
            if (d / p).exists():
                return (d / p).resolve()
        return (self.base / p).resolve()

    def asset(self, name: str, src: ET.Element) -> None:
        if not name:
            return
        p = self.resolve(name)
        if not p.exists():
            self.warn(src, f"file '{name}' not found (Mitsuba 3 will fail to load it)")
        self.assets.add(p)

    # entry point ---------------------------------------------------------------------------

    def run(self) -> LegacyTranslation:
        label = str(self.path)
        root, lines = _parse(self.path, label)
        self.lines.update(lines)
        line = lines.get(root, 1)
        if root.tag != "scene":
            raise InputError(f"{label}:{line}: the root element is <{root.tag}>, expected <scene>;"
                             " not a Mitsuba scene")
        version = root.get("version")
        if version is None:
            raise InputError(f"{label}:{line}: <scene> has no version attribute; a legacy "
                             "Mitsuba 0.6 scene starts with <scene version=\"0.6.0\">")
        if not _LEGACY_VERSION.match(version.strip()):
            raise InputError(f"{label}:{line}: scene version {version!r} is not a legacy "
                             "Mitsuba 0.x scene; load it with Mitsuba 3 directly")
        self.inline_includes(root, self.path, {self.path.resolve()})
        self.substitute(root)
        self.has_media = any(e.tag == "medium" for e in root.iter())
        for k in root.attrib:
            if k != "version":
                self.warn(root, f"attribute '{k}' of <scene> dropped")
        out = ET.Element("scene", {"version": "3.0.0"})
        for child in root:
            for o in self.node(child):
                out.append(o)
        ET.indent(out, space="    ")
        xml = ET.tostring(out, encoding="unicode") + "\n"
        assets = sorted(self.assets)
        warnings = [w[-1] for w in sorted(self.warnings)]  # by file, then line
        return LegacyTranslation(xml=xml, warnings=warnings, assets=assets)

    def inline_includes(self, el: ET.Element, file: Path, seen: set[Path]) -> None:
        for i, child in enumerate(list(el)):
            if child.tag != "include":
                self.inline_includes(child, file, seen)
                continue
            name = child.get("filename", "")
            target = self.resolve(name)
            el.remove(child)
            if target in seen or not target.exists():
                why = "includes itself" if target in seen else "not found"
                self.warn(child, f"<include filename=\"{name}\"> dropped: {why}")
                continue
            sub, lines = _parse(target, str(target))
            self.lines.update(lines)
            for e in sub.iter():
                self.files[e] = target.name
            self.inline_includes(sub, target, seen | {target})
            for j, grand in enumerate(list(sub)):
                el.insert(i + j, grand)

    def substitute(self, root: ET.Element) -> None:
        for d in root.iter("default"):
            if "name" in d.attrib:
                self.params.setdefault(d.get("name", ""), d.get("value", ""))
        for e in root.iter():
            for k, v in list(e.attrib.items()):
                if "$" not in v:
                    continue

                def sub(m: re.Match, e: ET.Element = e) -> str:
                    if m.group(1) in self.params:
                        return self.params[m.group(1)]
                    self.warn(e, f"${m.group(1)} has no <default>: left unresolved (pass it to "
                                 "mitsuba.load_file as a keyword argument)")
                    return m.group(0)

                e.set(k, _PARAM.sub(sub, v))

    # elements ------------------------------------------------------------------------------

    def node(self, el: ET.Element) -> list[ET.Element]:
        """Translate one child element; returns zero or more Mitsuba 3 elements."""
        tag = el.tag
        if tag in _PLUGIN_TAGS:
            out = self.plugin(el)
            return [] if out is None else [out]
        if tag in _PROPERTY_TAGS:
            if tag != "ref" and "name" not in el.attrib:
                self.warn(el, f"<{tag}> without a name dropped")
                return []
            out = self.prop(el)
            return [] if out is None else [out]
        if tag == "default":
            return []
        if tag == "alias":
            src, dst = el.get("id", ""), el.get("as", "")
            if src in self.defined and dst:
                dup = copy.deepcopy(self.defined[src])
                dup.set("id", dst)
                self.defined[dst] = dup
                return [dup]
            self.warn(el, f"<alias id=\"{src}\" as=\"{dst}\"> dropped: unknown id")
            return []
        if tag == "path":
            self.search.append(self.resolve(el.get("value", "")))
            self.warn(el, f"<path value=\"{el.get('value', '')}\"> dropped: files found there "
                          "must be given relative to the scene folder")
            return []
        self.warn(el, f"unknown element <{tag}> dropped")
        return []

    def extra_attrs(self, el: ET.Element, allowed: set[str]) -> None:
        for k, v in el.attrib.items():
            if k not in allowed:
                self.warn(el, f"attribute {k}=\"{v}\" of <{el.tag}> dropped")

    def prop(self, el: ET.Element) -> ET.Element | None:
        tag, name = el.tag, el.get("name")
        if tag in ("integer", "float", "boolean", "string"):
            self.extra_attrs(el, {"name", "value"})
            if "value" not in el.attrib:
                self.warn(el, f"<{tag} name=\"{name}\"> without a value dropped")
                return None
            value = el.get("value", "")
            if tag == "boolean":
                value = value.strip().lower()
            return _el(tag, name, value=value)
        if tag in ("rgb", "srgb"):
            return self.color(el)
        if tag == "spectrum":
            return self.spectrum(el)
        if tag == "blackbody":
            self.extra_attrs(el, {"name", "temperature", "scale"})
            t = _floats(el.get("temperature", "").strip().rstrip("kK"))
            s = _floats(el.get("scale", "1"))
            if not t or not s:
                self.warn(el, f"<blackbody name=\"{name}\"> has no valid temperature: dropped")
                return None
            c = _blackbody_rgb(t[0], s[0])
            self.warn(el, f"<blackbody temperature=\"{el.get('temperature')}\"> converted to "
                          f"linear rgb ({', '.join(_num(x) for x in c)}): Mitsuba 3 rgb variants "
                          "cannot evaluate blackbody spectra")
            return _rgb(name, c)
        if tag in ("point", "vector"):
            self.extra_attrs(el, {"name", "x", "y", "z", "value"})
            if "value" in el.attrib:
                tokens = [t for t in _NUM_SPLIT.split(el.get("value", "").strip()) if t]
                tokens = tokens * 3 if len(tokens) == 1 else tokens
            else:  # Mitsuba 3 needs all of x, y and z (0.6: missing ones are 0)
                tokens = [el.get(k, "0").strip() or "0" for k in "xyz"]
            if len(tokens) != 3 or _floats(" ".join(tokens)) is None:
                self.warn(el, f"<{tag} name=\"{name}\"> needs 3 numbers: dropped")
                return None
            return _el(tag, name, x=tokens[0], y=tokens[1], z=tokens[2])
        if tag == "transform":
            return self.transform(el)
        if tag == "animation":
            frames = [c for c in el if c.tag == "transform"]
            if not frames:
                self.warn(el, f"<animation name=\"{name}\"> without keyframes dropped")
                return None
            self.warn(el, f"<animation name=\"{name}\">: Mitsuba 3 has no animated transforms; "
                          "the first keyframe is used")
            frames[0].set("name", name or "")
            return self.transform(frames[0], ignore={"time"})
        if tag == "ref":
            self.extra_attrs(el, {"name", "id"})
            rid = el.get("id", "")
            if rid in self.dropped:
                self.warn(el, f"<ref id=\"{rid}\"> dropped: it refers to an object that was "
                              "dropped")
                return None
            if rid not in self.defined:
                self.warn(el, f"<ref id=\"{rid}\"> refers to an unknown id (kept)")
            return _el("ref", name, id=rid)
        return None

    def color(self, el: ET.Element) -> ET.Element | None:
        name, raw = el.get("name"), el.get("value", "").strip()
        self.extra_attrs(el, {"name", "value"})
        if raw.startswith("#") and len(raw) == 7:
            try:
                c = [_srgb_to_linear(int(raw[i:i + 2], 16) / 255.0) for i in (1, 3, 5)]
            except ValueError:
                c = None
        else:
            v = _floats(raw)
            c = None if not v or len(v) not in (1, 3) else (v * 3 if len(v) == 1 else v)
            if c is not None and el.tag == "rgb":  # keep the numbers as written
                tokens = [t for t in _NUM_SPLIT.split(raw) if t]
                return _el("rgb", name, value=", ".join(tokens * (3 if len(tokens) == 1 else 1)))
            if c is not None:
                c = [_srgb_to_linear(x) for x in c]
        if c is None:
            self.warn(el, f"<{el.tag} name=\"{name}\" value=\"{raw}\"> is not a colour: dropped")
            return None
        return _rgb(name, c)

    def spectrum(self, el: ET.Element) -> ET.Element | None:
        name = el.get("name")
        self.extra_attrs(el, {"name", "value", "filename"})
        if "filename" in el.attrib:
            self.asset(el.get("filename", ""), el)
            return _el("spectrum", name, filename=el.get("filename", ""))
        raw = el.get("value", "").strip()
        if ":" in raw:
            pairs = [p.split(":") for p in re.split(r"\s*,\s*|\s+(?=\d)", raw) if p]
            try:
                vals = [(float(a), float(b)) for a, b in pairs]
            except ValueError:
                vals = []
            if not vals:
                self.warn(el, f"<spectrum name=\"{name}\" value=\"{raw}\"> unreadable: dropped")
                return None
            return _el("spectrum", name,
                       value=", ".join(f"{_num(a)}:{_num(b)}" for a, b in vals))
        v = _floats(raw)
        if not v:
            self.warn(el, f"<spectrum name=\"{name}\" value=\"{raw}\"> unreadable: dropped")
            return None
        if len(v) == 1:
            return _el("spectrum", name, value=raw.strip(", "))
        if len(v) == 3:
            self.warn(el, f"<spectrum name=\"{name}\"> with 3 values read as linear rgb "
                          "(what a 3-sample Mitsuba 0.6 build stored)")
            return _rgb(name, v)
        avg = sum(v) / len(v)
        self.warn(el, f"<spectrum name=\"{name}\"> with {len(v)} values but no wavelengths: "
                      f"replaced by their mean {_num(avg)}")
        return _el("spectrum", name, value=_num(avg))

    def transform(self, el: ET.Element, ignore: set[str] | None = None) -> ET.Element:
        self.extra_attrs(el, {"name"} | (ignore or set()))
        out = _el("transform", el.get("name"))
        ops = {"translate": {"x", "y", "z", "value"}, "rotate": {"x", "y", "z", "angle", "value"},
               "scale": {"x", "y", "z", "value"}, "matrix": {"value"},
               "lookat": {"origin", "target", "up"}}
        for op in el:
            if op.tag not in ops:
                self.warn(op, f"transform operation <{op.tag}> dropped: Mitsuba 3 has no such "
                              "operation")
                continue
            self.extra_attrs(op, ops[op.tag])
            if op.tag == "matrix":
                v = _floats(op.get("value", ""))
                if not v or len(v) not in (9, 16):
                    self.warn(op, "<matrix> needs 9 or 16 numbers: dropped")
                    continue
            if op.tag == "lookat" and ("origin" not in op.attrib or "target" not in op.attrib):
                self.warn(op, "<lookat> needs origin and target: dropped")
                continue
            out.append(ET.Element(op.tag, {k: v for k, v in op.attrib.items() if k in ops[op.tag]}))
        return out

    # plugins -------------------------------------------------------------------------------

    def plugin(self, el: ET.Element) -> ET.Element | None:
        tag = _ALIASES.get(el.tag, el.tag)
        if tag != el.tag:
            self.warn(el, f"<{el.tag}> read as <{tag}>")
        if tag == "subsurface":
            self.warn(el, f"<subsurface type=\"{el.get('type')}\"> dropped: Mitsuba 3 has no "
                          "subsurface integrators")
            if el.get("id"):
                self.dropped.add(el.get("id", ""))
            return None
        pre = self.pre_bumpmap(el) if tag == "bsdf" and el.get("type") == "bumpmap" else None
        p = _P(self, el)
        p.tag = tag
        handler = getattr(self, f"h_{tag}_{p.src_type}".replace("-", "_"), None)
        if handler is None:
            handler = getattr(self, f"h_{tag}_default")
        out = handler(p, pre) if pre is not None else handler(p)
        if out is None:
            if p.id:
                self.dropped.add(p.id)
            return None
        if p.id and out.tag in _PLUGIN_TAGS:
            out.set("id", p.id)
            self.defined[p.id] = out
        elif p.id:
            self.dropped.add(p.id)
        if "name" in el.attrib:
            rest = {k: v for k, v in out.attrib.items() if k != "name"}
            out.attrib.clear()
            out.set("name", el.get("name", ""))
            out.attrib.update(rest)
        self.extra_attrs(el, {"type", "id", "name"})
        return out

    # integrators

    def h_integrator_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _PATH_INTEGRATORS:
            return p.build()
        if t == "volpath_simple":
            p.type = "volpath"
            p.warn("integrator 'volpath_simple' -> 'volpath' (full volumetric path tracer)")
            return p.build()
        nested = p.unnamed("integrator")
        if t in ("irrcache", "adaptive", "multichannel") and nested:
            p.warn(f"integrator '{t}' has no Mitsuba 3 equivalent: its nested integrator "
                   f"'{nested[0].get('type')}' is used" +
                   (" (the others are dropped)" if len(nested) > 1 else ""))
            for _name, _child, src in [i for i in p.items if i[0] is not None]:
                p.warn(f"integrator '{t}': <{src.tag} name=\"{_name}\"> dropped with it", src)
            return nested[0]
        p.type = "volpath" if (self.has_media and t in _VOLUMETRIC) else "path"
        depth = p.find("maxDepth")
        kept = f"max_depth {depth[1].get('value')} kept" if depth else "default max_depth"
        p.warn(f"integrator '{t}' has no Mitsuba 3 equivalent: '{p.type}' used ({kept})")
        for item in list(p.items):
            if item[0] is None and item[1].tag == "integrator":
                p.items.remove(item)
                p.warn(f"nested integrator '{item[1].get('type')}' dropped", item[2])
        return p.build()

    # sensors, films, samplers, filters

    def h_sensor_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t in _ALLOWED["sensor"]:
            if t == "thinlens" and not p.has("apertureRadius"):
                p.type = "perspective"
                p.warn("thinlens without apertureRadius -> 'perspective' (a pinhole)")
            return p.build()
        if t == "telecentric":
            p.type = "orthographic"
            p.warn("sensor 'telecentric' -> 'orthographic' (its aperture and focus are dropped)")
            return p.build()
        if t == "perspective_rdist":
            p.type = "perspective"
            p.warn("sensor 'perspective_rdist' -> 'perspective' (lens distortion dropped)")
            return p.build()
        p.warn(f"sensor '{t}' dropped: Mitsuba 3 has no such sensor (its film and sampler go "
               "with it)")
        return None

    def h_film_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t != "hdrfilm":
            p.type = "hdrfilm"
            p.warn(f"film '{t}' -> 'hdrfilm' (tone mapping and LDR output are not translated)")
        fmt = p.find("fileFormat")
        if fmt and fmt[1].get("value", "").lower() not in ("openexr", "exr", "rgbe", "pfm"):
            p.items.remove(fmt)
            p.warn(f"film: fileFormat '{fmt[1].get('value')}' dropped (hdrfilm writes OpenEXR)",
                   fmt[2])
        pix = p.find("pixelFormat")
        if pix:
            v = pix[1].get("value", "")
            mapping = {"luminanceAlpha": "luminance_alpha", "spectrum": "rgb",
                       "spectrumAlpha": "rgba", "xyzAlpha": "xyza"}
            if v in mapping:
                if v.startswith("spectrum"):
                    p.warn(f"film: pixelFormat '{v}' -> '{mapping[v]}'", pix[2])
                pix[1].set("value", mapping[v])
        return p.build()

    def h_sampler_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["sampler"]:
            return p.build()
        p.type = "ldsampler" if t in ("halton", "hammersley", "sobol") else "independent"
        p.warn(f"sampler '{t}' -> '{p.type}'")
        return p.build()

    def h_rfilter_default(self, p: _P) -> ET.Element | None:
        if p.src_type in _ALLOWED["rfilter"]:
            return p.build()
        p.warn(f"rfilter '{p.src_type}' dropped: Mitsuba 3's default (gaussian) is used")
        return None

    # BSDFs

    def h_bsdf_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["bsdf"]:
            return p.build()
        p.type = "diffuse"
        refl = _first(p.pop("reflectance"), p.pop("diffuseReflectance"))
        if refl is not None:
            p.put("reflectance", refl)
        p.warn(f"bsdf '{t}' has no Mitsuba 3 equivalent: 'diffuse' used"
               + (" with its reflectance" if refl is not None else " (grey 0.5)"))
        return p.build()

    def h_bsdf_diffuse(self, p: _P) -> ET.Element:
        if p.has("reflectance") and p.has("diffuseReflectance"):
            p.warn("diffuse: both reflectance and diffuseReflectance given; reflectance used",
                   p.line_of("diffuseReflectance"))
            p.pop("diffuseReflectance")
        return p.build()

    def h_bsdf_roughdiffuse(self, p: _P) -> ET.Element:
        p.type = "diffuse"
        alpha = p.find("alpha")
        shown = f" alpha {alpha[1].get('value')}" if alpha and alpha[1].get("value") else ""
        p.warn(f"bsdf 'roughdiffuse' -> 'diffuse': Oren-Nayar roughness{shown} dropped "
               "(Mitsuba 3 has no rough diffuse model)")
        p.pop("alpha")
        if p.has("useFastApprox"):
            p.warn("roughdiffuse: useFastApprox dropped with the roughness",
                   p.line_of("useFastApprox"))
            p.pop("useFastApprox")
        return self.h_bsdf_diffuse(p)

    def roughness(self, p: _P, rough_type: str) -> None:
        """Switch to the rough variant when a roughness is given; map the distribution."""
        present = [n for n in ("alpha", "alphaU", "alphaV", "distribution") if p.has(n)]
        if present and p.type != rough_type:
            p.warn(f"bsdf '{p.src_type}' with {', '.join(present)} -> '{rough_type}' (note: "
                   f"Mitsuba 0.6 ignored these on a smooth '{p.src_type}')")
            p.type = rough_type
        dist = p.find("distribution")
        if dist:
            v = dist[1].get("value", "").lower()
            if v not in ("beckmann", "ggx"):
                p.warn(f"{p.label()}: distribution '{v}' -> 'beckmann' (Mitsuba 3 has only "
                       "beckmann and ggx; alpha is kept as the Beckmann roughness)", dist[2])
                dist[1].set("value", "beckmann")
            else:
                dist[1].set("value", v)
        if p.type == "roughplastic" and (p.has("alphaU") or p.has("alphaV")):
            au, av = p.number("alphaU", 0.1), p.number("alphaV", 0.1)
            p.pop("alpha")
            a = math.sqrt((au or 0.1) * (av or 0.1))
            p.put("alpha", _el("float", value=_num(a)))
            p.warn(f"{p.label()}: anisotropic alphaU/alphaV -> isotropic alpha {_num(a)}")

    def h_bsdf_dielectric(self, p: _P) -> ET.Element:
        self.roughness(p, "roughdielectric")
        return p.build()

    h_bsdf_roughdielectric = h_bsdf_dielectric

    def h_bsdf_plastic(self, p: _P) -> ET.Element:
        self.roughness(p, "roughplastic")
        return p.build()

    h_bsdf_roughplastic = h_bsdf_plastic

    def h_bsdf_conductor(self, p: _P) -> ET.Element:
        self.roughness(p, "roughconductor")
        mat = p.find("material")
        has_nk = p.has("eta") or p.has("k")
        if mat:
            v = mat[1].get("value", "")
            if v not in _MATERIALS:
                near = v[:-6] if v.endswith("_palik") and v[:-6] in _MATERIALS else "Cu"
                p.warn(f"{p.label()}: material '{v}' unknown to Mitsuba 3: '{near}' used",
                       mat[2])
                mat[1].set("value", near)
        elif not has_nk:
            p.put("material", _el("string", value="Cu"))  # the 0.6 default (Mitsuba 3: none)
        ext = p.pop_item("extEta")
        if ext is not None:
            n = _ior(ext[1], 1.0)
            eta, k = p.find("eta"), p.find("k")
            if n is not None and abs(n - 1.0) < 1e-6:
                p.warn(f"{p.label()}: extEta = 1 dropped (Mitsuba 3 conductors have vacuum "
                       "outside; nothing changes)", ext[2])
            elif n is not None and not mat and all(
                    i is None or _const(i[1]) is not None for i in (eta, k)):
                for item in (eta, k):
                    if item is not None:
                        c = _const(item[1]) or (0.0, 0.0, 0.0)
                        item[1] = _rgb(None, [x / n for x in c])
                p.warn(f"{p.label()}: extEta {_num(n)} folded into eta and k (divided by it)",
                       ext[2])
            else:
                p.warn(f"{p.label()}: extEta dropped (cannot be folded into a named material or "
                       "textured eta/k); vacuum outside used", ext[2])
        return p.build()

    h_bsdf_roughconductor = h_bsdf_conductor

    def lobes(self, p: _P, kind: str, rd: ET.Element, rs: ET.Element, au: ET.Element,
              av: ET.Element | None, detail: str) -> ET.Element:
        """A diffuse + Beckmann specular sum (ward, phong) in Mitsuba 3 terms."""
        cd, cs = _const(rd), _const(rs)
        iso = av is None or (_const(au) is not None and _const(au) == _const(av))

        def alphas(into: ET.Element, allow_aniso: bool) -> None:
            if iso or not allow_aniso:
                a = au
                if not iso:
                    u, v = _const(au), _const(av)
                    a = _el("float", value=_num(math.sqrt(u[0] * v[0]))) if u and v else au
                into.append(_renamed(a, "alpha"))
            else:
                into.append(_renamed(au, "alpha_u"))
                into.append(_renamed(av, "alpha_v"))
            into.append(_el("string", "distribution", value="beckmann"))

        def specular(reflectance: ET.Element) -> ET.Element:
            s = ET.Element("bsdf", {"type": "roughconductor"})
            s.append(_el("string", "material", value="none"))
            s.append(_renamed(reflectance, "specular_reflectance"))
            alphas(s, True)
            return s

        if cd is not None and max(cd) <= 0.0:
            p.warn(f"bsdf '{kind}' ({detail}) -> 'roughconductor' (material none, tinted by "
                   "the specular reflectance, Beckmann): its diffuse reflectance is 0")
            out = specular(rs)
        elif cs is not None and max(cs) <= 0.0:
            p.warn(f"bsdf '{kind}' ({detail}) -> 'diffuse': its specular reflectance is 0")
            out = ET.Element("bsdf", {"type": "diffuse"})
            out.append(_renamed(rd, "reflectance"))
        elif cd is not None and cs is not None:
            md, ms = max(cd), max(cs)
            w = ms / (md + ms)
            out = ET.Element("bsdf", {"type": "blendbsdf"})
            out.append(_el("float", "weight", value=_num(w)))
            diffuse = ET.Element("bsdf", {"type": "diffuse"})
            diffuse.append(_rgb("reflectance", [x / (1 - w) for x in cd]))
            out.append(diffuse)
            out.append(specular(_rgb(None, [x / w for x in cs])))
            p.warn(f"bsdf '{kind}' ({detail}) -> 'blendbsdf' of 'diffuse' and 'roughconductor' "
                   f"(material none, Beckmann) with weight {_num(w)}: the two lobes' albedos "
                   "are kept, the specular lobe shape is approximated")
        else:
            out = ET.Element("bsdf", {"type": "roughplastic"})
            out.append(_renamed(rd, "diffuse_reflectance"))
            out.append(_renamed(rs, "specular_reflectance"))
            alphas(out, False)
            out.append(_el("boolean", "nonlinear", value="false"))
            p.warn(f"bsdf '{kind}' ({detail}) -> 'roughplastic' (Beckmann, nonlinear false): "
                   "textured reflectances; the specular lobe becomes Fresnel-weighted")
        for name, child, src in p.items:
            what = f"<{src.tag} name=\"{name}\">" if name is not None else \
                f"nested <{child.tag} type=\"{child.get('type')}\">"
            p.warn(f"bsdf '{kind}': {what} dropped: no Mitsuba 3 equivalent", src)
        return out

    def h_bsdf_ward(self, p: _P) -> ET.Element:
        variant = p.pop("variant")
        variant_name = variant.get("value", "balanced") if variant is not None else "balanced"
        alpha = p.pop("alpha")
        au = _first(p.pop("alphaU"), alpha, _el("float", value="0.1"))
        av = _first(p.pop("alphaV"), alpha, _el("float", value="0.1"))
        rd = _first(p.pop("diffuseReflectance"), _el("spectrum", value="0.5"))
        rs = _first(p.pop("specularReflectance"), _el("spectrum", value="0.2"))
        detail = f"variant {variant_name}"
        if (_const(au) == _const(av)) and _const(au) is not None:
            return self.lobes(p, "ward", rd, rs, au, None, f"{detail}, alpha {_num(_const(au)[0])}")
        return self.lobes(p, "ward", rd, rs, au, av, detail)

    def h_bsdf_phong(self, p: _P) -> ET.Element:
        n = p.number("exponent", 30.0)
        alpha = math.sqrt(2.0 / (max(n if n is not None else 30.0, 0.0) + 2.0))
        rd = _first(p.pop("diffuseReflectance"), _el("spectrum", value="0.5"))
        rs = _first(p.pop("specularReflectance"), _el("spectrum", value="0.2"))
        a = _el("float", value=_num(alpha))
        return self.lobes(p, "phong", rd, rs, a, None,
                          f"exponent {_num(n or 30.0)} -> alpha sqrt(2/(n+2)) = {_num(alpha)}")

    def unwrap(self, p: _P, nested: ET.Element) -> ET.Element:
        """Replace the plugin ``p`` by its nested BSDF (a reference is copied under p's id)."""
        if nested.tag == "ref":
            if p.id and nested.get("id", "") in self.defined:
                return copy.deepcopy(self.defined[nested.get("id", "")])
            return nested
        return nested

    def h_bsdf_twosided(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        bad = [n for n in nested if self.transmissive(n)]
        if len(nested) == 1 and bad:
            p.warn(f"twosided around the transmissive bsdf '{self.type_of(bad[0])}' removed "
                   "(Mitsuba 3 forbids it); the nested bsdf is used as is")
            return self.unwrap(p, bad[0])
        return p.build()

    def type_of(self, e: ET.Element) -> str:
        if e.tag == "ref":
            target = self.defined.get(e.get("id", ""))
            return target.get("type", "?") if target is not None else "?"
        return e.get("type", "?")

    def transmissive(self, e: ET.Element) -> bool:
        if e.tag == "ref":
            target = self.defined.get(e.get("id", ""))
            return target is not None and self.transmissive(target)
        if e.get("type") in _TRANSMISSIVE:
            return True
        return e.get("type") in ("blendbsdf", "bumpmap", "normalmap") and any(
            self.transmissive(c) for c in e if self.kind(c) == "bsdf")

    def h_bsdf_coating(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        if not nested:
            p.warn(f"{p.src_type} without a nested bsdf: 'diffuse' used underneath")
            nested = [ET.Element("bsdf", {"type": "diffuse"})]
        base = nested[0]
        n_in = _ior(p.find("intIOR")[1] if p.has("intIOR") else None, _IOR["bk7"])
        n_out = _ior(p.find("extIOR")[1] if p.has("extIOR") else None, _IOR["air"])
        if n_in is None or n_out is None:
            p.warn(f"{p.src_type}: intIOR/extIOR not understood; 1.5 used")
            n_in, n_out = 1.5, 1.0
        for n in ("thickness", "sigmaA"):
            if p.has(n):
                p.warn(f"{p.src_type}: '{n}' dropped (Mitsuba 3 has no absorbing coating)",
                       p.line_of(n))
                p.pop(n)
        rough = p.src_type == "roughcoating" or p.has("alpha")
        alpha = p.pop("alpha") if rough else None
        dist = p.pop("distribution")
        spec = p.pop("specularReflectance")
        int_ior, ext_ior = p.pop("intIOR"), p.pop("extIOR")
        if base.tag != "ref" and base.get("type") == "diffuse":
            p.type = "roughplastic" if rough else "plastic"
            p.items = [i for i in p.items if i[1] is not base]
            refl = next((c for c in base if c.get("name") == "reflectance"), None)
            if refl is not None:
                p.put("diffuse_reflectance", refl)
            for name, e in (("int_ior", int_ior), ("ext_ior", ext_ior),
                            ("specular_reflectance", spec), ("alpha", alpha)):
                if e is not None:
                    p.put(name, e)
            if rough:
                p.put("distribution", _el("string", value=self.dist(p, dist)))
            p.warn(f"bsdf '{p.src_type}' over 'diffuse' -> '{p.type}' (nonlinear false): the "
                   "same layered model up to internal-reflection details")
            return p.build()
        f0 = ((n_in - n_out) / (n_in + n_out)) ** 2
        if f0 < 1e-5:
            p.warn(f"bsdf '{p.src_type}' with matching indices of refraction removed: the "
                   "nested bsdf is used as is")
            return self.unwrap(p, base)
        p.type = "blendbsdf"
        p.items = [i for i in p.items if i[1] is not base]
        p.put("weight", _el("float", value=_num(f0)))
        p.add(base)
        mirror = ET.Element("bsdf", {"type": "roughconductor" if rough else "conductor"})
        mirror.append(_el("string", "material", value="none"))
        if spec is not None:
            mirror.append(_renamed(spec, "specular_reflectance"))
        if rough:
            mirror.append(_renamed(_first(alpha, _el("float", value="0.1")), "alpha"))
            mirror.append(_el("string", "distribution", value=self.dist(p, dist)))
        p.add(mirror)
        p.warn(f"bsdf '{p.src_type}' -> 'blendbsdf' of the nested '{self.type_of(base)}' and a "
               f"{'rough ' if rough else ''}mirror with weight {_num(f0)} (Fresnel reflectance "
               "at normal incidence): refraction into the layer is not modelled")
        return p.build()

    h_bsdf_roughcoating = h_bsdf_coating

    def dist(self, p: _P, e: ET.Element | None) -> str:
        v = (e.get("value", "beckmann") if e is not None else "beckmann").lower()
        if v not in ("beckmann", "ggx"):
            p.warn(f"{p.label()}: distribution '{v}' -> 'beckmann'")
            return "beckmann"
        return v

    def h_bsdf_mixturebsdf(self, p: _P) -> ET.Element:
        nested = p.unnamed("bsdf")
        w = _floats(p.pop("weights").get("value", "") if p.has("weights") else "") or []
        p.pop("ensureEnergyConservation")
        if not nested:
            p.type = "diffuse"
            p.items = []
            p.warn("mixturebsdf without nested bsdfs: grey 'diffuse' used")
            return p.build()
        if len(w) != len(nested):
            p.warn("mixturebsdf: weights do not match the nested bsdfs; equal weights used")
            w = [1.0] * len(nested)
        total = sum(w)
        if abs(total - 1.0) > 1e-6:
            p.warn(f"mixturebsdf: weights sum to {_num(total)}; Mitsuba 3's blendbsdf mixes "
                   "normalised weights")
        acc, acc_w = nested[0], w[0]
        for b, wb in zip(nested[1:], w[1:], strict=True):
            blend = ET.Element("bsdf", {"type": "blendbsdf"})
            blend.append(_el("float", "weight", value=_num(wb / (acc_w + wb))))
            blend.append(acc)
            blend.append(b)
            acc, acc_w = blend, acc_w + wb
        for name, _child, src in p.items:
            if name is not None:
                p.warn(f"mixturebsdf: <{src.tag} name=\"{name}\"> dropped", src)
        p.warn("bsdf 'mixturebsdf' -> nested 'blendbsdf'")
        return self.unwrap(p, acc)

    def h_bsdf_difftrans(self, p: _P) -> ET.Element:
        p.type = "diffuse"
        t = p.pop("transmittance")
        p.items = []
        if t is not None:
            p.put("reflectance", t)
        p.warn("bsdf 'difftrans' -> 'diffuse' (Mitsuba 3 has no diffuse transmitter: the "
               "transmittance becomes a reflectance)")
        return p.build()

    def pre_bumpmap(self, el: ET.Element) -> float | None:
        """A 0.6 bump map's nested ``scale`` texture becomes Mitsuba 3's bumpmap ``scale``."""
        for child in el:
            if child.tag == "texture" and child.get("type") == "scale":
                s = next((c for c in child if c.get("name") == "scale"), None)
                inner = [c for c in child if c.tag == "texture"]
                v = _floats(s.get("value", "")) if s is not None else [1.0]
                if inner and v and len(v) == 1:
                    el.remove(child)
                    el.insert(0, inner[0])
                    return v[0]
        return None

    def h_bsdf_bumpmap(self, p: _P, scale: float | None = None) -> ET.Element:
        if scale is not None:
            p.put("scale", _el("float", value=_num(scale)))
        return p.build()

    # textures

    def h_texture_default(self, p: _P) -> ET.Element:
        t = p.src_type
        if t in _ALLOWED["texture"]:
            self.uv(p)
            return p.build()
        if t == "vertexcolors":
            p.type = "mesh_attribute"
            p.put("name", _el("string", value="vertex_color"))
            p.warn("texture 'vertexcolors' -> 'mesh_attribute' vertex_color")
            return p.build()
        if t == "gridtexture":
            c0 = p.pop("color0")
            p.warn("texture 'gridtexture' has no Mitsuba 3 equivalent: its background colour "
                   "color0 is used")
            return self.constant(p, _const(c0) or (0.2, 0.2, 0.2))
        p.warn(f"texture '{t}' has no Mitsuba 3 equivalent: uniform grey 0.5 used")
        return self.constant(p, (0.5, 0.5, 0.5))

    def constant(self, p: _P, c: tuple[float, float, float]) -> ET.Element:
        """A constant in place of the texture ``p``: an rgb property, or a texture with p's id."""
        if not p.id:
            return _rgb(None, c)
        out = ET.Element("texture", {"type": "srgb"})
        out.append(_rgb("color", c))
        return out

    def uv(self, p: _P) -> None:
        offs = [p.number(n, 0.0) or 0.0 for n in ("uoffset", "voffset")]
        scales = [p.number(n, 1.0) for n in ("uscale", "vscale")]
        scales = [1.0 if s is None else s for s in scales]
        if offs != [0.0, 0.0] or scales != [1.0, 1.0]:
            t = ET.Element("transform")
            t.append(ET.Element("scale", {"x": _num(scales[0]), "y": _num(scales[1])}))
            t.append(ET.Element("translate", {"x": _num(offs[0]), "y": _num(offs[1])}))
            p.put("to_uv", t)

    def h_texture_bitmap(self, p: _P) -> ET.Element:
        fn = p.find("filename")
        name = fn[1].get("value", "") if fn else ""
        if not fn or not self.resolve(name).exists():
            what = f"'{name}' not found" if fn else "no filename"
            if self.missing_textures == "error":
                raise InputError(f"{self.where(p.el)}: texture 'bitmap': file {what} (import "
                                 "with --allow-missing-textures to use a uniform grey)")
            grey = 1.0 if p.el.get("name") == "opacity" else 0.5
            p.warn(f"texture 'bitmap': {what}: replaced by a uniform {grey}")
            return self.constant(p, (grey, grey, grey))
        gamma = p.pop_item("gamma")
        if gamma is not None:
            g = _const(gamma[1])
            ext = Path(name).suffix.lower()
            hdr = ext in (".exr", ".hdr", ".pfm", ".rgbe")
            if g is None:
                p.warn("bitmap: gamma is not a number: dropped", gamma[2])
            elif g[0] == 1.0:
                p.put("raw", _el("boolean", value="true"))
            elif hdr:
                p.warn(f"bitmap: gamma {_num(g[0])} on a linear {ext} image dropped (Mitsuba 3 "
                       "always reads it as linear)", gamma[2])
            elif g[0] == -1.0:
                pass  # sRGB: what Mitsuba 3 does for 8-bit images
            elif abs(g[0] - 1.0) < abs(g[0] - 2.2):
                p.put("raw", _el("boolean", value="true"))
                p.warn(f"bitmap: gamma {_num(g[0])} -> linear (raw true), the nearest Mitsuba 3 "
                       "offers", gamma[2])
            else:
                p.warn(f"bitmap: gamma {_num(g[0])} -> the sRGB curve (raw false), the nearest "
                       "Mitsuba 3 offers", gamma[2])
        ft = p.find("filterType")
        if ft:
            v = ft[1].get("value", "").lower()
            if v != "nearest":
                p.warn(f"bitmap: filterType '{v}' -> 'bilinear' (Mitsuba 3 has no mipmapping)",
                       ft[2])
                ft[1].set("value", "bilinear")
        modes = [p.pop_item(n) for n in ("wrapMode", "wrapModeU", "wrapModeV")]
        modes = [m for m in modes if m is not None]
        if modes:
            values = [m[1].get("value", "repeat").lower() for m in modes]
            v = values[0]
            if len(set(values)) > 1:
                p.warn(f"bitmap: wrap modes {values} differ per axis; '{v}' used for both",
                       modes[0][2])
            if v not in ("repeat", "mirror", "clamp"):
                p.warn(f"bitmap: wrapMode '{v}' -> 'clamp'", modes[0][2])
                v = "clamp"
            p.put("wrap_mode", _el("string", value=v))
        self.uv(p)
        return p.build()

    def h_texture_checkerboard(self, p: _P) -> ET.Element:
        self.uv(p)
        return p.build()

    def h_texture_scale(self, p: _P) -> ET.Element:
        s = p.pop("scale")
        nested = [i for i in p.items if i[1].tag in ("texture", "rgb", "spectrum", "ref")]
        sc = _const(s) if s is not None else (1.0, 1.0, 1.0)
        inner = nested[0][1] if nested else None
        ci = _const(inner)
        if inner is not None and ci is not None and sc is not None:
            p.warn("texture 'scale' folded into its constant")
            return self.constant(p, tuple(a * b for a, b in zip(ci, sc, strict=True)))
        if inner is None:
            p.warn("texture 'scale' without a nested texture: uniform grey 0.5 used")
            return self.constant(p, (0.5, 0.5, 0.5))
        p.warn(f"texture 'scale' has no Mitsuba 3 equivalent: its nested texture is used "
               f"unscaled (scale {s.get('value') if s is not None else '?'} dropped)")
        inner.attrib.pop("name", None)
        return self.unwrap(p, inner)

    # shapes

    def h_shape_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t not in _ALLOWED["shape"]:
            p.warn(f"shape '{t}' dropped: Mitsuba 3 has no such shape")
            return None
        msa = p.pop_item("maxSmoothAngle")
        if msa is not None:
            angle = _const(msa[1])
            fn = p.find("filename")
            idx = _const(p.find("shapeIndex")[1]) if p.has("shapeIndex") else (0.0,)
            has_n = None
            if fn:
                has_n = _mesh_has_normals(self.resolve(fn[1].get("value", "")), t,
                                          int(idx[0]) if idx else 0)
            a = angle[0] if angle else 0.0
            if has_n:
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped (Mitsuba 3 cannot "
                       "re-smooth at a crease angle); the file's own vertex normals are used",
                       msa[2])
            elif p.has("faceNormals"):
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped; faceNormals decides",
                       msa[2])
            elif a <= 45.0:
                p.put("face_normals", _el("boolean", value="true"))
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} -> face_normals (the file has "
                       "no normals; Mitsuba 3 cannot smooth at a crease angle)", msa[2])
            else:
                p.warn(f"shape '{t}': maxSmoothAngle {_num(a)} dropped: Mitsuba 3 smooths "
                       "across all edges", msa[2])
        return p.build()

    # emitters

    def h_emitter_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t in _ALLOWED["emitter"] and t != "sunsky":
            return p.build()
        p.warn(f"emitter '{t}' dropped: Mitsuba 3 has no such emitter")
        return None

    def h_emitter_sunsky(self, p: _P) -> ET.Element:
        t = p.src_type
        p.type = "sunsky"
        scale = p.number("scale", None)
        if t == "sunsky":
            sun_scale, sky_scale = p.number("sunScale", scale), p.number("skyScale", scale)
        else:
            sun_scale, sky_scale = (scale, 0.0) if t == "sun" else (0.0, scale)
        if sun_scale is not None:
            p.put("sun_scale", _el("float", value=_num(sun_scale)))
        if sky_scale is not None:
            p.put("sky_scale", _el("float", value=_num(sky_scale)))
        notes = []
        turb = p.find("turbidity")
        if turb:
            c = _const(turb[1])
            if c is not None and not 1.0 <= c[0] <= 10.0:
                v = min(max(c[0], 1.0), 10.0)
                p.warn(f"{t}: turbidity {_num(c[0])} clamped to {_num(v)} (Mitsuba 3 range)",
                       turb[2])
                turb[1] = _el("float", value=_num(v))
        if not p.has("albedo") and t != "sun":
            p.put("albedo", _el("float", value="0.15"))  # 0.6 default (Mitsuba 3: 0.3)
        if t != "sky":
            rs = p.number("sunRadiusScale", None)
            if rs is not None:
                aperture = _SUN_APERTURE_06 * rs
                if rs <= 0.0:
                    aperture = 0.01
                    p.warn(f"{t}: sunRadiusScale 0 (a directional sun) -> sun_aperture 0.01 "
                           "degrees (Mitsuba 3 needs a disc)")
                p.put("sun_aperture", _el("float", value=_num(aperture)))
                notes.append(f"sunRadiusScale {_num(rs)} -> sun_aperture {_num(aperture)} deg")
        for n in ("stretch", "resolution", "extend"):
            item = p.pop_item(n)
            if item is not None:
                p.warn(f"{t}: '{n}' ({item[1].get('value')}) dropped: Mitsuba 3's sunsky is "
                       "analytic and has no such option", item[2])
        # compose the frame change with the 0.6 toWorld
        tw = p.pop_item("toWorld")
        frame = ET.Element("transform")
        frame.append(ET.Element("matrix", {"value": _SKY_FRAME}))
        if tw is not None:
            for op in tw[1]:
                frame.append(op)
        p.put("to_world", frame)
        what = {"sun": "the sun alone (sky_scale 0)", "sky": "the sky alone (sun_scale 0)",
                "sunsky": "sun and sky"}[t]
        p.warn(f"emitter '{t}' -> Mitsuba 3 'sunsky' with {what}: Hosek-Wilkie sun and sky "
               "(0.6: Hosek-Wilkie sky, Preetham sun), so brightness and colour differ"
               + (f"; {'; '.join(notes)}" if notes else ""))
        return p.build()

    h_emitter_sun = h_emitter_sunsky
    h_emitter_sky = h_emitter_sunsky

    # media

    def h_medium_default(self, p: _P) -> ET.Element | None:
        t = p.src_type
        if t not in _ALLOWED["medium"]:
            p.warn(f"medium '{t}' dropped: Mitsuba 3 has no such medium")
            return None
        mat = p.pop_item("material")
        if mat is not None:
            p.warn(f"medium: material preset '{mat[1].get('value')}' dropped (Mitsuba 3 has no "
                   "presets)", mat[2])
        if p.has("density"):
            item = p.find("density")
            item[0] = "sigma_t"
        a, s = p.find("sigmaA"), p.find("sigmaS")
        if a or s:
            ca = _const(a[1]) if a else (0.0, 0.0, 0.0)
            cs = _const(s[1]) if s else (0.0, 0.0, 0.0)
            p.pop("sigmaA")
            p.pop("sigmaS")
            if ca is not None and cs is not None:
                st = [x + y for x, y in zip(ca, cs, strict=True)]
                al = [y / x if x > 0 else 0.0 for x, y in zip(st, cs, strict=True)]
                p.put("sigma_t", _rgb(None, st))
                p.put("albedo", _rgb(None, al))
            else:
                p.warn("medium: textured sigmaA/sigmaS cannot become sigma_t/albedo: dropped")
        if p.has("sigmaT"):
            p.find("sigmaT")[0] = "sigma_t"
        return p.build()

    def h_phase_default(self, p: _P) -> ET.Element:
        if p.src_type not in _ALLOWED["phase"]:
            p.type = "isotropic"
            p.warn(f"phase '{p.src_type}' -> 'isotropic'")
        return p.build()

    def h_volume_default(self, p: _P) -> ET.Element | None:
        if p.src_type not in _ALLOWED["volume"]:
            p.warn(f"volume '{p.src_type}' dropped: Mitsuba 3 has no such volume")
            return None
        return p.build()


def _first(*items: ET.Element | None) -> ET.Element | None:
    """The first item that is not None (elements without children are falsy: no ``or``)."""
    return next((i for i in items if i is not None), None)


def _renamed(e: ET.Element, name: str) -> ET.Element:
    """A copy of ``e`` called ``name`` (the name written first, as Mitsuba files do)."""
    out = ET.Element(e.tag, {"name": name} | {k: v for k, v in e.attrib.items() if k != "name"})
    out.extend(copy.deepcopy(list(e)))
    return out
