"""Numerical stability of the groundtruth stage, run end to end on small real Mitsuba scenes.

- A tiny (5 mm), very bright sphere light (radiance 1e5 and 1e6): everything stored is finite, the
  float16 log encoding never overflows and agrees with a float32 run of the same task within 1 %,
  while the true values exceed the half-float range.
- A near-black scene (the same room at radiance 1e-6): finite, non-zero, log-half agrees with
  float32, and the stored encoding is scale invariant (the same task at 1e5 stores the same codes).
- Grazing views (85-90 degrees from a floor's normal): valid pixels, finite features, unit normals,
  and fields that see exactly the sky.
- Uncovered hemispheres (tiles over a floor-wall corner): GT cells entirely below a pixel's own
  surface are exactly 0 even though tracing them would see the sky.
- A renderer NaN / Inf (monkeypatched tracer) fails the task with a "non-finite" report and leaves
  no task folder; a rerun without the fault completes it.
- Crops that see only an emitter or only the background: 0 valid pixels, empty arrays, no failure,
  counted in the dataset card.

Two regressions of bugs found on the way: ``gt_samples_per_cell: 1`` (no error estimate) works,
and a finite radiance above ~1.8e19 is stored finite or reported as non-finite (two-pass variances).
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.frames import to_world
from pipeline.directions.square import square_to_local
from pipeline.groundtruth.dataset import Crop, open_crop
from pipeline.groundtruth.stage import GroundtruthStage
from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, StageOutputs, run_stage
from pipeline.scenegen.stage import ScenegenStage
from pipeline.scenes.mitsuba_xml import write_xml
from pipeline.scenes.model import RGB, Plugin, SceneDesc, Transform, Vec, look_at

HALF_MAX = 65504.0
NO_RANDOMIZE = {"camera": None, "lights": None, "materials": None, "textures": None}
GT = {"crop_size": 16, "feature_spp": 2, "gt_resolution": 16, "gt_samples_per_cell": 2,
      "samples_per_block": [1, 4], "block_depths": [1, 2, 3], "parents_per_tile": 4}


# Scenes ---------------------------------------------------------------------------------------

def _scene(folder: Path, shapes: list[Plugin], origin, target, up=(0.0, 1.0, 0.0),
           fov: float = 40.0, size: int = 16) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    root = Plugin("scene", "scene", children=[
        Plugin("integrator", "path", props={"max_depth": 4}),
        Plugin("sensor", "perspective", props={
            "fov": fov, "to_world": Transform(look_at(origin, target, up)),
            "film": Plugin("film", "hdrfilm", props={"width": size, "height": size,
                                                     "rfilter": Plugin("rfilter", "box")})})])
    root.children += shapes
    path = folder / "scene.xml"
    write_xml(SceneDesc(root, folder.resolve()), path)
    return path


def _diffuse(a: float) -> Plugin:
    return Plugin("bsdf", "diffuse", props={"reflectance": RGB((a, a, a))})


def _area(radiance: float) -> Plugin:
    return Plugin("emitter", "area", props={"radiance": RGB((radiance,) * 3)})


def _sky() -> Plugin:
    return Plugin("emitter", "constant", props={"radiance": RGB((1.0, 1.0, 1.0))})


def _rect(centre, normal, half: float, up=(0.0, 0.0, 1.0)) -> Transform:
    """A rectangle's to_world: centred at ``centre``, facing ``normal``, side 2 * half."""
    c = np.asarray(centre, dtype=np.float64)
    return Transform(look_at(c, c + np.asarray(normal), up) @ np.diag([half, half, 1.0, 1.0]))


def tiny_light_room(folder: Path, radiance: float) -> Path:
    """A closed 3 x 2 x 3 m room lit only by a 5 mm sphere light 5 cm above the floor; the
    camera looks down at the floor around it, so the floor pixels' fields see the light."""
    box = np.diag([1.5, 1.0, 1.5, 1.0])
    box[1, 3] = 1.0
    room = Plugin("shape", "cube", props={"to_world": Transform(box), "flip_normals": True},
                  children=[_diffuse(0.7)])
    lamp = Plugin("shape", "sphere", props={"center": Vec("point", (0.0, 0.05, 0.0)),
                                            "radius": 0.005}, children=[_area(radiance)])
    return _scene(folder, [room, lamp], (0.0, 1.0, 0.3), (0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0),
                  fov=30.0)


