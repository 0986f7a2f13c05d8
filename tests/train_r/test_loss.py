"""The loss learns the clean field from targets noisier than the inputs; a loss biased under
noise (L2 of logs) does not."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.manifest.schema import RNetworkConfig
from pipeline.networks import make_r_network
from pipeline.train_r.loss import LOSSES, spb_weights

CFG = RNetworkConfig(image_layers=1, image_kernels=8, image_kernel_size=1, block_features=4,
                     direction_layers=1, direction_kernels=8, direction_kernel_size=3,
                     output="direct")  # the losses' minimisers, not the conserving output's
H = W = 4


def _clean(batch: int, rng: np.random.Generator) -> np.ndarray:
    """(B, 16, 3, H, W) smooth positive child values, one field per example."""
    level = rng.uniform(0.5, 2.0, (batch, 1, 1, 1, 1))
    slot = np.arange(16).reshape(1, 16, 1, 1, 1)
    return level * (1.0 + 0.5 * np.sin(slot / 3.0)) * np.ones((batch, 16, 3, H, W))


def _fit(loss_name: str) -> float:
    """Train on log-encoded clean inputs against targets with 100 % multiplicative noise
    (exponential, mean 1); return the mean of prediction / clean on fresh inputs."""
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    net = make_r_network(CFG, "image-direction", 2, 4)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    loss_fn = LOSSES[loss_name]
    g = torch.zeros(16, 2, H, W)
    mask = torch.ones(16, H, W, dtype=torch.bool)
    wrap = torch.ones(16, dtype=torch.bool)

    def inputs(clean: np.ndarray) -> torch.Tensor:
        r = np.concatenate([np.log1p(clean), np.zeros(clean.shape[:2] + (1, H, W))], 2)
        return torch.as_tensor(r, dtype=torch.float32)

    for _ in range(600):
        clean = _clean(16, rng)
        target = clean * rng.exponential(1.0, clean.shape)  # noisier than the inputs
        # The pixels' levels from the noisy targets themselves, as the GT's level is the mean
        # of the same noisy field.
        level = torch.as_tensor(target.mean((1, 2)), dtype=torch.float32)
        loss = loss_fn(net(g, inputs(clean), wrap), torch.as_tensor(target, dtype=torch.float32),
                       mask, level)
        opt.zero_grad()
        loss.backward()
        opt.step()
    clean = _clean(16, rng)
    with torch.no_grad():
        pred = net(g, inputs(clean), wrap).numpy()
    return float((pred / clean).mean())


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["score-l2", "field-l2", "rel-l2", "level-l2", "l2"])
def test_unbiased_losses_recover_the_clean_field_from_noisy_targets(loss):
    assert _fit(loss) == pytest.approx(1.0, abs=0.06)


@pytest.mark.slow
def test_log_l2_is_biased_under_the_same_noise():
    # E[log1p(c E)] < log1p(c) for E ~ Exp(1): the log loss learns a darker field.
    assert _fit("log-l2") < 0.85


def test_the_losses_ignore_masked_pixels():
    pred = torch.zeros(1, 16, 3, 2, 2)
    target = torch.ones(1, 16, 3, 2, 2)
    mask = torch.tensor([[[True, False], [False, False]]])
    target[..., 0, 1] = 1e6  # an unmasked-away outlier changes nothing
    level = torch.ones(1, 2, 2)
    for fn in LOSSES.values():
        assert float(fn(pred, target, mask, level)) == pytest.approx(
            float(fn(pred[..., :1, :1], target[..., :1, :1], mask[..., :1, :1],
                     level[..., :1, :1])))


def test_the_level_term_charges_an_overestimate_of_a_dark_pixel_in_proportion():
    # A pixel at 3 % of its tile's scale (a gap in a lit tile), predicted at 30x and 300x its
    # level: rel-l2 charges both about the same (its weight is the prediction itself),
    # level-l2 about 10x more for the larger error.
    target = torch.full((1, 16, 3, 1, 1), 0.03)
    mask = torch.ones(1, 1, 1, dtype=torch.bool)
    level = torch.full((1, 1, 1), 0.03)
    cost = {c: (float(LOSSES["rel-l2"](target * c, target, mask, level)),
                float(LOSSES["level-l2"](target * c, target, mask, level)))
            for c in (30.0, 300.0)}
    assert cost[300.0][0] < 1.2 * cost[30.0][0]
    assert cost[300.0][1] > 5.0 * cost[30.0][1]
    assert float(LOSSES["level-l2"](target, target, mask, level)) == 0.0


def test_score_l2_charges_a_leak_into_a_dark_pixel_as_the_score_does():
    # A dark pixel (1 % of its lit neighbour) given its neighbour's field: field-l2 weighs the
    # error by the prediction's own level and charges about 1; score-l2 charges the squared
    # relative error, about 1e4, as the evaluation's block error does.
    target = torch.ones(1, 16, 3, 1, 2)
    target[..., 0] = 0.01
    pred = torch.ones(1, 16, 3, 1, 2)
    mask = torch.tensor([[[True, False]]])
    level = torch.tensor([[[0.01, 1.0]]])
    leak = {n: float(LOSSES[n](pred, target, mask, level)) for n in ("field-l2", "score-l2")}
    assert leak["field-l2"] < 3.0
    assert leak["score-l2"] > 1e3
    assert float(LOSSES["score-l2"](target, target, mask, level)) == 0.0


def test_the_level_loss_needs_the_levels():
    t = torch.ones(1, 16, 3, 1, 1)
    with pytest.raises(ValueError, match="reference"):
        LOSSES["level-l2"](t, t, torch.ones(1, 1, 1, dtype=torch.bool))


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_per_example_weights_split_the_loss_over_examples(name):
    rng = np.random.default_rng(3)
    x = torch.as_tensor(rng.random((2, 16, 3, 4, 4)) + 0.1)
    y = torch.as_tensor(rng.random((2, 16, 3, 4, 4)) + 0.1)
    mask = torch.as_tensor(rng.random((2, 4, 4)) < 0.7)
    level = y.mean((1, 2))
    f = LOSSES[name]
    whole = f(x, y, mask, level)
    first = f(x, y, mask, level, torch.tensor([1.0, 0.0], dtype=x.dtype))
    second = f(x, y, mask, level, torch.tensor([0.0, 1.0], dtype=x.dtype))
    assert torch.allclose(first + second, whole)
    assert not torch.allclose(first, whole)
    assert torch.allclose(f(x, y, mask, level, torch.ones(2, dtype=x.dtype)), whole)


def test_spb_weights_grow_with_spb_and_average_to_one():
    spb = torch.tensor([1, 2, 4, 16], dtype=torch.int32)
    w = spb_weights(spb, 1.0)
    assert torch.allclose(w.mean(), torch.tensor(1.0)) and torch.allclose(w / w[0], spb / 1.0)
    assert torch.equal(spb_weights(spb, 0.0), torch.ones(4))


def _minimiser(loss_name: str, target: torch.Tensor, clip: float | None = None) -> float:
    """The value one free child value converges to under ``loss_name`` against a fixed batch
    of targets (B, 16, 3, 1, 1), each example one noisy draw of the same child."""
    theta = torch.zeros((), requires_grad=True)
    opt = torch.optim.Adam([theta], lr=0.05)
    y = target if clip is None else target.clamp(max=clip)
    mask = torch.ones(target.shape[0], 1, 1, dtype=torch.bool)
    level = torch.full((target.shape[0], 1, 1), float(target.mean()))
    for _ in range(3000):
        x = torch.exp(theta).expand_as(target)
        loss = LOSSES[loss_name](x, y, mask, level)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return float(torch.exp(theta.detach()))


def test_field_l2_keeps_a_rare_bright_lobe_that_a_target_clip_cuts():
    # One draw in 200 lands on a lobe 5e3 times the background: the mean is 26 times the
    # background. The loss's minimiser is the mean; a target clip at 1e3 (the one this
    # project used) keeps a fifth of the lobe's energy.
    t = torch.ones(200, 16, 3, 1, 1, dtype=torch.float64)
    t[7] = 5e3
    mean = float(t.mean())
    assert _minimiser("field-l2", t) == pytest.approx(mean, rel=0.05)
    assert _minimiser("field-l2", t, clip=1e3) < 0.3 * mean
