"""The ``"cuda"`` backend against the CPU backend, and the device's noise against kernels.rng.

These run where the backend can: on a CUDA GPU, or under Numba's CUDA simulator
(``NUMBA_ENABLE_CUDASIM=1``, chosen when ``numba.cuda`` is first imported, so the suite runs this
module in a separate process: tests/test_cuda_sim.py). Elsewhere they skip with the reason. The
simulator is slow (one Python thread per GPU thread), so lattices are small (L = 5, 6) and runs
short; on a GPU the same tests run as they are, plus the 1,000-step check on the paper's lattice
(L = 64) when ``MYOMETRIUM_CUDA_FULL=1`` (benchmarks/gpu_check.sh sets it).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from myometrium.backends import cuda_unavailable
from myometrium.engine import simulate
from myometrium.errors import SimulationDiverged
from myometrium.kernels import rng
from myometrium.observers import MemoryRecorder, RollingPower
from myometrium.params import (
    BurnInRamp,
    Constant,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.tissue import Tissue, realise_tissue

WHY = cuda_unavailable()
pytestmark = pytest.mark.skipif(
    WHY is not None,
    reason=f"cuda backend cannot run here ({WHY}); tests/test_cuda_sim.py runs this module under "
    "NUMBA_ENABLE_CUDASIM=1")

FIELDS = ("V", "g", "Vp", "mu", "power", "V_mean", "mu2_mean", "mu_bar")


def _cfg(L=6, steps=60, dt=0.1, sigma=0.0, tau=0.0, members=2, alpha=0.6, equilibration=20, seed=5):
    return SimulationConfig(
        tissue=TissueParams(L=L, D=1.0, nc=0.5, init_amplitude=0.3),
        control=ControlParams(alpha=alpha, tau=tau),
        noise=NoiseParams(sigma=sigma),
        integration=IntegrationParams(dt=dt, steps=steps, equilibration=equilibration),
        seed=seed, members=members,
    )


def _agree(a, b, tol=1e-10, fields=FIELDS):
    for f in fields:
        x, y = a[f].values, b[f].values
        np.testing.assert_allclose(x, y, rtol=0, atol=tol, err_msg=f)
    np.testing.assert_array_equal(a.steps_done.values, b.steps_done.values)
    np.testing.assert_array_equal(a.window_steps.values, b.window_steps.values)


def test_device_words_bit_equal_and_samples_match_cpu():
    """The device's 32-bit words are the CPU generator's (bit-equal); so are its float samples."""
    from myometrium.kernels.cuda import noise_field

    for L, key, step in ((5, 12345, 7), (6, 2**63 + 11, 2**33 + 5)):  # odd and even fields
        words, xi = noise_field(np.uint64(key), rng.STREAM_PROCESS, step, L)
        n = L * L
        cpu_words = np.array([rng.words(np.uint64(key), np.uint64(rng.STREAM_PROCESS), np.uint64(step), q)
                              for q in range((n + 1) // 2)], dtype=np.int64)
        np.testing.assert_array_equal(words, cpu_words)
        cpu = rng.normals(key, rng.STREAM_PROCESS, step, L).ravel()
        diff = float(np.max(np.abs(xi - cpu)))
        print(f"L={L}: max |xi_device - xi_cpu| = {diff:.3e}")
        assert diff == 0.0


#: (kernel, tile) of kernels.cuda.DeviceRun: the fused kernel with one tile per member (tile 16 >
#: L) and with 2 x 2 tiles, two of them partial (tile 4 at L = 6), and the one-launch-a-stage kernel
KERNELS = [("tiled", 16), ("tiled", 4), ("stages", 16)]


@pytest.fixture(params=KERNELS, ids=lambda kt: f"{kt[0]}-{kt[1]}")
def kernel(request, monkeypatch):
    import myometrium.kernels.cuda as KC

    monkeypatch.setattr(KC, "KERNEL", request.param[0])
    monkeypatch.setattr(KC, "TILE", request.param[1])
    return request.param


def test_deterministic_run_agrees_with_cpu_over_chunks(kernel):
    """Several chunks (odd lengths: the fused kernel's state buffers swap), the window opening
    mid-run, two members with their own tissues."""
    cfg = _cfg(L=6, steps=41, equilibration=20)
    cpu = simulate(cfg, backend="members", chunk=16)
    gpu = simulate(cfg, backend="cuda", chunk=16)
    _agree(gpu, cpu)
    assert np.ptp(gpu.V.values) > 1e-3  # the lattice moved


def test_noisy_delayed_per_member_schedules_agree_with_cpu(kernel):
    """Noise, a delay of 3.5 steps (interpolated reads of the ring buffer, the initial history) and
    a different ramp per member."""
    cfg = _cfg(L=6, steps=32, sigma=0.05, tau=0.35, equilibration=10)
    sched = [BurnInRamp(alpha_start=1.0, alpha_stop=0.2, t_burn=0.5, t_ramp=2.0), Constant(0.3)]
    cpu = simulate(cfg, schedules=sched, backend="members", chunk=15)
    gpu = simulate(cfg, schedules=sched, backend="cuda", chunk=15)
    _agree(gpu, cpu)
    det = simulate(cfg.replace(noise=NoiseParams(sigma=0.0)), schedules=sched, backend="members", chunk=15)
    assert np.max(np.abs(gpu.V.values - det.V.values)) > 1e-3  # the noise acted


def test_recorded_frames_and_observers_agree_with_cpu():
    cfg = _cfg(L=5, steps=36, sigma=0.02, members=1, equilibration=8)
    obs = lambda: [MemoryRecorder(fields=("V", "mu"), stride=2), RollingPower(window=8, step=4)]
    cpu = simulate(cfg, observers=obs(), backend="members", chunk=12)
    gpu = simulate(cfg, observers=obs(), backend="cuda", chunk=12)
    _agree(gpu, cpu, fields=FIELDS + ("rec_V", "rec_mu", "rolling_power"))


def test_divergence_reported_as_on_cpu():
    tissue = realise_tissue(TissueParams(L=5), 1)
    init = np.array(tissue.init)
    init[0, 2, 3] = 80.0
    init[0, 4, 1] = 80.0
    bad = Tissue(tissue.n_p, tissue.ctrl, init)
    cfg = SimulationConfig(tissue=TissueParams(L=5, D=0.0), integration=IntegrationParams(dt=0.1, steps=30),
                           members=2)
    errs = []
    for backend in ("members", "cuda"):
        with pytest.raises(SimulationDiverged) as exc:
            simulate(cfg, tissues=[tissue, bad], backend=backend, chunk=10)
        errs.append((exc.value.member, exc.value.step, exc.value.site))
    assert errs[0] == errs[1]
    assert errs[1][0] == 1 and errs[1][2] == (2, 3)


@pytest.mark.skipif(os.environ.get("MYOMETRIUM_CUDA_FULL", "0") != "1",
                    reason="the paper's lattice over 1,000 steps: on a GPU (MYOMETRIUM_CUDA_FULL=1)")
@pytest.mark.parametrize("sigma", [0.0, 0.05])
def test_paper_lattice_1000_steps_agree_with_cpu(sigma, kernel):
    cfg = _cfg(L=64, steps=1000, sigma=sigma, members=4, equilibration=500)
    cpu = simulate(cfg, backend="sweep")
    gpu = simulate(cfg, backend="cuda")
    _agree(gpu, cpu)
    print(f"{kernel} sigma={sigma}: max |V_gpu - V_cpu| = {np.max(np.abs(gpu.V.values - cpu.V.values)):.3e}")
