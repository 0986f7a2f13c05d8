"""The stage runner: tasks named by what they are computed from, atomic outputs, resumable runs.

A stage publishes its outputs through ``StageOutputs`` (its index); a later stage reads only that,
never another stage's internals.
"""

from pipeline.runner.executor import Executor, LocalExecutor, SerialExecutor
from pipeline.runner.executors import make_executor
from pipeline.runner.stage import Stage, StageOutputs, StageReport, TaskContext, run_stage
from pipeline.runner.task import Task

__all__ = [
    "Executor",
    "LocalExecutor",
    "SerialExecutor",
    "Stage",
    "StageOutputs",
    "StageReport",
    "Task",
    "TaskContext",
    "make_executor",
    "run_stage",
]
