"""Randomizers: deterministic, recorded, and only touching what a scene has."""

from __future__ import annotations

import numpy as np

from pipeline.manifest.schema import Randomizers, TextureRandomizer
from pipeline.scenegen.colour import blackbody_rgb
from pipeline.scenegen.randomize import SceneFrame, randomize
from pipeline.scenes.mitsuba_xml import read_xml, to_xml_string
from pipeline.scenes.model import Plugin
from tests.scenes.factory import small_room

FRAME = SceneFrame(diagonal=7.0, focus=2.6, up=(0.0, 1.0, 0.0))


def test_same_generator_same_variant(tmp_path):
    base = read_xml(small_room(tmp_path / "room"))
    a, ra = randomize(base, Randomizers(), FRAME, np.random.default_rng(5), tmp_path / "a")
    b, rb = randomize(base, Randomizers(), FRAME, np.random.default_rng(5), tmp_path / "b")
    c, _ = randomize(base, Randomizers(), FRAME, np.random.default_rng(6), tmp_path / "c")
    assert to_xml_string(a) == to_xml_string(b) and ra.entries == rb.entries
    assert to_xml_string(a) != to_xml_string(c)
    assert sorted(p.name for p in (tmp_path / "a" / "textures").iterdir()) == sorted(
        p.name for p in (tmp_path / "b" / "textures").iterdir())
    # The base is untouched.
    assert to_xml_string(base) == to_xml_string(read_xml(tmp_path / "room" / "scene.xml"))


def test_records_every_draw_and_changes_what_it_says(tmp_path):
    base = read_xml(small_room(tmp_path / "room"))
    v, rec = randomize(base, Randomizers(), FRAME, np.random.default_rng(1), tmp_path / "v")
    what = [e["what"] for e in rec.entries]
    assert "camera.origin" in what and "camera.target" in what
    assert any(w.endswith("power_scale") for w in what)
    assert any(w.startswith("material.") for w in what)
    assert any(w.startswith("texture.floor") for w in what)
    lamp = next(s for s in v.shapes() if s.id == "lamp")
    power = next(e["value"] for e in rec.entries if e["what"] == "light[0].lamp.power_scale")
    temp = next(e["value"] for e in rec.entries if e["what"] == "light[0].lamp.temperature_k")
    expected = 8.0 * power * np.array(blackbody_rgb(temp))
    assert np.allclose(v.shape_emitter(lamp).props["radiance"].value, expected)


def test_untextured_scene_gets_no_texture_unless_asked(tmp_path):
    base = read_xml(small_room(tmp_path / "room", with_texture=False))
    v, rec = randomize(base, Randomizers(), FRAME, np.random.default_rng(2), tmp_path / "v")
    assert not any(e["what"].startswith("texture.") for e in rec.entries)
    assert not (tmp_path / "v" / "textures").exists()
    cfg = Randomizers(textures=TextureRandomizer(add_probability=1.0))
    v, rec = randomize(base, cfg, FRAME, np.random.default_rng(2), tmp_path / "w")
    textured = [b for b in v.plugins("bsdf", "diffuse")
                if isinstance(b.props.get("reflectance"), Plugin)]
    assert textured and any(e["what"].startswith("texture.") for e in rec.entries)


def test_lights_are_never_removed_or_zeroed_and_lamp_material_kept(tmp_path):
    base = read_xml(small_room(tmp_path / "room"))
    for seed in range(20):
        v, _ = randomize(base, Randomizers(), FRAME, np.random.default_rng(seed), tmp_path / "v")
        emitters = v.emitters()
        assert len(emitters) == len(base.emitters())
        for e, _ in emitters:
            assert min(e.props["radiance"].value) > 0
        # Materials of emitting shapes are not swapped: 'walls' is shared with the lamp.
        assert v.by_id()["walls"].type == "diffuse"


def test_only_requested_randomizers_run(tmp_path):
    base = read_xml(small_room(tmp_path / "room"))
    cfg = Randomizers(camera=None, lights=None, materials=None, textures=None)
    v, rec = randomize(base, cfg, FRAME, np.random.default_rng(0), tmp_path / "v")
    assert rec.entries == [] and to_xml_string(v) == to_xml_string(base)
    cfg = Randomizers(lights=None, materials=None, textures=None)
    v, rec = randomize(base, cfg, FRAME, np.random.default_rng(0), tmp_path / "v")
    assert {e["what"].split(".")[0] for e in rec.entries} == {"camera"}
    def lamp(scene):
        return scene.shape_emitter(next(s for s in scene.shapes() if s.id == "lamp"))

    assert np.array_equal(lamp(v).props["radiance"].value, lamp(base).props["radiance"].value)


def test_blackbody_is_unit_luminance_and_warm_to_cool():
    for t in (2000, 4000, 6500, 10000):
        rgb = np.array(blackbody_rgb(t))
        assert abs(rgb @ [0.2126, 0.7152, 0.0722] - 1) < 1e-9 and rgb.min() >= 0
    assert blackbody_rgb(2700)[0] > blackbody_rgb(2700)[2]
    assert blackbody_rgb(10000)[2] > blackbody_rgb(10000)[0]
    assert np.allclose(blackbody_rgb(6500), 1, atol=0.06)
