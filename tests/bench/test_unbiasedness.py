"""bench unbiasedness: pt against pt with the report's test, JSON out (DESIGN.md section 8)."""

from __future__ import annotations

import json

import pytest


def test_false_alarm_bench_on_the_cornell_box(mi, tmp_path):
    from pipeline.bench.unbiasedness import bench_unbiasedness, family_p
    from pipeline.eval.metrics import parse_unbiasedness_configs, unbiasedness_config_name

    tests = parse_unbiasedness_configs("4:rgb,8:lum:floor")
    assert tests == [(4, False, False), (8, True, True)]
    assert [unbiasedness_config_name(t) for t in tests] == ["4:rgb", "8:lum:floor"]
    for bad in ("4", "x:rgb", "4:hsv", "4:rgb:floors", "0:lum"):
        with pytest.raises(ValueError, match="BLOCK"):
            parse_unbiasedness_configs(bad)
    r = bench_unbiasedness("cornell-box", tmp_path / "scene", tmp_path / "cache", width=16,
                           reference_spp=512, seeds=6, rounds=8, spp_round=32, tests=tests)
    json.dumps(r, allow_nan=False)
    assert set(r["configs"]) == {"4:rgb", "8:lum:floor"}
    for c in r["configs"].values():
        assert c["tests"] == 6 and c["rejected"] == 0  # an easy scene: pt passes against pt
        assert 0.0 <= c["rate_ci95"][0] <= c["rate_ci95"][1] <= 1.0
        assert c["family_p_below"]["0.5"] <= 1.0
    assert r["configs"]["4:rgb"]["blocks"] == 16 * 3 and r["configs"]["8:lum:floor"]["blocks"] == 4
    assert abs(family_p({"blocks": 10, "min_p": 0.01}) - (1 - 0.99 ** 10)) < 1e-12
