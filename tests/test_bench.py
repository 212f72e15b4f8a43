"""The benchmark instruments compute what they claim (their speed is measured by `myometrium bench`,
never asserted here)."""

from __future__ import annotations

import numba
import numpy as np

from myometrium import bench
from myometrium.engine import simulate
from myometrium.kernels import bound
from myometrium.model.equations import pack_params
from myometrium.params import (
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.tissue import Tissue


def test_arithmetic_bound_probe_is_the_cell_kernels_arithmetic():
    """kernels.bound (the bench's arithmetic bound) advances each site exactly as the engine
    advances an isolated cell (L = 1, constant gain, no noise, no delay): the same bits, so the
    probe does the whole RK4 step's work and the compiler has removed none of it."""
    n, steps, alpha = 8, 60, 0.3
    rng = np.random.default_rng(3)
    n_p = rng.poisson(0.7, n)
    ctrl = (np.arange(n) % 2).astype(float)
    init = np.zeros((n, 4))
    init[:, 0] = rng.uniform(-0.3, 0.3, n)
    init[:, 1] = rng.uniform(-0.1, 0.1, n)
    init[:, 2] = rng.uniform(0.0, 0.5, n)
    tissues = [Tissue(n_p[k].reshape(1, 1), ctrl[k].reshape(1, 1), init[k].reshape(4, 1, 1))
               for k in range(n)]
    cfg = SimulationConfig(
        tissue=TissueParams(L=1, D=1.0, nc=0.5),
        control=ControlParams(alpha=alpha),
        noise=NoiseParams(sigma=0.0),
        integration=IntegrationParams(dt=0.1, steps=steps, equilibration=steps // 2),
        members=n,
    )
    ds = simulate(cfg, tissues=tissues)
    prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, cfg.integration.dt,
                      cfg.integration.vmax)
    S = np.zeros((1, 6, n))
    S[0, :4] = init.T
    S[0, 4] = n_p * cfg.cell.Cr
    S[0, 5] = ctrl * cfg.control.gamma
    bound.advance_cells(S, alpha, prm, steps)
    assert np.abs(S[0, 0] - init[:, 0]).max() > 1e-3  # the state moved
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(S[0, i], ds[v].values.reshape(n), err_msg=v)


def test_arithmetic_bound_restores_the_thread_count():
    """The probe runs on the threads asked for and leaves Numba's thread count as it found it."""
    before = numba.get_num_threads()
    r = bench.arithmetic_bound(1, site_steps=1e5, repeats=1)
    assert numba.get_num_threads() == before
    assert np.isfinite(r) and r > 0


def test_numpy_calibration_times_numpy_sampler():
    """The machine calibration is a time per sample of NumPy's sampler: finite, and above what any
    sampler can reach (0.1 ns is a fraction of one clock cycle)."""
    ns = bench.numpy_normal_ns(n=4096, repeats=2)
    assert np.isfinite(ns) and 0.1 < ns < 1e4
