"""Training is stable over the HDR range (a 1e5 light, a near-black room), resumes from its
checkpoint to the same weights, and its examples are normalized from the inputs only."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

import pipeline.train_r.train as train_mod
from pipeline.manifest.schema import RNetworkConfig, TrainRConfig
from pipeline.runner.stage import StageOutputs
from pipeline.scenegen.stage import ScenegenStage
from pipeline.train_r.examples import crop_examples
from pipeline.train_r.loss import LOSSES
from pipeline.train_r.prepare import prepare
from pipeline.train_r.train import train_network
from tests.groundtruth.test_stability import (
    _groundtruth,
    _manifest,
    _run,
    background_only,
    corner,
    tiny_light_room,
)

RCFG = RNetworkConfig(image_layers=2, image_kernels=8, image_kernel_size=3, block_features=4,
                      direction_layers=1, direction_kernels=8, direction_kernel_size=3)


@pytest.fixture(scope="module")
def hdr_crops(mi, tmp_path_factory):
    """Groundtruth crops of a room lit by a tiny 1e5 light and of the same room at 1e-6."""
    out = {}
    for radiance in (1e5, 1e-6):
        d = tmp_path_factory.mktemp(f"hdr{radiance:g}")
        scenes = {"room": tiny_light_room(d / "scene", radiance)}
        assert _run(ScenegenStage(), _manifest(scenes), d / "run").failed == {}
        _groundtruth(_manifest(scenes), d / "run")
        (folder,) = StageOutputs.load(d / "run", "groundtruth").tasks.values()
        out[radiance] = folder
    return out


@pytest.mark.slow
def test_examples_are_finite_and_scale_free(hdr_crops):
    bright, dark = (crop_examples(hdr_crops[r]) for r in (1e5, 1e-6))
    for ex in (bright, dark):
        for k in ("g", "r", "target", "scale", "coverage"):
            assert np.all(np.isfinite(getattr(ex, k))), k
        assert ex.mask.any() and (ex.scale[ex.mask] > 0).all()
    # The same room 1e11 times brighter: the same normalized inputs and targets.
    assert np.allclose(bright.r, dark.r, atol=1e-3)
    m = bright.mask[:, None, None]
    assert np.allclose(bright.target * m, dark.target * m, rtol=1e-2, atol=1e-3)


@pytest.mark.slow
def test_children_below_the_pixels_surface_have_coverage_0_and_a_zero_target(mi, tmp_path):
    """A floor meeting a wall inside the tiles: pixels tilted 45 degrees from their tile's
    frame. Where the coverage calls a child fully below a pixel's surface its GT holds
    (almost) nothing; where it calls it fully above, the GT is the sky's."""
    scenes = {"corner": corner(tmp_path / "scene")}
    assert _run(ScenegenStage(), _manifest(scenes), tmp_path / "run").failed == {}
    _groundtruth(_manifest(scenes), tmp_path / "run")
    (folder,) = StageOutputs.load(tmp_path / "run", "groundtruth").tasks.values()
    ex = crop_examples(folder)
    m = np.broadcast_to(ex.mask[:, None], ex.coverage.shape)
    c, t = ex.coverage[m], ex.target.max(2)[m]
    assert 0 <= c.min() and c.max() <= 1
    assert (c == 0).mean() > 0.001 and ((c > 0) & (c < 1)).mean() > 0.001
    assert t[c == 0].mean() < 1e-2 * t[c == 1].mean()


@pytest.mark.slow
@pytest.mark.parametrize("loss", [
    "score-l2", "field-l2", "rel-l2",
    # From the conserving output's starting filter, level-l2's validation loss rises here
    # (1534 to 1546 in 60 steps, 1593 in 120): finite, but it does not learn these crops.
    pytest.param("level-l2", marks=pytest.mark.xfail(strict=True, reason="does not learn"))])
def test_training_on_a_1e5_light_and_a_near_black_room_stays_finite(hdr_crops, tmp_path, loss):
    # No target clip and no gradient clip (they cut the bright lobes): the loss of one batch
    # that holds the light is huge, so learning is judged on a fixed set of examples.
    files = prepare(list(hdr_crops.values()), tmp_path / "prepared")
    cfg = TrainRConfig(steps=60, batch_size=4, checkpoint_every=30, log_every=10, loss=loss,
                       dark_stripes=0.5, keep_best=False)  # the last step's weights
    first = train_network("image-direction", files, RCFG, cfg.model_copy(update={"steps": 1}),
                          seed=3, work=tmp_path / "work1", validation=files).validation_loss
    losses = []

    class Writer:
        def add_scalar(self, name, value, step):
            if name == "loss/train":
                losses.append(value)

        def close(self):
            pass

    res = train_network("image-direction", files, RCFG, cfg, seed=3, work=tmp_path / "work",
                        writer_factory=lambda p: Writer(), validation=files)
    assert all(np.isfinite(losses)) and len(losses) == 6
    assert np.isfinite(res.validation_loss)
    assert res.validation_loss < first  # it learns, it does not diverge
    for p in res.net.parameters():
        assert torch.isfinite(p).all()


