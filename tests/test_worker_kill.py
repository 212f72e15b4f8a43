"""Sweeps whose workers are killed with SIGKILL mid-task complete, with results bit-identical to an
uninterrupted run: the local process pool (broken pool replaced, unfinished tasks submitted again)
and a Dask LocalCluster (the nanny restarts the worker, the scheduler reruns its task)."""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from myometrium.experiments.base import RunContext
from myometrium.params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams
from myometrium.runtime import ResultStore, Task, WorkersDied, run_tasks, shutdown
from myometrium.runtime import executors

# ------------------------------------------------------------------------------ task functions
# Module-level, so that they pickle by reference into spawned pool workers and Dask workers. What
# a task does besides computing (leave a trace, kill its process) is driven by environment
# variables, which are not part of the store key.


def _config(seed: int) -> SimulationConfig:
    """A tiny noisy, partly controlled lattice: L=8, 200 RK4 steps."""
    return SimulationConfig(tissue=TissueParams(L=8, nc=0.5), control=ControlParams(alpha=0.3),
                            noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=200), seed=seed)


def member_task(args: dict) -> xr.Dataset:
    """Member ``args["member"]`` of :func:`_config`. With ``MYO_KILL_DIR`` set, the members listed
    in ``MYO_KILL_MEMBERS`` SIGKILL their own process once the result is computed (before it is
    returned or saved): the first attempt only, recorded by a marker file, or every attempt with
    ``MYO_KILL_ALWAYS=1``. ``MYO_TRACE_DIR`` gets one file per execution."""
    from myometrium.engine import simulate

    m = int(args["member"])
    trace = os.environ.get("MYO_TRACE_DIR")
    if trace:
        Path(trace, f"{m}-{os.getpid()}-{uuid.uuid4().hex[:8]}").touch()
    ds = simulate(_config(args["seed"]), member_ids=[m])
    kill_dir = os.environ.get("MYO_KILL_DIR")
    victims = {int(v) for v in os.environ.get("MYO_KILL_MEMBERS", "").split(",") if v}
    if kill_dir and m in victims:
        marker = Path(kill_dir, f"killed-{m}-{uuid.uuid4().hex[:8]}")
        if os.environ.get("MYO_KILL_ALWAYS") == "1" or not any(Path(kill_dir).glob(f"killed-{m}-*")):
            marker.touch()
            time.sleep(0.2)  # let tasks on the other worker run on meanwhile: killed mid-sweep
            os.kill(os.getpid(), signal.SIGKILL)
    return ds


def _tasks(n: int, seed: int = 5) -> list[Task]:
    return [Task(member_task, {"seed": seed, "member": k}, name=f"member {k}") for k in range(n)]


def _strip_wall(ds: xr.Dataset) -> xr.Dataset:
    out = ds.copy()
    out.attrs = {k: v for k, v in ds.attrs.items() if k != "wall_s"}  # the only thing that may differ
    return out


def _executions(trace: Path) -> list[int]:
    return sorted(int(p.name.split("-")[0]) for p in trace.iterdir())


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted sweep, in this process, and the batched engine run it must equal."""
    from myometrium.engine import simulate

    out = tmp_path_factory.mktemp("reference")
    ctx = RunContext(out=out, executor="serial", progress=False)
    res = run_tasks(_tasks(6), ctx, label="reference")
    batched = simulate(_config(5), member_ids=list(range(6)))
    for k, r in enumerate(res):
        np.testing.assert_array_equal(r["V"].values[0], batched["V"].values[k])
    assert float(batched.power.sum()) > 0  # the lattice moves: the comparisons are not of zeros
    return res


def _check_identical(res, reference) -> None:
    assert len(res) == len(reference)
    for a, b in zip(reference, res):
        xr.testing.assert_identical(_strip_wall(a), _strip_wall(b))
        for v in ("power", "V", "mu", "mu_bar", "f_o"):  # and the bits, explicitly
            np.testing.assert_array_equal(a[v].values, b[v].values)


def _kill_env(monkeypatch, tmp_path, members: str, always: bool = False) -> tuple[Path, Path]:
    kill, trace = tmp_path / "kill", tmp_path / "trace"
    kill.mkdir()
    trace.mkdir()
    monkeypatch.setenv("MYO_KILL_DIR", str(kill))
    monkeypatch.setenv("MYO_KILL_MEMBERS", members)
    monkeypatch.setenv("MYO_TRACE_DIR", str(trace))
    if always:
        monkeypatch.setenv("MYO_KILL_ALWAYS", "1")
    return kill, trace


def test_pool_worker_sigkilled_mid_task_sweep_completes_identically(tmp_path, monkeypatch, reference):
    kill, trace = _kill_env(monkeypatch, tmp_path, "2")
    ctx = RunContext(out=tmp_path / "run", executor="local", workers=2, progress=False)
    try:
        res = run_tasks(_tasks(6), ctx, label="sweep")
    finally:
        shutdown(ctx)
    assert len(list(kill.glob("killed-2-*"))) == 1  # member 2 really killed its worker, once
    ex = _executions(trace)
    assert ex.count(2) == 2 and set(ex) == set(range(6))  # and ran again; every task ran
    assert "a pool worker process died" in (ctx.out / "myometrium.log").read_text()
    assert ctx.extra["task_stats"]["computed"] == 6
    assert len(ResultStore(ctx.store_dir).keys()) == 6
    _check_identical(res, reference)


def test_pool_gives_up_on_a_task_that_kills_every_worker(tmp_path, monkeypatch):
    kill, _ = _kill_env(monkeypatch, tmp_path, "0,1", always=True)
    monkeypatch.setattr(executors, "MAX_POOL_BREAKS", 1)  # the loop, not its length, is under test
    ctx = RunContext(out=tmp_path / "run", executor="local", workers=2, progress=False)
    try:
        with pytest.raises(WorkersDied, match="died 2 times in a row"):
            run_tasks(_tasks(2), ctx, label="doomed")
    finally:
        shutdown(ctx)
    assert len(list(kill.glob("killed-*"))) >= 2  # two pools, each broken by a killed worker
    assert ResultStore(ctx.store_dir).keys() == []


def test_dask_worker_sigkilled_mid_sweep_completes_identically(tmp_path, monkeypatch, reference):
    kill, trace = _kill_env(monkeypatch, tmp_path, "3")
    ctx = RunContext(out=tmp_path / "run", executor="dask", dask_local=2, progress=False)
    try:
        res = run_tasks(_tasks(6), ctx, label="sweep")
    finally:
        shutdown(ctx)
    assert len(list(kill.glob("killed-3-*"))) == 1
    ex = _executions(trace)
    assert ex.count(3) == 2 and set(ex) == set(range(6))
    assert len(ResultStore(ctx.store_dir).keys()) == 6
    _check_identical(res, reference)
