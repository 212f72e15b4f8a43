"""A second implementation of the single-sweep RK4 step, in C (benchmarks/c_sweep/sweep.c, compiled
by gcc without contraction), gives the engine's bits: both of its variants (site-local stage values
carried in rings, or recomputed in every stage) against the engine's sweep and four-pass kernels."""

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from myometrium.params import IntegrationParams, SimulationConfig, TissueParams
from myometrium.engine import simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import c_sweep_probe as CP  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return CP.build(CP.DEFAULT_CFLAGS, tmp_path_factory.mktemp("csweep"))


@pytest.mark.parametrize("variant", CP.VARIANTS)
def test_c_sweep_gives_the_engine_bits(lib, variant):
    cfg = SimulationConfig(tissue=TissueParams(L=CP.L, D=1.0, nc=0.7, init_amplitude=0.3),
                           integration=IntegrationParams(dt=0.1, steps=25), members=2, seed=5)
    state, _ = CP.CKernel(lib, cfg, variant, threads=2).run(25)
    init = np.stack([t.init[0] for t in CP.CKernel(lib, cfg).tis])
    assert np.abs(state[0] - init).max() > 1e-3  # the state moved
    for backend in ("sweep", "members"):
        same, maxdiff = CP.compare(simulate(cfg, backend=backend), state)
        assert same, (backend, maxdiff)


def test_c_sweep_refuses_what_it_does_not_implement(lib):
    cfg = SimulationConfig(tissue=TissueParams(L=32), integration=IntegrationParams(steps=5))
    with pytest.raises(ValueError, match="L = 64"):
        CP.CKernel(lib, cfg)
