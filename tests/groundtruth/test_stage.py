"""The groundtruth stage on real scenegen outputs: layout, card, reader, resumption, splits,
parent chains across depths, nested sample densities, tile-frame inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.frames import to_world
from pipeline.groundtruth.dataset import crop_splits, open_crop, split_crops
from pipeline.groundtruth.features import G_LAYERS
from pipeline.groundtruth.field import LUMINANCE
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
                        "samples_per_block": [1, 2, 4], "block_depths": [1, 2, 3],
                        "parents_per_tile": 4,
                        # every split: a crop's data must not depend on its split's label
                        "second_gt": ["train", "validation", "test"]}})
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
        assert crop.buffers() == [(s, d) for s in (1, 2, 4) for d in (1, 2, 3)]
        for spb, depth in crop.buffers():
            b = crop.buffer(spb, depth)
            k = {1: 1, 2: 4, 3: 4}[depth]  # depth 2 has 16 parents > 4 per tile: sampled
            assert b.mean.shape == (len(crop.pixels), k, 16, 3)
            assert b.parents.shape[1:] == (k, 3) and (b.parents[..., 0] == depth - 1).all()
            assert np.isfinite(b.mean).all() and b.radiance_grad.shape == (12, 12, 2)
            assert b.count.shape == b.var.shape and b.count.dtype == np.uint16
            assert (b.count <= spb).all() and (b.count == spb).any()
            np.testing.assert_array_equal(b.mean[b.count == 0], 0.0)
            if spb == 1:
                assert (b.var == 0).all()
        assert crop.split == "train" and crop.meta["split"] == "train"
        assert crop.meta["base_scene"] == "room"
        assert crop.group["gt_count"][0, 0] == 2
        # Tiles: every valid pixel's tile has a unit normal.
        tn = np.asarray(crop.group["tile_normals"][:])
        assert np.allclose(np.linalg.norm(tn, axis=1), 1, atol=1e-5)


def test_parents_chain_across_depths(run):
    """The depth-(d+1) buffer's parents are children of the depth-d buffer's parents (per tile),
    the same at every spb of a depth, and the blocks with most buffer energy are preferred."""
    _, out, _ = run
    chained = 0
    for folder in StageOutputs.load(out, "groundtruth").tasks.values():
        crop = open_crop(folder)
        for depth in (1, 2, 3):
            ref = crop.buffer(4, depth).parents
            for spb in (1, 2):
                np.testing.assert_array_equal(crop.buffer(spb, depth).parents, ref)
        for depth in (2, 3):
            up, here = crop.buffer(4, depth - 1).parents, crop.buffer(4, depth).parents
            for t in range(len(here)):
                live = here[t][here[t, :, 0] >= 0]
                stored = {tuple(r) for r in up[t] if r[0] >= 0}
                assert stored, (folder.name, depth, t)
                assert {tuple(r) for r in np.stack(B.parent(*live.T), -1)} <= stored
                assert len({tuple(r) for r in live}) == len(live)  # without replacement
                chained += len(live)
    assert chained > 0


def test_nested_densities_in_the_stored_buffers(run):
    """Stored data alone shows the nesting: with x0, x1 the first two samples of a block,
    mean_1 = x0 and mean_2 = (x0 + x1) / 2, so var_2 = mean over RGB of 2 (mean_2 - mean_1)^2;
    counts never decrease with spb."""
    _, out, _ = run
    for folder in StageOutputs.load(out, "groundtruth").tasks.values():
        crop = open_crop(folder)
        for depth in (1, 2, 3):
            b1, b2, b4 = (crop.buffer(s, depth) for s in (1, 2, 4))
            expect = (2.0 * (b2.mean.astype(np.float64) - b1.mean) ** 2).mean(-1)
            np.testing.assert_allclose(b2.var, expect, rtol=2e-3,
                                       atol=1e-6 * max(float(expect.max()), 1e-12))
            assert (b1.count <= b2.count).all() and (b2.count <= b4.count).all()
            assert (b1.count <= 1).all()


def test_tile_frame_inputs(run):
    """Per valid pixel: its tile's normal, and its normal and position in the tile frame."""
    _, out, _ = run
    for folder in StageOutputs.load(out, "groundtruth").tasks.values():
        crop = open_crop(folder)
        tf = crop.tile_frame()
        v = len(crop.pixels)
        tile = np.asarray(crop.group["tile_of_pixel"][:])
        assert tf.tile_normal.shape == tf.normal.shape == tf.position.shape == (v, 3)
        np.testing.assert_allclose(tf.tile_normal,
                                   np.asarray(crop.group["tile_normals"][:])[tile], atol=0)
        np.testing.assert_allclose(np.linalg.norm(tf.normal, axis=-1), 1.0, atol=1e-5)
        # Back to world space: the stored shading normal and vertex.
        np.testing.assert_allclose(to_world(tf.normal.astype(np.float64), tf.tile_normal),
                                   crop.group["vertex_normal"][:], atol=1e-5)
        pos = to_world(tf.position.astype(np.float64), tf.tile_normal) + tf.origin[tile]
        np.testing.assert_allclose(pos, crop.group["vertex_position"][:], atol=1e-4)
        for t in np.unique(tile):  # the origin is the tile's mean vertex
            np.testing.assert_allclose(tf.position[tile == t].mean(0), 0.0, atol=1e-4)
        # The room's tiles straddle creases: some pixels lean away from their tile's normal.
        assert (tf.normal[:, 2] <= 1 + 1e-6).all() and (tf.normal[:, 2] < 0.99).any()
        img = crop.to_image(tf.normal)
        assert img.shape == (12, 12, 3)
        np.testing.assert_array_equal(img[tuple(crop.pixels.T)], tf.normal)
        np.testing.assert_array_equal(img[crop.features["mask"] == 0], 0.0)


