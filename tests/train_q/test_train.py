"""The two training phases: the loss falls, and a killed run resumes to the same weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.adaptive import Limits
from pipeline.adaptive.qfeatures import CHANNELS
from pipeline.manifest.schema import QNetworkConfig, TrainQConfig
from pipeline.networks.qnet import QNetwork
from pipeline.train_q.environment import Environment
from pipeline.train_q.examples import crop_examples
from pipeline.train_q.train import finetune, pretrain

QCFG = QNetworkConfig(conv_layers=1, conv_kernels=8, fc_widths=[8], learning_rate=3e-3)


@pytest.fixture(scope="module")
def setup(mi, tiny_groundtruth, untrained_rmodel):
    m, _, crops = tiny_groundtruth

    def env(i: int) -> Environment:
        return Environment(mi, crops[i % len(crops)], m.hierarchy.tile_size, untrained_rmodel,
                           Limits(2, 4, 3), 0.5, m.render.max_depth, 1 << 18, 7 + i)
    ex = crop_examples(env(0), np.random.default_rng(0), 3, 4, 4)
    return env, ex


def _net(seed=0):
    torch.manual_seed(seed)
    return QNetwork(QCFG, CHANNELS)


def test_pretrain_learns_and_resumes(setup, tmp_path):
    _, ex = setup
    cfg = TrainQConfig(pretrain_steps=60, batch_size=4, checkpoint_every=20, log_every=10)
    straight = _net()
    curve = pretrain(straight, ex, QCFG, cfg, np.random.default_rng(1), tmp_path / "a")
    assert curve.loss[-1] < curve.loss[0]
    # A run killed after 20 steps (its checkpoint), then resumed to 60.
    resumed = _net()
    pretrain(resumed, ex, QCFG, cfg.model_copy(update={"pretrain_steps": 20}),
             np.random.default_rng(1), tmp_path / "b")
    again = _net(5)  # a fresh process: other initial weights, restored from the checkpoint
    pretrain(again, ex, QCFG, cfg, np.random.default_rng(99), tmp_path / "b")
    for p, q in zip(straight.state_dict().values(), again.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_finetune_runs_algorithm_1_and_resumes(setup, tmp_path):
    """With the replay memory seeded by the pre-training's examples, as the stage runs it."""
    env, ex = setup
    cfg = TrainQConfig(finetune_episodes=2, batch_size=2, replay_size=8, train_per_action=1)
    straight = _net()
    curve, counts = finetune(straight, env, 2, QCFG, cfg, np.random.default_rng(2),
                             tmp_path / "a", seed_examples=ex)
    assert counts["episodes"] == 2 and counts["actions"] == 6 and len(curve.loss) == 6
    first = _net()
    finetune(first, env, 2, QCFG, cfg.model_copy(update={"finetune_episodes": 1}),
             np.random.default_rng(2), tmp_path / "b", seed_examples=ex)
    again = _net(3)
    _, c2 = finetune(again, env, 2, QCFG, cfg, np.random.default_rng(0), tmp_path / "b",
                     seed_examples=ex)
    assert c2["actions"] == 6
    for p, q in zip(straight.state_dict().values(), again.state_dict().values(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)
