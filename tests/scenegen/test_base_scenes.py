"""The base-scene registry: names, tags, coverage of the requirement groups, and every scene
builds deterministically, loads in Mitsuba and renders a non-black image from its camera."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.scenegen.base import BASE_SCENES, TAGS, build_base_scene
from pipeline.scenes.mitsuba_xml import to_xml_string, write_xml

KEBAB = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")
# The requirement groups of the dataset and the tags that satisfy each.
GROUPS = {
    "indirect lighting": {"indirect"},
    "occlusion": {"occlusion"},
    "small emitters": {"small-emitter"},
    "outdoor": {"outdoor"},
    "glossy": {"glossy"},
    "textured": {"textured"},
    "specular": {"specular"},
    "easy": {"easy"},
}
MAX_TRIANGLES = 20_000


def test_registry_names_descriptions_tags():
    assert len(BASE_SCENES) >= 20
    assert len({s.name for s in BASE_SCENES.values()}) == len(BASE_SCENES)
    for key, scene in BASE_SCENES.items():
        assert key == scene.name
        assert KEBAB.match(scene.name), scene.name
        d = scene.description
        assert d.strip() and d == d.strip() and "\n" not in d, scene.name
        assert scene.tags and set(scene.tags) <= set(TAGS), (scene.name, scene.tags)
        assert len(set(scene.tags)) == len(scene.tags), scene.name


def test_every_requirement_group_is_covered():
    for group, tags in GROUPS.items():
        hits = [s.name for s in BASE_SCENES.values() if tags & set(s.tags)]
        assert hits, f"no base scene covers {group}"


def test_unknown_name_lists_the_known_ones(tmp_path):
    with pytest.raises(InputError) as e:
        build_base_scene("no-such-scene", tmp_path / "x")
    msg = str(e.value)
    assert "no-such-scene" in msg
    assert all(name in msg for name in BASE_SCENES)


def test_film_size_comes_from_the_arguments(tmp_path):
    scene = build_base_scene("box-room", tmp_path / "cb", width=48, height=24)
    film = scene.sensor().props["film"]
    assert (film.props["width"], film.props["height"]) == (48, 24)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "scene.xml"}


def test_building_is_deterministic(tmp_path):
    for name in BASE_SCENES:
        texts, assets = [], []
        for k in range(2):
            folder = tmp_path / f"{name}-{k}"
            scene = build_base_scene(name, folder, 32, 32)
            write_xml(scene, folder / "scene.xml")
            texts.append((folder / "scene.xml").read_text().replace(str(folder), "<dir>"))
            assets.append(_files(folder))
        assert texts[0] == texts[1], name
        assert assets[0] == assets[1], name
        assert to_xml_string(scene) == (folder / "scene.xml").read_text()


def _ply_faces(path: Path) -> int:
    head = path.read_bytes()[:1024].split(b"end_header")[0].decode("ascii")
    return int(re.search(r"element face (\d+)", head).group(1))


@pytest.mark.parametrize("name", list(BASE_SCENES))
def test_scene_builds_loads_and_renders(mi, tmp_path, name):
    folder = tmp_path / name
    desc = build_base_scene(name, folder, 32, 32)
    assert desc.emitters(), f"{name}: no emitter"
    film = desc.sensor().props["film"]
    assert (film.props["width"], film.props["height"]) == (32, 32)
    for asset in desc.assets():
        assert asset.is_file() and folder.resolve() in asset.parents, asset
    triangles = sum(_ply_faces(p) for p in desc.assets() if p.suffix == ".ply")
    assert triangles < MAX_TRIANGLES, (name, triangles)

    write_xml(desc, folder / "scene.xml")
    scene = mi.load_file(str(folder / "scene.xml"))
    assert tuple(scene.sensors()[0].film().size()) == (32, 32)
    assert scene.emitters()
    integrator = mi.load_dict({"type": "path", "max_depth": 6})
    img = np.asarray(mi.render(scene, spp=16, integrator=integrator, seed=0))[..., :3]
    assert img.shape == (32, 32, 3)
    assert np.all(np.isfinite(img)), name
    assert img.min() >= 0, name
    assert img.mean() > 1e-4, (name, float(img.mean()))
    lit = float((img.max(axis=-1) > 0).mean())
    assert lit >= 0.05, (name, lit)
