"""Command-line options made from the schema: one flag per field, the schema's defaults and
validation, one-line errors naming the flag."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from pipeline.errors import InputError
from pipeline.manifest import parse_manifest
from pipeline.manifest.options import add_section_options, flag_of, section_from_options
from pipeline.manifest.schema import EvalConfig


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_section_options(p, EvalConfig, exclude=("scenes",))
    return p


def test_every_eval_setting_has_a_flag_and_no_flag_means_the_schema_default():
    p = _parser()
    flags = {a.dest for a in p._actions}
    assert set(EvalConfig.model_fields) - {"scenes"} <= flags
    assert section_from_options(EvalConfig, p.parse_args([])) == EvalConfig()


def test_flags_override_and_parse_like_the_manifest():
    args = _parser().parse_args(["--budgets", "5,20", "--methods", "pt,oracle-d2-L",
                                 "--no-gate", "--max-depth", "6", "--guide-frame", "tile"])
    cfg = section_from_options(EvalConfig, args)
    manifest = parse_manifest({"name": "x", "seed": 0, "eval": {
        "budgets": [5, 20], "methods": ["pt", "oracle-d2-L"], "gate": False, "max_depth": 6,
        "guide_frame": "tile"}})
    assert cfg == manifest.eval
    assert cfg.budgets == [5.0, 20.0] and cfg.gate is False


@pytest.mark.parametrize("argv, flag", [
    (["--max-depth", "-1"], "--max-depth"),  # the manifest refuses it too: one rule
    (["--max-depth", "1"], "--max-depth"),
    (["--budgets", "10,-3"], "--budgets"),
    (["--methods", "pt,pt"], "--methods"),
    (["--alpha-max", "1.0"], "--alpha-max"),
    (["--repeats", "0"], "--repeats"),
    (["--reference-spp", "8"], "--reference-spp"),
])
def test_a_bad_value_is_one_line_naming_the_flag(argv, flag):
    with pytest.raises(InputError) as e:
        section_from_options(EvalConfig, _parser().parse_args(argv))
    assert str(e.value).startswith(f"{flag} = ") and "\n" not in str(e.value)
    name = flag_of(argv[0][2:].replace("-", "_"))
    with pytest.raises(InputError):  # the same value in a manifest is refused as well
        parse_manifest({"name": "x", "seed": 0, "eval": {
            name[2:].replace("-", "_"): _manifest_value(argv[1])}})


def _manifest_value(text: str):
    if "," in text:
        parts = text.split(",")
        return [float(x) if x.lstrip("-").isdigit() else x for x in parts]
    return float(text) if "." in text else int(text)


def test_eval_scene_refuses_an_unbounded_depth_before_any_work(repo_root, tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline", "eval-scene", "--scene", "cornell-box",
                        "--out", str(tmp_path / "o"), "--max-depth", "-1"],
                       capture_output=True, text=True, cwd=repo_root, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: --max-depth = -1: input should be greater than or equal to 2"]
    assert not (tmp_path / "o").exists()
