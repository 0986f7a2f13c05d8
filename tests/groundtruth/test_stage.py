"""The groundtruth stage on real scenegen outputs: layout, card, reader, resumption."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.groundtruth.dataset import open_crop
from pipeline.groundtruth.features import G_LAYERS
from pipeline.groundtruth.stage import GroundtruthStage
from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, StageOutputs, run_stage
from pipeline.scenegen.stage import ScenegenStage
from tests.scenes.factory import small_room


@pytest.fixture(scope="module")
def run(mi, tmp_path_factory):
    d = tmp_path_factory.mktemp("gt")
    scene = small_room(d / "room", size=24)
    m = parse_manifest({
        "name": "gt", "seed": 3, "render": {"max_depth": 4},
        "hierarchy": {"tile_size": 6, "max_depth": 3},
        "scenegen": {"image_width": 24, "image_height": 24, "preview_spp": 4,
                     "scenes": [{"base": str(scene), "name": "room", "variants": 2}]},
        "groundtruth": {"crop_size": 12, "crops_per_variant": 2, "feature_spp": 2,
                        "gt_resolution": 16, "gt_samples_per_cell": 2,
                        "samples_per_block": [1, 4], "block_depths": [1, 2, 3],
                        "parents_per_tile": 4}})
    out = d / "run"
    run_stage(ScenegenStage(), m, out, SerialExecutor(), progress=False)
    report = run_stage(GroundtruthStage(), m, out, SerialExecutor(), progress=False)
    return m, out, report


def test_tasks_layout_and_reader(run):
    m, out, report = run
    assert report.failed == {} and report.ran == 4  # 2 variants x 2 crops
    outs = StageOutputs.load(out, "groundtruth")
    assert sorted(outs.tasks) == [f"room.v00{v}.c{c}" for v in (0, 1) for c in (0, 1)]
    for folder in outs.tasks.values():
        crop = open_crop(folder)
        f = crop.features
        assert set(G_LAYERS) <= set(f) and f["normal"].shape == (12, 12, 3)
        valid = f["mask"] > 0
        assert len(crop.pixels) == int(valid.sum()) > 0
        assert np.allclose(np.linalg.norm(f["normal"][valid], axis=-1), 1, atol=1e-4)
        field = crop.gt(slice(None))
        assert field.shape == (len(crop.pixels), 16, 16, 3) and np.isfinite(field).all()
        assert (field >= 0).all() and field.max() > 0
        assert crop.gt_stderr(0).shape == (16, 16)
        assert crop.buffers() == [(s, d) for s in (1, 4) for d in (1, 2, 3)]
        for spb, depth in crop.buffers():
            b = crop.buffer(spb, depth)
            k = {1: 1, 2: 4, 3: 4}[depth]  # depth 2 has 16 parents > 4 per tile: sampled
            assert b.mean.shape == (len(crop.pixels), k, 16, 3)
            assert b.parents.shape[1:] == (k, 3) and (b.parents[..., 0] == depth - 1).all()
            assert np.isfinite(b.mean).all() and b.radiance_grad.shape == (12, 12, 2)
            if spb == 1:
                assert (b.var == 0).all()
        assert crop.group["gt_count"][0, 0] == 2
        # Tiles: every valid pixel's tile has a unit normal.
        tn = np.asarray(crop.group["tile_normals"][:])
        assert np.allclose(np.linalg.norm(tn, axis=1), 1, atol=1e-5)


def test_card_and_rerun_does_nothing(run):
    m, out, _ = run
    card = json.loads((out / "groundtruth" / "card.json").read_text())
    assert card["tasks"] == 4 and card["bytes"] > 0 and card["rays"]["gt"] > 0
    assert card["scenes"]["room"]["crops"] == 4
    assert "median rel. std. error" in (out / "groundtruth" / "card.md").read_text()
    report = run_stage(GroundtruthStage(), m, out, SerialExecutor(), progress=False)
    assert (report.ran, report.skipped) == (0, 4)


def test_same_inputs_same_bytes(run, tmp_path):
    m, out, _ = run
    import shutil

    shutil.copytree(out / "scenegen", tmp_path / "scenegen")
    run_stage(GroundtruthStage(), m, tmp_path, SerialExecutor(), progress=False)
    a = StageOutputs.load(out, "groundtruth").tasks
    b = StageOutputs.load(tmp_path, "groundtruth").tasks
    for tid in a:
        fa = {p.relative_to(a[tid]): p.read_bytes() for p in a[tid].rglob("*") if p.is_file()}
        fb = {p.relative_to(b[tid]): p.read_bytes() for p in b[tid].rglob("*") if p.is_file()}
        for f in (fa, fb):
            f.pop(next(k for k in f if k.name == "timing.json"))
        assert fa == fb, tid