def grazing_floor(folder: Path) -> Path:
    """A 200 m floor under a sky; the camera, 10 cm up, looks 88 degrees off the normal (its
    rays span 85 to 91 degrees: the top rows miss the floor)."""
    floor = Plugin("shape", "rectangle", props={"to_world": _rect((0, 0, 0), (0, 1, 0), 100.0)},
                   children=[_diffuse(0.5)])
    a = np.radians(88.0)
    origin = np.array([0.0, 0.1, 0.0])
    return _scene(folder, [floor, _sky()], origin, origin + (0.0, -np.cos(a), -np.sin(a)),
                  fov=6.0)


def corner(folder: Path) -> Path:
    """A floor (normal +y) meeting a wall (normal +z) under a sky, seen obliquely: the corner
    runs diagonally through the tiles. Rays below either surface would escape to the sky."""
    floor = Plugin("shape", "rectangle", props={"to_world": _rect((0, 0, 2), (0, 1, 0), 2.0)},
                   children=[_diffuse(0.5)])
    wall = Plugin("shape", "rectangle", props={
        "to_world": _rect((0, 2, 0), (0, 0, 1), 2.0, up=(0, 1, 0))}, children=[_diffuse(0.5)])
    return _scene(folder, [floor, wall, _sky()], (0.9, 0.8, 1.1), (0.0, 0.0, 0.0), fov=50.0)


def emitter_only(folder: Path) -> Path:
    """The camera sees nothing but a big area light facing it."""
    lamp = Plugin("shape", "rectangle", props={"to_world": _rect((0, 0, 0), (0, 0, 1), 10.0,
                                                                 up=(0, 1, 0))},
                  children=[_area(2.0)])
    return _scene(folder, [lamp], (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))


def background_only(folder: Path) -> Path:
    """No geometry at all: a camera under a constant sky."""
    return _scene(folder, [_sky()], (0.0, 0.0, 1.0), (0.0, 0.0, 0.0))


# Running the stages ---------------------------------------------------------------------------

def _manifest(scenes: dict[str, Path], store: str = "log-half", **gt):
    return parse_manifest({
        "name": "stability", "seed": 5, "render": {"max_depth": 3},
        "hierarchy": {"tile_size": 8},
        "scenegen": {"image_width": 16, "image_height": 16, "preview_spp": 4,
                     "black_threshold": 0.0,
                     "scenes": [{"base": str(p), "name": n, "variants": 1,
                                 "randomize": NO_RANDOMIZE} for n, p in scenes.items()]},
        "groundtruth": {**GT, "store": store, **gt}})


def _run(stage, manifest, root: Path):
    return run_stage(stage, manifest, root, SerialExecutor(), progress=False)


def _groundtruth(manifest, root: Path) -> dict[str, Crop]:
    report = _run(GroundtruthStage(), manifest, root)
    assert report.failed == {}
    return {t: open_crop(f) for t, f in StageOutputs.load(root, "groundtruth").tasks.items()}


def _fresh_root(src: Path, dst: Path) -> Path:
    """A run folder with ``src``'s scenegen outputs and no groundtruth yet."""
    shutil.copytree(src / "scenegen", dst / "scenegen")
    return dst


def _all_finite(crop: Crop) -> None:
    for name, layer in crop.features.items():
        assert np.isfinite(layer).all(), name
    for name in ("gt", "gt_stderr", "gt_scale", "vertex_position", "vertex_normal",
                 "tile_normals"):
        assert np.isfinite(np.asarray(crop.group[name][:], dtype=np.float64)).all(), name
    assert np.isfinite(crop.gt(slice(None))).all()
    assert crop.buffers() == [(s, d) for s in GT["samples_per_block"] for d in GT["block_depths"]]
    for spb, depth in crop.buffers():
        buf = crop.buffer(spb, depth)
        for a in (buf.mean, buf.var, buf.radiance_grad):
            assert np.isfinite(a).all(), (spb, depth)


