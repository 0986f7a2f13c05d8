"""Rendering to a time budget: the calibration separates a render's fixed cost from its cost
per sample, so even a Python integrator's rounds (tens of ms of fixed cost each) are about
``target_rounds``; the calibration renders are kept in the image, not in the rounds."""

from __future__ import annotations

import numpy as np


def test_rounds_fill_the_budget_with_about_target_rounds(mi):
    import time

    from pipeline.eval.budget import render_budget
    from pipeline.render.gather import gather_integrator
    from tests.render.cornell import cornell

    scene = cornell(mi, "cornell", 16)
    integrator = gather_integrator(4, "irradiance")
    run = render_budget(mi, scene, integrator, 3.0, seed=1, t_start=time.perf_counter())
    assert 2 <= len(run.rounds) <= 16
    assert all(r.shape == (16, 16, 3) for r in run.rounds)
    spp_prior = [n for n, _ in run.prior]
    tail = run.extra.get("tail_spp")
    calibration = spp_prior[:-1] if tail else spp_prior
    assert tail is None or (spp_prior[-1] == tail and 1 <= tail)
    assert calibration[0] == 1 and calibration[1:] == [4 ** k for k in range(1, len(calibration))]
    assert run.spp == run.spp_round * len(run.rounds) + sum(spp_prior)
    assert run.time_s < 3.0 + 1.0 and run.time_s > 0.8 * 3.0
    # the image weighs every sample alike: rounds and calibration renders by their spp
    manual = (sum(n * img.astype(np.float64) for n, img in run.prior)
              + sum(run.spp_round * r.astype(np.float64) for r in run.rounds)) / run.spp
    assert np.allclose(run.image, manual, rtol=1e-5, atol=1e-7)


def test_spp_budgets_are_the_path_tracers_time_for_n_samples(mi):
    """A budget of N path-tracer samples is N times the warm time per sample; the path
    tracer itself, given that budget, renders about N samples a pixel."""
    import time

    import pytest

    from pipeline.eval.budget import render_budget, spp_budgets
    from tests.render.cornell import cornell

    scene = cornell(mi, "cornell", 32)
    path = mi.load_dict({"type": "path", "max_depth": 4})
    cal = spp_budgets(mi, scene, path, [1024, 256], seed=3)
    assert cal.spp == [256, 1024] and cal.round_spp == 32 and len(cal.round_s) == 3
    assert cal.seconds == pytest.approx([256 * cal.s_per_spp, 1024 * cal.s_per_spp])
    run = render_budget(mi, scene, path, cal.seconds[1], seed=1, t_start=time.perf_counter())
    assert run.time_s == pytest.approx(cal.seconds[1], rel=0.5)
    # The calibration's renders and fixed costs take their share (about 10 % here); a machine
    # shared with other jobs moves both timings, so the bound is loose.
    assert 0.5 * 1024 <= run.spp <= 1.5 * 1024
    with pytest.raises(ValueError, match="positive sample counts"):
        spp_budgets(mi, scene, path, [0], seed=3)
