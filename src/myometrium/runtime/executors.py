"""One task interface, three ways to run it: in process, on a local process pool, on Dask.

A :class:`Task` is a picklable pure function of its arguments, ``fn(args) -> xarray.Dataset``.
:func:`run_tasks` looks every task up in the result store (``ctx.out/store``), runs the missing ones
on the executor named by ``ctx.executor`` and saves each result the moment it arrives, so a run
killed at any point resumes where it stopped. The returned Datasets are always read back from the
store, so a result is the same object whether it was computed now or in an earlier run; and since
a task's seeds are among its arguments, the numbers do not depend on the executor, the number of
workers or the order in which tasks finish.

Executors
---------
``"serial"``
    In this process, one task after another (numba keeps all its threads).
``"local"`` (default)
    A :class:`concurrent.futures.ProcessPoolExecutor` of ``ctx.workers`` processes started with
    the ``spawn`` method (forking a process that has started numba's threading layer is unsafe).
    Each worker runs numba with one thread, so ``workers`` processes use ``workers`` cores.
    With ``workers <= 1``, or a single missing task, the task runs in this process instead.
``"dask"``
    A :class:`distributed.Client` on ``ctx.scheduler`` (an existing cluster; its workers must have
    this package installed) or on a :class:`distributed.LocalCluster` of ``ctx.dask_local`` worker
    processes with one thread each. Workers of an existing cluster send their results back to
    this process, which writes the store (they need no shared file system).

Pool and LocalCluster workers share this machine's file system and write their results into the
store themselves, in parallel (a NetCDF write costs ~0.1 s of HDF5 bookkeeping, which would
otherwise serialise in this process).

Workers that die
----------------
A pool worker killed mid-task (SIGKILL, the kernel's out-of-memory killer) breaks the whole
``ProcessPoolExecutor``: every task not yet finished fails with ``BrokenProcessPool``, and no task
can tell whether it was the one killed. :func:`run_tasks` then starts a new pool and submits again
every task whose result is not in the store (a task is pure, so its result is the one an
uninterrupted run would have made, bit for bit). It gives up, with :class:`WorkersDied`, after
more than :data:`MAX_POOL_BREAKS` breaks in a row with no task finished in between (a task that
kills every worker it runs on). A Dask worker that dies is restarted by its nanny and the scheduler runs its
tasks on another worker, up to ``distributed.scheduler.allowed-failures`` times per task (Dask's
own retry; then the task fails with ``KilledWorker``).

Stale results
-------------
A task's key includes the hash of the code it runs (:mod:`.store`, :mod:`.codehash`); a result
stored for the same configuration by other code is counted, reported on stderr and in the log
("N stored results are stale (made by other code); recomputing"), and computed again.

The pool or cluster is kept in ``ctx.extra`` and reused by later calls with the same context;
:func:`shutdown` closes it.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import sys
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

import xarray as xr

from ..errors import MyometriumError, ParameterError
from .log import get_logger
from .codehash import code_files, code_hash
from .store import ResultStore, canonical, fn_name, task_key

__all__ = ["EXECUTORS", "MAX_POOL_BREAKS", "Task", "TaskFailed", "WorkersDied", "run_tasks", "shutdown"]

#: Pool breaks (a worker process died) tolerated in a row, with no task finished in between.
MAX_POOL_BREAKS = 3

#: Hex digits of the code hash kept in a store key (128 bits).
CODE_DIGITS = 32

EXECUTORS = ("serial", "local", "dask")

#: environment given to worker processes so that numerical libraries use one thread each
_ONE_THREAD_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


@dataclass(frozen=True, eq=False)
class Task:
    """A unit of work: ``fn(args) -> xarray.Dataset``.

    Parameters
    ----------
    fn : callable
        A module-level function (so that it pickles by reference), pure in ``args``: any seed it
        uses must be in ``args``.
    args : object
        A frozen dataclass, a parameter object with ``to_dict``, or a JSON-able value (dicts,
        lists, numbers, strings). Its canonical JSON enters the store key.
    name : str
        A label for logs and the progress bar.
    """

    fn: Callable[[Any], xr.Dataset]
    args: Any
    name: str = ""
    _key: list = field(default_factory=list, repr=False, compare=False)

    def __post_init__(self) -> None:
        fn_name(self.fn)  # refuses lambdas and nested functions

    @property
    def key(self) -> str:
        """The store key ``CONFIG-CODE``: :func:`myometrium.runtime.store.task_key` of the
        function and arguments, and the first :data:`CODE_DIGITS` hex digits of
        :func:`myometrium.runtime.codehash.code_hash` of the function."""
        if not self._key:
            self._key.append(f"{task_key(self.fn, self.args)}-{code_hash(self.fn)[:CODE_DIGITS]}")
        return self._key[0]

    @property
    def label(self) -> str:
        return self.name or fn_name(self.fn).rsplit(".", 1)[-1]


class WorkersDied(RuntimeError):
    """Pool worker processes died (killed, out of memory) more than :data:`MAX_POOL_BREAKS` times in
    a row with no task finished in between."""


class TaskFailed(RuntimeError):
    """A task raised in a worker; carries the worker's traceback as text."""

    def __init__(self, name: str, key: str, exc_type: str, message: str, tb: str) -> None:
        self.name, self.key, self.exc_type, self.message, self.tb = name, key, exc_type, message, tb
        super().__init__(f"task {name!r} ({key[:12]}) failed: {exc_type}: {message}\n{tb}")


