"""The kernels' SIMD width (myometrium._codegen) changes speed, never results: the engine run in a
process compiled for 512-bit vectors and in one compiled for LLVM's default 256-bit gives the same
bits (the default sweep kernel with noise, delay, window sums and recorded fields)."""

import json
import os
import subprocess
import sys

import llvmlite.binding as ll
import pytest

SCRIPT = r"""
import hashlib, json, sys
import numpy as np
import myometrium
from myometrium import _codegen
from myometrium.engine import simulate
from myometrium.observers import MemoryRecorder
from myometrium.params import (ControlParams, IntegrationParams, NoiseParams, SimulationConfig,
                               TissueParams)
cfg = SimulationConfig(
    tissue=TissueParams(L=19, D=1.0, nc=0.5, init_amplitude=0.3),
    control=ControlParams(alpha=0.6, tau=0.35),
    noise=NoiseParams(sigma=0.05, sigma_obs=0.01),
    integration=IntegrationParams(dt=0.1, steps=60, equilibration=20),
    seed=5, members=2)
ds = simulate(cfg, observers=[MemoryRecorder(("V", "mu"), stride=7)], chunk=25, backend="sweep")
h = hashlib.sha256()
for v in sorted(ds.data_vars):
    h.update(v.encode()); h.update(np.ascontiguousarray(ds[v].values).tobytes())
print(json.dumps({"state": _codegen.state, "sweep": h.hexdigest()}))
"""


def _clean_env(*extra):
    """The environment without the CPU settings that importing myometrium here has made."""
    drop = ("NUMBA_CPU_FEATURES", "NUMBA_CPU_NAME", "MYOMETRIUM_SIMD_APPLIED", *extra)
    return {k: v for k, v in os.environ.items() if k not in drop}


def _run(width):
    env = _clean_env()
    env["MYOMETRIUM_VECTOR_WIDTH"] = width
    res = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True,
                         timeout=900, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_bits_do_not_depend_on_vector_width():
    ll.initialize_native_target()
    if not ll.get_host_cpu_features().get("avx512f", False):
        pytest.skip("no AVX-512 on this CPU: both settings compile the same code")
    wide, narrow = _run("auto"), _run("256")
    assert (wide["state"], narrow["state"]) == ("512", "default")
    assert wide["sweep"] == narrow["sweep"]


def test_bad_width_setting_warns_and_falls_back(monkeypatch):
    from myometrium import _codegen

    monkeypatch.setattr(_codegen, "state", _codegen.state)  # restored after the test
    monkeypatch.delenv("NUMBA_CPU_FEATURES", raising=False)  # as set by the import of myometrium
    monkeypatch.delenv("MYOMETRIUM_SIMD_APPLIED", raising=False)
    monkeypatch.setenv("MYOMETRIUM_VECTOR_WIDTH", "1024")
    with pytest.warns(UserWarning, match="MYOMETRIUM_VECTOR_WIDTH must be one of auto, 256; got '1024'"):
        state = _codegen.configure()
    from numba.core.registry import cpu_target

    ll.initialize_native_target()
    if "_toplevel_target_context" in cpu_target.__dict__:
        expected = "too-late"  # kernels were compiled in this process already
    else:
        expected = "512" if ll.get_host_cpu_features().get("avx512f", False) else "default"
    assert state == expected  # the 'auto' decision


WORKER = r"""
import numba
from numba import njit
from myometrium import _codegen
from myometrium.runtime import executors
before = numba.core.config.CPU_FEATURES
executors._init_worker()  # what every process-pool worker runs first
@njit
def f(x):
    return x + 1
assert f(1) == 2  # a compilation after the worker set NUMBA_NUM_THREADS=1
assert numba.get_num_threads() == 1
print(_codegen.state, numba.core.config.CPU_FEATURES == before)
"""


def test_pool_worker_compiles_and_keeps_the_width():
    """Regression: a compilation in a pool worker re-read NUMBA_* variables, and failed with 'Cannot
    set NUMBA_NUM_THREADS ... once the threads have been launched' (and would have reset the width)."""
    env = _clean_env("MYOMETRIUM_VECTOR_WIDTH", "NUMBA_NUM_THREADS")
    res = subprocess.run([sys.executable, "-c", WORKER], env=env, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    state, kept = res.stdout.split()
    assert kept == "True"
    ll.initialize_native_target()
    assert state == ("512" if ll.get_host_cpu_features().get("avx512f", False) else "default")
