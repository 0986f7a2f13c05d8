"""Executors: where the tasks of a stage run.

An executor maps a picklable module-level function over picklable items and yields an ``Outcome``
per item as it finishes, in any order. Stages never see which executor runs them: the Ray
executor (``runner.ray_executor``) stands behind the same interface.

``LocalExecutor`` runs N spawned worker processes, each replaced after a few tasks (Mitsuba's
memory grows across scene loads). A worker that dies (segfault, OOM kill) fails only the task it
was running; the others go on in a fresh worker.
"""

from __future__ import annotations

import abc
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any


@dataclass(frozen=True)
class Outcome:
    """The result of one item: ``error`` is None on success, else a one-line summary."""

    index: int
    result: Any = None
    error: str | None = None
    detail: str | None = None
    """The full traceback (or the worker's exit status) when the item failed."""
    seconds: float = 0.0


def _call(fn: Callable[[Any], Any], item: Any, index: int) -> Outcome:
    t0 = time.perf_counter()
    try:
        result = fn(item)
    except BaseException as e:  # noqa: BLE001 - report every failure, never lose the worker loop
        if isinstance(e, KeyboardInterrupt):
            raise
        return Outcome(index, None, f"{type(e).__name__}: {e}", traceback.format_exc(),
                       time.perf_counter() - t0)
    return Outcome(index, result, None, None, time.perf_counter() - t0)


class Executor(abc.ABC):
    """Runs ``fn`` over ``items``; yields one Outcome per item, in completion order."""

    workers: int = 1

    @abc.abstractmethod
    def map_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any],
                      resources: dict[str, float] | None = None) -> Iterator[Outcome]:
        """``resources``: what each item needs (``num_cpus``, ``num_gpus``); an executor that
        places tasks on machines (Ray) uses it, one that runs them here ignores it."""

    def close(self) -> None:  # noqa: B027 - most executors hold nothing between stages
        """Release what the executor holds (a local Ray instance); the default holds nothing."""


class SerialExecutor(Executor):
    """Everything in this process, one item after another (debugging, profiling)."""

    def map_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any],
                      resources: dict[str, float] | None = None) -> Iterator[Outcome]:
        for i, item in enumerate(items):
            yield _call(fn, item, i)


def _worker_main(conn: Connection, env: dict[str, str]) -> None:
    # The parent handles Ctrl-C and stops the workers; a worker must not die half-way on its own.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.update(env)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # parent gone: stop quietly
            return
        if msg is None:
            return
        fn, item, index = msg
        try:
            conn.send(_call(fn, item, index))
        except (BrokenPipeError, OSError):
            return


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    done: int = 0
    current: int | None = None
    started: float = 0.0


class LocalExecutor(Executor):
    """N worker processes on this machine, each recycled after ``tasks_per_worker`` items."""

    def __init__(self, workers: int | None = None, tasks_per_worker: int = 4,
                 env: dict[str, str] | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.tasks_per_worker = max(1, tasks_per_worker)
        self.env = dict(env or {})
        self._ctx = mp.get_context("spawn")  # fork after Dr.Jit/LLVM threads start is unsafe

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        # Not a daemon: a training task starts its own data-parallel processes, which a daemonic
        # process may not. A worker still ends with its parent: its pipe's EOF stops it.
        proc = self._ctx.Process(target=_worker_main, args=(child, self.env), daemon=False)
        proc.start()
        child.close()
        return _Worker(proc, parent)

    @staticmethod
    def _retire(w: _Worker) -> None:
        try:
            w.conn.send(None)
        except OSError:
            pass
        w.proc.join(timeout=10)
        if w.proc.is_alive():
            w.proc.kill()
            w.proc.join()
        w.conn.close()

    def map_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any],
                      resources: dict[str, float] | None = None) -> Iterator[Outcome]:
        pending = deque(range(len(items)))
        idle: list[_Worker] = []
        busy: dict[Connection, _Worker] = {}

        def assign(w: _Worker) -> None:
            i = pending.popleft()
            w.current, w.started = i, time.perf_counter()
            w.conn.send((fn, items[i], i))
            busy[w.conn] = w

        try:
            while pending or busy:
                while pending and len(busy) < self.workers:
                    assign(idle.pop() if idle else self._spawn())
                sentinels = {w.proc.sentinel: w for w in busy.values()}
                ready = wait(list(busy) + list(sentinels))
                finished: list[_Worker] = []
                for r in ready:
                    w = busy.get(r) if isinstance(r, Connection) else sentinels.get(r)
                    if w is None or w.conn not in busy:
                        continue
                    try:
                        outcome = w.conn.recv() if w.conn.poll() else None
                    except (EOFError, OSError):
                        outcome = None
                    if outcome is None:
                        if w.proc.is_alive() and isinstance(r, Connection):
                            continue  # spurious wake-up
                        w.proc.join(timeout=5)
                        code = w.proc.exitcode
                        outcome = Outcome(
                            w.current if w.current is not None else -1, None,
                            f"worker process died (exit code {code})",
                            f"the worker running this task exited with code {code}",
                            time.perf_counter() - w.started,
                        )
                        del busy[w.conn]
                        w.conn.close()
                    else:
                        del busy[w.conn]
                        w.done += 1
                        finished.append(w)
                    yield outcome
                for w in finished:
                    if w.done >= self.tasks_per_worker or not pending:
                        self._retire(w)
                    else:
                        idle.append(w)
        finally:
            for w in list(busy.values()) + idle:
                if w.proc.is_alive():
                    w.proc.kill()
                w.proc.join()
                w.conn.close()
