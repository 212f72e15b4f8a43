"""Running experiments: tasks, executors (process pool, Dask) and the result store.

>>> from myometrium.runtime import Task, run_tasks
>>> results = run_tasks([Task(fn, args, name="...") for args in sweep], ctx, label="fig 2a")

See :mod:`myometrium.runtime.executors` and :mod:`myometrium.runtime.store`.
"""

from .executors import EXECUTORS, Task, TaskFailed, run_tasks, shutdown
from .log import get_logger
from .store import ResultStore, canonical_json, read_netcdf, task_key, write_netcdf

__all__ = [
    "EXECUTORS",
    "ResultStore",
    "Task",
    "TaskFailed",
    "canonical_json",
    "get_logger",
    "read_netcdf",
    "run_tasks",
    "shutdown",
    "task_key",
    "write_netcdf",
]