def _agree(half: Crop, f32: Crop, rtol: float = 0.01) -> None:
    """Decoded log-half GT matches the float32 run of the same task."""
    assert half.mode == "log-half" and f32.mode == "float32"
    np.testing.assert_array_equal(half.pixels, f32.pixels)
    scale = np.asarray(half.group["gt_scale"][:])
    np.testing.assert_allclose(scale, np.asarray(f32.group["gt_scale"][:]), rtol=1e-6)
    exact = f32.gt(slice(None))
    assert exact.dtype == np.float32
    # The pixel scale the tolerance refers to: each pixel's mean, from the float32 run.
    mean = exact.mean(axis=(1, 2, 3), dtype=np.float64)
    for mine, ref in ((half.gt(slice(None)), exact),
                      (half.gt_stderr(slice(None)), f32.gt_stderr(slice(None)))):
        s = mean.reshape((-1,) + (1,) * (ref.ndim - 1))
        big = ref > 1e-4 * s
        assert big.any()
        rel = np.abs(mine[big] - ref[big]) / ref[big]
        assert rel.max() <= rtol, rel.max()
        # Below 1e-4 of the scale the encoding promises an absolute error under 1e-7 of it.
        assert np.all(np.abs(mine - ref)[~big] <= 1e-7 * np.broadcast_to(s, ref.shape)[~big])


# 1, 2: a tiny, very bright light and a near-black scene ---------------------------------------

LIGHTS = (1e5, 1e6, 1e-6)


@pytest.fixture(scope="module")
def light_runs(mi, tmp_path_factory) -> dict[float, dict[str, Crop]]:
    """Per light radiance: its task in log-half and float32. Every run names its scene "room",
    so the task ids, and with them all seeds, are the same across radiances."""
    out = {}
    for radiance in LIGHTS:
        d = tmp_path_factory.mktemp(f"light{radiance:g}")
        scenes = {"room": tiny_light_room(d / "scene", radiance)}
        report = _run(ScenegenStage(), _manifest(scenes), d / "run")
        assert report.failed == {}
        runs = {}
        for store in ("log-half", "float32"):
            runs[store] = _groundtruth(_manifest(scenes, store), d / "run")["room.v000.c0"]
        out[radiance] = runs
    return out


@pytest.mark.parametrize("radiance", [1e5, 1e6])
def test_tiny_bright_light_does_not_overflow_half(light_runs, radiance):
    half, f32 = light_runs[radiance]["log-half"], light_runs[radiance]["float32"]
    assert half.meta["valid_pixels"] > 200  # nearly the whole crop is floor
    for crop in (half, f32):
        _all_finite(crop)
    raw = np.asarray(half.group["gt"][:])
    assert raw.dtype == np.float16
    assert np.isfinite(raw).all() and np.abs(raw).max() < 20  # log codes, far from 65504
    assert np.isfinite(np.asarray(half.group["gt_stderr"][:])).all()
    exact = f32.gt(slice(None))
    # Floor pixels under the light see it directly: whole cells inside its disc.
    assert exact.max() > HALF_MAX
    assert exact.max() >= 0.5 * radiance
    assert half.gt(slice(None)).max() > HALF_MAX
    assert f32.meta["max_radiance"] > HALF_MAX
    _agree(half, f32)


