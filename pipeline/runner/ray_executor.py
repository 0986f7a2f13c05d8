"""The Ray executor: a stage's tasks on a Ray cluster (or a local Ray instance).

Same interface as ``LocalExecutor`` (``runner.executor``): ``map_unordered`` yields one
``Outcome`` per item in completion order, so stages and the runner do not know which one runs
them. Each item is one Ray task that declares its resources (CPUs: the task's thread count; a GPU
where it renders with ``cuda_ad_rgb`` or trains with ``--device cuda``); at most
``max_in_flight`` are submitted at once, and the next is submitted as one finishes.

A task whose worker process dies (killed, segfault, out of memory) is rerun by Ray up to
``retries`` times: task folders appear by an atomic rename and tasks are deterministic, so a rerun
can neither duplicate nor corrupt an output (a dead attempt leaves a ``.tmp-`` folder, which the
runner removes). A task that raises is not rerun: the same inputs would raise again. Worker
processes are replaced after ``tasks_per_worker`` tasks (Ray's ``max_calls``), as local workers
are, because Mitsuba's memory grows across scene loads.

Outputs go where the driver says (absolute paths in each task): a cluster needs a filesystem
that every node mounts at the same path (README, "Running on a Ray cluster").
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from pipeline.errors import InputError
from pipeline.runner.executor import Executor, Outcome, _call

DEFAULT_RETRIES = 3
LOCAL_OBJECT_STORE = 256 * 2**20
"""Bytes of the object store of a local instance: items and results are small (a task call,
a folder name); Ray's default (30 % of memory) would reserve gigabytes of shared memory."""


def _ray():
    try:
        import ray
    except ImportError:
        raise InputError("--executor ray: Ray is not installed (pip install -e '.[ray]')"
                         ) from None
    return ray


def _check_feasible(ray: Any, res: dict[str, float]) -> None:
    """A task that no node can hold would wait forever: say so instead."""
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    for key, name, why in (("num_cpus", "CPU", "--threads"),
                           ("num_gpus", "GPU", "--variant cuda_ad_rgb or --device cuda")):
        most = max((float(n.get(name, 0)) for n in nodes), default=0.0)
        if res[key] > most:
            raise InputError(f"--executor ray: a task asks for {res[key]:g} {name}(s) ({why}), "
                             f"and no node of the cluster has that many (the most on one "
                             f"node: {most:g})")


class RayExecutor(Executor):
    """Tasks as Ray tasks, on the cluster at ``address`` or on a local instance started here."""

    def __init__(self, workers: int | None = None, address: str | None = None,
                 tasks_per_worker: int = 4, env: dict[str, str] | None = None,
                 retries: int = DEFAULT_RETRIES, max_in_flight: int | None = None) -> None:
        """``workers``: tasks run at once at most (default: the cluster's CPUs); ``address``:
        a running cluster (``ray://host:10001``, ``host:6379`` or ``auto``), None: a local
        instance with this machine's cores, stopped by ``close``."""
        ray = _ray()
        self.tasks_per_worker = max(1, tasks_per_worker)
        self.retries = max(0, retries)
        self.env = dict(env or {})
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": "WARNING",
                                      "configure_logging": True}
            if address is None:
                kwargs |= {"num_cpus": os.cpu_count() or 1,
                           "object_store_memory": LOCAL_OBJECT_STORE}
            try:
                ray.init(address=address, **kwargs)
            except (ConnectionError, ValueError, RuntimeError) as e:
                raise InputError(f"--address {address}: cannot connect to Ray: {e}") from None
            self._started = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = max(1, workers or cpus)
        self.max_in_flight = max(1, max_in_flight or self.workers)
        self._remote = ray.remote(max_calls=self.tasks_per_worker)(_call)

    def map_unordered(self, fn: Callable[[Any], Any], items: Sequence[Any],
                      resources: dict[str, float] | None = None) -> Iterator[Outcome]:
        ray = _ray()
        res = {"num_cpus": 1, "num_gpus": 0} | dict(resources or {})
        if items:
            _check_feasible(ray, res)
        remote = self._remote.options(
            num_cpus=res["num_cpus"], num_gpus=res["num_gpus"], max_retries=self.retries,
            retry_exceptions=False,
            runtime_env={"env_vars": self.env} if self.env else None)
        pending = list(range(len(items)))[::-1]
        running: dict[Any, tuple[int, float]] = {}
        try:
            while pending or running:
                while pending and len(running) < self.max_in_flight:
                    i = pending.pop()
                    running[remote.remote(fn, items[i], i)] = (i, time.perf_counter())
                done, _ = ray.wait(list(running), num_returns=1)
                for ref in done:
                    i, t0 = running.pop(ref)
                    try:
                        outcome = ray.get(ref)
                    except ray.exceptions.RayError as e:  # the worker died every try
                        outcome = Outcome(i, None, f"worker process died ({type(e).__name__}, "
                                          f"{self.retries + 1} tries)", str(e),
                                          time.perf_counter() - t0)
                    yield outcome
        finally:
            for ref in running:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        """Stop the local instance this executor started (a cluster is left running)."""
        if self._started:
            _ray().shutdown()
            self._started = False
