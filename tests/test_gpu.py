"""The GPU path (``cuda_ad_rgb`` renders, torch on CUDA): the smoke manifest end to end on the GPU
agrees with the CPU run where the two must agree (``bench gpu-compare``), and data-parallel
training with NCCL matches one process. Machines without a CUDA GPU skip these, saying why."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch


def _why_no_gpu() -> str | None:
    if not torch.cuda.is_available():
        return f"no CUDA GPU: torch {torch.__version__} sees no CUDA device"
    import drjit as dr

    if not dr.has_backend(dr.JitBackend.CUDA):
        return "no CUDA GPU: Dr.Jit has no CUDA backend on this machine"
    return None


WHY = _why_no_gpu()
pytestmark = pytest.mark.skipif(WHY is not None, reason=WHY or "")


@pytest.mark.slow
def test_the_smoke_run_on_the_gpu_agrees_with_the_cpu_run(smoke_run, repo_root, tmp_path):
    from pipeline.bench.gpu_check import compare_runs

    cpu, done = smoke_run
    assert done.returncode == 0, done.stderr[-2000:]
    r = subprocess.run([sys.executable, "-m", "pipeline", "run", "--manifest",
                        "manifests/smoke.yaml", "--out", str(tmp_path / "gpu"), "--variant",
                        "cuda_ad_rgb", "--device", "cuda", "--no-progress"],
                       capture_output=True, text=True, cwd=repo_root, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = compare_runs(cpu, tmp_path / "gpu")
    renders = [row for row in rows if row["tolerance"] < 0.1]
    assert renders and all(row["agree"] for row in renders), rows


@pytest.mark.skipif(WHY is None and torch.cuda.device_count() < 2,
                    reason="one CUDA GPU: NCCL data-parallel training needs two")
def test_nccl_data_parallel_pretraining_matches_one_process(tmp_path):
    import numpy as np

    from pipeline.adaptive.qfeatures import CHANNELS
    from pipeline.distributed import launch
    from pipeline.manifest.schema import QNetworkConfig, TrainQConfig
    from pipeline.networks.qnet import QNetwork
    from pipeline.train_q.train import pretrain, pretrain_in

    qcfg = QNetworkConfig(conv_layers=1, conv_kernels=8, fc_widths=[8], learning_rate=3e-3)
    rng = np.random.default_rng(0)
    p = 25
    ex = {"x": rng.normal(size=(16, CHANNELS, 5, 5)).astype(np.float16),
          "target": rng.normal(size=(16, 2, p)).astype(np.float32),
          "valid": np.ones((16, 2), bool), "mask": rng.random((16, p)) < 0.8}
    cfg = TrainQConfig(pretrain_steps=6, batch_size=8, checkpoint_every=3, log_every=3)
    torch.manual_seed(0)
    init = {k: v.clone() for k, v in QNetwork(qcfg, CHANNELS).state_dict().items()}
    one = QNetwork(qcfg, CHANNELS).cuda()
    one.load_state_dict(init)
    pretrain(one, ex, qcfg, cfg, np.random.default_rng(1), tmp_path / "one", "cuda")
    state, _ = launch(pretrain_in, 2, "cuda", init, qcfg, CHANNELS, ex, cfg,
                         np.random.default_rng(1).bit_generator.state, tmp_path / "two")
    for k, v in one.state_dict().items():
        torch.testing.assert_close(state[k], v.cpu(), rtol=1e-3, atol=1e-5)