def test_gradients_are_per_normalized_image_coordinate(run):
    _, out, _ = run
    folder = next(iter(StageOutputs.load(out, "groundtruth").tasks.values()))
    crop = open_crop(folder)
    assert crop.group.attrs["gradient_unit"] == "image_width"
    assert crop.group.attrs["gradient_scale"] == crop.meta["gradient_scale"] == 24
    b = crop.buffer(4, 2)
    img = np.zeros((12, 12), np.float32)
    img[tuple(crop.pixels.T)] = b.mean.mean(axis=(1, 2)) @ LUMINANCE.astype(np.float32)
    gy, gx = np.gradient(img)
    np.testing.assert_allclose(b.radiance_grad, np.stack([gx, gy], -1) * 24, rtol=1e-5,
                               atol=1e-6)


def test_card_and_rerun_does_nothing(run):
    m, out, _ = run
    card = json.loads((out / "groundtruth" / "card.json").read_text())
    assert card["tasks"] == 4 and card["bytes"] > 0 and card["rays"]["gt"] > 0
    assert card["scenes"]["room"]["crops"] == 4 and card["scenes"]["room"]["split"] == "train"
    # The splits: everything train (no split is assigned); validation and test empty.
    assert card["splits"]["train"]["base_scenes"] == ["room"]
    assert card["splits"]["train"]["tasks"] == sorted(StageOutputs.load(out, "groundtruth").tasks)
    assert card["splits"]["test"]["tasks"] == card["splits"]["validation"]["tasks"] == []
    # The GT's relative error per depth 1..5; G = 16 is depth 2, deeper rows are the cell's.
    by_depth = card["gt_rel_stderr_by_depth"]
    assert list(by_depth) == ["1", "2", "3", "4", "5"]
    assert [by_depth[d]["of_depth"] for d in by_depth] == [1, 2, 2, 2, 2]
    for d, e in by_depth.items():
        assert e["blocks"] > 0 and 0 < e["median"] and 0 < e["weighted_mean"], d
    assert by_depth["1"]["median"] < by_depth["2"]["median"]  # 16 cells per depth-1 block
    assert by_depth["5"]["median"] == by_depth["2"]["median"]
    # The per-task numbers are exact; the card's median comes from their merged histograms.
    metas = [open_crop(f).meta for f in StageOutputs.load(out, "groundtruth").tasks.values()]
    total_se = sum(mm["gt_rel_stderr_by_depth"]["2"]["sum_stderr"] for mm in metas)
    total_v = sum(mm["gt_rel_stderr_by_depth"]["2"]["sum_value"] for mm in metas)
    assert by_depth["2"]["weighted_mean"] == pytest.approx(total_se / total_v)
    md = (out / "groundtruth" / "card.md").read_text()
    assert "median rel. std. error" in md and "GT noise per block depth" in md
    assert "| train | room | 4 |" in md and "| test | (none) | 0 |" in md
    assert "its depth-2 cell" in md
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