@dataclass(frozen=True)
class _Outcome:
    ok: bool
    ds: xr.Dataset | None  # the result as read back from the store (None if not saved here)
    wall_s: float
    saved: bool = False
    exc_type: str = ""
    message: str = ""
    tb: str = ""
    user_error: bool = False


def _set_threads(nthreads: int | None) -> None:
    if not nthreads:
        return
    import numba

    numba.set_num_threads(max(1, min(int(nthreads), numba.config.NUMBA_NUM_THREADS)))


def _meta(task: Task, label: str, executor: str) -> dict[str, Any]:
    return {"fn": fn_name(task.fn), "args": canonical(task.args), "name": task.name,
            "label": label, "executor": executor, "code_hash": code_hash(task.fn),
            "code_files": code_files(task.fn)}


def _execute(task: Task, nthreads: int | None = None, store_root: str | None = None,
             meta: dict[str, Any] | None = None) -> _Outcome:
    """Run one task where it lands (worker side).

    With ``store_root`` the worker writes the result into the store itself (workers that share
    the file system save in parallel) and returns it as read back from the file; without, it
    returns the Dataset for the caller to save. Exceptions come back as text, because the
    package's error types do not all survive pickling.
    """
    _set_threads(nthreads)  # numba's thread count is per calling thread: set it here
    t0 = time.perf_counter()
    try:
        ds = task.fn(task.args)
        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"task function {fn_name(task.fn)} returned {type(ds).__name__}, not a Dataset")
        ds = ds.load()
    except Exception as exc:  # noqa: BLE001 - reported to the caller, which re-raises
        return _Outcome(False, None, time.perf_counter() - t0, False, type(exc).__name__, str(exc),
                        traceback.format_exc(), isinstance(exc, MyometriumError))
    wall = time.perf_counter() - t0
    if store_root is None:
        return _Outcome(True, ds, wall)
    store = ResultStore(store_root)
    store.save(task.key, ds, {**(meta or {}), "wall_s": wall})
    return _Outcome(True, store.load(task.key), wall, saved=True)


def _init_worker(notices=None) -> None:
    """Set up a pool worker: one numba thread, and the compile notice sent to the parent through the
    queue ``notices`` (see :func:`_forward_notices`)."""
    if notices is not None:
        from .jitnotice import announce_compilation

        announce_compilation(notices.put)
    os.environ.update(_ONE_THREAD_ENV)
    # Numba re-reads NUMBA_* variables at its next compilation and refuses a NUMBA_NUM_THREADS that
    # differs from the running thread pool's: read them now, before the pool is launched
    import numba

    numba.core.config.reload_config()
    _set_threads(1)


# --------------------------------------------------------------------------------------------
# pools