def test_near_black_scene_is_finite_and_scale_invariant(light_runs):
    half, f32 = light_runs[1e-6]["log-half"], light_runs[1e-6]["float32"]
    for crop in (half, f32):
        _all_finite(crop)
    assert np.isfinite(np.asarray(half.group["gt"][:])).all()
    exact = f32.gt(slice(None))
    assert exact.max() > 0 and (exact > 0).mean() > 0.5
    assert exact.max() < 1e-5  # really near-black
    assert half.gt(slice(None)).max() > 0
    _agree(half, f32)
    # Same task, same seeds, 1e11 times the light: the path tracer is linear in the emission, so
    # the stored codes (log1p of value / scale) are the same to rounding and the scales scale.
    bright = light_runs[1e5]["log-half"]
    np.testing.assert_array_equal(half.pixels, bright.pixels)
    np.testing.assert_allclose(np.asarray(half.group["gt_scale"][:]) * 1e11,
                               np.asarray(bright.group["gt_scale"][:]), rtol=1e-4)
    codes = np.asarray(half.group["gt"][:], dtype=np.float32)
    ref = np.asarray(bright.group["gt"][:], dtype=np.float32)
    np.testing.assert_allclose(codes, ref, rtol=2e-3, atol=1e-6)


# 3: grazing views ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def grazing_run(mi, tmp_path_factory):
    """(run folder, manifest, the crop) of the grazing scene."""
    d = tmp_path_factory.mktemp("grazing")
    m = _manifest({"grazing": grazing_floor(d / "scene")})
    assert _run(ScenegenStage(), m, d / "run").failed == {}
    return d / "run", m, _groundtruth(m, d / "run")["grazing.v000.c0"]


def test_grazing_views(grazing_run):
    _, _, crop = grazing_run
    camera = np.array([0.0, 0.1, 0.0])
    f = crop.features
    valid = f["mask"] > 0.5
    assert 20 <= valid.sum() < valid.size  # the upper rows see the sky
    assert crop.meta["valid_pixels"] == valid.sum() == len(crop.pixels)
    _all_finite(crop)
    # The view really is grazing: 85 to 90 degrees from the normal on every valid pixel.
    to_cam = camera - f["position"][valid]
    cos = (to_cam @ np.array([0.0, 1.0, 0.0])) / np.linalg.norm(to_cam, axis=-1)
    angle = np.degrees(np.arccos(cos))
    assert angle.min() > 84.5 and angle.max() > 89.5 and np.all(angle < 90.0)
    n = f["normal"][valid]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(n, np.broadcast_to([0.0, 1.0, 0.0], n.shape), atol=1e-5)
    np.testing.assert_allclose(crop.group["vertex_normal"][:], f["normal"][tuple(crop.pixels.T)],
                               atol=1e-6)
    # Every direction of the (flat) hemisphere sees the sky of radiance 1, nothing else.
    np.testing.assert_allclose(crop.gt(slice(None)), 1.0, rtol=2e-3)


# 4: uncovered hemispheres ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def corner_run(mi, tmp_path_factory):
    """(run folder, manifest, the crop) of the corner scene."""
    d = tmp_path_factory.mktemp("corner")
    m = _manifest({"corner": corner(d / "scene")})
    assert _run(ScenegenStage(), m, d / "run").failed == {}
    return d / "run", m, _groundtruth(m, d / "run")["corner.v000.c0"]


def _below(pixel_normal: np.ndarray, tile_normal: np.ndarray, u0, u1, v0, v1,
           margin: float = 0.05) -> np.ndarray:
    """Which square regions ``[u0, u1] x [v0, v1]`` (arrays, tile frame) lie entirely below the
    pixel's surface: checked on a 9 x 9 grid of each (its corners and centre included), with a
    margin for the curvature of the map in between."""
    t = np.linspace(0.0, 1.0, 9)
    u0, u1, v0, v1 = (np.asarray(x, np.float64)[..., None, None] for x in (u0, u1, v0, v1))
    u = u0 + (u1 - u0) * t[:, None]
    v = v0 + (v1 - v0) * t[None, :]
    u, v = np.broadcast_arrays(u, v)
    w = to_world(np.stack(square_to_local(u, v), -1), np.asarray(tile_normal, np.float64))
    return (w @ np.asarray(pixel_normal, np.float64)).max(axis=(-2, -1)) < -margin


