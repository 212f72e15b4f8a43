"""Running experiments: tasks, executors (process pool, Dask) and the result store.

>>> from myometrium.runtime import Task, run_tasks
>>> results = run_tasks([Task(fn, args, name="...") for args in sweep], ctx, label="fig 2a")

See :mod:`myometrium.runtime.executors` and :mod:`myometrium.runtime.store`.
"""

from .codehash import code_hash
from .executors import EXECUTORS, Task, TaskFailed, WorkersDied, run_tasks, shutdown
from .log import get_logger
from .store import ResultStore, StaleResult, canonical_json, read_netcdf, task_key, write_netcdf

__all__ = [
    "EXECUTORS",
    "ResultStore",
    "StaleResult",
    "Task",
    "TaskFailed",
    "WorkersDied",
    "canonical_json",
    "code_hash",
    "get_logger",
    "read_netcdf",
    "run_tasks",
    "shutdown",
    "task_key",
    "write_netcdf",
]