@pytest.mark.slow
def test_keep_best_returns_the_checkpoint_of_the_lowest_validation_loss(hdr_crops, tmp_path):
    files = prepare(list(hdr_crops.values()), tmp_path / "prepared")
    logged = {}

    class Writer:
        def add_scalar(self, name, value, step):
            if name == "loss/validation":
                logged[step] = value

        def close(self):
            pass

    cfg = TrainRConfig(steps=60, batch_size=4, checkpoint_every=10, log_every=10,
                       dark_stripes=0.5)
    res = train_network("image-direction", files, RCFG, cfg, seed=3, work=tmp_path / "w",
                        writer_factory=lambda p: Writer(), validation=files)
    step = min(logged, key=logged.get)
    assert res.validation_loss == pytest.approx(logged[step], rel=1e-6)
    assert res.best_step == (None if step == 60 else step)
    # The weights returned are that checkpoint's: their validation loss is the logged one.
    val = train_mod.validation_batch(files, "paper", 3)
    again = train_mod.validation_loss(res.net, res.normalization, val, LOSSES[cfg.loss], "cpu",
                                      train_mod.loss_options(cfg))
    assert again == pytest.approx(logged[step], rel=1e-5)


@pytest.mark.slow
def test_a_killed_training_resumes_to_the_same_weights(hdr_crops, tmp_path, monkeypatch):
    files = prepare([hdr_crops[1e5]], tmp_path / "prepared")
    cfg = TrainRConfig(steps=40, batch_size=2, checkpoint_every=10, augment=True,
                       dark_stripes=0.5, loss="level-l2")
    # With a validation split the best checkpoint's weights come back (keep_best): they and
    # their step resume too.
    whole = train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "a",
                          validation=files)

    saves = []
    real_save = train_mod.save_checkpoint

    def dies_after_two(work, step, state):
        real_save(work, step, state)
        saves.append(step)
        if len(saves) == 2:
            raise KeyboardInterrupt  # the kill, right after the step-20 checkpoint

    monkeypatch.setattr(train_mod, "save_checkpoint", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "b",
                      validation=files)
    monkeypatch.setattr(train_mod, "save_checkpoint", real_save)
    resumed_from = []
    real_load = train_mod.load_checkpoint
    monkeypatch.setattr(train_mod, "load_checkpoint",
                        lambda w: resumed_from.append(real_load(w)[0]) or real_load(w))
    again = train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "b",
                          validation=files)
    assert resumed_from == [20]
    assert again.best_step == whole.best_step and again.validation_loss == whole.validation_loss
    for (ka, a), (kb, b) in zip(whole.net.state_dict().items(), again.net.state_dict().items(),
                                strict=True):
        assert ka == kb and torch.equal(a, b), ka
    # Killed after the last checkpoint, before the outputs: the rerun trains nothing and still
    # reports the last step's loss (a NaN here once failed every such task at its JSON).
    final = train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "b",
                          validation=files)
    assert final.best_step == whole.best_step
    assert final.final_loss == whole.final_loss and np.isfinite(final.final_loss)
    # The training time is the checkpoint's: the runs before, not this one's few milliseconds.
    assert final.seconds is not None and 0.5 * again.seconds < final.seconds <= again.seconds


