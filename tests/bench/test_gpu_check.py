"""bench gpu-compare: two runs of the same samples agree on every row; a preview 10 % brighter
in one of them is a disagreement of its stage, and only of its stage."""

from __future__ import annotations

import shutil

import numpy as np

from pipeline.bench.gpu_check import compare_runs, table
from pipeline.storage.exr import read_exr, write_exr


def test_gpu_compare_agrees_with_itself_and_sees_a_brighter_preview(smoke_run, tmp_path):
    root, done = smoke_run
    assert done.returncode == 0, done.stderr[-2000:]
    rows = compare_runs(root, root)
    assert len(rows) == 7
    assert all(r["agree"] and r["max_rel_diff"] == 0 and r["tasks"] > 0 for r in rows), rows
    other = tmp_path / "other"
    shutil.copytree(root / "scenegen", other / "scenegen")
    for stage in ("groundtruth", "train_r", "train_q", "eval"):
        shutil.copytree(root / stage, other / stage)
    preview = next((other / "scenegen").glob("*/preview.exr"))
    write_exr(preview, {k: np.asarray(v) * 1.1 for k, v in read_exr(preview).items()})
    rows = {(r["stage"], r["compared"]): r for r in compare_runs(root, other)}
    bad = rows[("scenegen", "preview mean")]
    assert not bad["agree"] and abs(bad["max_rel_diff"] - 0.1 / 1.1) < 1e-3
    assert all(r["agree"] for k, r in rows.items() if k[0] != "scenegen")
    assert "| scenegen |" in table(list(rows.values()), {"scenegen": {"cpu": 1.0, "gpu": 0.5}})
