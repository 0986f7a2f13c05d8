"""The four real legacy scenes of ../shared/scenes: import, render, and serve as base scenes.
Skipped when ../shared is absent (a user's fresh clone)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, StageOutputs, run_stage
from pipeline.scenegen.stage import ScenegenStage
from pipeline.scenes.importer import import_scene
from pipeline.scenes.mitsuba_xml import to_xml_string, write_xml
from pipeline.scenes.usd import read_usd

NAMES = ("veach-lamp", "torus", "sponza", "living-room")


@pytest.mark.parametrize("name", NAMES)
def test_shared_scene_imports_and_renders(mi, shared_scenes, tmp_path, name):
    out = tmp_path / name
    result = import_scene(shared_scenes / name / "scene.xml", out)
    assert result.format == "mitsuba0.6"
    assert result.warnings  # each of them needs approximations, and says which
    meta = json.loads((out / "import.json").read_text())
    assert meta["warnings"] == result.warnings
    back, _ = read_usd(out / "scene.usda")
    assert to_xml_string(back) == to_xml_string(result.scene)
    small = result.scene.copy()
    small.set_film_size(32, 18)
    write_xml(small, out / "small.xml")
    img = np.asarray(mi.render(mi.load_file(str(out / "small.xml")), spp=8, seed=0))
    assert img.shape[:2] == (18, 32) and np.isfinite(img).all() and img.min() >= 0
    assert img.mean() > 1e-3


@pytest.mark.slow
def test_shared_scenes_as_base_scenes(mi, shared_scenes, tmp_path):
    m = parse_manifest({"name": "shared", "seed": 4, "render": {"max_depth": 5},
                        "scenegen": {"image_width": 32, "image_height": 18, "preview_spp": 4,
                                     "scenes": [{"base": str(shared_scenes / n / "scene.xml"),
                                                 "variants": 1} for n in ("veach-lamp", "torus")]}})
    report = run_stage(ScenegenStage(), m, tmp_path / "run", SerialExecutor(), progress=False)
    assert report.failed == {} and report.ran == 4
    outs = StageOutputs.load(tmp_path / "run", "scenegen")
    assert sorted(outs.tasks) == ["torus.base", "torus.v000", "veach-lamp.base", "veach-lamp.v000"]
    meta = json.loads((outs.tasks["torus.v000"] / "meta.json").read_text())
    assert meta["import_warnings"] and meta["drawn"]
