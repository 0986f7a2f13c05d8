"""Stages and the runner that runs them (Kubric's rule: a task is complete when its outputs exist).

Layout under the run folder ``OUT`` (default ``runs/<manifest name>/``)::

    OUT/manifest.resolved.yaml            the manifest with every default filled in
    OUT/<stage>/<task id>.<hash>/         one folder per finished task, renamed into place whole,
                                          with ``task.json``: what its hash is made of
    OUT/<stage>/.work/<task id>.<hash>/   a running task's working state (checkpoints); handed
                                          back to the task on a rerun, removed once the task's
                                          folder is in place
    OUT/<stage>/index.json                the stage's published outputs: task id -> folder
    OUT/logs/<stage>.log                  timings and failures (not outputs; never compared)

A rerun skips every task whose folder exists, so rerunning a finished stage does no work, and a run
killed at any moment (SIGKILL included) resumes to exactly the outputs of an uninterrupted run: task
folders appear only by an atomic rename, tasks are deterministic, and the index is written last. A
long task resumes from the last checkpoint it kept in its work folder (``runner.checkpoint``).
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import fcntl
import importlib
import importlib.util
import inspect
import json
import os
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import yaml
from tqdm import tqdm

from pipeline.errors import InputError
from pipeline.manifest.schema import Manifest
from pipeline.runner.executor import Executor
from pipeline.runner.progress import bar, interactive
from pipeline.runner.task import Task, package_versions, source_hash, task_hash, task_record
from pipeline.seeds import task_rng, uint32_seed
from pipeline.storage.atomic import (
    atomic_directory,
    atomic_write_json,
    atomic_write_text,
    remove_stale_tmp,
)

INDEX = "index.json"
TASK_RECORD = "task.json"
WORK = ".work"
RESOLVED_MANIFEST = "manifest.resolved.yaml"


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
    work_dir: Path | None = None
    """Working state that survives a kill (checkpoints): the same folder on every rerun of this
    task until its outputs are in place; then it is removed. Never part of the outputs."""
    device: str = "cpu"
    """The torch device the task computes on: "cpu" or "cuda" (manifest ``runner.device`` or
    ``--device``)."""
    show_progress: bool = False
    """Whether ``progress`` bars are shown (the run's ``--no-progress`` turns them off)."""

    def progress(self, total: int | None = None, desc: str = "", unit: str = "step",
                 initial: int = 0) -> tqdm:
        """A progress bar for steps or epochs inside the task (shown on stderr unless the run is
        quiet); use it as a context manager and ``update`` it."""
        return bar(self.show_progress, total=total, desc=f"{self.task.id} {desc}".strip(),
                   unit=unit, initial=initial, leave=False)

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
    """The stages this one may read; ``dependencies`` says which a given manifest needs."""
    code_version: ClassVar[str | None] = None
    """Bump to invalidate outputs; None: a hash of the stage's source (see ``version``)."""
    code_modules: ClassVar[tuple[str, ...]] = ()
    """The modules or packages of the stage whose code decides its outputs (e.g. a network and
    its training loop, not its report); empty: the whole stage package."""
    code_packages: ClassVar[tuple[str, ...]] = ()
    """Shared packages whose source also decides the outputs (e.g. ``"pipeline.scenes"``)."""
    exclusive: ClassVar[bool] = False
    """True: tasks are timed (benchmarks): one at a time, in this process, with every core."""
    renders: ClassVar[bool] = True
    """Whether tasks render with Mitsuba (a ``cuda_ad_rgb`` run gives each a GPU)."""
    uses_torch: ClassVar[bool] = False
    """Whether tasks compute with torch (a ``--device cuda`` run gives each a GPU)."""

    def resources(self, manifest: Manifest, device: str, threads: int | None
                  ) -> dict[str, float]:
        """What one task needs, for an executor that places tasks on machines (Ray): its
        threads as CPUs, and a GPU where it renders on CUDA or computes with torch on CUDA (a
        GPU for each data-parallel process of a training task)."""
        torch_gpu = self.uses_torch and device == "cuda"
        gpus = manifest.runner.train_processes if torch_gpu else 0
        if self.renders and manifest.render.variant.startswith("cuda"):
            gpus = max(gpus, 1)
        return {"num_cpus": float(threads or 1), "num_gpus": float(gpus)}

    @classmethod
    def version(cls) -> str:
        """``code_version``, or a hash of the code of ``code_modules`` (default: the stage's
        folder) and ``code_packages``. Editing code the outputs come from makes new task
        folders; editing a comment or a docstring does not (``source_hash`` hashes the syntax)."""
        if cls.code_version is not None:
            return cls.code_version
        files: list[Path] = []
        if not cls.code_modules:
            files += Path(inspect.getfile(cls)).parent.rglob("*.py")
        for name in (*cls.code_modules, *cls.code_packages):
            files += _module_files(name, cls.name)
        return source_hash(sorted(set(files)))

    def dependencies(self, manifest: Manifest) -> tuple[str, ...]:
        """The upstream stages this manifest needs (default: all of ``depends_on``); e.g. an
        eval of baselines on scene files needs neither scenegen nor the networks."""
        return self.depends_on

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


def _module_files(name: str, stage: str) -> list[Path]:
    """The .py files of a module (its file) or of a package (every file under it)."""
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None:
        raise ValueError(f"stage {stage}: no module or package {name!r}")
    origin = Path(spec.origin)
    if spec.submodule_search_locations:
        return list(origin.parent.rglob("*.py"))
    return [origin]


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
    record: dict[str, Any]
    """The task's ``task.json``: what its folder's hash is made of."""
    device: str = "cpu"
    progress: bool = False


def work_dir_of(final_dir: Path) -> Path:
    """Where the task that makes ``final_dir`` keeps its working state."""
    return final_dir.parent / WORK / final_dir.name


def execute_task(call: TaskCall) -> str:
    """Run one task in a worker; its folder appears whole or not at all. Its work folder is
    created (or found, after a kill) first and removed only once the folder is in place."""
    stage = load_stage(call.stage_ref)
    work = work_dir_of(call.final_dir)
    if not call.final_dir.is_dir():  # else finished meanwhile by someone else
        work.mkdir(parents=True, exist_ok=True)
        try:
            with atomic_directory(call.final_dir) as tmp:
                stage.run_task(TaskContext(call.manifest, stage.name, call.task, tmp,
                                           call.threads, work, call.device, call.progress))
                atomic_write_json(tmp / TASK_RECORD, call.record)
        finally:  # a failed task keeps the state it saved, but leaves no empty folder
            _remove_empty(work)
    shutil.rmtree(work, ignore_errors=True)
    return call.final_dir.name


def _remove_empty(folder: Path) -> None:
    """Remove ``folder`` if it is empty. ``.work`` itself is only removed by the runner, under the
    stage's lock, once no task runs: a worker removing it could race another worker's mkdir."""
    with contextlib.suppress(OSError):
        folder.rmdir()


def write_resolved_manifest(out_root: Path, manifest: Manifest) -> Path:
    """Write the manifest with every default filled in to ``OUT/manifest.resolved.yaml``."""
    path = Path(out_root) / RESOLVED_MANIFEST
    atomic_write_text(path, yaml.safe_dump(manifest.model_dump(mode="json"), sort_keys=False))
    return path


def _remove_stale_work(stage_dir: Path, current: set[str]) -> None:
    """Drop work folders of tasks that finished (killed between the rename and the removal) or
    that no longer exist under this code and manifest (their state cannot be resumed)."""
    work = stage_dir / WORK
    if not work.is_dir():
        return
    for p in work.iterdir():
        if p.name not in current or (stage_dir / p.name).is_dir():
            shutil.rmtree(p, ignore_errors=True)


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
    device: str | None = None,
) -> StageReport:
    """Run every missing task of ``stage`` (only the first ``limit`` tasks if given: a probe of
    the cost of a big run); publish the index of the tasks that are done. ``device`` overrides
    the manifest's ``runner.device``."""
    t0 = time.perf_counter()
    out_root = Path(out_root)
    stage_dir = out_root / stage.name
    report = StageReport(stage.name)
    with _StageLock(out_root, stage.name):
        stage_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_tmp(stage_dir)
        upstream = {dep: StageOutputs.load(out_root, dep)
                    for dep in stage.dependencies(manifest)}
        tasks = stage.tasks(manifest, upstream)
        ids = [t.id for t in tasks]
        if len(set(ids)) != len(ids):
            raise ValueError(f"stage {stage.name}: duplicate task ids")
        version, section, packages = stage.version(), stage.section(manifest), package_versions()
        records = {t.id: task_record(stage.name, version, t, section, packages) for t in tasks}
        folders = {t.id: f"{t.id}.{task_hash(records[t.id])}" for t in tasks}
        _remove_stale_work(stage_dir, set(folders.values()))
        if limit is not None:
            tasks = tasks[:limit]
            ids = ids[:limit]
        todo = [t for t in tasks if not (stage_dir / folders[t.id]).is_dir()]
        report.total, report.skipped = len(tasks), len(tasks) - len(todo)
        dev = device or manifest.runner.device
        calls = [TaskCall(stage_ref(stage), manifest, t, stage_dir / folders[t.id], threads,
                          records[t.id], dev, progress and executor.workers <= 1)
                 for t in todo]
        shown_at_all = progress and bool(tasks)
        lines = shown_at_all and not interactive()  # a log: one line per task, no bar
        with bar(shown_at_all, total=len(tasks), initial=report.skipped, desc=stage.name,
                 unit="task") as shown:
            for outcome in executor.map_unordered(execute_task, calls,
                                                  stage.resources(manifest, dev, threads)):
                task = todo[outcome.index]
                if outcome.error is None and not (stage_dir / folders[task.id]).is_dir():
                    # Finished on a node whose --out is not this one's (no shared filesystem).
                    outcome = dataclasses.replace(outcome, error=(
                        f"the task finished but its folder {stage_dir / folders[task.id]} is "
                        "not here: --out must be a filesystem every node shares"))
                if outcome.error is None:
                    report.ran += 1
                    _log(out_root, stage.name, f"done {task.id} in {outcome.seconds:.2f}s")
                else:
                    report.failed[task.id] = outcome.error
                    if outcome.error.startswith("InputError"):
                        report.input_errors += 1
                    _log(out_root, stage.name, f"FAILED {task.id}: {outcome.error}\n"
                         f"{outcome.detail or ''}")
                    shown.write(f"{stage.name}: task {task.id} failed: {outcome.error}",
                                file=sys.stderr)
                shown.update(1)
                if lines:
                    state = "done" if outcome.error is None else "FAILED"
                    finished = report.skipped + report.ran + len(report.failed)
                    print(f"{stage.name}: {finished}/{len(tasks)} {state} {task.id} "
                          f"({outcome.seconds:.1f} s)", file=sys.stderr, flush=True)
        _remove_empty(stage_dir / WORK)
        remove_stale_tmp(stage_dir)  # a worker killed mid-task leaves its temporary folder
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
