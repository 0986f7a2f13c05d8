"""The Ray executor on a local Ray instance: the smoke manifest's scenegen and groundtruth stages
write the local executor's bytes, a worker killed mid-run costs nothing, a task that kills every
worker it runs on fails after a bounded number of tries, and results come in completion order."""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time
from pathlib import Path

import pytest

from pipeline.groundtruth.stage import GroundtruthStage
from pipeline.manifest import load_manifest
from pipeline.render.variant import threads_per_worker
from pipeline.runner import run_stage
from pipeline.runner.ray_executor import RayExecutor
from pipeline.scenegen.stage import ScenegenStage
from tests.runner import ray_tasks

ROOT = Path(__file__).resolve().parents[2]
THREADS = threads_per_worker(2)
"""Threads of every task: the smoke run's (its manifest's 2 workers on this machine's cores),
whose scenegen and groundtruth are the local executor's outputs compared here (the bytes are
promised for a fixed thread count)."""


def _tree(root: Path) -> dict[str, bytes]:
    """Every output file except timings, logs and locks, by path."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "timing.json"
            and p.relative_to(root).parts[0] not in {"logs", ".locks"}}


def _run(executor, out: Path, stages) -> None:
    m = load_manifest(ROOT / "manifests" / "smoke.yaml")
    for stage in stages:
        report = run_stage(stage, m, out, executor, progress=False, threads=THREADS)
        assert report.ok, report.failed


@pytest.fixture(scope="module")
def ray_executor():
    ex = RayExecutor(workers=2, retries=2)
    yield ex
    ex.close()


@pytest.fixture(scope="module")
def local_run(smoke_run):
    """The smoke run's folder: its scenegen and groundtruth ran on the local executor."""
    root, done = smoke_run
    assert done.returncode == 0, done.stderr[-2000:]
    return root


@pytest.mark.slow
def test_ray_writes_the_local_executors_bytes(ray_executor, local_run, tmp_path):
    out = tmp_path / "o"
    _run(ray_executor, out, [ScenegenStage(), GroundtruthStage()])
    local = {k: v for k, v in _tree(local_run).items()
             if k.split("/")[0] in ("scenegen", "groundtruth")}
    ray = _tree(out)
    assert sorted(ray) == sorted(local)
    crops = {k.split("/")[1] for k in ray if k.startswith("groundtruth/") and k.count("/") > 1}
    assert len(crops) == 4  # the smoke manifest's 4 crops, each a task folder
    differ = [k for k in local if local[k] != ray[k]]
    assert not differ, f"files that differ between the local and the Ray executor: {differ}"


def _ray_task_pids() -> list[int]:
    """Ray worker processes executing a task now (Ray titles them ``ray::<function>``)."""
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::_call"):
                pids.append(int(d))
    return pids


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_and_duplicates_nothing(ray_executor, local_run, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    shutil.copytree(local_run / "scenegen", out / "scenegen")
    killed: list[int] = []
    stop = threading.Event()

    def kill_one() -> None:  # the first worker seen running a groundtruth task, 1 s into it
        seen: dict[int, float] = {}
        while not stop.is_set() and not killed:
            now = time.monotonic()
            for pid in _ray_task_pids():
                if now - seen.setdefault(pid, now) > 1.0:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    break
            time.sleep(0.1)

    killer = threading.Thread(target=kill_one, daemon=True)
    killer.start()
    try:
        _run(ray_executor, out, [GroundtruthStage()])
    finally:
        stop.set()
        killer.join()
    assert killed, "no Ray worker was seen running a task, so none was killed"
    ran = _tree(out)
    local = {k: v for k, v in _tree(local_run).items() if k.startswith("groundtruth/")}
    got = {k: v for k, v in ran.items() if k.startswith("groundtruth/")}
    assert sorted(got) == sorted(local)  # nothing lost, nothing extra
    assert [k for k in local if local[k] != got[k]] == []
    leftovers = [p.name for p in (out / "groundtruth").iterdir()
                 if p.name.startswith(".") and p.name != ".work"]
    assert leftovers == [], "a killed attempt left its temporary folder behind"


def test_a_task_that_kills_every_worker_fails_after_its_tries(ray_executor):
    t0 = time.monotonic()
    out = list(ray_executor.map_unordered(ray_tasks.die, [0]))
    assert len(out) == 1 and out[0].result is None
    assert out[0].error == "worker process died (WorkerCrashedError, 3 tries)"
    assert time.monotonic() - t0 < 120


def test_results_in_completion_order_with_a_bounded_number_in_flight(ray_executor, tmp_path):
    # The first item sleeps longest: completion order puts it last, submission order first.
    items = [(str(tmp_path), s) for s in (3.0, 0.5, 0.5, 0.5)]
    got = list(ray_executor.map_unordered(ray_tasks.sleep_then_count, items))
    assert sorted(o.index for o in got) == [0, 1, 2, 3]
    assert all(o.error is None for o in got)
    ends = [o.result[1] for o in got]
    assert ends == sorted(ends) and got[0].index != 0
    assert max(o.result[0] for o in got) == 2  # the instance's 2 CPUs ran two at once
    # The same instance, one in flight: never two at once although two CPUs are free.
    one = RayExecutor(workers=2, max_in_flight=1)
    got = list(one.map_unordered(ray_tasks.sleep_then_count, items))
    assert [o.index for o in got] == [0, 1, 2, 3]
    assert max(o.result[0] for o in got) == 1


def test_a_task_no_node_can_hold_is_an_input_error(ray_executor):
    from pipeline.errors import InputError

    gpu = r"asks for 1 GPU\(s\) \(--variant cuda_ad_rgb or --device cuda\), and no node"
    with pytest.raises(InputError, match=gpu):
        list(ray_executor.map_unordered(ray_tasks.square, [1], {"num_cpus": 1, "num_gpus": 1}))
    n = os.cpu_count()
    cpu = rf"asks for {n + 1} CPU\(s\) \(--threads\).*the most on one node: {n}\)"
    with pytest.raises(InputError, match=cpu):
        list(ray_executor.map_unordered(ray_tasks.square, [1], {"num_cpus": n + 1}))
