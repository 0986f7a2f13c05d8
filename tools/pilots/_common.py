"""Shared pieces of the pilot scripts: where a run's prepared crops are, and bench-style scores."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.runner.task import source_hash
from pipeline.train_r import examples, prepare
from pipeline.train_r.evaluate import Scores, predict, worst_ratio
from pipeline.train_r.examples import CropExamples


def split_files(runs: Path, checkpoint: Path, split: str) -> list[Path]:
    """The prepared files of ``split`` of a train_r task, in the stage's prepared cache."""
    cache = runs / "cpu/train_r/.prepared" / source_hash(
        [Path(examples.__file__), Path(prepare.__file__)])
    task = json.loads((checkpoint / "task.json").read_text())
    files = (cache / f"{v}.npz" for k, v in task["upstream"].items() if k.startswith(split + "/"))
    return [f for f in files if f.is_file()]


def newest(folder: Path, n: int | None = None) -> list[Path]:
    """The ``n`` most recently prepared files of ``folder`` (all if None), sorted by name: a
    bench folder keeps the crops of earlier dataset settings beside the current ones."""
    fs = sorted(folder.glob("*.npz"), key=lambda p: p.stat().st_mtime)
    return sorted(fs[-n:] if n else fs)


def living_room_sets(runs: Path) -> dict[str, list[Path]]:
    """The prepared crops that ``bench reconstruct`` made on living-room (newest per folder)."""
    return {"W64": newest(runs / "recon-living-64/prepared", 3),
            "W128": newest(runs / "recon-living-128/prepared", 3),
            "W128-8crops": newest(runs / "recon-living-128-c8/prepared")}


def bench_ratios(preds, files: list[Path]) -> dict:
    """``bench reconstruct``'s ratio for each prediction ``preds(ex)`` returns (a dict: name ->
    child values): (the worst over rows, {"spb/depth": network/raw block error}), by the
    noise-corrected block error of ``train_r.evaluate``."""
    sc = Scores()
    names: dict[str, None] = {}  # in first-seen order
    for f in files:
        ex = CropExamples.load(f)
        sc.add_baselines(ex)
        for name, pred in preds(ex).items():
            sc.add(name, pred, ex)
            names[name] = None
    return {name: (worst_ratio(sc, name),
                   {f"{s}/d{d}": sc.block(name, s, d) / sc.block("raw", s, d)
                    for s, d in sc.keys()}) for name in names}


def print_ratios(sets: dict[str, list[Path]], preds) -> None:
    """``bench_ratios`` of every prediction on every named set of files, one line each."""
    for name, files in sets.items():
        for who, (ratio, rows) in bench_ratios(preds, files).items():
            print(f"{name} {who}: ratio {ratio:.3g}",
                  {s: round(float(v), 3) for s, v in rows.items()}, flush=True)


def test_table(net, norm, inputs: str, files: list[Path]) -> list[tuple[int, int, float, float]]:
    """(spb, depth, network block error, raw block error) over ``files``."""
    sc = Scores()
    for f in files:
        ex = CropExamples.load(f)
        sc.add_baselines(ex)
        sc.add("network", predict(net, norm, ex, "cpu", inputs)[0], ex)
    return [(r["spb"], r["depth"], r["network"], r["raw"]) for r in sc.rows("network")]
