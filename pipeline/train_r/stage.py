"""The train_r stage: one task per R-network and input set (paper sections 4 and 6.1).

Tasks are named by the network's kind (``image-direction``) for the paper's inputs and
``<kind>+extended`` for the extended inputs (``examples``).

A task prepares the groundtruth crops of the train, validation and test splits, trains its
network in its work folder (``train``; checkpoints survive a kill; the validation loss goes to
TensorBoard), then, if the manifest asks, a blend head on the frozen network (``refine``),
chooses on the validation split how the network's values are refined (a prior candidate, the
blend head, or nothing: ``evaluate.choose_prior``), scores it and the raw sample means on the
test split (``evaluate``), and publishes::

    weights.safetensors   the network (``networks.io``: loads without running code), with its
                          kind, configuration, input normalization and ``prior_samples`` (the
                          shrinking toward the samples, ``networks.shrink``; None: none) in the
                          metadata, and the blend head (``networks.blend``) if it was chosen
    metrics.json          Fig. 7's errors per (spb, depth) for the network as stored (with its
                          refinement), without it, and for the raw means; the validation
                          ratios of every candidate; the inference time per megapixel, the
                          training time and steps
    tensorboard/          the training scalars

``finalize`` writes the comparison of every network (``report``). The report's code is not part
of the tasks' code version: editing it reruns no training. Prepared crops are shared by the
stage's tasks in ``OUT/train_r/.prepared/<code version of the preparation>/``, a cache like eval's
reference cache: crop folders are content-named, so a prepared file is valid wherever it is read.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.manifest import Manifest
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.storage import atomic_write_json

WEIGHTS = "weights.safetensors"
METRICS = "metrics.json"
PREPARED = ".prepared"


def task_name(kind: str, inputs: str) -> str:
    """The task id of network ``kind`` trained on input set ``inputs``."""
    return kind if inputs == "paper" else f"{kind}+{inputs}"


class TrainRStage(Stage):
    name = "train_r"
    depends_on = ("groundtruth",)
    renders = False
    uses_torch = True
    code_modules = ("pipeline.train_r.examples", "pipeline.train_r.prepare",
                    "pipeline.train_r.augment", "pipeline.train_r.loss",
                    "pipeline.train_r.train", "pipeline.train_r.refine",
                    "pipeline.train_r.evaluate", "pipeline.train_r.stage")
    code_packages = ("pipeline.networks", "pipeline.runner")

    def section(self, manifest: Manifest) -> dict[str, Any]:
        return {"seed": manifest.seed, "train_r": manifest.train_r.model_dump(mode="json"),
                "r": manifest.networks.r.model_dump(mode="json")}

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        from pipeline.groundtruth import crop_splits

        crops = upstream["groundtruth"].tasks
        splits = crop_splits(upstream["groundtruth"])
        train = [t for t, s in splits.items() if s == "train"]
        test = [t for t, s in splits.items() if s == "test"]
        val = [t for t, s in splits.items() if s == "validation"]
        if not train or not test:
            raise InputError(f"train_r: the groundtruth has {len(train)} train and {len(test)} "
                             "test crops; groundtruth.splits must give both at least one")
        for field in ("prior_samples", "blend_steps"):
            if getattr(manifest.train_r, field) and not val:
                raise InputError(f"train_r.{field}: choosing the refinement needs validation "
                                 "crops; groundtruth.splits.validation gives none")
        up = {f"{s}/{t}": crops[t] for t, s in splits.items()}
        return [Task(task_name(kind, inputs),
                     {"kind": kind, "inputs": inputs, "train": train, "validation": val,
                      "test": test}, up)
                for kind in manifest.train_r.networks for inputs in manifest.train_r.inputs]

    def run_task(self, ctx: TaskContext) -> None:
        import torch

        from pipeline.distributed import launch
        from pipeline.networks.io import save_weights
        from pipeline.train_r.evaluate import (
            BLEND,
            choose_prior,
            column,
            image_ratio,
            prior_name,
            score,
            worst_ratio,
        )
        from pipeline.train_r.prepare import prepare
        from pipeline.train_r.refine import train_blend
        from pipeline.train_r.train import tensorboard_writer, train_network_in

        cfg, rcfg = ctx.manifest.train_r, ctx.manifest.networks.r
        # One torch thread per core this worker owns: more threads than cores stalls torch's
        # small convolutions badly on a shared machine.
        threads = cfg.threads or ctx.threads
        if threads:
            torch.set_num_threads(threads)
        from pipeline.runner.task import source_hash
        from pipeline.train_r import examples
        from pipeline.train_r import prepare as preparation

        kind = ctx.task.inputs["kind"]
        inputs = ctx.task.inputs.get("inputs", "paper")
        work = ctx.work_dir or ctx.out_dir / ".work"
        folders = {k: Path(v) for k, v in ctx.task.upstream.items()}
        # One preparation for every network of the stage, named by the code that makes it.
        cache = ctx.out_dir.parent / PREPARED / source_hash(
            [Path(examples.__file__), Path(preparation.__file__)])
        train_files = prepare([folders[f"train/{t}"] for t in ctx.task.inputs["train"]], cache)
        test_files = prepare([folders[f"test/{t}"] for t in ctx.task.inputs["test"]], cache)
        val_files = prepare([folders[f"validation/{t}"]
                             for t in ctx.task.inputs.get("validation", [])], cache)

        depths = set(ctx.manifest.groundtruth.dense_depths())
        if not depths:
            gt = ctx.manifest.groundtruth
            raise InputError(f"train_r: no block depth of groundtruth.block_depths "
                             f"{gt.block_depths} has {gt.min_gt_samples_per_block} GT samples "
                             f"a block (groundtruth.min_gt_samples_per_block); raise "
                             f"gt_samples_per_cell or use coarser depths")
        processes = ctx.manifest.runner.train_processes
        result = launch(train_network_in, processes, ctx.device, kind, train_files, rcfg, cfg,
                        seed=ctx.seed32("train", kind), work=work, device=ctx.device,
                        inputs=inputs, validation=val_files,
                        progress=ctx.progress if processes == 1 else None,
                        writer_factory=tensorboard_writer, depths=depths,
                        threads=threads)
        net, norm = result.net.to(ctx.device), result.normalization
        head, blend_loss = None, None
        if cfg.blend_steps:
            (work / "blend").mkdir(parents=True, exist_ok=True)
            head, blend_loss = train_blend(net, norm, train_files, cfg,
                                           seed=ctx.seed32("blend", kind), work=work / "blend",
                                           device=ctx.device, inputs=inputs,
                                           progress=ctx.progress,
                                           desc=f"{ctx.task.id} blend")
            head = head.cpu()  # the scoring runs it on the CPU
        prior, prior_ratios = (choose_prior(net, norm, val_files, cfg.prior_samples,
                                            ctx.device, inputs, head, depths)
                               if cfg.prior_samples or head is not None else (None, {}))
        chosen = head if prior == BLEND else None
        meta = {"kind": kind, "inputs": inputs, "config": rcfg.model_dump(mode="json"),
                "normalization": norm.to_json(), "steps": result.steps,
                "best_step": result.best_step,
                "prior_samples": None if prior == BLEND else prior,
                "depths": sorted(depths)}
        # save_weights copies the weights to the CPU
        save_weights(ctx.out_dir / WEIGHTS, net, meta, blend=chosen)
        sc, speed = score(net, norm, test_files, ctx.device, inputs,
                          (prior,) if prior is None else (prior, None), chosen, depths)
        atomic_write_json(ctx.out_dir / METRICS, {
            "kind": kind, "inputs": inputs, "depths": sorted(depths),
            "rows": sc.rows(column(prior)), "image": sc.image_rows(column(prior)),
            "ratio": worst_ratio(sc, column(prior)),
            "black_ratio": worst_ratio(sc, column(prior), "black"),
            "image_ratio": image_ratio(sc, column(prior)),
            "inference_s_per_megapixel": speed,
            "refinement": prior_name(prior), "prior_samples": meta["prior_samples"],
            "validation_prior_ratios": prior_ratios, "blend_final_loss": blend_loss,
            "rows_without_prior": None if prior is None else sc.rows(column(None)),
            "train_seconds": result.seconds, "final_loss": result.final_loss,
            "validation_loss": result.validation_loss, "best_step": result.best_step,
            "steps": result.steps, "device": ctx.device,
            "train_crops": len(train_files), "validation_crops": len(val_files),
            "test_crops": len(test_files)})
        if (work / "tensorboard").is_dir():
            shutil.copytree(work / "tensorboard", ctx.out_dir / "tensorboard")

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        from pipeline.train_r.report import write_report

        metrics = {tid: json.loads((f / METRICS).read_text())
                   for tid, f in sorted(outputs.tasks.items())}
        write_report(Path(outputs.root), manifest.name, metrics)
