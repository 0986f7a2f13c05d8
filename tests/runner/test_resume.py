"""Long tasks resume: a stateful toy stage SIGKILLed at random steps resumes from its last
checkpoint and ends byte-identical to an uninterrupted run; task records, code versions and
manifest-driven upstreams."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, Stage, run_stage
from pipeline.runner.checkpoint import load_checkpoint, save_checkpoint
from pipeline.runner.task import task_hash
from tests.runner.toy_train import ToyTrainStage

STEPS = 60


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.relative_to(root).parts[0] not in {"logs", ".locks"}}


def _start(out: Path, log: Path, repo_root: Path) -> subprocess.Popen:
    env = {**os.environ, "TOY_LOG": str(log), "TOY_STEPS": str(STEPS), "TOY_EVERY": "4"}
    return subprocess.Popen([sys.executable, "-m", "tests.runner.run_toy", "--out", str(out)],
                            cwd=repo_root, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _lines(log: Path) -> list[str]:
    return log.read_text().splitlines() if log.exists() else []


def _checkpoint_step(out: Path) -> int:
    found = [load_checkpoint(d) for d in (out / "toy_train" / ".work").glob("*")]
    found = [f for f in found if f is not None]
    assert len(found) <= 1
    return found[0][0] if found else 0


@pytest.mark.slow
def test_sigkill_at_random_steps_resumes_from_the_last_checkpoint(tmp_path, repo_root):
    ref_log = tmp_path / "ref.log"
    p = _start(tmp_path / "ref", ref_log, repo_root)
    assert p.wait(timeout=300) == 0, p.stderr.read()
    assert _lines(ref_log)[0] == "start 0"
    reference = _tree(tmp_path / "ref")

    out, rng, resumed = tmp_path / "killed", random.Random(7), []
    for kill in range(20):
        log = tmp_path / f"run{kill}.log"
        expected = _checkpoint_step(out)
        p = _start(out, log, repo_root)
        # Kill a few steps after this run's start: a random step, never the last one.
        target = min(expected + rng.randint(1, 9), STEPS - 1)
        deadline = time.monotonic() + 120
        while f"step {target}" not in _lines(log):
            assert p.poll() is None, f"run {kill} ended before step {target}: {p.stderr.read()}"
            assert time.monotonic() < deadline, f"run {kill} never reached step {target}"
            time.sleep(0.005)
        p.send_signal(signal.SIGKILL)
        p.wait()
        lines = _lines(log)
        # Each rerun starts where the checkpoint on disk left off, not at step 0.
        assert lines[0] == f"start {expected}", (kill, lines[:2])
        resumed.append(expected)
    assert sum(s > 0 for s in resumed) >= 15, resumed
    assert _checkpoint_step(out) > 0

    log = tmp_path / "final.log"
    expected = _checkpoint_step(out)
    p = _start(out, log, repo_root)
    assert p.wait(timeout=300) == 0, p.stderr.read()
    assert _lines(log)[0] == f"start {expected}" and expected > 0
    assert _tree(out) == reference  # byte-identical, work folder gone
    assert not any((out / "toy_train" / ".work").glob("*"))


def test_task_record_names_the_folder_and_a_rerun_does_no_work(tmp_path, monkeypatch):
    monkeypatch.setenv("TOY_STEPS", "5")
    monkeypatch.setenv("TOY_LOG", str(tmp_path / "log"))
    manifest = parse_manifest({"name": "toy", "seed": 3})
    report = run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(),
                       progress=False)
    assert report.ran == 1
    (folder,) = (tmp_path / "o" / "toy_train").glob("fit.*")
    record = json.loads((folder / "task.json").read_text())
    assert folder.name == f"fit.{task_hash(record)}"
    assert record["inputs"]["steps"] == 5 and record["section"]["seed"] == 3
    assert record["code_version"] == ToyTrainStage.version()
    again = run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(),
                      progress=False)
    assert (again.ran, again.skipped) == (0, 1)
    assert _lines(tmp_path / "log").count("start 0") == 1


def test_a_stale_work_folder_of_a_finished_task_is_removed(tmp_path, monkeypatch):
    monkeypatch.setenv("TOY_STEPS", "4")
    manifest = parse_manifest({"name": "toy", "seed": 3})
    run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(), progress=False)
    (folder,) = (tmp_path / "o" / "toy_train").glob("fit.*")
    stale = tmp_path / "o" / "toy_train" / ".work" / folder.name  # killed after the rename
    save_checkpoint(stale, 2, b"x")
    orphan = tmp_path / "o" / "toy_train" / ".work" / "fit.0000000000000000"  # old code
    save_checkpoint(orphan, 2, b"x")
    run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(), progress=False)
    assert not stale.exists() and not orphan.exists()


def test_code_version_follows_code_modules_and_ignores_comments(tmp_path, monkeypatch):
    pkg = tmp_path / "toypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "network.py").write_text('"""A network."""\n\nWIDTH = 8  # a comment\n')
    (pkg / "report.py").write_text("TITLE = 'a'\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    class Narrow(Stage):
        name = "narrow"
        code_modules = ("toypkg.network",)

        def tasks(self, manifest, upstream):
            return []

        def run_task(self, ctx):
            pass

    v0 = Narrow.version()
    (pkg / "report.py").write_text("TITLE = 'b'\n")  # not a module the outputs depend on
    assert Narrow.version() == v0
    (pkg / "network.py").write_text('"""A network, reworded."""\n\n# why\nWIDTH = 8\n')
    assert Narrow.version() == v0  # comments and docstrings are not code
    (pkg / "network.py").write_text('"""A network."""\n\nWIDTH = 16\n')
    assert Narrow.version() != v0


def test_eval_upstream_follows_the_manifest(repo_root):
    from pipeline.eval.stage import EvalStage

    files = parse_manifest({"name": "x", "seed": 0,
                            "eval": {"scenes": ["cornell-box"], "methods": ["pt"]}})
    assert EvalStage().dependencies(files) == ()
    generated = parse_manifest({"name": "x", "seed": 0,
                                "eval": {"scenes": ["some-scenegen-task"], "methods": ["pt"]}})
    assert EvalStage().dependencies(generated) == ("scenegen",)
