"""The scene tree in Mitsuba 3 XML and USD: lossless round trips, foreign USD, meshes, checks."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.scenes.checks import check_scene, scene_problems
from pipeline.scenes.importer import import_scene
from pipeline.scenes.meshes import shape_mesh
from pipeline.scenes.mitsuba_xml import read_xml, to_xml_string, write_xml
from pipeline.scenes.model import RGB, Transform, look_at, rotate
from pipeline.scenes.usd import read_usd, write_usd
from tests.scenes.factory import small_room


def _render(mi, path, spp=16):
    return np.asarray(mi.render(mi.load_file(str(path)), spp=spp, seed=1))


def test_xml_round_trip_is_lossless_and_loads(mi, tmp_path):
    path = small_room(tmp_path / "room")
    scene = read_xml(path)
    text = to_xml_string(scene)
    write_xml(scene, tmp_path / "room" / "again.xml")
    assert to_xml_string(read_xml(tmp_path / "room" / "again.xml")) == text
    img = _render(mi, tmp_path / "room" / "again.xml")
    assert np.isfinite(img).all() and img.mean() > 1e-3


def test_transform_operations_compose_like_mitsuba(mi, tmp_path):
    xml = tmp_path / "t.xml"
    xml.write_text("""<scene version="3.0.0"><shape type="sphere" id="s">
      <transform name="to_world"><scale value="2"/><rotate y="1" angle="30"/>
      <translate x="1" y="2" z="3"/></transform></shape></scene>""")
    m = read_xml(xml).shapes()[0].props["to_world"].matrix
    expected = np.array(mi.ScalarTransform4f().translate([1, 2, 3]).rotate([0, 1, 0], 30)
                        .scale(2).matrix)
    assert np.allclose(m, expected, atol=1e-6)
    xml.write_text("""<scene version="3.0.0"><sensor type="perspective"><transform name="to_world">
      <lookat origin="1, 2, 3" target="0, 0, 0" up="0, 1, 0"/></transform></sensor></scene>""")
    m = read_xml(xml).sensor().props["to_world"].matrix
    ref = np.array(mi.ScalarTransform4f().look_at(origin=[1, 2, 3], target=[0, 0, 0],
                                                  up=[0, 1, 0]).matrix)
    assert np.allclose(m, ref, atol=1e-6)
    assert np.allclose(rotate((0, 0, 1), 90)[:3, :3] @ [1, 0, 0], [0, 1, 0])


def test_usd_round_trip_exact_and_renders_the_same(mi, tmp_path):
    path = small_room(tmp_path / "room")
    scene = read_xml(path)
    write_usd(scene, tmp_path / "room" / "scene.usda")
    back, warnings = read_usd(tmp_path / "room" / "scene.usda")
    assert warnings == [] and to_xml_string(back) == to_xml_string(scene)
    from pxr import Usd, UsdGeom, UsdLux, UsdShade

    stage = Usd.Stage.Open(str(tmp_path / "room" / "scene.usda"))
    prims = {p.GetName(): p for p in stage.Traverse()}
    assert prims["Camera"].IsA(UsdGeom.Camera)
    assert prims["room"].IsA(UsdGeom.Mesh) and prims["sphere"].IsA(UsdGeom.Mesh)
    assert prims["lamp"].HasAPI(UsdLux.MeshLightAPI)
    mat, _ = UsdShade.MaterialBindingAPI(prims["sphere"]).ComputeBoundMaterial()
    assert mat and mat.GetPrim().GetName() == "ball"


def test_foreign_usd_maps_to_mitsuba(mi, tmp_path):
    """A USD file without our custom data (as another tool writes it) imports and renders close
    to the original."""
    from pxr import Usd

    path = small_room(tmp_path / "room", with_texture=False)
    write_usd(read_xml(path), tmp_path / "room" / "scene.usda")
    stage = Usd.Stage.Open(str(tmp_path / "room" / "scene.usda"))
    stage.GetRootLayer().customLayerData = {}
    stage.GetRootLayer().Export(str(tmp_path / "foreign.usda"))
    out = tmp_path / "imported"
    result = import_scene(tmp_path / "foreign.usda", out)
    assert result.format == "usd"
    # The foreign path re-derives the camera: same view, same aspect.
    a = read_xml(path).sensor().props["to_world"].matrix
    b = result.scene.sensor().props["to_world"].matrix
    assert np.allclose(a, b, atol=1e-5)
    result.scene.set_film_size(24, 24)
    write_xml(result.scene, out / "small.xml")
    ref, got = _render(mi, path, 64), _render(mi, out / "small.xml", 64)
    assert abs(got.mean() / ref.mean() - 1) < 0.1


def test_meshes_of_every_shape_kind(mi, tmp_path):
    path = small_room(tmp_path / "room")
    scene = read_xml(path)
    for shape in scene.shapes():
        m = shape_mesh(scene, shape)
        assert m.vertices.ndim == 2 and m.faces.max() < len(m.vertices)
    room = next(s for s in scene.shapes() if s.id == "room")
    assert len(shape_mesh(scene, room).faces) == 12


def test_checks_find_bad_inputs(tmp_path):
    path = small_room(tmp_path / "room")
    scene = read_xml(path)
    check_scene(scene, "room")  # fine as written
    lamp = next(s for s in scene.shapes() if s.id == "lamp")
    emitter = scene.shape_emitter(lamp)
    emitter.props["radiance"] = RGB((float("nan"), 1.0, 1.0))
    assert any("radiance" in p and "finite" in p for p in scene_problems(scene, "room"))
    emitter.props["radiance"] = RGB((-1.0, 1.0, 1.0))
    assert any(">= 0" in p for p in scene_problems(scene, "room"))
    lamp.children = [c for c in lamp.children if getattr(c, "tag", "") != "emitter"]
    with pytest.raises(InputError, match="no emitter"):
        check_scene(scene, "room")
    scene = read_xml(path)
    scene.root.children = [c for c in scene.root.children if getattr(c, "tag", "") != "sensor"]
    assert any("no camera" in p for p in scene_problems(scene, "room"))
    (tmp_path / "room" / "meshes" / "room.ply").unlink()
    with pytest.raises(InputError, match="room.ply: file not found"):
        check_scene(read_xml(path), "room")


def test_texture_with_nan_is_refused(tmp_path):
    import OpenEXR

    path = small_room(tmp_path / "room")
    scene = read_xml(path)
    bad = np.ones((4, 4), np.float32)
    bad[0, 0] = np.nan
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION},
                 {"R": bad, "G": bad, "B": bad}).write(str(tmp_path / "room" / "bad.exr"))
    floor = scene.by_id()["floor"]
    floor.props["reflectance"].props["filename"] = "bad.exr"
    with pytest.raises(InputError, match="bad.exr: texture has NaN"):
        check_scene(scene, "room")


def test_import_mitsuba3_copies_assets_and_bad_files(mi, tmp_path):
    path = small_room(tmp_path / "src")
    out = tmp_path / "out"
    result = import_scene(path, out)
    assert (out / "meshes" / "room.ply").is_file() and (out / "textures" / "floor.png").is_file()
    assert (out / "scene.usda").is_file() and (out / "import.json").is_file()
    assert _render(mi, out / "scene.xml").mean() > 1e-3
    assert result.warnings == []
    broken = tmp_path / "broken.xml"
    broken.write_text("<scene version='3.0.0'><shape type='ply'>")
    with pytest.raises(InputError, match=r"broken.xml:1: XML syntax error"):
        import_scene(broken, tmp_path / "b")
    with pytest.raises(InputError, match="unknown scene format"):
        import_scene(tmp_path / "x.obj", tmp_path / "c")


def test_look_at_matches_camera_frame():
    m = look_at((0, 0, 0), (0, 0, -1), (0, 1, 0))
    t = Transform(m).matrix
    assert np.allclose(t[:3, :3] @ [0, 0, 1] + t[:3, 3], [0, 0, -1])