def test_uncovered_hemisphere_cells_are_zero(corner_run):
    _, _, crop = corner_run
    _all_finite(crop)
    g = crop.resolution
    tiles = np.asarray(crop.group["tile_normals"][:])
    tile_of = np.asarray(crop.group["tile_of_pixel"][:])
    normals = np.asarray(crop.group["vertex_normal"][:])
    floor = normals[:, 1] > 0.99
    wall = normals[:, 2] > 0.99
    assert floor.any() and wall.any() and np.all(floor | wall)
    mixed = [t for t in np.unique(tile_of)
             if floor[tile_of == t].any() and wall[tile_of == t].any()]
    assert mixed, "no tile spans the corner"
    fields = crop.gt(slice(None))
    stderr = crop.gt_stderr(slice(None))
    i = np.arange(g)
    cell = (i[:, None] / g, (i[:, None] + 1) / g, i[None, :] / g, (i[None, :] + 1) / g)
    buffers = [crop.buffer(spb, depth) for spb, depth in crop.buffers()]
    tested = tested_blocks = 0
    uncovered = set()
    for p in range(len(normals)):
        n, frame = normals[p], tiles[tile_of[p]]
        below = _below(n, frame, *cell)
        tested += int(below.sum())
        if below.any():
            uncovered.add(int(tile_of[p]))
        np.testing.assert_array_equal(fields[p][below], 0.0, err_msg=f"pixel {p}")
        np.testing.assert_array_equal(stderr[p][below], 0.0, err_msg=f"pixel {p}")
        assert fields[p][~below].max() > 0.1  # the sky is seen above the surface
        # The sparse sample buffers: children blocks entirely below carry no radiance either.
        for buf in buffers:
            ids = buf.parents[tile_of[p]]
            ids = ids[ids[:, 0] >= 0]
            blocks = _below(n, frame, *B.block_bounds(*B.children(*ids.T)))
            tested_blocks += int(blocks.sum())
            np.testing.assert_array_equal(buf.mean[p][: len(ids)][blocks], 0.0)
            np.testing.assert_array_equal(buf.var[p][: len(ids)][blocks], 0.0)
    assert tested > 1000 and tested_blocks > 100
    assert uncovered <= {int(t) for t in mixed}  # a pixel of a flat tile has nothing below


# 5: a renderer NaN fails the task, nothing is written -----------------------------------------

@pytest.mark.parametrize(("where", "bad"), [("trace_fields", float("nan")),
                                            ("trace_buffers", float("inf"))])
def test_renderer_non_finite_fails_the_task(corner_run, tmp_path, monkeypatch, where, bad):
    from pipeline.render.tracer import IncidentRadianceTracer

    src, m, _ = corner_run
    root = _fresh_root(src, tmp_path / "run")
    original = IncidentRadianceTracer.radiance
    calls = []

    def poisoned(self, p, n, w, active, sampler):
        out = original(self, p, n, w, active, sampler)
        if sys._getframe(1).f_code.co_name != where:  # poison only the GT or only the buffers
            return out
        calls.append(where)
        dr, mi = self._dr, self._mi
        lane = dr.arange(mi.UInt32, dr.width(out))
        return dr.select(lane % 97 == 0, mi.Color3f(bad), out)

    monkeypatch.setattr(IncidentRadianceTracer, "radiance", poisoned)
    report = _run(GroundtruthStage(), m, root)
    tid = "corner.v000.c0"
    assert calls and report.ran == 0 and set(report.failed) == {tid}
    err = report.failed[tid]
    assert err.startswith("RuntimeError") and "non-finite" in err and tid in err
    assert ("GT field" if where == "trace_fields" else "buffer") in err
    stage_dir = root / "groundtruth"
    assert [p.name for p in stage_dir.iterdir() if p.is_dir()] == []  # no folder, no temp
    index = json.loads((stage_dir / "index.json").read_text())
    assert index["tasks"] == {} and index["failed"] == [tid]
    # Without the fault the same task completes.
    monkeypatch.undo()
    report = _run(GroundtruthStage(), m, root)
    assert report.failed == {} and report.ran == 1
    assert list(StageOutputs.load(root, "groundtruth").tasks) == [tid]


