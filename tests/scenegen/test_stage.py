"""The scenegen stage end to end: variants, rejection and redraw, bad inputs, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, StageOutputs, run_stage
from pipeline.scenegen.stage import ScenegenStage
from tests.scenes.factory import small_room


def _manifest(scenes: list[dict], **sg) -> object:
    return parse_manifest({
        "name": "t", "seed": 11, "render": {"max_depth": 4},
        "scenegen": {"image_width": 24, "image_height": 24, "preview_spp": 4,
                     "max_tries": 6, **sg, "scenes": scenes}})


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.suffix != ".png"}  # PNG previews are derived from the EXR


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    good = small_room(d / "room")
    dark = small_room(d / "dark")
    text = dark.read_text().replace('<emitter type="area">', '<!-- no emitter -->').replace(
        "</emitter>", "")
    (d / "noemit").mkdir()
    (d / "noemit" / "scene.xml").write_text(
        "\n".join(line for line in text.splitlines() if "radiance" not in line))
    for sub in ("meshes", "textures"):
        (d / "noemit" / sub).symlink_to(d / "dark" / sub)
    (d / "broken.xml").write_text("<scene version='3.0.0'>\n<shape type='ply'>\n")
    nan = good.read_text().replace('value="8.0, 8.0, 8.0"', 'value="nan, 1, 1"')
    assert nan != good.read_text()
    (d / "room" / "nan.xml").write_text(nan)
    (d / "nomesh").mkdir()
    (d / "nomesh" / "scene.xml").write_text(good.read_text())  # its meshes/ stayed behind
    (d / "nomesh" / "textures").symlink_to(d / "room" / "textures")
    return {"good": good, "noemit": d / "noemit" / "scene.xml", "broken": d / "broken.xml",
            "nan": d / "room" / "nan.xml", "missing": d / "nope" / "scene.xml",
            "nomesh": d / "nomesh" / "scene.xml"}


def test_variants_contact_sheet_and_bad_inputs(mi, tmp_path, inputs):
    m = _manifest([
        {"base": str(inputs["good"]), "name": "room", "variants": 3},
        {"base": str(inputs["missing"]), "name": "missing", "variants": 1},
        {"base": str(inputs["noemit"]), "name": "noemit", "variants": 1},
        {"base": str(inputs["broken"]), "name": "broken", "variants": 1},
        {"base": str(inputs["nan"]), "name": "nan", "variants": 1},
        {"base": str(inputs["nomesh"]), "name": "nomesh", "variants": 1},
    ])
    report = run_stage(ScenegenStage(), m, tmp_path / "run", SerialExecutor(), progress=False)
    assert report.ran == 4  # room.base + 3 variants
    failed = report.failed
    assert set(failed) == {f"{n}.{k}" for n in ("missing", "noemit", "broken", "nan", "nomesh")
                           for k in ("base", "v000")}
    assert all(e.startswith("InputError") for e in failed.values())
    assert "nope/scene.xml: no such scene file" in failed["missing.base"]
    assert "has no emitter" in failed["noemit.v000"]
    assert "broken.xml:3: XML syntax error" in failed["broken.base"]
    assert "radiance" in failed["nan.base"] and "finite" in failed["nan.base"]
    assert "nomesh/meshes/room.ply: file not found" in failed["nomesh.base"]
    outs = StageOutputs.load(tmp_path / "run", "scenegen")
    assert sorted(outs.tasks) == ["room.base", "room.v000", "room.v001", "room.v002"]
    for tid, folder in outs.tasks.items():
        for f in ("scene.xml", "scene.usda", "preview.png", "preview.exr", "meta.json"):
            assert (folder / f).is_file(), (tid, f)
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["base"] == str(inputs["good"]) and meta["seed"] == 11
        if tid != "room.base":
            assert meta["drawn"] and meta["variant"] == int(tid[-3:])
        scene = mi.load_file(str(folder / "scene.xml"))  # loads as written
        assert tuple(scene.sensors()[0].film().size()) == (24, 24)
    root = tmp_path / "run" / "scenegen"
    assert (root / "contact_sheet.png").is_file() and (root / "bases.png").is_file()
    dataset = json.loads((root / "dataset.json").read_text())
    assert len(dataset["scenes"]) == 4


def test_degenerate_draws_are_redrawn_with_reasons(mi, tmp_path, inputs):
    # Intensities over six orders of magnitude against a threshold: many draws come out black.
    rnd = {"lights": {"intensity_log10": [-6.0, 0.0], "temperature_k": None}}
    m = _manifest([{"base": str(inputs["good"]), "name": "room", "variants": 4,
                    "randomize": rnd}], black_threshold=1e-4)
    report = run_stage(ScenegenStage(), m, tmp_path / "run", SerialExecutor(), progress=False)
    assert report.failed == {}
    metas = [json.loads((f / "meta.json").read_text())
             for t, f in StageOutputs.load(tmp_path / "run", "scenegen").tasks.items()
             if t != "room.base"]
    rejected = [r for meta in metas for r in meta["rejected"]]
    assert rejected and all(r["reason"].startswith("black to the path tracer") for r in rejected)
    for meta in metas:
        assert meta["preview"]["mean"] > 1e-4
    # A range that can only give black images fails the variant, with its reasons.
    rnd = {"lights": {"intensity_log10": [-12.0, -11.0]}}
    m = _manifest([{"base": str(inputs["good"]), "name": "room", "variants": 1,
                    "randomize": rnd}], black_threshold=1e-4, max_tries=3)
    report = run_stage(ScenegenStage(), m, tmp_path / "run2", SerialExecutor(), progress=False)
    err = report.failed["room.v000"]
    assert "no usable variant in 3 draws" in err and err.count("black") == 3


def test_variants_are_deterministic(mi, tmp_path, inputs):
    m = _manifest([{"base": str(inputs["good"]), "name": "room", "variants": 2}])
    for d in ("a", "b"):
        run_stage(ScenegenStage(), m, tmp_path / d, SerialExecutor(), progress=False)
    a = StageOutputs.load(tmp_path / "a", "scenegen")
    b = StageOutputs.load(tmp_path / "b", "scenegen")
    assert a.tasks.keys() == b.tasks.keys()
    for tid in a.tasks:
        assert a.tasks[tid].name == b.tasks[tid].name  # same content hash
        assert _files(a.tasks[tid]) == _files(b.tasks[tid]), tid
    # More variants in the manifest leave the existing ones done (same folders).
    m3 = _manifest([{"base": str(inputs["good"]), "name": "room", "variants": 3}])
    r = run_stage(ScenegenStage(), m3, tmp_path / "a", SerialExecutor(), progress=False)
    assert (r.ran, r.skipped) == (1, 3)
    va = (a.tasks["room.v000"] / "scene.xml").read_text()
    vb = (a.tasks["room.v001"] / "scene.xml").read_text()
    assert va != vb
    img = np.asarray(mi.render(mi.load_file(str(a.tasks["room.v001"] / "scene.xml")), spp=4))
    assert np.isfinite(img).all()
