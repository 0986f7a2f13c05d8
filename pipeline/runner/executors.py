"""Choosing an executor by name: ``local`` (worker processes here) or ``ray`` (a Ray cluster or
a local Ray instance). Ray is imported only when asked for: it is an optional extra."""

from __future__ import annotations

from pipeline.errors import InputError
from pipeline.runner.executor import Executor, LocalExecutor, SerialExecutor

EXECUTORS = ("local", "ray")


def make_executor(workers: int | None, tasks_per_worker: int = 4,
                  env: dict[str, str] | None = None, kind: str = "local",
                  address: str | None = None) -> Executor:
    """``kind="local"``: ``workers=0`` runs in-process (SerialExecutor), otherwise a
    LocalExecutor; ``kind="ray"``: a RayExecutor on the cluster at ``address`` (None: a local
    Ray instance)."""
    if kind == "ray":
        from pipeline.runner.ray_executor import RayExecutor

        return RayExecutor(workers or None, address, tasks_per_worker, env)
    if kind != "local":
        raise ValueError(f"unknown executor {kind!r} (expected one of {EXECUTORS})")
    if address is not None:
        raise InputError("--address needs --executor ray")
    if workers == 0:
        return SerialExecutor()
    return LocalExecutor(workers, tasks_per_worker, env)
