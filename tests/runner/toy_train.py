"""A toy stateful stage for the runner's resume test: a seeded least-squares fit by SGD with
momentum, checkpointed every few steps in the task's work folder.

Each step's data derive from (manifest seed, task, step), and the checkpoint holds the weights,
the momentum and the step, so a run resumed from any checkpoint ends byte-identical to one that
was never stopped. Every start and every step is appended to the file named by ``TOY_LOG`` (for the
test to see where a run started and when to kill it); ``TOY_STEPS`` and ``TOY_EVERY`` size it.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Mapping

import numpy as np

from pipeline.manifest import Manifest
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.runner.checkpoint import load_checkpoint, save_checkpoint
from pipeline.storage import atomic_write_json

DIM = 16


def _log(line: str) -> None:
    path = os.environ.get("TOY_LOG")
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(line + "\n")


class ToyTrainStage(Stage):
    name = "toy_train"
    code_modules = ("tests.runner.toy_train",)

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        return [Task("fit", {"steps": int(os.environ.get("TOY_STEPS", "60")),
                             "every": int(os.environ.get("TOY_EVERY", "4")), "lr": 0.05})]

    def run_task(self, ctx: TaskContext) -> None:
        steps, every, lr = (ctx.task.inputs[k] for k in ("steps", "every", "lr"))
        truth = ctx.rng("truth").standard_normal(DIM)
        w, v, start = np.zeros(DIM), np.zeros(DIM), 0
        found = load_checkpoint(ctx.work_dir)
        if found is not None:
            start, state = found
            with np.load(io.BytesIO(state)) as f:
                w, v = f["w"], f["v"]
        _log(f"start {start}")
        with ctx.progress(total=steps, desc="fit", initial=start) as bar:
            for step in range(start, steps):
                x = ctx.rng("batch", step).standard_normal((32, DIM))
                y = x @ truth
                r = x @ w - y
                v = 0.9 * v + x.T @ r / len(x)
                w = w - lr * v
                if (step + 1) % every == 0:
                    buf = io.BytesIO()
                    np.savez(buf, w=w, v=v)
                    save_checkpoint(ctx.work_dir, step + 1, buf.getvalue())
                _log(f"step {step + 1}")
                bar.update(1)
                time.sleep(0.04)
        np.save(ctx.out_dir / "weights.npy", w)
        atomic_write_json(ctx.out_dir / "fit.json",
                          {"error": float(np.abs(w - truth).max()), "steps": steps})
