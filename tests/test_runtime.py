"""Result store and executors: keys, atomic NetCDF round trips, identical results on every
executor (serial, local process pool, a real dask.distributed LocalCluster), and a run killed with
SIGKILL that resumes without recomputing what it had finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from myometrium.errors import MyometriumError, ParameterError
from myometrium.experiments.base import RunContext
from myometrium.params import (
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.runtime import ResultStore, Task, TaskFailed, run_tasks, shutdown, task_key
from myometrium.runtime.store import canonical_json, read_netcdf, write_netcdf

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent

# ------------------------------------------------------------------------------ task functions
# Module-level, so they pickle by reference into spawned pool workers, Dask workers and the
# subprocess of the SIGKILL test (which imports this module from tests/).


def small_config(seed: int = 7) -> SimulationConfig:
    """A tiny noisy, partly controlled lattice: L=8, 200 RK4 steps (the noise exercises the
    counter-based RNG, the control the mu equation)."""
    return SimulationConfig(
        tissue=TissueParams(L=8, nc=0.5),
        control=ControlParams(alpha=0.3),
        noise=NoiseParams(sigma=0.05),
        integration=IntegrationParams(steps=200),
        seed=seed,
    )


def sim_task(args: dict) -> xr.Dataset:
    """One member of :func:`small_config`. For the kill test, environment variables (not part
    of the key) make it leave a marker file per execution (``MYO_TRACE_DIR``) and sleep
    (``MYO_TASK_SLEEP`` seconds) so that a run can be killed mid-sweep."""
    from myometrium.engine import simulate

    trace = os.environ.get("MYO_TRACE_DIR")
    if trace:
        Path(trace, f"{args['member']}-{os.getpid()}-{uuid.uuid4().hex[:8]}").touch()
    time.sleep(float(os.environ.get("MYO_TASK_SLEEP", "0")))
    return simulate(small_config(args["seed"]), member_ids=[args["member"]])


def failing_task(args: dict) -> xr.Dataset:
    if args.get("user"):
        raise ParameterError("x", "positive", -1)
    raise RuntimeError("boom")


def sweep(n: int = 6, seed: int = 7) -> list[Task]:
    return [Task(sim_task, {"seed": seed, "member": k}, name=f"member {k}") for k in range(n)]


def strip_wall(ds: xr.Dataset) -> xr.Dataset:
    """Drop the attributes that measure time (the only thing allowed to differ between runs)."""
    out = ds.copy()
    out.attrs = {k: v for k, v in ds.attrs.items() if k != "wall_s"}
    return out


# ------------------------------------------------------------------------------ keys


@dataclass(frozen=True)
class _ArgsA:
    x: float
    n: int


@dataclass(frozen=True)
class _ArgsB:
    x: float
    n: int


def test_task_key_is_canonical_and_sensitive():
    k = task_key(sim_task, {"a": 1, "b": [1.0, 2.5]})
    assert k == task_key(sim_task, {"b": [1.0, 2.5], "a": 1})  # dict order does not matter
    assert k == task_key(sim_task, {"a": np.int64(1), "b": np.array([1.0, 2.5]).tolist()})
    assert k != task_key(sim_task, {"a": 1, "b": [1.0, 2.5000000001]})
    assert k != task_key(failing_task, {"a": 1, "b": [1.0, 2.5]})  # the function is in the key
    assert k != task_key(sim_task, {"a": 1, "b": [1.0, 2.5]}, version="0.0.0")  # and the version
    assert len(k) == 64
    # dataclasses: by fields and type; parameter objects through to_dict
    assert task_key(sim_task, _ArgsA(1.0, 2)) == task_key(sim_task, _ArgsA(1.0, 2))
    assert task_key(sim_task, _ArgsA(1.0, 2)) != task_key(sim_task, _ArgsB(1.0, 2))
    c1, c2 = small_config(1), small_config(2)
    assert task_key(sim_task, c1) == task_key(sim_task, small_config(1))
    assert task_key(sim_task, c1) != task_key(sim_task, c2)
    assert json.loads(canonical_json(c1))["seed"] == 1
    with pytest.raises(TypeError):
        Task(lambda a: a, {})  # not picklable by reference
    with pytest.raises(TypeError):
        task_key(sim_task, {"a": object()})


# ------------------------------------------------------------------------------ store


def _odd_dataset() -> xr.Dataset:
    rng = np.random.default_rng(0)
    return xr.Dataset(
        {
            "x": (("member", "y"), rng.normal(size=(3, 40))),
            "mask": (("member", "y"), rng.random((3, 40)) > 0.5),
            "n": (("member",), np.array([1, 2, 3], dtype=np.int64)),
            "gap": (("member",), np.array([np.nan, 1.0, np.inf])),
        },
        coords={"member": [4, 5, 6], "label": ("member", ["a", "bb", "ccc"])},
        attrs={"flag": True, "none": None, "nested": {"a": [1, 2], "b": "c"}, "s": "text", "f": 0.1},
    )


def test_store_round_trip_bool_nan_strings_and_attrs(tmp_path):
    store = ResultStore(tmp_path)
    ds = _odd_dataset()
    key = task_key(sim_task, {"k": 1})
    assert not store.has(key)
    with pytest.raises(KeyError):
        store.load(key)
    store.save(key, ds, {"note": "hi"})
    assert store.has(key) and store.keys() == [key]
    back = store.load(key)
    xr.testing.assert_identical(back, ds)
    assert back.mask.dtype == bool
    assert back.attrs["flag"] is True and back.attrs["none"] is None
    assert back.attrs["nested"] == {"a": [1, 2], "b": "c"}
    assert store.meta(key)["note"] == "hi" and store.meta(key)["key"] == key
    # nothing but the two result files is left (no temporary files)
    assert sorted(p.name for p in store.path(key).parent.iterdir()) == [f"{key}.json", f"{key}.nc"]


_WRITER = textwrap.dedent(
    """
    import sys, numpy as np, xarray as xr
    from myometrium.runtime.store import ResultStore
    root, key, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    ds = xr.Dataset({"v": (("i", "j"), np.arange(200 * 200, dtype=float).reshape(200, 200))},
                    attrs={"writer": "same content from every writer"})
    store = ResultStore(root)
    print("ready", flush=True)
    for _ in range(n):
        store.save(key, ds)
    """
)


def test_store_concurrent_writers_and_a_killed_writer_never_corrupt(tmp_path):
    """Two processes write the same key over and over while this one reads it; a third writer is
    SIGKILLed mid-stream. Every read must see a complete, correct Dataset."""
    key = "ab" * 32
    expect = np.arange(200 * 200, dtype=float).reshape(200, 200)
    procs = [
        subprocess.Popen([sys.executable, "-c", _WRITER, str(tmp_path), key, str(n)],
                         stdout=subprocess.PIPE, text=True)
        for n in (12, 12, 10_000)
    ]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    store = ResultStore(tmp_path)
    reads = 0
    t_kill = time.monotonic() + 1.0
    killed = False
    while any(p.poll() is None for p in procs[:2]) or reads < 5:
        if not killed and time.monotonic() > t_kill:
            procs[2].send_signal(signal.SIGKILL)  # mid-write, most likely
            killed = True
        if store.has(key):
            ds = store.load(key)
            np.testing.assert_array_equal(ds.v.values, expect)
            reads += 1
        time.sleep(0.005)
    if not killed:
        procs[2].send_signal(signal.SIGKILL)
    for p in procs:
        p.communicate(timeout=30)  # waits, and closes the pipes
    assert procs[0].returncode == 0 and procs[1].returncode == 0
    assert procs[2].returncode == -signal.SIGKILL
    assert reads >= 5
    np.testing.assert_array_equal(store.load(key).v.values, expect)
    assert store.keys() == [key]  # a killed writer leaves at most temporary files, never a key
    n_tmp = len(list(tmp_path.glob("??/.*.tmp-*")))
    assert store.clean_tmp(older_than_s=0.0) == n_tmp


def test_write_netcdf_is_atomic_on_failure(tmp_path):
    path = tmp_path / "x.nc"
    write_netcdf(xr.Dataset({"a": ("i", [1.0, 2.0])}), path)
    bad = xr.Dataset({"a": ("i", np.array([object(), object()], dtype=object))})
    with pytest.raises(ValueError):  # xarray cannot encode arbitrary Python objects
        write_netcdf(bad, path)
    np.testing.assert_array_equal(read_netcdf(path).a.values, [1.0, 2.0])  # old result intact
    assert [p.name for p in tmp_path.iterdir()] == ["x.nc"]


# ------------------------------------------------------------------------------ executors


def _ctx(out, **kw) -> RunContext:
    kw.setdefault("progress", False)
    return RunContext(out=Path(out), **kw)


@pytest.fixture(scope="module")
def pool_extra():
    """One ``ctx.extra`` (where run_tasks keeps its process pool) shared by the tests of this
    module, so the 2-process pool is spawned once."""
    extra: dict = {}
    yield extra
    shutdown(RunContext(out=Path("."), extra=extra))


def test_executors_give_identical_results(tmp_path, pool_extra):
    """serial, a 2-process pool, a 2-worker dask LocalCluster (workers write the store) and the
    same cluster reached through --scheduler (results saved by the client) give the same Datasets,
    equal to one batched engine call (the engine's seeds are per member, whatever the batching)."""
    from myometrium.engine import simulate

    tasks = sweep(6)
    ref = simulate(small_config(7), member_ids=list(range(6)))
    results = {}
    runs = {
        "serial": {"executor": "serial"},
        "local": {"executor": "local", "workers": 2, "extra": pool_extra},
        "dask": {"executor": "dask", "dask_local": 2},
        "dask-scheduler": {"executor": "dask"},  # the same cluster, reached by its address
    }
    dask_ctx = None
    try:
        for name, kw in runs.items():
            if name == "dask-scheduler":
                kw["scheduler"] = dask_ctx.extra["_dask_cluster"].scheduler_address
            ctx = _ctx(tmp_path / name, **kw)
            results[name] = run_tasks(tasks, ctx, label=name)
            if name == "dask":
                dask_ctx = ctx
                client = ctx.extra["_dask_client"]
                assert len(client.scheduler_info()["workers"]) == 2  # two worker processes
            if name == "dask-scheduler":
                assert "_dask_cluster" not in ctx.extra  # connected, did not start one
                shutdown(ctx)
            assert ctx.extra.pop("task_stats")["computed"] == 6
            assert len(ResultStore(ctx.store_dir).keys()) == 6
            assert "done member 5" in (ctx.out / "myometrium.log").read_text()
    finally:
        if dask_ctx is not None:
            shutdown(dask_ctx)
    for name, res in results.items():
        assert len(res) == 6
        for k, (a, b) in enumerate(zip(results["serial"], res)):
            xr.testing.assert_identical(strip_wall(a), strip_wall(b))
            # the values equal the batched run's member k (bit for bit: same seeds, same kernel)
            for v in ("power", "V", "mu", "f_o", "mu_bar", "controlled", "n_p"):
                np.testing.assert_array_equal(b[v].values[0], ref[v].values[k], err_msg=f"{name} {v}")
    assert float(ref.power.sum()) > 0  # the lattice moves: the comparison is not of zeros


def test_rerun_skips_stored_tasks_and_keeps_order(tmp_path):
    ctx = _ctx(tmp_path, executor="serial")
    tasks = sweep(3)
    first = run_tasks(tasks, ctx)
    mtimes = [ResultStore(ctx.store_dir).path(t.key).stat().st_mtime_ns for t in tasks]
    tasks2 = sweep(4)[::-1] + [tasks[0]]  # reordered, one new, one duplicate
    again = run_tasks(tasks2, ctx)
    st = ctx.extra["task_stats"]
    assert st["computed"] == 4 and st["cached"] == 3  # only member 3 was new
    assert [int(d.member[0]) for d in again] == [3, 2, 1, 0, 0]
    for t, m in zip(tasks, mtimes):
        assert ResultStore(ctx.store_dir).path(t.key).stat().st_mtime_ns == m  # not rewritten
    xr.testing.assert_identical(first[0], again[3])
    # results come from an in-process cache after the first read, as copies: altering one
    # changes neither the store nor what the next call returns
    again[3]["power"].values[:] = -1.0
    third = run_tasks(tasks, ctx)
    xr.testing.assert_identical(third[0], first[0])
    xr.testing.assert_identical(ResultStore(ctx.store_dir).load(tasks[0].key), first[0])


def test_task_errors(tmp_path, pool_extra):
    ctx = _ctx(tmp_path, executor="local", workers=2, extra=pool_extra)
    ok = sweep(2)
    with pytest.raises(TaskFailed, match="RuntimeError: boom"):
        run_tasks(ok + [Task(failing_task, {"user": False}, name="bad")], ctx)
    with pytest.raises(MyometriumError, match="x must be positive"):
        run_tasks([Task(failing_task, {"user": True}), Task(failing_task, {"user": True, "b": 1})], ctx)
    # the good tasks that ran beside the failing one were kept
    assert all(ResultStore(ctx.store_dir).has(t.key) for t in ok)
    with pytest.raises(ParameterError, match="executor"):
        run_tasks(ok, _ctx(tmp_path, executor="threads"))
    with pytest.raises(RuntimeError, match="boom"):  # serial: the original exception
        run_tasks([Task(failing_task, {})], _ctx(tmp_path, executor="serial"))


# ------------------------------------------------------------------------------ SIGKILL + resume

_SCRIPT = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_runtime import sweep
    from myometrium.experiments.base import RunContext
    from myometrium.runtime import run_tasks, shutdown

    if __name__ == "__main__":
        out, n, executor = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
        ctx = RunContext(out=out, executor=executor, workers=2, progress=False)
        try:
            res = run_tasks(sweep(n), ctx, label="sweep")
        finally:
            shutdown(ctx)
        print("finished", len(res), flush=True)
    """
)


def _run_script(script, out, n, sleep, executor, trace, **popen):
    env = dict(os.environ, MYO_TRACE_DIR=str(trace), MYO_TASK_SLEEP=str(sleep), NUMBA_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, str(script), str(out), str(n), executor],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def _executed(trace: Path) -> list[int]:
    return sorted(int(p.name.split("-")[0]) for p in trace.iterdir())


def test_sigkill_mid_sweep_resumes_without_recomputing(tmp_path, monkeypatch):
    """A sweep running in a subprocess is SIGKILLed (its whole process group) after a few
    results are stored; rerunning it computes exactly the missing tasks and leaves the store
    equal, member by member, to one uninterrupted batched engine call. (In process, to keep the
    test short: the pool and Dask paths write the store through the same atomic save.)"""
    from myometrium.engine import simulate

    n, sleep = 12, 0.2
    script = tmp_path / "run_sweep.py"
    script.write_text(_SCRIPT.format(tests=str(TESTS)))
    out = tmp_path / "run"
    trace1, trace2 = tmp_path / "trace1", tmp_path / "trace2"
    trace1.mkdir()
    trace2.mkdir()
    store = ResultStore(out / "store")
    tasks = sweep(n)

    # 1. start the sweep in its own process group; SIGKILL the group once 4 results are stored
    p = _run_script(script, out, n, sleep, "serial", trace1, start_new_session=True)
    deadline = time.monotonic() + 80
    while len(store.keys()) < 4:
        assert p.poll() is None, p.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    os.killpg(p.pid, signal.SIGKILL)
    p.communicate(timeout=30)  # waits, and closes the pipes
    assert p.returncode == -signal.SIGKILL
    time.sleep(0.3)  # the killed workers are gone (nothing else writes the store now)
    done_at_kill = {t.key for t in tasks if store.has(t.key)}
    assert 4 <= len(done_at_kill) < n  # really killed mid-sweep
    mtimes = {k: store.path(k).stat().st_mtime_ns for k in done_at_kill}

    # 2. resume, here in this process (the store does not care which executor wrote it)
    monkeypatch.setenv("MYO_TRACE_DIR", str(trace2))
    ctx = _ctx(out, executor="serial")
    assert len(run_tasks(tasks, ctx, label="sweep")) == n
    missing = sorted(int(t.args["member"]) for t in tasks if t.key not in done_at_kill)
    assert _executed(trace2) == missing  # exactly the unfinished tasks ran, each once
    assert {k: store.path(k).stat().st_mtime_ns for k in done_at_kill} == mtimes  # untouched
    assert set(_executed(trace1)) >= set(range(n)) - set(missing)
    st = ctx.extra["task_stats"]
    assert (st["computed"], st["cached"]) == (len(missing), n - len(missing))

    # 3. the resumed store equals an uninterrupted run: one batched engine call, member by member
    ref = simulate(small_config(7), member_ids=list(range(n)))
    for k, t in enumerate(tasks):
        got = store.load(t.key)
        for v in ("power", "V", "g", "Vp", "mu", "f_o", "mu_bar", "n_p", "controlled"):
            np.testing.assert_array_equal(got[v].values[0], ref[v].values[k], err_msg=f"member {k} {v}")