def _local_pool(ctx) -> ProcessPoolExecutor:
    key = ("_pool", int(ctx.workers))
    pool = ctx.extra.get(key)
    if pool is None:
        for k in [k for k in ctx.extra if isinstance(k, tuple) and k[0] == "_pool"]:
            ctx.extra.pop(k).shutdown(wait=True)
        mp = multiprocessing.get_context("spawn")
        notices = mp.SimpleQueue()
        pool = ProcessPoolExecutor(
            max_workers=int(ctx.workers),
            mp_context=mp,
            initializer=_init_worker,
            initargs=(notices,),
        )
        ctx.extra[key] = pool
        ctx.extra["_pool_notices"] = notices
        # a pool left in ctx by library users is closed before interpreter teardown (otherwise its
        # management thread can hit "Bad file descriptor" while the interpreter finalises)
        atexit.register(pool.shutdown, wait=True, cancel_futures=True)
    return pool


def _dask_client(ctx):
    client = ctx.extra.get("_dask_client")
    if client is not None:
        return client
    from distributed import Client, LocalCluster

    if ctx.scheduler:
        client = Client(ctx.scheduler)
    else:
        n = int(ctx.dask_local or ctx.workers or 1)
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            env=dict(_ONE_THREAD_ENV),
        )
        ctx.extra["_dask_cluster"] = cluster
        client = Client(cluster)
    from .daskworker import install

    install(client)  # Numba re-reads its settings in each worker; their compile notices reach us
    ctx.extra["_dask_client"] = client
    return client


def shutdown(ctx) -> None:
    """Close the process pool and the Dask client/cluster that :func:`run_tasks` kept in ``ctx``."""
    for k in [k for k in ctx.extra if isinstance(k, tuple) and k[0] == "_pool"]:
        ctx.extra.pop(k).shutdown(wait=True, cancel_futures=True)
    ctx.extra.pop("_pool_notices", None)
    client = ctx.extra.pop("_dask_client", None)
    if client is not None:
        client.close()
    cluster = ctx.extra.pop("_dask_cluster", None)
    if cluster is not None:
        cluster.close()


# --------------------------------------------------------------------------------------------
# progress


class _Bar:
    def __init__(self, label: str, total: int, done: int, enabled: bool) -> None:
        self.p = None
        if not enabled or total == 0:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.p = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("tasks"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=Console(stderr=True),  # stdout stays for results (--json)
        )
        self.p.start()
        self.t = self.p.add_task(label or "tasks", total=total, completed=done)

    def advance(self) -> None:
        if self.p is not None:
            self.p.advance(self.t)

    def close(self) -> None:
        if self.p is not None:
            self.p.stop()


# --------------------------------------------------------------------------------------------
# the entry point


