"""The fast preview and the irradiance image in the evaluation: the names, the rows and the
plots of each application, the references, the tests of the unbiased ones, and OIDN missing."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from pipeline.manifest.method_names import APPLICATIONS, parse_method_name


def test_application_names_parse_and_make_their_methods():
    from pipeline.eval.applications import FieldApplication, MonteCarlo, Oidn
    from pipeline.eval.registry import make_method

    kinds = {"ours": FieldApplication, "oracle": FieldApplication, "oidn": Oidn,
             "mc": MonteCarlo}
    for app, names in APPLICATIONS.items():
        for name in names:
            parsed = parse_method_name(name)
            assert parsed.application == app
            m = make_method(name)
            assert isinstance(m, kinds[parsed.kind]) and m.name == name
            assert m.application == app
    ind = parse_method_name("oracle-irradiance-indirect")
    assert (ind.kind, ind.application, ind.tokens) == ("oracle", "irradiance", ("indirect",))
    m = make_method("ours-preview-indirect")
    assert isinstance(m, FieldApplication) and m.indirect and m.name == "ours-preview-indirect"
    for bad in ("pt-preview-indirect", "oidn-irradiance-indirect", "ours-indirect"):
        with pytest.raises(ValueError):
            parse_method_name(bad)
    assert parse_method_name("pt").application == "render"
    assert parse_method_name("oracle-d2").kind == "oracle"  # not an application's oracle
    with pytest.raises(ValueError):
        parse_method_name("ours-glossy")


def _cli(repo_root, *args, env=None):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=repo_root,
                          capture_output=True, text=True, env=env)


@pytest.mark.slow
def test_eval_scene_runs_both_applications(repo_root, tmp_path):
    out = tmp_path / "out"
    methods = ",".join(APPLICATIONS["preview"] + APPLICATIONS["irradiance"])
    r = _cli(repo_root, "eval-scene", "--scene", "cornell-box", "--out", str(out),
             "--budgets", "3", "--width", "16", "--height", "16", "--reference-spp", "1024",
             "--max-depth", "4", "--cache", str(tmp_path / "cache"), "--repeats", "1",
             "--methods", methods, "--no-progress")
    assert r.returncode == 0, r.stderr
    rep = json.loads((out / "report.json").read_text())
    apps = rep["applications"]
    assert set(apps) == {"preview", "irradiance"}
    assert apps["preview"]["baseline"] == "pt-preview"
    assert apps["irradiance"]["baseline"] == "mc-irradiance"
    assert apps["irradiance"]["reference"]["spp"] == 1024
    assert set(rep["methods"]) == set(APPLICATIONS["preview"] + APPLICATIONS["irradiance"])
    # The unbiased Monte Carlo images are tested against their own references; the biased
    # ones are not tested.
    assert set(rep["unbiasedness"]) == {"pt-preview", "mc-irradiance"}
    assert rep["unbiasedness"]["mc-irradiance"]["passed"]
    ours = rep["methods"]["ours-irradiance"][0]
    assert ours["learned"]["steps"] > 0 and ours["time_s"] >= ours["learned"]["total_s"]
    oidn = rep["methods"]["oidn-preview"][0]
    assert oidn["denoise_s"] > 0 and oidn["raw_rmse"] > 0
    # the oracle (the GT on the partition) is far closer than the learned field's bias allows
    # to be judged here, but it must be a sane image of the same quantity
    assert rep["methods"]["oracle-irradiance"][0]["rmse"] < 0.1
    for f in ["error_vs_time_preview.png", "error_vs_time_irradiance.png",
              "images/reference-irradiance.exr", "errors/ours-preview.png",
              "errors/oidn-irradiance.png", "images/oracle-preview.png"]:
        assert (out / f).is_file(), f
    md = (out / "report.md").read_text()
    assert "ratio to mc-irradiance" in md and "ratio to pt-preview" in md


def test_the_oidn_methods_say_why_they_cannot_run(mi):
    from pipeline.eval.applications import MethodUnavailable, Oidn
    from pipeline.eval.context import EvalContext
    from tests.render.cornell import cornell

    ec = EvalContext(mi, cornell(mi, "cornell", 8), 4, 0, (4, 4))
    ec.shared["oidn:error"] = "Open Image Denoise (pyoidn) is unavailable: ImportError: x"
    with pytest.raises(MethodUnavailable, match="pyoidn"):
        Oidn("preview").run(ec, 1.0, seed=1)


def test_the_evaluation_goes_on_without_oidn(mi, tmp_path, monkeypatch, capsys):
    """pyoidn failing to load: the oidn methods are listed as not run, with the reason, on one
    stderr line; the rest of the report is written."""
    import pipeline.render.denoise as dn
    from pipeline.eval.scene_eval import SceneRun, evaluate_scene
    from pipeline.manifest.schema import EvalConfig

    monkeypatch.setattr(dn, "oidn_error", lambda: "Open Image Denoise (pyoidn) is "
                        "unavailable: OSError: libOpenImageDenoise.so: cannot open")
    o = EvalConfig(width=8, height=8, budgets=[0.5], repeats=1, reference_spp=64, max_depth=3,
                   methods=["oidn-preview", "pt-preview"])
    rep = evaluate_scene("cornell-box", tmp_path / "out", o, SceneRun(progress=False), None)
    assert set(rep["methods"]) == {"pt-preview"}
    assert "pyoidn" in rep["unavailable"]["oidn-preview"]
    err = [x for x in capsys.readouterr().err.splitlines() if "oidn-preview" in x]
    assert len(err) == 1 and "the other methods go on" in err[0]
    assert "not run: oidn-preview" in (tmp_path / "out" / "report.md").read_text()
