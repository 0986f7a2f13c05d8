"""Data-parallel training (2 processes, gloo, CPU) ends at a single process's weights on the same
global batch: the R-network with augmentation and per-example weights (batch statistics), and the
Q-network's pre-training (a loss over valid entries and blocks). A single process on half the
batch, which a loss normalized per shard would amount to, ends elsewhere."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.adaptive import Limits
from pipeline.adaptive.qfeatures import CHANNELS
from pipeline.distributed import World, launch
from pipeline.manifest.schema import QNetworkConfig, RNetworkConfig, TrainQConfig, TrainRConfig
from pipeline.networks.qnet import QNetwork
from pipeline.train_q.environment import Environment
from pipeline.train_q.examples import crop_examples
from pipeline.train_q.train import pretrain, pretrain_in
from pipeline.train_r.prepare import prepare
from pipeline.train_r.train import train_network, train_network_in

RCFG = RNetworkConfig(image_layers=2, image_kernels=8, image_kernel_size=3, block_features=4,
                      direction_layers=1, direction_kernels=8, direction_kernel_size=3)
QCFG = QNetworkConfig(conv_layers=1, conv_kernels=8, fc_widths=[8], learning_rate=3e-3)
TOL = {"rtol": 1e-4, "atol": 1e-6}


def _gap(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> float:
    return max(float((a[k] - b[k]).abs().max()) for k in a)


def test_shards_cover_the_batch_once():
    for n in (4, 5, 7):
        rows = [list(range(n))[World(r, 3).shard(n)] for r in range(3)]
        assert sum(rows, []) == list(range(n))
        assert max(map(len, rows)) - min(map(len, rows)) <= 1


@pytest.mark.slow
def test_two_processes_train_the_r_network_to_one_process_weights(tiny_groundtruth, tmp_path):
    _, _, crops = tiny_groundtruth
    files = prepare(crops, tmp_path / "prepared")
    cfg = TrainRConfig(steps=8, batch_size=4, checkpoint_every=4, log_every=4, loss="score-l2",
                       augment=True, dark_stripes=0.5, spb_weight_exponent=1.0,
                       clip_grad_norm=1.0, keep_best=False)
    kw = {"seed": 3, "depths": {1, 2}}
    one = train_network("image-direction", files, RCFG, cfg, work=tmp_path / "one", **kw)
    two = launch(train_network_in, 2, "cpu", "image-direction", files, RCFG, cfg,
                 work=tmp_path / "two", threads=1, **kw)
    half = train_network("image-direction", files, RCFG, cfg.model_copy(update={"batch_size": 2}),
                         work=tmp_path / "half", **kw)
    torch.manual_seed(3)
    a, b = one.net.state_dict(), two.net.state_dict()
    moved = _gap(a, half.net.state_dict())
    for k in a:
        torch.testing.assert_close(b[k], a[k], **TOL)
    assert abs(two.final_loss - one.final_loss) <= 1e-4 * abs(one.final_loss)
    assert moved > 100 * _gap(a, b) and moved > 1e-4  # the tolerance can tell batches apart
    # Rank 0 alone checkpointed, into its own work folder.
    assert (tmp_path / "two").is_dir() and any((tmp_path / "two").iterdir())


@pytest.mark.slow
def test_two_processes_pretrain_the_q_network_to_one_process_weights(
        mi, tiny_groundtruth, untrained_rmodel, tmp_path):
    m, _, crops = tiny_groundtruth
    env = Environment(mi, crops[0], m.hierarchy.tile_size, untrained_rmodel, Limits(2, 4, 3),
                      0.5, m.render.max_depth, 1 << 18, 7)
    ex = crop_examples(env, np.random.default_rng(0), 3, 4, 4)
    cfg = TrainQConfig(pretrain_steps=12, batch_size=4, checkpoint_every=6, log_every=4)
    torch.manual_seed(0)
    init = {k: v.clone() for k, v in QNetwork(QCFG, CHANNELS).state_dict().items()}
    one = QNetwork(QCFG, CHANNELS)
    one.load_state_dict(init)
    curve = pretrain(one, ex, QCFG, cfg, np.random.default_rng(1), tmp_path / "one")
    state, curve2 = launch(pretrain_in, 2, "cpu", init, QCFG, CHANNELS, ex, cfg,
                              np.random.default_rng(1).bit_generator.state, tmp_path / "two",
                              threads=1)
    for k, v in one.state_dict().items():
        torch.testing.assert_close(state[k], v, **TOL)
    np.testing.assert_allclose(curve2.loss, curve.loss, rtol=1e-4)
    assert _gap(init, state) > 1e-3  # it trained


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for t in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            out |= {int(c) for c in (t / "children").read_text().split()}
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_the_processes_of_a_killed_task_die_with_it(repo_root):
    task = subprocess.Popen([sys.executable, "-m", "tests.distributed.ddp_tasks"], cwd=repo_root)
    try:
        deadline = time.monotonic() + 60
        ranks: set[int] = set()
        while time.monotonic() < deadline:  # the spawn start-up process, then the two ranks
            ranks = {g for c in _children(task.pid) for g in _children(c) | {c}}
            if len(ranks) >= 2:
                break
            time.sleep(0.2)
        assert len(ranks) >= 2, "the two processes never started"
        time.sleep(1.0)  # starting up or in fn: either way they must not outlive the task
        task.send_signal(signal.SIGKILL)
        task.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(p) for p in ranks):
            time.sleep(0.2)
        assert not [p for p in ranks if _alive(p)], "orphans outlived the task's process"
    finally:
        if task.poll() is None:
            task.kill()
