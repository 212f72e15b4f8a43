"""The compile notice (runtime/jitnotice.py): one line when Numba compiles the package's code, none
when it loads the same code from its disk cache or compiles someone else's."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

_PROBE = '''
import sys
from numba import njit
from myometrium.runtime.jitnotice import announce_compilation

said = []
announce_compilation(said.append, package="probe_pkg")
from probe_pkg.kern import double, triple

@njit
def other(x):  # not the package's: no notice
    return x - 1

other(1.0)
values = double(2.0), triple(2.0)
print(len(said), *values, flush=True)
'''

_KERN = '''
from numba import njit

@njit(cache=True)
def double(x):
    return 2.0 * x

@njit(cache=True)
def triple(x):
    return 3.0 * x
'''


def _run(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    return p.stdout.split()


def test_notice_once_on_compilation_and_never_on_a_cache_hit(tmp_path):
    pkg = tmp_path / "probe_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kern.py").write_text(textwrap.dedent(_KERN))
    # first process: two of the package's functions compiled, one notice; the other function none
    assert _run(tmp_path) == ["1", "4.0", "6.0"]
    # second process: both loaded from the disk cache, no compilation, no notice
    assert _run(tmp_path) == ["0", "4.0", "6.0"]
    # an edit recompiles that function: the notice again
    (pkg / "kern.py").write_text(textwrap.dedent(_KERN).replace("2.0 * x", "x + x"))
    assert _run(tmp_path) == ["1", "4.0", "6.0"]


_PROBE_TEMPLATE = '''
import sys
import time
from pathlib import Path
from myometrium.experiments.base import RunContext
from myometrium.runtime.executors import Task, run_tasks, shutdown
from myometrium.runtime.jitnotice import MESSAGE, announce_compilation
from probe_task import normals_task


def main():
    said = []
    announce_compilation(said.append)
    ctx = RunContext(out=Path(sys.argv[1]), workers=2, executor="local", progress=False)
    try:
        out = run_tasks([Task(normals_task, {"step": s}) for s in (1, 2)], ctx, "probe")
        deadline = time.monotonic() + WAIT_S  # for a notice that travels beside the results
        while not said and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        shutdown(ctx)
    assert all(MESSAGE == m for m in said)
    print(len(said), round(float(abs(out[0]["xi"]).sum()), 6) > 0, flush=True)


if __name__ == "__main__":  # spawned workers import this file as their main module
    main()
'''

# the same run on a 2-worker Dask LocalCluster; the notice travels worker -> scheduler -> client
# beside the results, so the probe gives it up to 5 s after the tasks (the pool's parent has read
# every notice when its tasks are done)
_DASK_PROBE = _PROBE_TEMPLATE.replace('executor="local"', "dask_local=2").replace("WAIT_S", "5.0")
_POOL_PROBE = _PROBE_TEMPLATE.replace("WAIT_S", "0.0")


_POOL_TASK = '''
import xarray as xr


def normals_task(args):
    from myometrium.kernels.rng import normals  # compiled in the worker, not in the parent

    return xr.Dataset({"xi": (("y", "x"), normals(3, 0, args["step"], 4))})
'''


def _run_pool_probe(tmp_path, out, probe=_POOL_PROBE):
    """Run ``probe`` as a script file: spawned workers then import it as their main module first,
    as they import the ``myometrium`` command's script (which loads Numba before the worker's
    environment is set)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    script = tmp_path / "probe_main.py"
    script.write_text(probe)
    p = subprocess.run([sys.executable, str(script), str(tmp_path / out)], env=env,
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    return p.stdout.split()


def test_pool_workers_compiling_give_the_parent_one_notice(tmp_path):
    """Two pool workers compile the package's kernels (a fresh cache): the parent, which compiles
    nothing itself, gets the notice once; with the cache filled, a second run gets none."""
    (tmp_path / "probe_task.py").write_text(textwrap.dedent(_POOL_TASK))
    assert _run_pool_probe(tmp_path, "run1") == ["1", "True"]
    assert _run_pool_probe(tmp_path, "run2") == ["0", "True"]


def test_dask_workers_compiling_give_the_client_one_notice(tmp_path):
    """The same through a 2-worker Dask LocalCluster: the workers' notices reach the client as Dask
    events, one line for the run; with the cache filled, none (the probe waits 5 s for it)."""
    (tmp_path / "probe_task.py").write_text(textwrap.dedent(_POOL_TASK))
    assert _run_pool_probe(tmp_path, "run1", _DASK_PROBE) == ["1", "True"]
    assert _run_pool_probe(tmp_path, "run2", _DASK_PROBE) == ["0", "True"]
