"""Manifest validation: the shipped manifests, one-line errors, seeds."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.manifest import load_manifest, parse_manifest
from pipeline.manifest.schema import eval_base_scene
from pipeline.seeds import task_rng, task_seed_sequence, uint32_seed


@pytest.mark.parametrize("name", sorted(p.name for p in (Path(__file__).resolve().parents[2]
                                                          / "manifests").glob("*.yaml")))
def test_every_shipped_manifest_validates(repo_root, name):
    m = load_manifest(repo_root / "manifests" / name)
    if name.startswith(("learned", "applications-", "applications.")):
        # The learned tables run in the paper's regime; the 32-px tables are smoke's.
        e = m.eval
        assert e.width >= 256 and e.repeats == 5 and e.budget_spp
        assert e.budget_spp == ([350, 1400] if name.startswith("learned") else [16, 64])


def test_shipped_manifests_validate(repo_root):
    smoke = load_manifest(repo_root / "manifests" / "smoke.yaml")
    paper = load_manifest(repo_root / "manifests" / "paper.yaml")
    assert smoke.name == "smoke" and paper.name == "paper"
    assert paper.hierarchy.tile_size == 25 and paper.hierarchy.max_depth == 5
    assert paper.hierarchy.max_samples_per_block == 16 and paper.hierarchy.max_actions == 100
    assert paper.groundtruth.gt_resolution == 256
    assert paper.groundtruth.samples_per_block == [1, 2, 4, 8, 16]
    assert paper.groundtruth.block_depths == [1, 2, 3, 4, 5]
    assert len(paper.scenegen.scenes) >= 20
    assert 280 <= sum(e.variants for e in paper.scenegen.scenes) <= 320
    from pipeline.scenegen.base import BASE_SCENES

    assert {e.base for e in paper.scenegen.scenes} <= set(BASE_SCENES)
    assert len(smoke.scenegen.scenes) == 2 and all(e.variants == 2 for e in smoke.scenegen.scenes)
    r = paper.networks.r
    assert (r.image_layers, r.image_kernels, r.image_kernel_size) == (6, 100, 5)
    assert (r.direction_layers, r.direction_kernels, r.direction_kernel_size) == (3, 50, 3)
    assert paper.networks.q.conv_kernels == 50 and paper.networks.q.conv_layers == 2


CASES = [
    ("name: x\nseed: 1\nhierarchy:\n  tile_size: -3\n", "hierarchy.tile_size = -3"),
    ("name: x\nseed: 1\nrender:\n  varient: llvm\n", "render.varient: unknown key"),
    ("name: x\nseed: 1\nbogus: 3\n", "bogus: unknown key"),
    ("name: x\nseed: 1\nrender: [\n", ":4:1: YAML syntax error"),
    ("name: x\nseed: 1\nseed: 2\n", "duplicate key 'seed'"),
    ("name: x\n", "seed: missing required field"),
    ("- 1\n- 2\n", "expected a mapping"),
    ("name: x\nseed: 1\ngroundtruth:\n  gt_resolution: 100\n", "must be a power of 4"),
    ("name: x\nseed: 1\nhierarchy:\n  max_depth: 2\n", "deeper than hierarchy.max_depth 2"),
    ("name: x\nseed: 1\nrender:\n  variant: optix\n", "render.variant = 'optix'"),
    ("name: x\nseed: abc\n", "seed = 'abc'"),
    ("name: a/b\nseed: 1\n", "name = 'a/b'"),
    ("name: x\nseed: 1\ngroundtruth:\n  samples_per_block: [1, 1]\n", "must be distinct"),
    ("name: x\nseed: 1\nscenegen:\n  scenes:\n    - {base: a, variants: -1}\n",
     "scenegen.scenes.0.variants = -1"),
    ("name: x\nseed: 1\nscenegen:\n  scenes:\n    - {base: a, variants: 1}\n"
     "    - {base: a, variants: 2}\n", "base scene names must be unique"),
    ("name: x\nseed: 1\nscenegen:\n  randomize:\n    lights: {intensity_log10: [2, 1]}\n",
     "intensity_log10: the range [2.0, 1.0] is empty"),
    ("name: x\nseed: 1\nscenegen:\n  randomize:\n    textures: {patterns: [plaid]}\n",
     "scenegen.randomize.textures.patterns.0 = 'plaid'"),
    ("name: x\nseed: 1\ngroundtruth:\n  block_depths: [1, 3]\n", "must be 1, 2, ..., D"),
    ("name: x\nseed: 1\ntrain_r:\n  prior_samples: [4, 0]\n", "prior_samples must be > 0"),
]

ROOT = Path(__file__).resolve().parents[2]
SCENES = ("scenegen:\n  scenes:\n    - {base: box-room, variants: 1}\n"
          "    - {base: slit-room, variants: 1}\n    - {base: x/y/scene.xml, variants: 1}\n")
SPLIT_CASES = [
    ("groundtruth:\n  splits: {train: [box-room], test: [box-room]}\n",
     "groundtruth.splits: base scene 'box-room' is listed in both train and test"),
    ("groundtruth:\n  splits: {validation: [slit-room, slit-room]}\n",
     "base scene 'slit-room' is listed twice in validation"),
    ("groundtruth:\n  splits: {test: [slit-rom]}\n",
     "groundtruth.splits.test: unknown base scene(s) ['slit-rom'] (the base scenes of "
     "scenegen.scenes: box-room, slit-room, y)"),
    ("groundtruth:\n  splits: {holdout: [box-room]}\n", "groundtruth.splits.holdout: unknown key"),
    # Eval scenes may never be trained on: listed in train, or not listed (train by default).
    ("groundtruth:\n  splits: {train: [slit-room]}\neval:\n  scenes: [slit-room.v000]\n",
     "eval.scenes ['slit-room.v000']: their base scene(s) ['slit-room'] are in the train split"),
    ("eval:\n  scenes: [box-room.base, slit-room.v003, cornell-box]\n",
     "eval.scenes ['box-room.base', 'slit-room.v003']: their base scene(s) ['box-room', "
     "'slit-room'] are in the train split"),
    ("groundtruth:\n  splits: {test: [box-room, slit-room]}\neval:\n  scenes: [./x/y/scene.xml]\n",
     "eval.scenes ['./x/y/scene.xml']: their base scene(s) ['y'] are in the train split"),
]


@pytest.mark.parametrize(("text", "expected"), SPLIT_CASES)
def test_split_errors_are_one_line_exit_2(tmp_path, repo_root, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nseed: 1\n" + SCENES + text)
    with pytest.raises(InputError) as e:
        load_manifest(path)
    assert expected in str(e.value) and "\n" not in str(e.value)
    r = subprocess.run([sys.executable, "-m", "pipeline", "validate", "--manifest", str(path)],
                       capture_output=True, text=True, cwd=repo_root)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and "Traceback" not in r.stderr


def test_splits_assign_base_scenes():
    m = parse_manifest({
        "name": "x", "seed": 1,
        "scenegen": {"scenes": [{"base": b, "variants": 1} for b in
                                ("box-room", "slit-room", "stairs")]},
        "groundtruth": {"splits": {"validation": ["stairs"], "test": ["slit-room"]}},
        "eval": {"scenes": ["slit-room.v000", "stairs.base", "cornell-box"]}})
    s = m.groundtruth.splits
    assert [s.split_of(n) for n in ("box-room", "slit-room", "stairs")] == [
        "train", "test", "validation"]
    assert eval_base_scene("slit-room.v012", m.scenegen.scenes) == "slit-room"
    assert eval_base_scene("cornell-box", m.scenegen.scenes) is None
    assert eval_base_scene("slit-room.v0x", m.scenegen.scenes) is None
    # The shipped smoke manifest: slit-room (eval's scene) is test, box-room train.
    smoke = load_manifest(ROOT / "manifests" / "smoke.yaml")
    assert smoke.groundtruth.splits.split_of("slit-room") == "test"
    assert smoke.groundtruth.splits.split_of("box-room") == "train"


@pytest.mark.parametrize(("text", "expected"), CASES)
def test_bad_manifest_errors_name_file_field_value(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        load_manifest(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg


def test_missing_file():
    with pytest.raises(InputError, match="not found"):
        load_manifest("/nonexistent/m.yaml")


def test_cli_bad_manifest_is_one_line_exit_2(tmp_path, repo_root):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nseed: 1\nrunner:\n  workers: 0\n")
    r = subprocess.run([sys.executable, "-m", "pipeline", "run", "--manifest", str(path)],
                       capture_output=True, text=True, cwd=repo_root)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "runner.workers = 0" in lines[0] and "Traceback" not in r.stderr


def test_seeds_derive_from_manifest_seed_and_identity():
    a = task_rng(7, "groundtruth", "scene.1", "crop-0").random(4)
    b = task_rng(7, "groundtruth", "scene.1", "crop-0").random(4)
    c = task_rng(7, "groundtruth", "scene.1", "crop-1").random(4)
    d = task_rng(8, "groundtruth", "scene.1", "crop-0").random(4)
    assert np.array_equal(a, b) and not np.allclose(a, c) and not np.allclose(a, d)
    assert uint32_seed(7, "x") == uint32_seed(7, "x") != uint32_seed(7, "y")
    # Identity is hashed, not concatenated: ("ab", "c") and ("a", "bc") differ.
    assert task_seed_sequence(1, "ab", "c").spawn_key != task_seed_sequence(1, "a", "bc").spawn_key
    # Stable across runs and machines (a fixed expected value).
    assert uint32_seed(0, "stable") == 1184652268
    assert task_rng(0, "stable").integers(1 << 30) == 920039396
