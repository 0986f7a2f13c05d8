"""``bench executor``: what the Ray executor costs over the local one, on the same stage.

Runs the groundtruth stage of a manifest (default: the smoke manifest) ``repeats`` times with
each executor, alternating, with the same workers and threads per task, each time into a fresh
run folder that holds the same scenegen outputs. The ratio is of the median stage wall times
(Ray over local); starting the local Ray instance is timed apart (a cluster is started once
for many stages), and ``ratio_with_start`` charges it to one stage. Every Ray run's outputs are
compared with the first local run's, byte for byte, timings excepted. On one machine overhead
is all this measures; scaling needs more machines.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from pipeline.groundtruth.stage import GroundtruthStage
from pipeline.manifest import load_manifest
from pipeline.runner import LocalExecutor, run_stage
from pipeline.runner.stage import write_resolved_manifest
from pipeline.scenegen.stage import ScenegenStage


def output_tree(root: Path) -> dict[str, bytes]:
    """A stage folder's files by path, timings excepted (the one thing two runs differ in)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "timing.json"}


def bench_executor(manifest: str | Path = "manifests/smoke.yaml", workers: int = 2,
                   threads: int | None = None, repeats: int = 3,
                   address: str | None = None) -> dict[str, Any]:
    from pipeline.render.variant import threads_per_worker
    from pipeline.runner.ray_executor import RayExecutor

    m = load_manifest(manifest)
    threads = threads or threads_per_worker(workers)
    with tempfile.TemporaryDirectory(prefix="bench-executor-") as tmp:
        base = Path(tmp) / "base"
        write_resolved_manifest(base, m)
        report = run_stage(ScenegenStage(), m, base, LocalExecutor(workers), progress=False,
                           threads=threads)
        if not report.ok:
            raise RuntimeError(f"scenegen failed: {report.failed}")
        t0 = time.perf_counter()
        ray_ex = RayExecutor(workers, address, m.runner.tasks_per_worker)
        start_s = time.perf_counter() - t0
        times: dict[str, list[float]] = {"local": [], "ray": []}
        reference: dict[str, bytes] | None = None
        identical = True
        tasks = 0
        try:
            for r in range(repeats):
                for kind in ("local", "ray"):
                    out = Path(tmp) / f"{kind}{r}"
                    shutil.copytree(base, out)
                    ex = LocalExecutor(workers, m.runner.tasks_per_worker) if kind == "local" \
                        else ray_ex
                    t = time.perf_counter()
                    rep = run_stage(GroundtruthStage(), m, out, ex, progress=False,
                                    threads=threads)
                    times[kind].append(time.perf_counter() - t)
                    if not rep.ok:
                        raise RuntimeError(f"groundtruth ({kind}) failed: {rep.failed}")
                    tasks = rep.ran
                    tree = output_tree(out / "groundtruth")
                    if reference is None:
                        reference = tree
                    elif tree != reference:
                        identical = False
                    shutil.rmtree(out)
        finally:
            ray_ex.close()
    local, ray = statistics.median(times["local"]), statistics.median(times["ray"])
    return {
        "manifest": str(manifest), "stage": "groundtruth", "tasks": tasks,
        "workers": workers, "threads_per_task": threads, "repeats": repeats,
        "cores": os.cpu_count(), "address": address or "local instance",
        "local_s": times["local"], "ray_s": times["ray"],
        "local_s_median": local, "ray_s_median": ray, "ray_start_s": start_s,
        "ratio": ray / local, "ratio_with_start": (ray + start_s) / local,
        "identical_outputs": identical,
    }
