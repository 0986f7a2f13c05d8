"""What a task asks a cluster for: its threads as CPUs, a GPU where it renders on CUDA or trains
with torch on CUDA, one per data-parallel process."""

from __future__ import annotations

from pathlib import Path

from pipeline.groundtruth.stage import GroundtruthStage
from pipeline.manifest import load_manifest
from pipeline.train_q.stage import TrainQStage
from pipeline.train_r.stage import TrainRStage

SMOKE = Path(__file__).resolve().parents[2] / "manifests" / "smoke.yaml"


def _manifest(variant: str = "llvm_ad_rgb", processes: int = 1):
    m = load_manifest(SMOKE)
    return m.model_copy(update={
        "render": m.render.model_copy(update={"variant": variant}),
        "runner": m.runner.model_copy(update={"train_processes": processes})})


def test_tasks_declare_cpus_and_gpus():
    gt, tr, tq = GroundtruthStage(), TrainRStage(), TrainQStage()
    assert gt.resources(_manifest(), "cpu", 3) == {"num_cpus": 3.0, "num_gpus": 0.0}
    assert gt.resources(_manifest("cuda_ad_rgb"), "cpu", 1)["num_gpus"] == 1.0
    assert gt.resources(_manifest(), "cuda", 1)["num_gpus"] == 0.0  # renders on the CPU
    # train_r does not render: the variant does not give it a GPU, the device does.
    assert tr.resources(_manifest("cuda_ad_rgb"), "cpu", 2)["num_gpus"] == 0.0
    assert tr.resources(_manifest(processes=2), "cuda", 2)["num_gpus"] == 2.0
    # train_q renders its environment and trains: one GPU serves both, P for P processes.
    assert tq.resources(_manifest("cuda_ad_rgb"), "cpu", 1)["num_gpus"] == 1.0
    assert tq.resources(_manifest("cuda_ad_rgb", 3), "cuda", 1)["num_gpus"] == 3.0
