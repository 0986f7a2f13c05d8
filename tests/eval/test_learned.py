"""The learned methods of the evaluation: ``ours`` runs Algorithm 2 or gets out of the way,
``ours-r-only`` uses uniform blocks, ``oracle`` puts the GT on ours's partition."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.manifest.schema import EvalConfig


@pytest.fixture(scope="module")
def ctx(mi):
    from pipeline.eval.context import EvalContext
    from tests.render.cornell import cornell

    scene = cornell(mi, "cornell", 20)

    def make(**kw):
        return EvalContext(mi, scene, 5, 0, (10, 10), EvalConfig(**kw))

    return make


@pytest.mark.slow
def test_ours_runs_algorithm2_and_counts_it(ctx, monkeypatch):
    import pipeline.eval.learned as learned
    from pipeline.eval.learned import Ours

    # The headroom probe decides on measured times (its own test is below): here it lets
    # Algorithm 2 run whatever the machine's load.
    monkeypatch.setattr(learned, "headroom", lambda ec, seed: {
        "best_ratio": 0.0, "cost_floor": 1.0, "prior": [], "seconds": 0.0})
    ec = ctx(ours_max_fraction=1.0, gate=False)
    run = Ours().run(ec, 6.0, seed=1)
    x = run.extra
    assert x["learned"]["steps"] > 0 and x["learned"]["rays"] > 0
    assert run.preprocess_s >= x["learned"]["total_s"]  # Algorithm 2 is in the method's time
    assert run.time_s >= run.preprocess_s and np.all(np.isfinite(run.image))
    assert 0 < x["alpha_mean"] <= 0.5 and x["samples_per_pixel"] > 16
    # The field's grid is the finest depth the checkpoint reconstructs: 4^d cells a side.
    from pipeline.adaptive.checkpoint import load_checkpoint

    side = 4 ** load_checkpoint().limits.max_depth
    assert ec.shared["ours:field"].values.shape == (400, side * side)
    assert ec.shared["ours:seconds_per_pixel"] > 0


def test_ours_gets_out_of_the_way_when_it_cannot_pay(ctx):
    from pipeline.eval.learned import Ours

    ec = ctx(ours_max_fraction=0.01)
    run = Ours().run(ec, 1.0, seed=1)
    assert run.extra["gate"] == "path" and "predicted" in run.extra["gate_reason"]
    assert "ours:field" not in ec.shared  # Algorithm 2 did not run


def test_the_headroom_probe_runs_once_a_scene(ctx, monkeypatch):
    """A scene's headroom is measured on its first run; the later runs decide from it, with no
    probe (here it says no: every run renders with path)."""
    import pipeline.eval.learned as learned
    from pipeline.eval.learned import Ours

    calls = []

    def probe(ec, seed):
        calls.append(seed)
        return {"best_ratio": 1.0, "cost_floor": 1.0, "prior": [], "seconds": 0.5}

    monkeypatch.setattr(learned, "headroom", probe)
    monkeypatch.setattr(Ours, "_predicted_s", lambda self, ec: 0.0)  # Algorithm 2 would fit
    ec = ctx(ours_max_fraction=1.0)
    first = Ours().run(ec, 0.5, seed=1)
    second = Ours().run(ec, 0.5, seed=2)
    assert calls == [1]
    assert first.extra["gate"] == second.extra["gate"] == "path"
    assert not first.extra["headroom_cached"] and first.extra["headroom_s"] == 0.5
    assert second.extra["headroom_cached"] and second.extra["headroom_s"] == 0.0
    assert "ours:field" not in ec.shared


def test_the_headroom_must_pay_for_the_field(ctx, monkeypatch):
    """A perfect guide that would keep 0.8 of the variance at cost 1 gains 20 %: enough where
    the field is free, not where it is predicted to take 20 % of the budget (0.8 / 0.8 = 1 >
    0.9). Then Algorithm 2 is not run, and the reason says how much of the budget was left."""
    import pipeline.eval.learned as learned
    from pipeline.eval.learned import Ours

    monkeypatch.setattr(learned, "headroom", lambda ec, seed: {
        "best_ratio": 0.8, "cost_floor": 1.0, "prior": [], "seconds": 0.0})
    monkeypatch.setattr(learned, "learned_run", lambda *a, **k: (_ for _ in ()).throw(
        AssertionError("Algorithm 2 ran")))
    monkeypatch.setattr(Ours, "_predicted_s", lambda self, ec: 0.2)
    ec = ctx(ours_max_fraction=1.0)
    run = Ours().run(ec, 1.0, seed=1)
    assert run.extra["gate"] == "path" and run.extra["learned_field"] == "not built"
    assert "80% of the budget" in run.extra["gate_reason"]
    monkeypatch.setattr(Ours, "_predicted_s", lambda self, ec: 0.0)
    with pytest.raises(AssertionError, match="Algorithm 2 ran"):
        Ours().run(ec, 1.0, seed=2)  # free: the same headroom is worth the field


def test_r_only_uses_uniform_blocks(ctx):
    from pipeline.eval.learned import learned_run

    out = learned_run(ctx(r_only_spb=2), seed=2, uniform_spb=2)
    f = out["field"]
    assert out["times"]["steps"] == 0 and np.all(f.leaves == 16)
    assert np.allclose(f.samples[f.valid], 32)


@pytest.mark.slow
def test_oracle_is_the_gt_on_ours_partition(ctx):
    from pipeline.adaptive.guide import partition_values
    from pipeline.eval.learned import LearnedOracle

    ec = ctx(oracle_spl=1)
    oracle = LearnedOracle()
    g = oracle.guide(ec)  # no ours run yet: it runs Algorithm 2 itself, not timed
    field, ours_alpha = ec.shared["ours:field"], ec.shared["ours:alpha"]
    assert np.allclose(g.values, partition_values(field, ec.shared["oracle:gt"]))
    assert np.array_equal(g.alpha, ours_alpha.alpha)
    assert g.values[field.valid].sum() > 0


def test_learned_method_names_parse():
    from pipeline.manifest.method_names import parse_method_name

    assert parse_method_name("ours").kind == "ours"
    assert parse_method_name("ours-r-only").kind == "ours-r-only"
    assert parse_method_name("oracle").kind == "learned-oracle"
    assert parse_method_name("oracle-d2").kind == "oracle"  # the uniform oracles stay apart
    for bad in ("ours-x", "oracle-d4", "Ours"):
        with pytest.raises(ValueError):
            parse_method_name(bad)


def test_reference_adequacy():
    from pipeline.eval.report import MethodResult
    from pipeline.eval.scene_eval import reference_adequacy

    res = [MethodResult("pt", 10.0, 10.0, 100, 0.02, 0.02),
           MethodResult("ours", 10.0, 10.0, 100, 0.01, 0.01),
           MethodResult("pt", 1.0, 1.0, 10, 0.001, 0.001)]  # another budget: not counted
    ok = reference_adequacy(0.0009, res, 10.0)
    assert ok["adequate"] and ok["smallest_method_rmse"] == 0.01
    bad = reference_adequacy(0.004, res, 10.0)
    assert not bad["adequate"] and np.isclose(bad["spp_factor_needed"], 16.0)
    assert "--reference-spp" in bad["message"]


def test_headroom_is_a_ratio_and_keeps_its_probes(ctx):
    from pipeline.eval.learned import headroom

    room = headroom(ctx(), seed=4)
    assert 0.0 <= room["best_ratio"] <= 1.0 and room["cost_floor"] > 0
    assert len(room["prior"]) == 6 and all(n >= 2 for n, _ in room["prior"])
    assert all(np.all(np.isfinite(img)) for _, img in room["prior"])