@pytest.mark.slow
def test_the_blend_head_trains_on_a_frozen_network_and_resumes_to_the_same_weights(
        hdr_crops, tmp_path, monkeypatch):
    import pipeline.train_r.refine as refine_mod
    from pipeline.networks.inputs import INPUTS, Normalization
    from pipeline.train_r.refine import train_blend

    files = prepare(list(hdr_crops.values()), tmp_path / "prepared")
    cfg = TrainRConfig(steps=1, batch_size=2, checkpoint_every=10, blend_steps=30,
                       loss="level-l2", spb_weight_exponent=1.0, dark_stripes=0.5)
    torch.manual_seed(0)
    net = train_mod.make_r_network(RCFG, "image-direction", *INPUTS["paper"])
    norm = Normalization(np.zeros(26, np.float32), np.ones(26, np.float32))
    before = [p.clone() for p in net.parameters()]
    whole, loss = train_blend(net, norm, files, cfg, seed=5, work=tmp_path / "a")
    assert np.isfinite(loss)
    assert all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))
    saves = []
    real_save = refine_mod.save_checkpoint

    def dies_after_one(work, step, state):
        real_save(work, step, state)
        saves.append(step)
        if len(saves) == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(refine_mod, "save_checkpoint", dies_after_one)
    with pytest.raises(KeyboardInterrupt):
        train_blend(net, norm, files, cfg, seed=5, work=tmp_path / "b")
    monkeypatch.setattr(refine_mod, "save_checkpoint", real_save)
    again, again_loss = train_blend(net, norm, files, cfg, seed=5, work=tmp_path / "b")
    assert saves == [10] and again_loss == loss
    for (ka, a), (kb, b) in zip(whole.state_dict().items(), again.state_dict().items(),
                                strict=True):
        assert ka == kb and torch.equal(a, b), ka


@pytest.mark.slow
def test_a_crop_without_valid_pixels_is_left_out(mi, tmp_path):
    scenes = {"sky": background_only(tmp_path / "scene")}
    assert _run(ScenegenStage(), _manifest(scenes), tmp_path / "run").failed == {}
    _groundtruth(_manifest(scenes), tmp_path / "run")
    (folder,) = StageOutputs.load(tmp_path / "run", "groundtruth").tasks.values()
    assert crop_examples(folder) is None
    assert prepare([folder], tmp_path / "prepared") == []
    assert prepare([folder], tmp_path / "prepared") == []  # remembered, not prepared again
    assert list((tmp_path / "prepared").glob("*.empty"))


@pytest.mark.slow
def test_the_reconstructor_on_linear_statistics_matches_the_training_examples(hdr_crops):
    # What eval and train_q run (linear sample statistics in, radiance out) must be exactly
    # the network the training saw (the prepared, normalized examples).
    from pipeline.groundtruth import G_LAYERS, open_crop
    from pipeline.imaging import LUMINANCE
    from pipeline.networks import make_r_network
    from pipeline.networks.blend import BlendHead
    from pipeline.networks.inputs import (
        INPUTS,
        Normalization,
        RadianceReconstructor,
        geometry,
        reference_depth,
        scale_floor,
    )
    from pipeline.train_r.evaluate import BLEND, predict, refined

    folder = hdr_crops[1e5]
    crop, ex = open_crop(folder), crop_examples(folder)
    torch.manual_seed(0)
    net = make_r_network(RCFG, "image-direction", *INPUTS["extended"])
    rng = np.random.default_rng(0)
    norm = Normalization(rng.normal(0, 0.1, 32).astype(np.float32),
                         rng.uniform(0.5, 2, 32).astype(np.float32))
    pred, _ = predict(net, norm, ex, inputs="extended")
    feats, tile = crop.features, np.asarray(crop.group["tile_of_pixel"][:])
    bufs = [crop.buffer(spb, d) for spb, d in crop.buffers()]
    brightest = max(float(np.max(b.mean.astype(np.float64) @ LUMINANCE)) for b in bufs)
    head = BlendHead(8)
    torch.nn.init.normal_(head.mlp[-1].weight)
    rec = RadianceReconstructor(net, norm, "extended", scale_floor(brightest), blend=head)
    geo = np.concatenate([geometry(feats, G_LAYERS), np.zeros((2,) + feats["mask"].shape),
                          crop.tile_geometry(reference_depth(feats))], 0)
    n, checked = 0, 0
    for b in bufs:
        pid = b.parents[tile]
        count = b.count if b.count is not None else np.full(b.var.shape, b.spb)
        for k in range(pid.shape[1]):
            ok = pid[:, k, 0] >= 0
            if not ok.any():
                continue
            if n % 3 == 0:  # a sample of the examples, every buffer and slot kind
                stats = np.concatenate([b.mean[:, k], b.var[:, k, :, None],
                                        count[:, k, :, None]], -1)
                g = geo.copy()
                g[24:26] = b.radiance_grad.transpose(2, 0, 1)
                tiles = crop.to_image(np.where(ok, tile, -1), fill=-1)
                st = torch.as_tensor(crop.to_image(stats).transpose(2, 3, 0, 1)[None],
                                     dtype=torch.float32)
                with torch.no_grad():
                    y = rec(torch.as_tensor(g[None], dtype=torch.float32), st,
                            torch.as_tensor(ex.wrap[n:n + 1]), torch.as_tensor(tiles[None]))
                    z = rec.refine(y * torch.as_tensor(ex.coverage[n:n + 1])[:, :, None], st,
                                   torch.as_tensor(tiles[None]))
                want = pred[n] * ex.scale[n][None, None]
                m = ex.mask[n][None, None]
                np.testing.assert_allclose(y[0].numpy() * m, want * m, rtol=2e-3,
                                           atol=2e-3 * float(want.max()))
                # The blend head on live statistics is the one the stage scored (and trained).
                one = dataclasses.replace(ex, r=ex.r[n:n + 1])
                want_b = refined(pred[n:n + 1], one, BLEND, head)[0] * ex.scale[n][None, None]
                assert not np.allclose(want_b * m, want * m, rtol=1e-2)
                np.testing.assert_allclose(z[0].numpy() * m, want_b * m, rtol=5e-3,
                                           atol=5e-3 * float(want_b.max()))
                checked += 1
            n += 1
    assert n == len(ex.wrap) and checked >= 3


