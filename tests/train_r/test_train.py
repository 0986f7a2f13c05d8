"""Training is stable over the HDR range (a 1e5 light, a near-black room), resumes from its
checkpoint to the same weights, and its examples are normalized from the inputs only."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import pipeline.train_r.train as train_mod
from pipeline.manifest.schema import RNetworkConfig, TrainRConfig
from pipeline.runner.stage import StageOutputs
from pipeline.scenegen.stage import ScenegenStage
from pipeline.train_r.examples import crop_examples
from pipeline.train_r.train import prepare, train_network
from tests.groundtruth.test_stability import (
    _groundtruth,
    _manifest,
    _run,
    background_only,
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
        for k in ("g", "r", "target", "scale"):
            assert np.all(np.isfinite(getattr(ex, k))), k
        assert ex.mask.any() and (ex.scale[ex.mask] > 0).all()
    # The same room 1e11 times brighter: the same normalized inputs and targets.
    assert np.allclose(bright.r, dark.r, atol=1e-3)
    m = bright.mask[:, None, None]
    assert np.allclose(bright.target * m, dark.target * m, rtol=1e-2, atol=1e-3)


@pytest.mark.slow
def test_training_on_a_1e5_light_and_a_near_black_room_stays_finite(hdr_crops, tmp_path):
    files = prepare(list(hdr_crops.values()), tmp_path / "prepared")
    cfg = TrainRConfig(steps=60, batch_size=4, checkpoint_every=30, log_every=10)
    losses = []

    class Writer:
        def add_scalar(self, name, value, step):
            if name == "loss/train":
                losses.append(value)

        def close(self):
            pass

    res = train_network("image-direction", files, RCFG, cfg, seed=3, work=tmp_path / "work",
                        writer_factory=lambda p: Writer())
    assert all(np.isfinite(losses)) and len(losses) == 6
    assert np.mean(losses[-2:]) < np.mean(losses[:2])  # it learns, it does not diverge
    for p in res.net.parameters():
        assert torch.isfinite(p).all()


@pytest.mark.slow
def test_a_killed_training_resumes_to_the_same_weights(hdr_crops, tmp_path, monkeypatch):
    files = prepare([hdr_crops[1e5]], tmp_path / "prepared")
    cfg = TrainRConfig(steps=40, batch_size=2, checkpoint_every=10, augment=True)
    whole = train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "a")

    saves = []
    real_save = train_mod.save_checkpoint

    def dies_after_two(work, step, state):
        real_save(work, step, state)
        saves.append(step)
        if len(saves) == 2:
            raise KeyboardInterrupt  # the kill, right after the step-20 checkpoint

    monkeypatch.setattr(train_mod, "save_checkpoint", dies_after_two)
    with pytest.raises(KeyboardInterrupt):
        train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "b")
    monkeypatch.setattr(train_mod, "save_checkpoint", real_save)
    resumed_from = []
    real_load = train_mod.load_checkpoint
    monkeypatch.setattr(train_mod, "load_checkpoint",
                        lambda w: resumed_from.append(real_load(w)[0]) or real_load(w))
    again = train_network("image-direction", files, RCFG, cfg, seed=9, work=tmp_path / "b")
    assert resumed_from == [20]
    for (ka, a), (kb, b) in zip(whole.net.state_dict().items(), again.net.state_dict().items(),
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
