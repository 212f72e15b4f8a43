"""Runs tests/test_cuda.py under Numba's CUDA simulator, in its own process (the simulator is chosen
when ``numba.cuda`` is first imported): the GPU backend's code is exercised without a GPU."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("numba_cuda") is None,
                    reason="numba-cuda is not installed (pip install 'myometrium[cuda]' or the test extra)")
def test_cuda_backend_under_the_simulator():
    here = Path(__file__).parent
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1")
    env.pop("MYOMETRIUM_CUDA_FULL", None)
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs",
                          str(here / "test_cuda.py")], env=env, capture_output=True, text=True, timeout=3000,
                         check=False)
    tail = (out.stdout + out.stderr)[-4000:]
    assert out.returncode == 0, tail
    assert " passed" in out.stdout and "failed" not in out.stdout, tail
    assert "cuda backend cannot run here" not in out.stdout, tail  # ran, not skipped


def test_cuda_refused_with_reason_where_it_cannot_run_and_auto_stays_on_cpu(capsys):
    from myometrium.backends import cuda_unavailable, gpu_present, select
    from myometrium.cli import main
    from myometrium.engine import simulate
    from myometrium.errors import ParameterError
    from myometrium.params import IntegrationParams, SimulationConfig, TissueParams

    if not gpu_present():
        assert select("auto", 64, 4096, 2).name != "cuda"  # a large batch, but no GPU
    assert select("cpu", 64, 4096, 2).name != "cuda"
    why = cuda_unavailable()
    if why is None:
        pytest.skip("the cuda backend can run here")
    cfg = SimulationConfig(tissue=TissueParams(L=4), integration=IntegrationParams(steps=4))
    with pytest.raises(ParameterError, match="cuda") as exc:
        simulate(cfg, backend="cuda")
    assert why in str(exc.value)
    capsys.readouterr()
    for argv in (["simulate", "--L", "4", "--steps", "4", "--device", "cuda", "--json"],
                 ["bench", "--device", "cuda", "--quick"]):
        assert main(argv) == 2
        cap = capsys.readouterr()
        errors = [line for line in cap.err.splitlines() if line.startswith("error:")]
        assert cap.out == "" and len(errors) == 1 and why in errors[0]