def test_prepared_targets_beyond_half_precision_are_kept_in_float32():
    from pipeline.train_r.prepare import storable

    small = np.array([1.0, 3e4], np.float32)
    big = np.array([1.0, 1e6], np.float32)  # a block 1e6 times its tile's scale
    assert storable("target", small).dtype == np.float16
    kept = storable("target", big)
    assert kept.dtype == np.float32 and np.isfinite(kept).all()
    assert storable("scale", big).dtype == np.float32  # not a half-precision field


@pytest.mark.slow
def test_the_stage_chooses_the_prior_on_the_validation_split_and_stores_it(mi, tmp_path):
    """Train, validation and test on three scenes: the stage stores the candidate (or none)
    with the lowest worst network/raw ratio on validation, and scores the test split with it.
    A prior worth a million samples is the network alone; without validation crops a prior
    is refused."""
    import json

    from pipeline.errors import InputError
    from pipeline.manifest import parse_manifest
    from pipeline.networks import load_blend, load_weights
    from pipeline.train_r import METRICS, WEIGHTS
    from pipeline.train_r.stage import TrainRStage

    scenes = {"corner": corner(tmp_path / "c"), "bright": tiny_light_room(tmp_path / "b", 1e3),
              "dim": tiny_light_room(tmp_path / "d", 1.0)}
    base = _manifest(scenes).model_dump(mode="json")
    base["groundtruth"]["splits"] = {"train": ["corner"], "validation": ["bright"],
                                     "test": ["dim"]}
    base["networks"]["r"].update(RCFG.model_dump(mode="json"))
    base["train_r"].update({"networks": ["image-direction"], "steps": 20, "batch_size": 2,
                            "checkpoint_every": 10, "loss": "level-l2",
                            "spb_weight_exponent": 1.0, "prior_samples": [1.0, 1e6],
                            "blend_steps": 10})
    m = parse_manifest(base)
    root = tmp_path / "run"
    assert _run(ScenegenStage(), m, root).failed == {}
    _groundtruth(m, root)
    assert _run(TrainRStage(), m, root).failed == {}
    (folder,) = StageOutputs.load(root, "train_r").tasks.values()
    metrics = json.loads((folder / METRICS).read_text())
    ratios = metrics["validation_prior_ratios"]
    assert set(ratios) == {"none", "1", "1e+06", "blend"} and all(r > 0 for r in ratios.values())
    assert abs(ratios["1e+06"] / ratios["none"] - 1) < 1e-3
    assert ratios[metrics["refinement"]] == min(ratios.values())
    assert np.isfinite(metrics["blend_final_loss"])
    chosen = metrics["prior_samples"]
    if metrics["refinement"] != "blend":
        assert metrics["refinement"] == ("none" if chosen is None else f"{chosen:g}")
    _, meta = load_weights(folder / WEIGHTS)
    assert meta["prior_samples"] == chosen
    assert (load_blend(folder / WEIGHTS) is not None) == (metrics["refinement"] == "blend")
    if metrics["refinement"] == "none":
        assert metrics["rows_without_prior"] is None
    else:
        assert metrics["rows"] != metrics["rows_without_prior"]
    gt = StageOutputs.load(root, "groundtruth")
    no_validation = StageOutputs(gt.stage, gt.root, {t: f for t, f in gt.tasks.items()
                                                     if not t.startswith("bright")})
    with pytest.raises(InputError, match="prior_samples"):
        TrainRStage().tasks(m, {"groundtruth": no_validation})
    base["train_r"]["prior_samples"] = []
    with pytest.raises(InputError, match="blend_steps"):
        TrainRStage().tasks(parse_manifest(base), {"groundtruth": no_validation})