def run_tasks(tasks: Sequence[Task], ctx, label: str = "") -> list[xr.Dataset]:
    """Results of ``tasks``, in order, computing only those not already in the store.

    Parameters
    ----------
    tasks : sequence of Task
    ctx : myometrium.experiments.RunContext
        ``ctx.store_dir`` is the store, ``ctx.out/myometrium.log`` the log; ``ctx.executor``,
        ``ctx.workers``, ``ctx.scheduler``, ``ctx.dask_local`` choose the executor (module
        docstring); ``ctx.progress`` turns the progress bar on or off.
    label : str
        Name of this batch in the progress bar and the log.

    Returns
    -------
    list of xarray.Dataset
        One per task, read back from the store.

    Raises
    ------
    ParameterError
        Unknown executor or a bad worker count.
    MyometriumError
        A task raised one (bad parameters, diverged simulation); on the pool and Dask the message
        names the task. Results that completed before are kept in the store.
    TaskFailed
        A task raised any other exception in a worker process.
    """
    executor = ctx.executor
    if ctx.scheduler or ctx.dask_local:
        executor = "dask"
    if executor not in EXECUTORS:
        raise ParameterError("executor", f"one of {EXECUTORS}", executor)
    if executor == "local" and (isinstance(ctx.workers, bool) or int(ctx.workers) < 1):
        raise ParameterError("workers", "an integer >= 1", ctx.workers)
    tasks = list(tasks)
    for t in tasks:
        if not isinstance(t, Task):
            raise TypeError(f"run_tasks takes Task objects; got {type(t).__name__}")
    store = ResultStore(ctx.store_dir)
    log = get_logger(ctx.out)
    keys = [t.key for t in tasks]
    missing: dict[str, Task] = {}
    for t, k in zip(tasks, keys):
        if k not in missing and not store.has(k):
            missing[k] = t
    n_unique = len(set(keys))
    n_cached = n_unique - len(missing)
    n_stale = sum(1 for k in missing if store.stale(k))
    stats = ctx.extra.setdefault("task_stats", {"computed": 0, "cached": 0, "task_wall_s": 0.0})
    stats["cached"] += n_cached
    # the compute time of the results read from the store, as their sidecars recorded it: a run
    # resumed many times reports what its figures cost in all, not only what this run computed
    stats["stored_wall_s"] = stats.get("stored_wall_s", 0.0) + sum(
        float(store.meta(k).get("wall_s") or 0.0) for k in set(keys) if k not in missing)
    stats["stale"] = stats.get("stale", 0) + n_stale
    if n_stale:
        msg = f"{label or 'tasks'}: {n_stale} stored results are stale (made by other code); recomputing"
        log.warning("%s", msg)
        print(f"myometrium: {msg}", file=sys.stderr, flush=True)
    if executor == "local" and (int(ctx.workers) <= 1 or len(missing) <= 1):
        executor = "serial"
    log.info("%s: %d tasks (%d distinct, %d in store, %d to run, executor %s)",
             label or "tasks", len(tasks), n_unique, n_cached, len(missing), executor)

    bar = _Bar(label, n_unique, n_cached, bool(ctx.progress))
    got: dict[str, xr.Dataset] = {}

    def finish(task: Task, out: _Outcome) -> None:
        if not out.saved:
            store.save(task.key, out.ds, {**_meta(task, label, executor), "wall_s": out.wall_s})
            got[task.key] = store.load(task.key)
        else:
            got[task.key] = out.ds
        stats["computed"] += 1
        stats["task_wall_s"] += out.wall_s
        log.info("%s: done %s (%s) in %.2f s", label or "tasks", task.label, task.key[:12], out.wall_s)
        bar.advance()

    def fail(task: Task, out: _Outcome) -> Exception:
        log.error("%s: task %s (%s) failed: %s: %s\n%s", label or "tasks", task.label, task.key[:12],
                  out.exc_type, out.message, out.tb)
        err = TaskFailed(task.label, task.key, out.exc_type, out.message, out.tb)
        if out.user_error:
            user = MyometriumError(f"task {task.label!r} failed: {out.message}")
            user.__cause__ = err
            return user
        return err

    root = str(store.root)
    try:
        if executor == "serial":
            for t in missing.values():
                t0 = time.perf_counter()
                ds = t.fn(t.args)  # exceptions propagate unchanged
                if not isinstance(ds, xr.Dataset):
                    raise TypeError(f"task function {fn_name(t.fn)} returned {type(ds).__name__}, not a Dataset")
                finish(t, _Outcome(True, ds.load(), time.perf_counter() - t0))
        elif executor == "local":
            subs = {k: (_execute, t, 1, root, _meta(t, label, executor)) for k, t in missing.items()}
            _run_pool(ctx, missing, subs, finish, fail, store, log)
        else:
            # workers of a LocalCluster share this file system and save in parallel; those of a
            # remote scheduler may not, so their results come back here to be saved
            shared = None if ctx.scheduler else root
            subs = {k: (_execute, t, 1, shared, _meta(t, label, executor)) for k, t in missing.items()}
            _run_dask(_dask_client(ctx), missing, subs, finish, fail)
    finally:
        bar.close()
    cache = _ResultCache.of(ctx)
    out = []
    for k in keys:
        ds = got.get(k)
        if ds is None:
            ds = cache.get(k)
        if ds is None:
            ds = store.load(k)
        cache.put(k, ds)
        out.append(ds.copy(deep=True))  # callers may not alter what the cache holds
    return out


