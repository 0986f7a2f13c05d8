"""The train_q stage: one task, the Q-network on the R-network of ``train_q.r_network``.

The task, in its work folder (each step resumes after a kill):

1. ``examples/train/``: states and exhaustively evaluated blocks of the first
   ``pretrain_crops`` train crops; ``examples/test/``: the same for ``heldout_crops`` test
   crops (``examples``);
2. ``pretrain/``: the deterministic pre-training; then ``finetune/``: Algorithm 1 on the train
   crops (``train``);
3. the held-out ranking of the pre-trained and of the fine-tuned network, and Fig. 10 on the
   held-out test crops (``evaluate``), one JSON per crop in ``compare/``.

It publishes::

    q.safetensors     the Q-network (``networks.qnet``) with the R-network it was trained on,
                      the G normalization, the limits and the stop fraction in its metadata
    q-pretrained.safetensors  the network after the pre-training alone
    metrics.json      learning curves, ranking scores, the GT-noise check of the rewards,
                      Fig. 10's table, times
    report.md         the same as tables, with learning_curves.png and partitions.png
    tensorboard/      the training scalars
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.manifest import Manifest
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.storage import atomic_write_json, atomic_write_text
from pipeline.train_q import METRICS, PRETRAINED, Q_WEIGHTS

TASK = "q"


class TrainQStage(Stage):
    name = "train_q"
    depends_on = ("groundtruth", "train_r")
    uses_torch = True
    code_modules = ("pipeline.train_q.environment", "pipeline.train_q.examples",
                    "pipeline.train_q.train", "pipeline.train_q.evaluate",
                    "pipeline.train_q.stage")
    code_packages = ("pipeline.adaptive", "pipeline.networks", "pipeline.runner")

    def section(self, manifest: Manifest) -> dict[str, Any]:
        return {"seed": manifest.seed, "train_q": manifest.train_q.model_dump(mode="json"),
                "q": manifest.networks.q.model_dump(mode="json"),
                "hierarchy": manifest.hierarchy.model_dump(mode="json"),
                "variant": manifest.render.variant, "max_depth": manifest.render.max_depth}

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        from pipeline.groundtruth import crop_splits

        cfg = manifest.train_q
        rtasks = upstream["train_r"].tasks
        if cfg.r_network not in rtasks:
            raise InputError(f"train_q.r_network: {cfg.r_network!r} is not a train_r task of "
                             f"this run (have: {', '.join(sorted(rtasks)) or 'none'})")
        crops = upstream["groundtruth"].tasks
        splits = crop_splits(upstream["groundtruth"])
        train = [t for t, s in sorted(splits.items()) if s == "train"]
        test = [t for t, s in sorted(splits.items()) if s == "test"]
        if not train or not test:
            raise InputError(f"train_q: the groundtruth has {len(train)} train and {len(test)} "
                             "test crops; groundtruth.splits must give both")
        train = _spread(train, cfg.pretrain_crops)
        test = _spread(test, cfg.heldout_crops)
        up = {"r": rtasks[cfg.r_network]}
        up.update({f"train/{t}": crops[t] for t in train})
        up.update({f"test/{t}": crops[t] for t in test})
        return [Task(TASK, {"train": train, "test": test, "r_network": cfg.r_network}, up)]

    def run_task(self, ctx: TaskContext) -> None:
        import torch

        from pipeline.adaptive.algorithm2 import QModel
        from pipeline.adaptive.qfeatures import CHANNELS
        from pipeline.adaptive.reconstruct import RModel
        from pipeline.adaptive.state import Limits
        from pipeline.distributed import launch
        from pipeline.networks.qnet import QNetwork, save_q
        from pipeline.render.variant import init_mitsuba
        from pipeline.train_q import examples as X
        from pipeline.train_q.environment import Environment
        from pipeline.train_q.evaluate import compare_partitions, predict, ranking, summarize
        from pipeline.train_q.report import partition_pictures, write_report
        from pipeline.train_q.train import finetune, pretrain, pretrain_in

        m, cfg, qcfg = ctx.manifest, ctx.manifest.train_q, ctx.manifest.networks.q
        threads = cfg.threads or ctx.threads
        if threads:
            torch.set_num_threads(threads)
        mi = init_mitsuba(m.render.variant, threads=ctx.threads)
        work = ctx.work_dir or ctx.out_dir / ".work"
        up = {k: Path(v) for k, v in ctx.task.upstream.items()}
        rmodel = RModel.load(up["r"], ctx.device)
        limits = Limits.from_manifest(m.hierarchy)
        t_start = time.perf_counter()

        def env_of(folder: Path) -> Environment:
            return Environment(mi, folder, m.hierarchy.tile_size, rmodel, limits, qcfg.gamma,
                               m.render.max_depth, m.render.rays_per_batch,
                               ctx.seed32("env", folder.name))

        def make_examples(split: str) -> list[Path]:
            folder = work / "examples" / split
            folder.mkdir(parents=True, exist_ok=True)
            out = []
            ids = ctx.task.inputs[split]
            with ctx.progress(len(ids), f"{split} examples", "crop") as bar:
                for tid in ids:
                    path = folder / f"{tid}.npz"
                    if not path.is_file():
                        env = env_of(up[f"{split}/{tid}"])
                        X.save(path, X.crop_examples(env, ctx.rng("examples", tid),
                                                     cfg.states_per_crop, cfg.walk_steps,
                                                     cfg.blocks_per_state))
                    out.append(path)
                    bar.update(1)
            return out

        t0 = time.perf_counter()
        train_ex = X.load(make_examples("train"))
        test_ex = X.load(make_examples("test"))
        t_examples = time.perf_counter() - t0

        def writer(path: Path) -> Any:
            from torch.utils.tensorboard import SummaryWriter

            return SummaryWriter(str(path))

        tb = writer(work / "tensorboard")
        torch.manual_seed(ctx.seed32("init"))
        net = QNetwork(qcfg, CHANNELS).to(ctx.device)
        t0 = time.perf_counter()
        processes = m.runner.train_processes
        if processes == 1:
            pre_curve = pretrain(net, train_ex, qcfg, cfg, ctx.rng("pretrain"),
                                 work / "pretrain", ctx.device, tb, ctx.progress)
        else:  # data-parallel: rank 0's weights and curve come back
            state, pre_curve = launch(
                pretrain_in, processes, ctx.device,
                {k: v.cpu() for k, v in net.state_dict().items()}, qcfg, CHANNELS, train_ex,
                cfg, ctx.rng("pretrain").bit_generator.state, work / "pretrain",
                threads=threads)
            net.load_state_dict(state)
            for step, loss in zip(pre_curve.steps, pre_curve.loss, strict=True):
                tb.add_scalar("pretrain/loss", loss, step)
        t_pre = time.perf_counter() - t0
        save_q(ctx.out_dir / PRETRAINED, net, {"phase": "pretrained"})
        net.to(ctx.device)
        rank_pre = ranking(predict(net, test_ex, ctx.device), test_ex)
        rank_pre_train = ranking(predict(net, train_ex, ctx.device), train_ex)
        train_ids = ctx.task.inputs["train"]
        ft_curve, ft = finetune(net, lambda i: env_of(up[f"train/{train_ids[i]}"]),
                                len(train_ids), qcfg, cfg, ctx.rng("finetune"),
                                work / "finetune", ctx.device, tb, ctx.progress, train_ex)
        rank_ft = ranking(predict(net, test_ex, ctx.device), test_ex)
        tb.close()

        qmodel = QModel(net.eval(), rmodel.rec.norm, ctx.device)
        cmp_dir = work / "compare"
        cmp_dir.mkdir(parents=True, exist_ok=True)
        per_crop, pictures = [], None
        t0 = time.perf_counter()
        with ctx.progress(len(ctx.task.inputs["test"]), "fig. 10", "crop") as bar:
            for tid in ctx.task.inputs["test"]:
                env = env_of(up[f"test/{tid}"])
                scores, res = compare_partitions(env, qmodel, cfg.stop_fraction,
                                                 m.hierarchy.initial_depth, m.eval.alpha_max,
                                                 cfg.actions_per_step, cfg.block_stop)
                per_crop.append({k: v for k, v in scores.items() if not k.startswith("_")})
                if pictures is None and res.states:
                    pictures = partition_pictures(work, env, res.states[0],
                                                  scores["_greedy_states"][0])
                bar.update(1)
        fig10 = summarize(per_crop)
        fig10["algorithm2_seconds"] = time.perf_counter() - t0
        meta = {"r_network": ctx.task.inputs["r_network"], "channels": CHANNELS,
                "normalization": rmodel.rec.norm.to_json(),
                "limits": {"max_depth": limits.max_depth, "max_spb": limits.max_spb,
                           "max_actions": limits.max_actions},
                "initial_depth": m.hierarchy.initial_depth, "stop_fraction": cfg.stop_fraction,
                "actions_per_step": cfg.actions_per_step, "block_stop": cfg.block_stop,
                "pretrain_steps": cfg.pretrain_steps, "finetune": ft}
        save_q(ctx.out_dir / Q_WEIGHTS, net.cpu(), meta)
        metrics = {
            "examples": {"train_blocks": int(len(train_ex["x"])),
                         "test_blocks": int(len(test_ex["x"])),
                         "train_crops": len(train_ids),
                         "test_crops": len(ctx.task.inputs["test"]), "seconds": t_examples},
            "pretrain": {"steps": pre_curve.steps, "loss": pre_curve.loss, "seconds": t_pre},
            "finetune": {"steps": ft_curve.steps, "loss": ft_curve.loss, **ft},
            "ranking_pretrained": rank_pre, "ranking_pretrained_train": rank_pre_train,
            "ranking": rank_ft, "fig10": fig10,
            "seconds": time.perf_counter() - t_start, "device": ctx.device,
        }
        metrics = _finite(metrics)
        atomic_write_json(ctx.out_dir / METRICS, metrics)
        if pictures is not None:
            shutil.copy(pictures, ctx.out_dir / "partitions.png")
        write_report(ctx.out_dir, m.name, metrics)
        if (work / "tensorboard").is_dir():
            shutil.copytree(work / "tensorboard", ctx.out_dir / "tensorboard")

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        for folder in outputs.tasks.values():
            report = Path(folder) / "report.md"
            if report.is_file():
                atomic_write_text(Path(outputs.root) / "report.md", report.read_text())
                metrics = json.loads((Path(folder) / METRICS).read_text())
                atomic_write_json(Path(outputs.root) / "report.json", metrics["fig10"])


def _finite(x: Any) -> Any:
    """``x`` with every NaN or infinite float replaced by None (JSON has neither)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _spread(ids: list[str], n: int) -> list[str]:
    """``n`` ids spread evenly over the sorted list (every base scene gets a share)."""
    if len(ids) <= n:
        return list(ids)
    idx = sorted({int(round(i * (len(ids) - 1) / max(n - 1, 1))) for i in range(n)})
    return [ids[i] for i in idx]
