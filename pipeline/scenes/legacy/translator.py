"""The legacy translator's core: bookkeeping, the walk over the scene, dispatch to the handlers.

``_Translator`` is assembled from one mixin per concern (parsing, properties, sensors, BSDFs,
textures, shapes, emitters, media); ``plugin`` calls the handler ``h_<tag>_<type>`` of each
plugin, or ``h_<tag>_default``.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError
from pipeline.scenes.legacy.bsdfs import BsdfHandlers
from pipeline.scenes.legacy.emitters import EmitterHandlers
from pipeline.scenes.legacy.media import MediumHandlers
from pipeline.scenes.legacy.params import PropertyMixin
from pipeline.scenes.legacy.parsing import _LEGACY_VERSION, ParsingMixin, _parse
from pipeline.scenes.legacy.plugin import _P
from pipeline.scenes.legacy.sensors import SensorHandlers
from pipeline.scenes.legacy.shapes import ShapeHandlers
from pipeline.scenes.legacy.tables import _ALIASES, _PLUGIN_TAGS, _PROPERTY_TAGS
from pipeline.scenes.legacy.textures import TextureHandlers


@dataclass(frozen=True)
class LegacyTranslation:
    """The result of translating one legacy scene."""

    xml: str  # Mitsuba 3 XML text; file references relative to the source scene's folder
    warnings: list[str]  # one line each: "<file>:<line>: what changed and what was used instead"
    assets: list[Path]  # absolute paths of the files the scene references, deduplicated, sorted


def translate_legacy(path: Path, missing_textures: str = "error") -> LegacyTranslation:
    """Translate the Mitsuba 0.6 scene ``path`` into Mitsuba 3 XML (see ``pipeline.scenes.legacy``).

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


class _Translator(ParsingMixin, PropertyMixin, SensorHandlers, BsdfHandlers, TextureHandlers,
                  ShapeHandlers, EmitterHandlers, MediumHandlers):
    """The state of one translation: warnings, assets, line numbers, translated objects by id."""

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

    def extra_attrs(self, el: ET.Element, allowed: set[str]) -> None:
        for k, v in el.attrib.items():
            if k not in allowed:
                self.warn(el, f"attribute {k}=\"{v}\" of <{el.tag}> dropped")

    def unwrap(self, p: _P, nested: ET.Element) -> ET.Element:
        """Replace the plugin ``p`` by its nested BSDF (a reference is copied under p's id)."""
        if nested.tag == "ref":
            if p.id and nested.get("id", "") in self.defined:
                return copy.deepcopy(self.defined[nested.get("id", "")])
            return nested
        return nested

    # entry point and elements -----------------------------------------------------------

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
