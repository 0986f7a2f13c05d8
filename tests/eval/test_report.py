"""The report of one scene: report.json, report.md and the figures (DESIGN.md section 8)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.eval.metrics import Rounds, rmse, rmse_estimate, rmse_trimmed, unbiasedness_test
from pipeline.eval.report import (
    ENTRY_KEYS,
    GUIDE_PX,
    MethodResult,
    ReferenceResult,
    build_report,
    write_report,
)
from pipeline.storage.exr import read_layer

W, H = 16, 12
BUDGETS = (1.0, 2.0, 4.0)
PIXEL = (5, 7)  # (x, y)


def _png_size(path):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        spec = inp.spec()
        return spec.width, spec.height, spec.nchannels
    finally:
        inp.close()


@pytest.fixture(scope="module")
def case():
    rng = np.random.default_rng(0)
    ref_rounds = Rounds(rng.gamma(4.0, 0.25, size=(4, H, W, 3)) * 0.5)
    reference = ref_rounds.mean
    images, results, unbiased = {}, [], {}
    noise = {"pt": 0.3, "ours": 0.1, "broken": 0.2}
    for name, sigma in noise.items():
        for i, budget in enumerate(BUDGETS):
            image = reference * (1 + rng.normal(0, sigma / 2**i, size=reference.shape))
            if name == "broken":
                image[2, 3, 1] = np.nan
            extra = {"passes": i + 1, "alpha": np.float32(0.5)} if name == "ours" else {}
            results.append(MethodResult(name, budget, budget * 1.05, 4 * 2**i,
                                        rmse(image, reference), rmse_trimmed(image, reference),
                                        extra))
        images[name] = image
        if name != "pt":
            rounds = Rounds(reference * rng.gamma(8.0, 1 / 8.0, size=(3, H, W, 3)))
            unbiased[name] = unbiasedness_test(rounds, ref_rounds, block=4)
    guides = {"ours": rng.uniform(0, 2, size=(8, 8)), "broken": np.zeros((8, 8))}
    guides["broken"][0, 0] = 5.0
    report = build_report("toy", ReferenceResult(4096, rmse_estimate(ref_rounds)),
                          results[::-1], unbiased, resolution=(W, H), max_depth=5, pixel=PIXEL)
    return report, images, reference, guides, results


def test_report_structure(case):
    report, _, _, _, results = case
    assert set(report) == {"scene", "reference", "methods", "unbiasedness", "budgets",
                           "resolution", "max_depth", "pixel"}
    assert report["scene"] == "toy" and report["resolution"] == [W, H]
    assert report["max_depth"] == 5 and report["pixel"] == list(PIXEL)
    assert set(report["reference"]) == {"spp", "rmse_estimate"}
    assert report["budgets"] == list(BUDGETS)
    assert list(report["methods"]) == ["broken", "ours", "pt"]  # order of first appearance
    for name, entries in report["methods"].items():
        assert [e["budget_s"] for e in entries] == list(BUDGETS)
        extra = {"passes", "alpha"} if name == "ours" else set()
        assert all(set(e) == set(ENTRY_KEYS) | extra for e in entries)
    assert all(e["rmse"] == "inf" and e["rmse_trimmed"] == "inf"
               for e in report["methods"]["broken"])
    assert report["methods"]["ours"][2]["alpha"] == 0.5
    assert set(report["unbiasedness"]) == {"ours", "broken"}
    assert report["unbiasedness"]["ours"]["test"] == "welch-t over pixel blocks"
    # The dataclass round-trips through its entry.
    for r in results:
        entry = next(e for e in report["methods"][r.name] if e["budget_s"] == r.budget_s)
        back = MethodResult.from_json(r.name, entry)
        assert back.to_json() == entry and back.spp == r.spp
        assert back.rmse == r.rmse or (math.isnan(back.rmse) and math.isnan(r.rmse))


def test_build_report_refuses_duplicates_and_bad_names():
    ref = ReferenceResult(16, 0.1)
    dup = [MethodResult("pt", 1.0, 1.0, 4, 0.1, 0.1), MethodResult("pt", 1.0, 1.1, 4, 0.2, 0.2)]
    with pytest.raises(ValueError, match="more than one result"):
        build_report("s", ref, dup)
    for bad in ("reference", "../x", "a b", ".hidden"):
        with pytest.raises(ValueError, match="method name"):
            build_report("s", ref, [MethodResult(bad, 1.0, 1.0, 4, 0.1, 0.1)])
    with pytest.raises(ValueError, match="clash"):
        MethodResult("pt", 1.0, 1.0, 4, 0.1, 0.1, {"spp": 3}).to_json()


def test_write_report(case, tmp_path):
    report, images, reference, guides, _ = case
    written = write_report(tmp_path, report, images, reference, guides, PIXEL)
    text = (tmp_path / "report.json").read_text()
    assert json.loads(text) == written
    assert {k: v for k, v in written.items() if k != "figures"} == report
    assert written["figures"]["nonfinite_pixels"] == {"pt": 0, "ours": 0, "broken": 1}

    names = ["pt", "ours", "broken"]
    for name in names + ["reference"]:
        assert _png_size(tmp_path / "images" / f"{name}.png") == (W, H, 3)
        exr = read_layer(tmp_path / "images" / f"{name}.exr", "rgb")
        expected = reference if name == "reference" else images[name]
        np.testing.assert_array_equal(exr, np.nan_to_num(expected.astype(np.float32), nan=0.0))
    for name in names:
        assert _png_size(tmp_path / "errors" / f"{name}.png") == (W, H, 3)
    for name in guides:
        assert _png_size(tmp_path / "guides" / f"{name}.png") == (GUIDE_PX, GUIDE_PX, 3)
    assert not (tmp_path / "guides" / "pt.png").exists()
    width, height, _ = _png_size(tmp_path / "error_vs_time.png")
    assert width > 300 and height > 200

    md = (tmp_path / "report.md").read_text()
    pt = {e["budget_s"]: e["rmse"] for e in report["methods"]["pt"]}
    ours = " | ".join(f"{e['rmse']:.3g} ({e['rmse'] / pt[e['budget_s']]:.3g})"
                      for e in report["methods"]["ours"])
    assert "rMSE at equal time (ratio to pt)" in md
    assert "| method | 1 s | 2 s | 4 s |" in md
    assert f"| ours | {ours} |" in md
    assert "| pt | " + " | ".join(f"{v:.3g} (1)" for v in pt.values()) + " |" in md
    assert "| broken | inf (inf) | inf (inf) | inf (inf) |" in md
    assert "(images/ours.png)" in md and "(guides/ours.png)" in md and "(errors/pt.png)" in md
    assert "4096 spp" in md
    leftovers = [p for p in tmp_path.rglob("*") if ".tmp" in p.name]
    assert leftovers == []


def test_write_report_checks_before_writing(case, tmp_path):
    report, images, reference, guides, _ = case
    bad = dict(images, pt=images["pt"][:, :-1])
    with pytest.raises(ValueError, match="shape"):
        write_report(tmp_path, report, bad, reference, guides, PIXEL)
    with pytest.raises(ValueError, match="pixel"):
        write_report(tmp_path, report, images, reference, guides, (W, 0))
    with pytest.raises(ValueError, match="negative or non-finite"):
        write_report(tmp_path, report, images, reference, {"ours": -np.ones((4, 4))}, PIXEL)
    assert list(tmp_path.iterdir()) == []


def test_budget_heads_name_path_tracer_samples_where_the_report_has_them():
    from pipeline.eval.report.data import budget_heads

    assert budget_heads({"budgets": [5.0, 20.0]}, [5.0, 20.0]) == ["5 s", "20 s"]
    rep = {"budget_spp": {"spp": [350, 1400], "seconds": [22.05, 88.2]}}
    assert budget_heads(rep, [22.05, 88.2]) == ["350 spp (22.1 s)", "1400 spp (88.2 s)"]


def test_report_md_says_what_each_gated_method_rendered():
    """report.md's gate table: per method and budget, how many repeats guided and how many went
    to path, each reason once, whether the learned field was built, and the largest share of
    the budget that a path run spent before its rounds; methods without a gate get no row."""
    from pipeline.eval.report.markdown import markdown

    def run(repeat, gate, pre, reason, field=None):
        return {"repeat": repeat, "rmse": 1.0, "rmse_trimmed": 1.0, "spp": 10, "time_s": 10.0,
                "preprocess_s": pre, "gate": gate, "gate_reason": reason,
                **({"learned_field": field} if field else {})}

    reps = [run(0, "path", 0.4, "no headroom", "not built"),
            run(1, "guided", 2.0, "gain beats cost", "Algorithm 2"),
            run(2, "path", 0.2, "no headroom", "not built")]
    entry = {"budget_s": 10.0, "time_s": 10.0, "spp": 10, "rmse": 1.0, **reps[1],
             "repeats": reps}
    pt = {"budget_s": 10.0, "time_s": 10.0, "spp": 12, "rmse": 1.0}
    report = {"scene": "toy", "reference": {"spp": 64, "rmse_estimate": 0.01},
              "budgets": [10.0], "methods": {"pt": [pt], "ours": [entry]}}
    md = markdown(report, ["pt", "ours"], set(), set(), {})
    table = md.split("## What rendered (the gates)")[1].split("\n\n")[1].splitlines()
    assert len(table) == 3 and not any(line.startswith("| pt ") for line in table)
    assert table[2] == ("| ours | guided 1/3, path 2/3: no headroom; gain beats cost; field "
                        "built 1/3 (Algorithm 2); path runs spent up to 4.0 % of the budget "
                        "before rendering |")