# 6: crops with nothing to guide ---------------------------------------------------------------

def test_emitter_and_background_only_crops(mi, tmp_path):
    m = _manifest({"emitter": emitter_only(tmp_path / "emitter"),
                   "background": background_only(tmp_path / "background")})
    root = tmp_path / "run"
    assert _run(ScenegenStage(), m, root).failed == {}
    crops = _groundtruth(m, root)
    assert sorted(crops) == ["background.v000.c0", "emitter.v000.c0"]
    g = GT["gt_resolution"]
    for tid, crop in crops.items():
        assert crop.meta["valid_pixels"] == 0, tid
        assert crop.meta["pixels"] == 16 * 16
        f = crop.features
        assert f["mask"].shape == (16, 16) and not f["mask"].any()
        assert not f["valid_fraction"].any()
        for layer in f.values():
            assert np.isfinite(layer).all()
        assert crop.pixels.shape == (0, 2)
        assert crop.group["tile_of_pixel"].shape == (0,)
        assert crop.group["vertex_position"].shape == (0, 3)
        assert crop.group["gt"].shape == (0, g, g, 3)
        assert crop.gt(slice(None)).shape == (0, g, g, 3)
        assert crop.group["gt_scale"].shape == (0,)
        assert not np.asarray(crop.group["tile_valid"][:]).any()
        for spb, depth in crop.buffers():
            buf = crop.buffer(spb, depth)
            assert buf.mean.shape[0] == 0 and buf.var.shape[0] == 0
            np.testing.assert_array_equal(buf.radiance_grad, 0.0)
        assert crop.meta["rays"]["gt"] == 0 and crop.meta["rays"]["buffers"] == 0
        assert crop.meta["gt_rel_stderr_irradiance"] == {"median": None, "p90": None}
    # The emitter crop saw the light: it is recorded as emitted radiance, not as a field.
    np.testing.assert_allclose(crops["emitter.v000.c0"].features["emitted"], 2.0, rtol=1e-5)
    card = json.loads((root / "groundtruth" / "card.json").read_text())
    assert card["tasks"] == 2 and card["valid_pixels"] == 0
    assert card["rays"]["gt"] == 0 and card["rays"]["buffers"] == 0
    assert card["scenes"] == {
        s: {"split": "train", "crops": 1, "valid_pixels": 0,
            "median_rel_stderr_irradiance": None}
        for s in ("background", "emitter")}
    # No block to measure the GT's error on: every depth says so (no numbers).
    for e in card["gt_rel_stderr_by_depth"].values():
        assert e["blocks"] == 0 and e["median"] is None and e["weighted_mean"] is None
    assert "tasks (variant x crop): 2, valid pixels: 0" in (
        root / "groundtruth" / "card.md").read_text()


# Regressions of bugs found while writing these tests ---------------------------------------

def test_one_sample_per_cell_has_no_error_estimate(grazing_run, tmp_path):
    src, m, _ = grazing_run
    root = _fresh_root(src, tmp_path / "run")
    m1 = m.model_copy(update={"groundtruth": m.groundtruth.model_copy(
        update={"gt_samples_per_cell": 1})})
    crop = _groundtruth(m1, root)["grazing.v000.c0"]
    assert crop.gt_stderr(0) is None and crop.meta["valid_pixels"] > 0
    assert crop.meta["gt_rel_stderr_irradiance"] == {"median": None, "p90": None}
    np.testing.assert_allclose(crop.gt(slice(None)), 1.0, rtol=2e-3)


def test_huge_but_finite_radiance_is_stored_finite_or_reported(mi, tmp_path):
    m = _manifest({"room": tiny_light_room(tmp_path / "scene", 1e20)})
    root = tmp_path / "run"
    assert _run(ScenegenStage(), m, root).failed == {}
    report = _run(GroundtruthStage(), m, root)
    for err in report.failed.values():
        assert "non-finite" in err, err
    for folder in StageOutputs.load(root, "groundtruth").tasks.values():
        _all_finite(open_crop(folder))
