"""``bench gpu-compare``: where a CPU run and a GPU run of the same manifest must agree.

``tools/gpu_check.sh`` runs the smoke manifest twice, ``llvm_ad_rgb`` on the CPU and
``cuda_ad_rgb --device cuda``, and this compares the two run folders stage by stage, task by task
(matched by task id: the hashes differ, the variant is part of them):

- scenegen: the previews' mean (same scene, same seed and sampler: the two backends draw the same
  numbers, so they differ by float rounding and the rare path it diverts, not by noise);
- groundtruth: the GT fields' energy per crop and the feature images' mean;
- train_r, train_q: the final training loss (each trains on its own backend's data, and GPU
  kernels are not bitwise deterministic: a loose check, reported rather than required);
- eval: the reference image's mean and the unbiasedness verdicts.

Each row gives the largest relative difference over the stage's tasks and whether it is within
the row's tolerance.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

RENDER_TOL = 0.02
"""Relative difference allowed between two backends' renders of the same samples."""
TRAIN_TOL = 0.25
"""Relative difference of final losses expected between two devices' training runs."""


def _tasks(run: Path, stage: str) -> dict[str, Path]:
    index = run / stage / "index.json"
    if not index.is_file():
        return {}
    doc = json.loads(index.read_text())
    return {tid: run / stage / folder for tid, folder in doc["tasks"].items()}


def _exr_mean(path: Path) -> float:
    from pipeline.storage.exr import read_exr

    chans = read_exr(path)
    return float(np.mean([np.nanmean(a) for a in chans.values()]))


def _rel(a: float, b: float) -> float:
    scale = max(abs(a), abs(b), 1e-12)
    return abs(a - b) / scale


@dataclass(frozen=True)
class _Matched:
    """A stage's tasks in both runs: (task id, cpu folder, gpu folder) of those in both, and
    how many each run has."""

    stage: str
    pairs: list[tuple[str, Path, Path]]
    n_cpu: int
    n_gpu: int

    def row(self, what: str, diffs: list[float], tol: float) -> dict[str, Any]:
        worst = max(diffs) if diffs else None
        return {"stage": self.stage, "compared": what, "tasks": len(diffs),
                "cpu_tasks": self.n_cpu, "gpu_tasks": self.n_gpu, "max_rel_diff": worst,
                "tolerance": tol,
                "agree": bool(diffs) and self.n_cpu == self.n_gpu and worst <= tol}


def _matched(cpu: Path, gpu: Path, stage: str) -> _Matched:
    a, b = _tasks(cpu, stage), _tasks(gpu, stage)
    return _Matched(stage, [(t, a[t], b[t]) for t in sorted(set(a) & set(b))], len(a), len(b))


def compare_runs(cpu: str | Path, gpu: str | Path) -> list[dict[str, Any]]:
    """The rows of the comparison (module docstring) of run folders ``cpu`` and ``gpu``."""
    from pipeline.groundtruth.dataset import open_crop

    cpu, gpu = Path(cpu), Path(gpu)
    rows = []

    m = _matched(cpu, gpu, "scenegen")
    rows.append(m.row("preview mean", [
        _rel(_exr_mean(a / "preview.exr"), _exr_mean(b / "preview.exr"))
        for _, a, b in m.pairs if (a / "preview.exr").is_file()], RENDER_TOL))

    def energy(folder: Path) -> float:
        crop = open_crop(folder)
        return float(crop.gt(slice(None)).astype(np.float64).sum())

    m = _matched(cpu, gpu, "groundtruth")
    rows.append(m.row("GT field energy per crop",
                      [_rel(energy(a), energy(b)) for _, a, b in m.pairs], RENDER_TOL))
    rows.append(m.row("feature images' mean",
                      [_rel(_exr_mean(a / "features.exr"), _exr_mean(b / "features.exr"))
                       for _, a, b in m.pairs], RENDER_TOL))

    def final_loss(folder: Path, stage: str) -> float:
        metrics = json.loads((folder / "metrics.json").read_text())
        if stage == "train_r":
            return float(metrics["final_loss"])
        curve = metrics["pretrain"].get("loss") or [np.nan]
        return float(curve[-1])

    for stage in ("train_r", "train_q"):
        m = _matched(cpu, gpu, stage)
        rows.append(m.row("final training loss",
                          [_rel(final_loss(a, stage), final_loss(b, stage))
                           for _, a, b in m.pairs], TRAIN_TOL))

    def verdicts(folder: Path) -> dict[str, bool]:
        rep = json.loads((folder / "report.json").read_text())
        return {k: bool(v.get("passed")) for k, v in rep["unbiasedness"].items()}

    m = _matched(cpu, gpu, "eval")
    rows.append(m.row("reference image mean",
                      [_rel(_exr_mean(a / "images" / "reference.exr"),
                            _exr_mean(b / "images" / "reference.exr")) for _, a, b in m.pairs],
                      RENDER_TOL))
    rows.append(m.row("unbiasedness verdicts (1: differ)",
                      [0.0 if verdicts(a) == verdicts(b) else 1.0 for _, a, b in m.pairs], 0.0))
    return rows


def table(rows: list[dict[str, Any]], seconds: dict[str, dict[str, float]] | None = None
          ) -> str:
    """The rows as a Markdown table, with each stage's seconds on each device if given."""
    seconds = seconds or {}
    out = ["| stage | cpu s | gpu s | compared | tasks | max rel. diff | tolerance | agree |",
           "|---|---:|---:|---|---:|---:|---:|---|"]
    for r in rows:
        s = seconds.get(r["stage"], {})
        diff = "-" if r["max_rel_diff"] is None else f"{r['max_rel_diff']:.2e}"
        out.append(f"| {r['stage']} | {s.get('cpu', float('nan')):.1f} | "
                   f"{s.get('gpu', float('nan')):.1f} | {r['compared']} | "
                   f"{r['tasks']} ({r['cpu_tasks']}/{r['gpu_tasks']}) | {diff} | "
                   f"{r['tolerance']:g} | {'yes' if r['agree'] else 'NO'} |")
    return "\n".join(out)