def test_split_lists_and_moving_a_scene_relabels_the_same_data(run, tmp_path):
    """``split_crops`` lists a split's task folders from the index; moving the base scene to the
    test split reruns its tasks into new folders holding the same data under the new label."""
    m, out, _ = run
    outs = StageOutputs.load(out, "groundtruth")
    for where in (outs, out, out / "groundtruth", out / "groundtruth" / "index.json"):
        assert split_crops(where, "train") == [outs.tasks[t] for t in sorted(outs.tasks)]
        assert split_crops(where, "test") == split_crops(where, "validation") == []
    assert set(crop_splits(outs).values()) == {"train"}
    with pytest.raises(ValueError, match="unknown split"):
        split_crops(outs, "holdout")
    import shutil

    shutil.copytree(out / "scenegen", tmp_path / "scenegen")
    gt = m.groundtruth.model_copy(update={"splits": m.groundtruth.splits.model_copy(
        update={"test": ["room"]})})
    moved = m.model_copy(update={"groundtruth": gt})
    run_stage(GroundtruthStage(), moved, tmp_path, SerialExecutor(), progress=False)
    new = StageOutputs.load(tmp_path, "groundtruth")
    assert split_crops(new, "test") == [new.tasks[t] for t in sorted(new.tasks)]
    assert split_crops(new, "train") == []
    card = json.loads((tmp_path / "groundtruth" / "card.json").read_text())
    assert card["splits"]["test"]["base_scenes"] == ["room"]
    assert card["scenes"]["room"]["split"] == "test"
    for tid in outs.tasks:
        assert new.tasks[tid].name != outs.tasks[tid].name  # a new folder: its label changed
        assert open_crop(new.tasks[tid]).split == "test"
        za = {p.relative_to(outs.tasks[tid]): p.read_bytes()
              for p in (outs.tasks[tid] / "field.zarr").rglob("*") if p.is_file()}
        zb = {p.relative_to(new.tasks[tid]): p.read_bytes()
              for p in (new.tasks[tid] / "field.zarr").rglob("*") if p.is_file()}
        assert za == zb, tid


def test_the_second_gt_is_an_independent_draw_of_the_same_field(run):
    _, out, _ = run
    z = []
    for folder in StageOutputs.load(out, "groundtruth").tasks.values():
        crop = open_crop(folder)
        assert crop.has_gt2 and crop.meta["rays"]["gt2"] > 0
        a, b = crop.gt(slice(None)), crop.gt2(slice(None))
        assert a.shape == b.shape and not np.array_equal(a, b)
        # Per pixel, the two irradiances agree within their errors (each GT's error from the
        # first's cell errors: the same sample counts).
        ea, eb = (x.astype(np.float64).mean((1, 2)) @ LUMINANCE for x in (a, b))
        se = np.sqrt((crop.gt_stderr(slice(None)).astype(np.float64) ** 2).sum((1, 2))) / 256
        ok = se > 0
        z.append((ea - eb)[ok] / (np.sqrt(2) * se[ok]))
    z = np.concatenate(z)
    assert len(z) > 100
    # Robust location and spread: a cell that finds the light in one draw only is a heavy tail
    # that a 2-sample error estimate cannot see.
    spread = 1.4826 * np.median(np.abs(z - np.median(z)))
    assert abs(np.median(z)) < 0.15 and 0.6 < spread < 1.5, (np.median(z), spread)
