"""Two small real stages for testing the runner: seeded numpy work written as EXR, npy and JSON.

``demo`` makes a seeded field per task (several files, written with pauses so that a kill lands
mid-task); ``demo_sum`` reads each demo task's published outputs and reduces them. Task behaviour is
chosen through the environment of the parent process: DEMO_TASKS (count), DEMO_MODES
("3:raise,5:crash,6:input").
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping

import numpy as np

from pipeline.errors import InputError
from pipeline.manifest import Manifest
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.storage import atomic_write_json, read_exr, write_exr


class DemoStage(Stage):
    name = "demo"

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        n = int(os.environ.get("DEMO_TASKS", "8"))
        modes = dict(kv.split(":") for kv in os.environ.get("DEMO_MODES", "").split(",") if kv)
        return [Task(f"t{i:03d}", {"index": i, "mode": modes.get(str(i), "ok")})
                for i in range(n)]

    def run_task(self, ctx: TaskContext) -> None:
        mode = ctx.task.inputs["mode"]
        if mode == "raise":
            raise RuntimeError("demo failure")
        if mode == "input":
            raise InputError("demo.yaml: field x = -1: expected >= 0")
        if mode == "crash":
            os._exit(3)
        rng = ctx.rng("field")
        field = rng.standard_normal((48, 48, 3)).astype(np.float32)
        for part in range(3):
            time.sleep(0.08)
            write_exr(ctx.out_dir / f"part{part}.exr", {"field": field * (part + 1)})
        np.save(ctx.out_dir / "values.npy", ctx.rng("values").random(2000))
        atomic_write_json(ctx.out_dir / "meta.json",
                          {"task": ctx.task.id, "seed32": ctx.seed32("meta")})


class DemoSumStage(Stage):
    name = "demo_sum"
    depends_on = ("demo",)

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        demo = upstream["demo"]
        return [Task(f"sum-{tid}", {}, {"demo": path}) for tid, path in sorted(demo.tasks.items())]

    def run_task(self, ctx: TaskContext) -> None:
        src = ctx.task.upstream["demo"]
        values = np.load(src / "values.npy")
        field = read_exr(src / "part2.exr")["field.R"]
        atomic_write_json(ctx.out_dir / "sum.json",
                          {"values": float(values.sum()), "field": float(field.sum())})

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        total = sum(1 for _ in outputs.tasks)
        atomic_write_json(outputs.root / "summary.json", {"tasks": total})