class _ResultCache:
    """Results already read in this process, most recently used last, up to ``max_bytes``.

    Several figures read the same tasks (every figure built on the Fig. 2a phase boundary reads its
    realisations); a NetCDF read costs ~0.1 s of HDF5 bookkeeping, so re-reading them would add
    minutes to a reproduction. Kept in ``ctx.extra["_result_cache"]``; the byte budget is
    ``ctx.extra.get("result_cache_bytes", 512 MiB)``.
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.items: OrderedDict[str, xr.Dataset] = OrderedDict()
        self.nbytes = 0

    @classmethod
    def of(cls, ctx) -> _ResultCache:
        c = ctx.extra.get("_result_cache")
        if c is None:
            c = ctx.extra["_result_cache"] = cls(ctx.extra.get("result_cache_bytes", 512 * 2**20))
        return c

    def get(self, key: str) -> xr.Dataset | None:
        ds = self.items.get(key)
        if ds is not None:
            self.items.move_to_end(key)
        return ds

    def put(self, key: str, ds: xr.Dataset) -> None:
        if key in self.items:
            self.items.move_to_end(key)
            return
        n = int(ds.nbytes)
        if n > self.max_bytes:
            return
        self.items[key] = ds
        self.nbytes += n
        while self.nbytes > self.max_bytes:
            _, old = self.items.popitem(last=False)
            self.nbytes -= int(old.nbytes)


#: Seconds between looks at the workers' compile notices while tasks run.
NOTICE_POLL_S = 0.5


def _forward_notices(notices) -> None:
    """Pass the workers' compile notices on to this process's (``jitnotice.forward``: one line)."""
    if notices is None:
        return
    from .jitnotice import forward

    while not notices.empty():
        forward(notices.get())


def _run_pool(ctx, missing: dict[str, Task], subs, finish, fail, store: ResultStore, log) -> None:
    """Run ``missing`` on the context's pool; after a pool break (a worker died), on a new pool,
    every task whose result is not in the store (module docstring, "Workers that die")."""
    todo = dict(missing)
    first_error: Exception | None = None
    breaks = 0
    while todo and first_error is None:
        pool = _local_pool(ctx)
        notices = ctx.extra.get("_pool_notices")
        futs = {}
        broken = progressed = False
        try:
            for k in todo:
                futs[pool.submit(*subs[k])] = k
        except BrokenProcessPool:  # a worker died while the tasks were being submitted
            broken = True
        pending = set(futs)
        try:
            while pending:
                done, pending = wait(pending, timeout=NOTICE_POLL_S, return_when=FIRST_COMPLETED)
                _forward_notices(notices)
                for f in done:
                    if f.cancelled():
                        continue
                    k = futs[f]
                    try:
                        out = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    task = todo.pop(k)
                    if out.ok:
                        finish(task, out)
                        progressed = True
                    elif first_error is None:
                        first_error = fail(task, out)
                        for g in pending:  # stop starting new tasks; let running ones finish and save
                            g.cancel()
        except BaseException:
            for g in futs:
                g.cancel()
            raise
        if not broken:
            break
        breaks = 1 if progressed else breaks + 1
        # the broken pool is of no further use; the next round starts a fresh one
        for key in [key for key in ctx.extra if isinstance(key, tuple) and key[0] == "_pool"]:
            ctx.extra.pop(key).shutdown(wait=False, cancel_futures=True)
        for k in [k for k in todo if store.has(k)]:  # saved before its worker died
            finish(todo.pop(k), _Outcome(True, store.load(k), 0.0, saved=True))
        if breaks > MAX_POOL_BREAKS and first_error is None:
            raise WorkersDied(f"pool worker processes died {breaks} times in a row with no task finished "
                              f"in between ({len(todo)} tasks left); a task may be killing its worker "
                              f"(memory?); see the log")
        if todo and first_error is None:
            log.warning("a pool worker process died; %d tasks not finished are submitted again to a new pool",
                        len(todo))
    if first_error is not None:
        raise first_error


def _run_dask(client, missing: dict[str, Task], subs, finish, fail) -> None:
    from distributed import as_completed

    futs = {}
    for k, t in missing.items():
        f = client.submit(*subs[k], key=f"myometrium-{k}", pure=False)
        futs[f.key] = (f, t)
    first_error: Exception | None = None
    try:
        for f in as_completed([f for f, _ in futs.values()]):
            t = futs[f.key][1]
            if f.cancelled():
                continue
            out = f.result()
            f.release()
            if out.ok:
                finish(t, out)
            elif first_error is None:
                first_error = fail(t, out)
                client.cancel([g for g, _ in futs.values() if not g.done()])
    except BaseException:
        client.cancel([g for g, _ in futs.values()])
        raise
    if first_error is not None:
        raise first_error
