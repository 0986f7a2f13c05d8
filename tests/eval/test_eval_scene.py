"""``eval-scene`` end to end on a tiny scene: the report's structure, the cache, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pipeline.manifest.method_names import METHODS


def _cli(repo_root, *args):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True,
                          text=True, cwd=repo_root, timeout=900)


@pytest.mark.slow
def test_eval_scene_writes_the_report_and_reuses_the_reference(repo_root, tmp_path):
    out, cache = tmp_path / "out", tmp_path / "cache"
    args = ["eval-scene", "--scene", "cornell-box", "--out", str(out), "--budgets", "0.5,1",
            "--width", "16", "--height", "16", "--reference-spp", "256", "--max-depth", "4",
            "--cache", str(cache), "--repeats", "1", "--no-progress"]
    r = _cli(repo_root, *args)
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["scene"] == "cornell-box"
    assert rep["reference"]["spp"] == 256 and rep["reference"]["rmse_estimate"] > 0
    assert rep["reference"]["cached"] is False
    assert set(rep["methods"]) == set(METHODS)
    for name, entries in rep["methods"].items():
        assert [e["budget_s"] for e in entries] == [0.5, 1.0]
        for e in entries:
            assert e["spp"] >= 2 and e["time_s"] > 0
            assert 0 < e["rmse"] < 1 and 0 < e["rmse_trimmed"] <= e["rmse"] * 1.000001
        test = rep["unbiasedness"][name]
        assert test["false_alarm_rate"] == 0.01 and test["blocks"] > 0
    for f in ["report.md", "error_vs_time.png", "images/reference.exr", "images/pt.png",
              "errors/sdtree.png", "guides/oracle-d3.png", "guides/pt.png", "guides/sdtree.png"]:
        assert (out / f).is_file(), f
    md = (out / "report.md").read_text()
    assert "| oracle-d2 |" in md and "Unbiasedness" in md
    # What the gates measured stays beside the reference for the next evaluation of the scene.
    (costs,) = cache.glob("*.gate.json")
    assert all(k.startswith("gate:") for k in json.loads(costs.read_text()))
    # The reference comes from the cache the second time; repeated runs keep the median.
    r = _cli(repo_root, *args[:-3], "--methods", "pt,sdtree", "--repeats", "3", "--no-progress")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["reference"]["cached"] is True and list(rep["methods"]) == ["pt", "sdtree"]
    for entries in rep["methods"].values():
        for e in entries:
            runs = e["repeats"]
            assert [x["repeat"] for x in runs] == [0, 1, 2]
            assert len({x["rmse"] for x in runs}) == 3  # independent seeds
            assert e["rmse"] == sorted(x["rmse"] for x in runs)[1]
            c = e["comparison"]
            assert c["repeats"] == 3
            assert c["rmse_mean"] == pytest.approx(np.mean([x["rmse"] for x in runs]))
            assert c["rmse_median"] == e["rmse"]
    c = rep["methods"]["sdtree"][-1]["comparison"]
    pt = rep["methods"]["pt"][-1]["comparison"]["rmse_mean"]
    assert c["ratio_of_means"] == pytest.approx(c["rmse_mean"] / pt)
    assert c["interval"][0] <= c["ratio_of_means"] <= c["interval"][1]
    assert c["verdict"] in ("better", "worse", "not resolved")
    # The test pools every repeat's rounds of the last budget.
    assert rep["unbiasedness"]["pt"]["rounds"][0] >= 3 * 2  # at least 2 rounds a run
    md = (out / "report.md").read_text()
    assert "Every run's rMSE ratio" in md and "paired bootstrap interval" in md


def test_eval_scene_budgets_in_path_tracer_samples(repo_root, tmp_path):
    out = tmp_path / "out"
    r = _cli(repo_root, "eval-scene", "--scene", "cornell-box", "--out", str(out),
             "--budget-spp", "64,16", "--width", "16", "--height", "16", "--reference-spp",
             "256", "--max-depth", "4", "--cache", str(tmp_path / "cache"), "--repeats", "1",
             "--methods", "pt", "--no-progress")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    cal = rep["budget_spp"]
    assert cal["spp"] == [16, 64] and cal["round_spp"] == 2
    assert rep["budgets"] == pytest.approx(cal["seconds"])
    assert cal["seconds"][1] == pytest.approx(4 * cal["seconds"][0])
    assert [e["budget_s"] for e in rep["methods"]["pt"]] == pytest.approx(cal["seconds"])
    md = (out / "report.md").read_text()
    assert "| 16 spp (" in md and "| 64 spp (" in md and "budgets in path-tracer samples" in md


@pytest.mark.parametrize("extra, words", [
    (["--scene", "nope.xml"], "nope.xml"),
    (["--scene", "cornell-box", "--methods", "pt,magic"], "magic"),
    (["--scene", "cornell-box", "--budgets", "10,x"], "--budgets"),
    (["--scene", "cornell-box", "--budgets", "0"], "--budgets"),
    (["--scene", "cornell-box", "--budget-spp", "0,16"], "--budget-spp"),
    (["--scene", "cornell-box", "--max-depth", "1"], "--max-depth"),
    (["--scene", "cornell-box", "--repeats", "0"], "--repeats"),
])
def test_eval_scene_bad_input_is_one_line_and_exit_2(repo_root, tmp_path, extra, words):
    r = _cli(repo_root, "eval-scene", "--out", str(tmp_path / "o"), *extra)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0], r.stderr
    assert not (tmp_path / "o" / "report.json").exists()


def test_eval_scene_refuses_a_corrupt_checkpoint_before_rendering(repo_root, tmp_path):
    import shutil

    from pipeline.adaptive.checkpoint import SHIPPED

    folder, cache = tmp_path / "ck", tmp_path / "cache"
    shutil.copytree(SHIPPED, folder)
    q = folder / "q.safetensors"
    q.write_bytes(q.read_bytes()[:1000])
    r = _cli(repo_root, "eval-scene", "--scene", "cornell-box", "--out", str(tmp_path / "o"),
             "--budgets", "1", "--methods", "pt,ours", "--checkpoint", str(folder),
             "--width", "8", "--height", "8", "--cache", str(cache), "--no-progress")
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and str(q) in lines[0], r.stderr
    assert not cache.exists() or not any(cache.rglob("*"))  # no reference was rendered
    assert not (tmp_path / "o" / "report.json").exists()


_NAN_EMITTER = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/>
        </film>
    </sensor>
    <shape type="rectangle">
        <emitter type="area"><rgb name="radiance" value="nan, 1, 1"/></emitter>
    </shape>
</scene>
"""


