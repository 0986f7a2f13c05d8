"""Stages and the runner that runs them (Kubric's rule: a task is complete when its outputs exist).

Layout under the run folder ``OUT`` (default ``runs/<manifest name>/``)::

    OUT/<stage>/<task id>.<hash>/   one folder per finished task, renamed into place whole
    OUT/<stage>/index.json          the stage's published outputs: task id -> folder
    OUT/logs/<stage>.log            timings and failures (not outputs; never compared)

A rerun skips every task whose folder exists, so rerunning a finished stage does no work, and a run
killed at any moment (SIGKILL included) resumes to exactly the outputs of an uninterrupted run: task
folders appear only by an atomic rename, tasks are deterministic, and the index is written last.
"""

from __future__ import annotations

import abc
import fcntl
import importlib
import importlib.util
import inspect
import json
import os
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from tqdm import tqdm

from pipeline.errors import InputError
from pipeline.manifest.schema import Manifest
from pipeline.runner.executor import Executor
from pipeline.runner.task import Task, source_hash, task_hash
from pipeline.seeds import task_rng, uint32_seed
from pipeline.storage.atomic import atomic_directory, atomic_write_json, remove_stale_tmp

INDEX = "index.json"


@dataclass(frozen=True)
class TaskContext:
    """What a running task may use: its manifest, its identity-derived seeds, its output folder."""

    manifest: Manifest
    stage: str
    task: Task
    out_dir: Path
    """The (temporary) folder to write outputs into; it is renamed into place on success."""
    threads: int | None = None
    """Dr.Jit threads this worker may use (cores / workers), or None for all."""

    def rng(self, *sub: object) -> np.random.Generator:
        """A generator derived from (manifest seed, stage, task id, *sub)."""
        return task_rng(self.manifest.seed, self.stage, self.task.id, *sub)

    def seed32(self, *sub: object) -> int:
        """A 32-bit seed (for a Mitsuba sampler) derived the same way."""
        return uint32_seed(self.manifest.seed, self.stage, self.task.id, *sub)


@dataclass(frozen=True)
class StageOutputs:
    """A finished stage's published outputs, as a later stage sees them."""

    stage: str
    root: Path
    tasks: Mapping[str, Path]
    """Task id -> output folder (only tasks that completed)."""

    @classmethod
    def load(cls, out_root: Path, stage: str) -> StageOutputs:
        path = out_root / stage / INDEX
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: stage '{stage}' has not been run for this manifest"
                             ) from None
        root = out_root / stage
        return cls(stage, root, {k: root / v for k, v in doc["tasks"].items()})


class Stage(abc.ABC):
    """A stage of the pipeline: a list of tasks and how to compute one."""

    name: ClassVar[str]
    depends_on: ClassVar[tuple[str, ...]] = ()
    code_version: ClassVar[str | None] = None
    """Bump to invalidate outputs; None: a hash of the stage's source (see ``version``)."""
    code_packages: ClassVar[tuple[str, ...]] = ()
    """Shared packages whose source also decides the outputs (e.g. ``"pipeline.scenes"``)."""
    exclusive: ClassVar[bool] = False
    """True: tasks are timed (benchmarks): one at a time, in this process, with every core."""

    @classmethod
    def version(cls) -> str:
        """``code_version``, or a hash of every .py file under the stage's folder and under
        ``code_packages``: editing any code the outputs come from makes new task folders."""
        if cls.code_version is not None:
            return cls.code_version
        folders = [Path(inspect.getfile(cls)).parent]
        for name in cls.code_packages:
            spec = importlib.util.find_spec(name)
            if spec is None or spec.origin is None:
                raise ValueError(f"stage {cls.name}: no package {name!r}")
            folders.append(Path(spec.origin).parent)
        return source_hash([f for d in folders for f in d.rglob("*.py")])

    def section(self, manifest: Manifest) -> dict[str, Any]:
        """The manifest values this stage's outputs depend on (part of every task hash)."""
        sec = getattr(manifest, self.name, None)
        return {
            "seed": manifest.seed,
            "render": manifest.render.model_dump(mode="json", exclude={"rays_per_batch"}),
            self.name: sec.model_dump(mode="json") if sec is not None else None,
        }

    @abc.abstractmethod
    def tasks(self, manifest: Manifest, upstream: Mapping[str, StageOutputs]) -> list[Task]:
        """The tasks of this stage, given the published outputs of ``depends_on``."""

    @abc.abstractmethod
    def run_task(self, ctx: TaskContext) -> None:
        """Compute one task, writing every output under ``ctx.out_dir``."""

    def finalize(self, manifest: Manifest, outputs: StageOutputs) -> None:  # noqa: B027
        """Stage-level outputs (e.g. a contact sheet); runs before the index is published.

        Optional: the default writes nothing."""


