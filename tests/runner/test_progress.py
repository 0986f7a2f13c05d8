"""Progress bars draw on a terminal only: a stage run into a log writes one line per task and no
carriage returns (a tqdm bar in a file is thousands of redraws)."""

from __future__ import annotations

import io

from pipeline.manifest import parse_manifest
from pipeline.runner import SerialExecutor, run_stage
from pipeline.runner.progress import bar, interactive
from tests.runner.toy_train import ToyTrainStage


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_draws_on_a_terminal_and_not_in_a_file():
    tty, log = _Terminal(), io.StringIO()
    assert interactive(tty) and not interactive(log)
    for stream in (tty, log):
        with bar(True, stream=stream, total=50, desc="x", mininterval=0) as b:
            for _ in range(50):
                b.update(1)
    assert "\r" in tty.getvalue() and "50/50" in tty.getvalue()
    assert log.getvalue() == ""
    quiet = _Terminal()
    with bar(False, stream=quiet, total=5) as b:
        b.update(5)
    assert quiet.getvalue() == ""  # --no-progress holds on a terminal too


def test_a_stage_run_into_a_log_writes_one_line_per_task(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("TOY_STEPS", "40")
    monkeypatch.setenv("TOY_EVERY", "4")
    manifest = parse_manifest({"name": "toy", "seed": 3})
    report = run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(),
                       progress=True)
    assert report.ran == 1
    err = capsys.readouterr().err  # pytest's capture is not a terminal
    assert "\r" not in err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("toy_train: 1/1 done fit"), err
    again = run_stage(ToyTrainStage(), manifest, tmp_path / "o", SerialExecutor(),
                      progress=True)
    assert again.skipped == 1 and capsys.readouterr().err == ""  # nothing ran, nothing said
