"""Shared pieces of the pilot scripts: where a run's prepared crops are, and bench-style scores."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.runner.task import source_hash
from pipeline.train_r import examples, prepare
from pipeline.train_r.evaluate import Scores, errors, predict, raw_means
from pipeline.train_r.examples import CropExamples


def split_files(runs: Path, checkpoint: Path, split: str) -> list[Path]:
    """The prepared files of ``split`` of a train_r task, in the stage's prepared cache."""
    cache = runs / "cpu/train_r/.prepared" / source_hash(
        [Path(examples.__file__), Path(prepare.__file__)])
    task = json.loads((checkpoint / "task.json").read_text())
    files = (cache / f"{v}.npz" for k, v in task["upstream"].items() if k.startswith(split + "/"))
    return [f for f in files if f.is_file()]


def living_room_sets(runs: Path) -> dict[str, list[Path]]:
    """The prepared crops that ``bench reconstruct`` made on living-room (newest per folder)."""
    def newest(folder: Path, n: int | None) -> list[Path]:
        fs = sorted(folder.glob("*.npz"), key=lambda p: p.stat().st_mtime)
        return sorted(fs[-n:] if n else fs)
    return {"W64": newest(runs / "recon-living-64/prepared", 3),
            "W128": newest(runs / "recon-living-128/prepared", 3),
            "W128-8crops": newest(runs / "recon-living-128-c8/prepared", None)}


def bench_ratios(preds, files: list[Path]) -> dict:
    """``bench reconstruct``'s ratio for each prediction ``preds(ex)`` returns (a dict: name ->
    child values): per spb the block rMSE over depths against the raw means', and the worst."""
    per: dict = {}
    for f in files:
        ex = CropExamples.load(f)
        br, _ = errors(raw_means(ex), ex)
        for name, pred in preds(ex).items():
            bn, _ = errors(pred, ex)
            for e in range(len(ex.wrap)):
                m = ex.mask[e]
                d = per.setdefault(name, {}).setdefault(int(ex.spb[e]), [0.0, 0.0])
                d[0] += bn[e][m].sum()
                d[1] += br[e][m].sum()
    out = {}
    for name, spbs in per.items():
        rows = {s: a / b for s, (a, b) in sorted(spbs.items())}
        out[name] = (max(rows.values()), rows)
    return out


def test_table(net, norm, inputs: str, files: list[Path]) -> list[tuple[int, int, float, float]]:
    """(spb, depth, network block rMSE, raw block rMSE) over ``files``."""
    sn, sr = Scores(), Scores()
    for f in files:
        ex = CropExamples.load(f)
        sn.add(predict(net, norm, ex, "cpu", inputs)[0], ex)
        sr.add(raw_means(ex), ex)
    return [(a["spb"], a["depth"], a["block_rmse"], b["block_rmse"])
            for a, b in zip(sn.table(), sr.table(), strict=True)]