def stage_ref(stage: Stage | type[Stage]) -> str:
    cls = stage if isinstance(stage, type) else type(stage)
    return f"{cls.__module__}:{cls.__qualname__}"


def load_stage(ref: str) -> Stage:
    module, _, qual = ref.partition(":")
    obj: Any = importlib.import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj()


@dataclass(frozen=True)
class TaskCall:
    """Everything a worker needs to run one task (picklable)."""

    stage_ref: str
    manifest: Manifest
    task: Task
    final_dir: Path
    threads: int | None


def execute_task(call: TaskCall) -> str:
    """Run one task in a worker; its folder appears whole or not at all."""
    stage = load_stage(call.stage_ref)
    if call.final_dir.is_dir():  # finished meanwhile by someone else
        return call.final_dir.name
    with atomic_directory(call.final_dir) as tmp:
        stage.run_task(TaskContext(call.manifest, stage.name, call.task, tmp, call.threads))
    return call.final_dir.name


@dataclass
class StageReport:
    stage: str
    total: int = 0
    ran: int = 0
    skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    input_errors: int = 0
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed


class _StageLock:
    """An exclusive lock per (run folder, stage): two runners never share a stage's folder."""

    def __init__(self, out_root: Path, stage: str) -> None:
        self.path = out_root / ".locks" / f"{stage}.lock"

    def __enter__(self) -> _StageLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            raise InputError(f"{self.path.parent.parent}: another run is using stage "
                             f"'{self.path.stem}' of this run folder") from None
        return self

    def __exit__(self, *exc: object) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def _log(out_root: Path, stage: str, line: str) -> None:
    log = out_root / "logs" / f"{stage}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a", encoding="utf-8") as f:
        f.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")


def run_stage(
    stage: Stage,
    manifest: Manifest,
    out_root: Path,
    executor: Executor,
    *,
    progress: bool = True,
    threads: int | None = None,
    limit: int | None = None,
) -> StageReport:
    """Run every missing task of ``stage`` (only the first ``limit`` tasks if given: a probe of
    the cost of a big run); publish the index of the tasks that are done."""
    t0 = time.perf_counter()
    out_root = Path(out_root)
    stage_dir = out_root / stage.name
    report = StageReport(stage.name)
    with _StageLock(out_root, stage.name):
        stage_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_tmp(stage_dir)
        upstream = {dep: StageOutputs.load(out_root, dep) for dep in stage.depends_on}
        tasks = stage.tasks(manifest, upstream)
        if limit is not None:
            tasks = tasks[:limit]
        ids = [t.id for t in tasks]
        if len(set(ids)) != len(ids):
            raise ValueError(f"stage {stage.name}: duplicate task ids")
        version, section = stage.version(), stage.section(manifest)
        folders = {t.id: f"{t.id}.{task_hash(stage.name, version, t, section)}" for t in tasks}
        todo = [t for t in tasks if not (stage_dir / folders[t.id]).is_dir()]
        report.total, report.skipped = len(tasks), len(tasks) - len(todo)
        calls = [TaskCall(stage_ref(stage), manifest, t, stage_dir / folders[t.id], threads)
                 for t in todo]
        bar = tqdm(total=len(tasks), initial=report.skipped, desc=stage.name, unit="task",
                   disable=not progress or not tasks, file=sys.stderr, dynamic_ncols=True)
        with bar:
            for outcome in executor.map_unordered(execute_task, calls):
                task = todo[outcome.index]
                if outcome.error is None:
                    report.ran += 1
                    _log(out_root, stage.name, f"done {task.id} in {outcome.seconds:.2f}s")
                else:
                    report.failed[task.id] = outcome.error
                    if outcome.error.startswith("InputError"):
                        report.input_errors += 1
                    _log(out_root, stage.name, f"FAILED {task.id}: {outcome.error}\n"
                         f"{outcome.detail or ''}")
                    bar.write(f"{stage.name}: task {task.id} failed: {outcome.error}",
                              file=sys.stderr)
                bar.update(1)
        done = {tid: folders[tid] for tid in ids if (stage_dir / folders[tid]).is_dir()}
        index = {"stage": stage.name, "code_version": version, "tasks": done,
                 "failed": sorted(report.failed)}
        index_path = stage_dir / INDEX
        current = json.loads(index_path.read_text()) if index_path.exists() else None
        if current != index:
            stage.finalize(manifest, StageOutputs(stage.name, stage_dir,
                                                  {k: stage_dir / v for k, v in done.items()}))
            atomic_write_json(index_path, index)
    report.seconds = time.perf_counter() - t0
    return report