def test_eval_scene_checks_the_scene_before_rendering(repo_root, tmp_path):
    scene, cache = tmp_path / "nan.xml", tmp_path / "cache"
    scene.write_text(_NAN_EMITTER)
    r = _cli(repo_root, "eval-scene", "--scene", str(scene), "--out", str(tmp_path / "o"),
             "--budgets", "1", "--methods", "pt", "--reference-spp", "16", "--repeats", "2",
             "--width", "16", "--cache", str(cache))
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert str(scene) in lines[0] and "radiance" in lines[0] and "nan" in lines[0], r.stderr
    assert not cache.exists() or not any(cache.rglob("*"))  # no reference was rendered
    assert not (tmp_path / "o" / "report.json").exists()


@pytest.mark.slow
def test_eval_scene_runs_the_learned_methods_with_the_shipped_checkpoint(repo_root, tmp_path):
    """``ours``, ``ours-r-only`` and ``oracle`` with NEE off: rows in the report, their guides
    and ours's partition, the reference's adequacy; a bad checkpoint is one line, exit 2."""
    out = tmp_path / "out"
    args = ["eval-scene", "--scene", "cornell-box", "--out", str(out), "--budgets", "4",
            "--width", "20", "--height", "20", "--reference-spp", "256", "--max-depth", "4",
            "--cache", str(tmp_path / "cache"), "--repeats", "1", "--nee", "off",
            "--ours-max-fraction", "1", "--no-progress"]
    # No gate: measured costs (the headroom probe's, the gate's) would decide on the machine's
    # load whether Algorithm 2 runs.
    r = _cli(repo_root, *args, "--no-gate", "--methods", "pt,oracle,ours,ours-r-only")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    assert set(rep["methods"]) == {"pt", "ours", "ours-r-only", "oracle"}
    assert rep["nee"] == "off" and "adequate" in rep["reference_adequacy"]
    ours = rep["methods"]["ours"][0]
    assert ours["learned"]["steps"] > 0 and ours["headroom_best_ratio"] is None
    assert rep["methods"]["oracle"][0]["partition_of"] == "ours"
    for f in ["ours_partition.png", "guides/ours.png", "guides/oracle.png", "errors/ours.png"]:
        assert (out / f).is_file(), f
    assert "| ours |" in (out / "report.md").read_text()
    r = _cli(repo_root, *args, "--methods", "pt,ours", "--checkpoint", str(tmp_path / "none"))
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "q.safetensors" in lines[0], r.stderr


_SUN = """<scene version="3.0.0">
    <sensor type="perspective"><transform name="to_world">
        <lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/>
        </film></sensor>
    <emitter type="directional"><vector name="direction" x="0" y="0" z="-1"/></emitter>
    <shape type="rectangle"/>
</scene>
"""


def test_eval_scene_refuses_nee_off_with_a_delta_light(repo_root, tmp_path):
    scene = tmp_path / "sun.xml"
    scene.write_text(_SUN)
    r = _cli(repo_root, "eval-scene", "--scene", str(scene), "--out", str(tmp_path / "o"),
             "--budgets", "1", "--methods", "pt", "--nee", "off", "--reference-spp", "16",
             "--width", "8", "--cache", str(tmp_path / "cache"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and "delta emitter" in lines[0], r.stderr
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())
