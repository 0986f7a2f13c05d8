"""Scene import: Mitsuba 3 XML, legacy Mitsuba 0.6 XML, or USD -> a self-contained scene folder.

``import_scene(FILE, DIR)`` writes ``DIR/scene.xml`` (Mitsuba 3, loads with ``mitsuba.load_file``
as written), ``DIR/scene.usda``, the assets the scene uses (copied, relative paths kept where they
were relative), and ``DIR/import.json`` with the source, its format and every warning: what could
not be translated exactly and what was used instead. Nothing is dropped silently.
"""

from __future__ import annotations

import os
import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import InputError
from pipeline.scenes.checks import check_scene
from pipeline.scenes.mitsuba_xml import read_xml, write_xml
from pipeline.scenes.model import SceneDesc
from pipeline.scenes.usd import read_usd, write_usd
from pipeline.storage import atomic_write_json

USD_EXTS = (".usd", ".usda", ".usdc", ".usdz")


@dataclass(frozen=True)
class ImportedScene:
    scene: SceneDesc
    xml: Path
    usd: Path
    format: str
    warnings: list[str]


def scene_format(path: Path) -> str:
    """'usd', 'mitsuba3' or 'mitsuba0.6' (from the file, not only its name)."""
    if path.suffix.lower() in USD_EXTS:
        return "usd"
    if path.suffix.lower() != ".xml":
        raise InputError(f"{path}: unknown scene format (expected .xml or {', '.join(USD_EXTS)})")
    try:
        for _, el in ET.iterparse(path, events=("start",)):
            version = el.attrib.get("version", "")
            if el.tag != "scene":
                raise InputError(f"{path}: root element <{el.tag}> is not <scene>")
            return "mitsuba3" if version.startswith("3.") else "mitsuba0.6"
    except ET.ParseError as e:
        raise InputError(f"{path}:{e.position[0]}: XML syntax error: {e.msg}") from None
    except FileNotFoundError:
        raise InputError(f"{path}: no such scene file") from None
    raise InputError(f"{path}: empty XML file")


def link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link ``src`` to ``dst`` (same file system) or copy it."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists():
        return
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def gather_assets(scene: SceneDesc, out_dir: Path) -> SceneDesc:
    """Copy every file the scene references under ``out_dir``; return the tree rebased there.

    Relative names inside the source folder keep their paths; others go to ``assets/``.
    """
    out_dir = Path(out_dir)
    scene = scene.copy()
    taken: dict[str, Path] = {}
    for plugin, key in scene.filenames():
        name = str(plugin.props[key])
        src = (scene.base_dir / name).resolve()
        if not src.is_file():
            raise InputError(f"{src}: file not found ({plugin.tag} {plugin.id or plugin.type!r})")
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts:
            rel = Path("assets") / src.name
            k = 1
            while str(rel) in taken and taken[str(rel)] != src:
                rel = Path("assets") / f"{src.stem}_{k}{src.suffix}"
                k += 1
        taken[str(rel)] = src
        if (out_dir / rel).resolve() != src:
            link_or_copy(src, out_dir / rel)
        plugin.props[key] = rel.as_posix()
    return SceneDesc(scene.root, out_dir.resolve())


def load_scene_desc(path: str | Path, work_dir: str | Path,
                    allow_missing_textures: bool = False) -> tuple[SceneDesc, str, list[str]]:
    """Read any supported scene file into a tree (legacy XML is translated; USD meshes land in
    ``work_dir``). Returns (scene, format, warnings). A legacy scene's missing texture is an
    error unless ``allow_missing_textures`` (then: uniform grey, with a warning)."""
    path = Path(path)
    fmt = scene_format(path)
    if fmt == "usd":
        scene, warnings = read_usd(path, Path(work_dir))
    elif fmt == "mitsuba3":
        scene, warnings = read_xml(path), []
    else:
        from pipeline.scenes.legacy import translate_legacy

        tr = translate_legacy(path, "grey" if allow_missing_textures else "error")
        staged = Path(work_dir) / f".legacy-{path.stem}.xml"
        staged.parent.mkdir(parents=True, exist_ok=True)
        staged.write_text(tr.xml, encoding="utf-8")
        try:
            scene = read_xml(staged)
        finally:
            staged.unlink(missing_ok=True)
        scene = SceneDesc(scene.root, path.parent.resolve())
        warnings = list(tr.warnings)
    return scene, fmt, warnings


def import_scene(path: str | Path, out_dir: str | Path,
                 allow_missing_textures: bool = False) -> ImportedScene:
    """Import ``path`` into ``out_dir`` (see the module docstring)."""
    path, out_dir = Path(path), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scene, fmt, warnings = load_scene_desc(path, out_dir, allow_missing_textures)
    check_scene(scene, str(path))
    scene = gather_assets(scene, out_dir)
    xml, usd = out_dir / "scene.xml", out_dir / "scene.usda"
    write_xml(scene, xml)
    write_usd(scene, usd)
    atomic_write_json(out_dir / "import.json", {
        "source": str(path.resolve()), "format": fmt, "warnings": warnings})
    return ImportedScene(scene, xml, usd, fmt, warnings)
