"""The eval stage: one task per test scene of the manifest (``eval.scenes``), then a summary.

Each task runs ``scene_eval.evaluate_scene`` (reference, every method at every budget, the
report) into its task folder. The tasks are timed, so they run one at a time in the main process
with every core (``exclusive``), whatever ``--workers`` says. References are cached in
``<run>/eval/.reference-cache/`` by (scene, resolution, spp, depth), across reruns. ``finalize``
writes ``summary.json``, ``summary.md`` and ``report.html`` (an index of the scenes' viewers):
per scene and budget each method's rMSE and its ratio to its baseline (``pt``; for the preview
and irradiance methods, their application's Monte Carlo image), and each method's unbiasedness
test.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from pipeline.manifest import Manifest
from pipeline.manifest.method_names import LEARNED_KINDS, parse_method_name
from pipeline.render.scenes import BUILTIN
from pipeline.runner import Stage, StageOutputs, Task, TaskContext
from pipeline.storage import atomic_write_json, atomic_write_text


def checkpoint_digest(folder: str | None) -> str:
    """The sha256 of a learned checkpoint's files (None: the shipped one): its tasks rerun when
    the weights change."""
    from pipeline.adaptive.checkpoint import SHIPPED

    root = Path(folder) if folder else SHIPPED
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.safetensors")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _task_id(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name) or "scene"


class EvalStage(Stage):
    name = "eval"
    depends_on = ("scenegen",)
    code_packages = ("pipeline.render", "pipeline.directions", "pipeline.storage",
                     "pipeline.scenes", "pipeline.adaptive", "pipeline.networks",
                     "pipeline.groundtruth")
    exclusive = True
    uses_torch = True  # the learned methods' networks

    def dependencies(self, manifest: Manifest) -> tuple[str, ...]:
        """scenegen only when a test scene is one of its tasks (not a built-in or a file)."""
        generated = any(e not in BUILTIN and not manifest.resolve_path(e).is_file()
                        for e in manifest.eval.scenes)
        return ("scenegen",) if generated else ()

    def section(self, manifest: Manifest) -> dict[str, Any]:
        out = {"seed": manifest.seed, "variant": manifest.render.variant,
               "max_depth": manifest.eval.depth(manifest.render),
               "eval": manifest.eval.model_dump(mode="json")}
        if any(parse_method_name(m).kind in LEARNED_KINDS for m in manifest.eval.methods):
            out["checkpoint_sha256"] = checkpoint_digest(manifest.eval.checkpoint)
        return out

    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        scenes = upstream["scenegen"].tasks if "scenegen" in upstream else {}
        out = []
        for entry in manifest.eval.scenes:
            if entry in scenes:
                out.append(Task(_task_id(entry), {"scene": entry}, {"scene": scenes[entry]}))
            elif entry in BUILTIN:
                out.append(Task(_task_id(entry), {"scene": entry}, {}))
            else:
                path = manifest.resolve_path(entry)
                if not path.is_file():
                    raise InputError(f"eval.scenes: {entry!r} is not a scenegen task of this "
                                     f"run, a built-in ({', '.join(BUILTIN)}) or a file")
                digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
                out.append(Task(_task_id(path.parent.name if path.stem == "scene"
                                         else path.stem),
                                {"scene": str(path.resolve()), "sha256": digest}, {}))
        return out

    def run_task(self, ctx: TaskContext) -> None:
        from pipeline.eval.scene_eval import SceneRun, evaluate_scene

        spec = (str(ctx.task.upstream["scene"] / "scene.xml") if "scene" in ctx.task.upstream
                else ctx.task.inputs["scene"])
        run = SceneRun(ctx.seed32("eval"), ctx.manifest.render, progress=ctx.show_progress,
                       device=ctx.device)
        cache = ctx.out_dir.parent / ".reference-cache"
        evaluate_scene(spec, ctx.out_dir, ctx.manifest.eval, run, cache)

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:
        from pipeline.eval.report.data import budget_heads

        reports = {tid: json.loads((f / "report.json").read_text())
                   for tid, f in sorted(outputs.tasks.items())}
        summary: dict[str, Any] = {"manifest": manifest.name, "scenes": {}}
        lines = [f"# Evaluation summary: {manifest.name}", "",
                 "rMSE of the median run (its ratio to the baseline: pt, or the preview's and the "
                 "irradiance's Monte Carlo image; with repeats, the ratio of the mean rMSEs in "
                 "brackets) per scene, method and budget; unbiasedness test result.", ""]
        for tid, rep in reports.items():
            entry = summary["scenes"][tid] = scene_summary(rep)
            budgets = rep["budgets"]
            lines += [f"## {tid}", "", "| method | baseline | "
                      + " | ".join(budget_heads(rep, budgets))
                      + " | unbiased |", "|---|---|" + "---:|" * len(budgets) + "---|"]
            for name, row in entry["methods"].items():
                cells = [f"{r:.3g}" + (f" ({ratio:.2f})" if ratio is not None else "")
                         + (f" [{of_means:.2f}]" if of_means is not None else "")
                         for r, ratio, of_means in zip(row["rmse"], row["ratio_to_baseline"],
                                                       row["ratio_of_means"], strict=True)]
                ok = row["unbiased"]
                lines.append(f"| {name} | {row['baseline']} | " + " | ".join(cells) + " | "
                             + ("-" if ok is None else ("passed" if ok else "REJECTED")) + " |")
            lines.append("")
        atomic_write_json(Path(outputs.root) / "summary.json", summary)
        atomic_write_text(Path(outputs.root) / "summary.md", "\n".join(lines) + "\n")
        from pipeline.eval.report.html import write_index_page

        write_index_page(outputs.root, f"Evaluation: {manifest.name}",
                         [(tid, outputs.tasks[tid], rep, summary["scenes"][tid])
                          for tid, rep in reports.items()])


def scene_summary(rep: Mapping[str, Any]) -> dict[str, Any]:
    """A scene's entry of summary.json from its report: the budgets, and per method its median
    runs' rMSE, their ratio to its baseline's, the ratio of mean rMSEs, the times and the
    unbiasedness result."""
    apps = rep.get("applications") or {}
    baseline = {n: info["baseline"] for info in apps.values() for n in info["methods"]}
    rows = {}
    for name, entries in rep["methods"].items():
        base_name = baseline.get(name, "pt")
        base = {e["budget_s"]: float(e["rmse"]) for e in rep["methods"].get(base_name, [])}
        ratios, of_means = [], []
        for e in entries:
            r = float(e["rmse"])
            ratios.append(r / base[e["budget_s"]] if base.get(e["budget_s"], 0) > 0 else None)
            mean_ratio = (e.get("comparison") or {}).get("ratio_of_means")
            of_means.append(None if mean_ratio is None else float(mean_ratio))
        test = rep.get("unbiasedness", {}).get(name, {})
        rows[name] = {"rmse": [float(e["rmse"]) for e in entries], "baseline": base_name,
                      "ratio_to_baseline": ratios, "ratio_of_means": of_means,
                      "time_s": [float(e["time_s"]) for e in entries],
                      "unbiased": test.get("passed"), "min_p": test.get("min_p")}
    return {"budgets": rep["budgets"], "budget_spp": (rep.get("budget_spp") or {}).get("spp"),
            "methods": rows, "reference": rep["reference"]}


def index_scenes(root: str | Path) -> list[tuple[str, Path, dict[str, Any], dict[str, Any]]]:
    """(task id, report folder, report, its summary.json entry) of every scene of the eval
    stage folder ``root``."""
    outputs = StageOutputs.load(Path(root).parent, Path(root).name)
    summary = json.loads((Path(root) / "summary.json").read_text())["scenes"]
    return [(tid, Path(f), json.loads((Path(f) / "report.json").read_text()), summary[tid])
            for tid, f in sorted(outputs.tasks.items())]
