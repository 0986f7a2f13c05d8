"""The stage runner: resumable, atomic, SIGKILL-safe, failures isolated, hashes track inputs."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, StageOutputs, make_executor, run_stage
from tests.runner.demo_stage import DemoStage, DemoSumStage

IGNORED = {"logs", ".locks"}


def _tree(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if rel.parts[0] in IGNORED or not p.is_file():
            continue
        out[str(rel)] = p.read_bytes()
    return out


def _run(out: Path, repo_root: Path, env_extra: dict | None = None, **popen) -> subprocess.Popen:
    env = {**os.environ, "DEMO_TASKS": "12", **(env_extra or {})}
    return subprocess.Popen(
        [sys.executable, "-m", "tests.runner.run_demo", "--out", str(out)],
        cwd=repo_root, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        **popen)


@pytest.mark.slow
def test_sigkill_at_any_moment_then_rerun_gives_identical_outputs(tmp_path, repo_root):
    ref = tmp_path / "ref"
    t0 = time.perf_counter()
    p = _run(ref, repo_root)
    assert p.wait(timeout=300) == 0, p.stderr.read()
    duration = time.perf_counter() - t0
    reference = _tree(ref)
    assert len([k for k in reference if k.endswith("meta.json")]) == 12

    out = tmp_path / "killed"
    rng = random.Random(1234)
    kills = 0
    mid_task = 0  # kills that landed while a task folder was half-written
    for attempt in range(60):
        if kills >= 6 and mid_task >= 3:
            break
        # Alternate: kill the whole process group (Ctrl-C-like, OOM of the session) or only the
        # parent (its workers are orphaned and may still commit the task they were running).
        # Even attempts kill while a task folder is being written, odd ones at a random moment.
        group = attempt % 4 < 2
        targeted = attempt % 2 == 0
        p = _run(out, repo_root, start_new_session=True)
        deadline = time.perf_counter() + rng.uniform(0.1, 0.9) * duration
        writing = False
        while p.poll() is None:
            writing = bool(list(out.glob("*/.tmp-*")))
            now = time.perf_counter()
            if (targeted and writing) or (not targeted and now >= deadline) or now > deadline + 60:
                break
            time.sleep(0.005)
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL) if group else p.kill()
            p.wait()
            kills += 1
            mid_task += writing
            if not group:
                time.sleep(0.3)  # let orphans notice
            continue
        assert p.returncode == 0, p.stderr.read()
        # Finished before enough kills landed: start over to get kills mid-run.
        shutil.rmtree(out)
    assert kills >= 6 and mid_task >= 3, (kills, mid_task)
    p = _run(out, repo_root)  # the rerun after the last kill
    assert p.wait(timeout=300) == 0, p.stderr.read()
    assert _tree(out) == reference
    assert not [q for q in out.rglob(".tmp-*")]
    # A rerun of a finished run does no work.
    p = _run(out, repo_root)
    assert p.wait(timeout=300) == 0
    report = json.loads(p.stdout.read())
    assert report["demo"] == {"ran": 0, "skipped": 12, "failed": {}}
    assert report["demo_sum"]["ran"] == 0
    assert _tree(out) == reference


def test_failures_are_reported_and_others_go_on(tmp_path, repo_root):
    out = tmp_path / "fail"
    p = _run(out, repo_root, {"DEMO_TASKS": "8", "DEMO_MODES": "2:raise,5:crash,6:input"})
    rc = p.wait(timeout=300)
    report = json.loads(p.stdout.read())
    assert rc == 1
    failed = report["demo"]["failed"]
    assert set(failed) == {"t002", "t005", "t006"}
    assert "RuntimeError: demo failure" in failed["t002"]
    assert "worker process died (exit code 3)" in failed["t005"]
    assert failed["t006"].startswith("InputError: demo.yaml")
    assert report["demo"]["ran"] == 5
    index = json.loads((out / "demo" / "index.json").read_text())
    assert sorted(index["tasks"]) == ["t000", "t001", "t003", "t004", "t007"]
    assert index["failed"] == ["t002", "t005", "t006"]
    # The downstream stage runs on what completed.
    assert report["demo_sum"]["ran"] == 5
    log = (out / "logs" / "demo.log").read_text()
    assert "FAILED t002" in log and "Traceback" in log


def test_serial_and_process_executors_agree_and_hash_tracks_inputs(tmp_path, monkeypatch):
    monkeypatch.setenv("DEMO_TASKS", "4")
    m5 = parse_manifest({"name": "demo", "seed": 5})
    a, b = tmp_path / "a", tmp_path / "b"
    run_stage(DemoStage(), m5, a, SerialExecutor(), progress=False)
    run_stage(DemoStage(), m5, b, make_executor(2, 1), progress=False)
    assert _tree(a) == _tree(b)
    outs = StageOutputs.load(a, "demo")
    assert sorted(outs.tasks) == ["t000", "t001", "t002", "t003"]
    # Another seed is another content hash: new folders, old ones untouched.
    m6 = parse_manifest({"name": "demo", "seed": 6})
    r = run_stage(DemoStage(), m6, a, SerialExecutor(), progress=False)
    assert r.ran == 4
    outs6 = StageOutputs.load(a, "demo")
    assert set(outs6.tasks.values()).isdisjoint(outs.tasks.values())
    assert all(p.is_dir() for p in outs.tasks.values())


def test_missing_upstream_is_an_input_error(tmp_path):
    from pipeline.errors import InputError

    with pytest.raises(InputError, match="stage 'demo' has not been run"):
        run_stage(DemoSumStage(), parse_manifest({"name": "d", "seed": 1}), tmp_path,
                  SerialExecutor(), progress=False)
