"""Coupling that changes in time, D(t), and structured process noise (Ornstein-Uhlenbeck in time,
Gaussian on the torus in space, sigma(t)): the kernels against the NumPy reference and the oracle,
the generated noise against its analytic covariances (tolerances from the sample size), the
refusals, and the same bits whatever the batch split."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import integrate

from myometrium import reference
from myometrium.cli import main
from myometrium.engine import simulate
from myometrium.errors import ParameterError, UnsupportedModelError
from myometrium.kernels.noise import structure_field
from myometrium.kernels.rng import STREAM_PROCESS, fill_field
from myometrium.model.noise import (
    ou_coefficients,
    spatial_covariance,
    spatial_kernel,
    torus_kernel_taps,
)
from myometrium.model.stability import max_stable_dt
from myometrium.params import (
    AbstractSchedule,
    BurnInRamp,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from myometrium.tissue import member_rng, noise_key, realise_tissue

#: z-score of every statistical tolerance below: a correct generator fails one comparison with
#: probability ~6e-7, so the ~150 comparisons of this file fail together with probability < 1e-4
Z = 5.0

D_RAMP = Tabulated((0.0, 12.0, 30.0), (0.4, 1.6, 0.9))
SIGMA_RAMP = Tabulated((0.0, 20.0), (0.01, 0.08))


def _cfg(L=8, steps=300, members=1, tau_n=0.7, ell_n=1.2, sigma=0.05, **kw):
    return SimulationConfig(
        tissue=TissueParams(L=L, D=1.0, nc=0.5, init_amplitude=0.3),
        control=ControlParams(alpha=0.6),
        noise=NoiseParams(sigma=sigma, tau_n=tau_n, ell_n=ell_n),
        integration=IntegrationParams(dt=0.1, steps=steps),
        seed=5, members=members, **kw)


def _final(ds, b=0):
    return np.stack([ds[v].values[b] for v in ("V", "g", "Vp", "mu")])


def _noise_series(L, N, dt, tau_n, ell_n, key=11):
    """(N, L*L): the unit-variance noise xi_k the kernels' passes produce (the OU state where
    tau_n > 0, else the structured field itself)."""
    ou = np.array(ou_coefficients(dt, tau_n)) if tau_n > 0 else np.zeros(0)
    xoff, xw = torus_kernel_taps(L, ell_n) if ell_n > 0 else (np.zeros(0, np.int64), np.zeros(0))
    xi, state, tmp = np.empty(L * L), np.zeros(L * L), np.empty(L * L)
    out = np.empty((N, L * L))
    for k in range(N):
        fill_field(xi, key, STREAM_PROCESS, k, 0, 1)
        structure_field(xi, state, tmp, L, k, ou, xoff, xw)
        out[k] = state if tau_n > 0 else xi
    return out


# ----------------------------------------------------------------------------- the noise itself
def test_ou_autocorrelation_is_exp_of_lag_over_tau():
    """Per site, xi_k is a stationary AR(1) with autocovariance exp(-|lag| dt / tau_n). The sample
    autocovariance over M independent sites and N steps has, for a Gaussian process with known
    zero mean, the exact variance (1 / (M n^2)) sum_{t,s < n} [g(t-s)^2 + g(t-s+k) g(t-s-k)],
    n = N - k (Isserlis): the tolerance is Z of its square root at every lag."""
    L, N, dt, tau = 32, 2048, 0.1, 0.5
    x = _noise_series(L, N, dt, tau, 0.0)
    M = L * L
    lags = np.arange(16)
    g = lambda u: np.exp(-np.abs(u) * dt / tau)
    est, sd = [], []
    for k in lags:
        n = N - k
        est.append(float(np.mean(x[: N - k] * x[k:])))
        u = np.arange(-(n - 1), n)
        sd.append(math.sqrt(float(np.sum((n - np.abs(u)) * (g(u) ** 2 + g(u + k) * g(u - k)))) / (M * n * n)))
        assert abs(est[k] - g(k)) < Z * sd[k], (k, est[k], g(k), sd[k])
    # the resolution tells tau_n from 10% off at every lag from 3 on
    assert all(abs(est[k] - math.exp(-k * dt / (1.1 * tau))) > Z * sd[k] for k in lags[3:])


def test_ou_spectrum_matches_ar1():
    """The periodogram I_j = |sum_t x_t e^{-2 pi i j t / N}|^2 / N averaged over the sites has the
    exact expectation E[I_j] = sum_{|u| < N} (1 - |u| / N) rho^|u| cos(2 pi j u / N) (rho =
    exp(-dt / tau_n)), and its ordinates are asymptotically E[I_j] chi^2_2 / 2, independent across
    frequencies: averaged over M sites and a band of m ordinates the relative standard error is
    1 / sqrt(M m). The spectrum is far from white (S(0) / S(1/2) = ((1 + rho)/(1 - rho))^2 ~ 100)."""
    L, N, dt, tau = 32, 2048, 0.1, 0.5
    x = _noise_series(L, N, dt, tau, 0.0, key=12)
    M = L * L
    rho = math.exp(-dt / tau)
    I = np.mean(np.abs(np.fft.rfft(x, axis=0)) ** 2, axis=1) / N
    j = np.arange(I.size)
    u = np.arange(1, N)
    expect = 1.0 + 2.0 * ((1 - u / N) * rho**u) @ np.cos(2 * np.pi * np.outer(u, j) / N)
    m = 16
    for b0 in range(1, I.size - m, m):  # bands of m ordinates, j = 0 and N/2 left out
        got, want = I[b0:b0 + m].mean(), expect[b0:b0 + m].mean()
        assert abs(got / want - 1.0) < Z / math.sqrt(M * m), (b0, got, want)
    s = lambda f: (1 - rho**2) / (1 - 2 * rho * np.cos(2 * np.pi * f) + rho**2)
    assert s(0.0) / s(0.5) > 90
    np.testing.assert_allclose(expect[1:], s(j[1:] / N), rtol=0.02)  # the finite-N expectation is S


def test_spatial_covariance_is_the_stated_gaussian_on_the_torus():
    """The structured field has unit variance and covariance C(dy) C(dx) with C the circular
    autocorrelation of the kernel, equal to exp(-d^2 / (2 ell_n^2)) (torus distance d) up to
    2 exp(-pi^2 ell_n^2 / 2) + exp(-L^2 / (8 ell_n^2)) ~ 1e-9 here. The sample covariance of F fields
    of n sites has the exact variance (1 / (F n)) sum_r [C(r)^2 + C(r + d) C(r - d)] (Isserlis,
    translation invariance on the torus): tolerance Z of its square root at every offset."""
    L, F, ell = 32, 300, 2.5
    C1 = spatial_covariance(L, ell)
    d = np.minimum(np.arange(L), L - np.arange(L))
    np.testing.assert_allclose(C1, np.exp(-(d**2) / (2 * ell**2)), rtol=0, atol=1e-8)
    C = np.outer(C1, C1)
    X = _noise_series(L, F, 0.1, 0.0, ell, key=13).reshape(F, L, L)
    n = L * L
    for dy in range(9):
        for dx in range(9):
            est = float(np.mean(X * np.roll(X, (-dy, -dx), axis=(1, 2))))
            var = float(np.sum(C**2 + np.roll(C, (-dy, -dx), (0, 1)) * np.roll(C, (dy, dx), (0, 1)))) / (F * n)
            assert abs(est - C[dy, dx]) < Z * math.sqrt(var), (dy, dx, est, C[dy, dx])
    # the kernel: k(d) ~ exp(-d^2 / ell^2), sum k^2 = 1
    k = spatial_kernel(L, ell)
    assert abs(float(np.sum(k * k)) - 1.0) < 1e-14
    np.testing.assert_allclose(k[1:6] / k[0], np.exp(-(np.arange(1, 6) / ell) ** 2), rtol=1e-14)


def test_ou_normalisation_is_the_exact_step_integral_and_the_white_limit():
    """``ou_scale="intensity"``: c^2 h equals the variance of the step integral of zeta, whose
    covariance is exp(-|t - s| / tau) / (2 tau) (scipy's dblquad); tau -> 0 gives rho -> 0, c -> 1,
    the white noise; ``"variance"`` gives c = sqrt(h) (the step adds sigma h xi)."""
    h = 0.1
    for tau in (0.01, 0.3, 5.0):
        rho, s, c = ou_coefficients(h, tau)
        # twice the integral over u < t, where the integrand is smooth
        half, _ = integrate.dblquad(lambda u, t, tau=tau: math.exp(-(t - u) / tau) / (2 * tau), 0, h, 0,
                                    lambda t: t, epsabs=1e-14, epsrel=1e-12)
        exact = 2 * half
        assert abs(c * c * h - exact) < 1e-9 * h
        assert abs(rho - math.exp(-h / tau)) < 1e-15 and abs(s * s + rho * rho - 1) < 1e-14
    rho, s, c = ou_coefficients(h, 1e-12)
    assert rho == 0.0 and s == 1.0 and abs(c - 1.0) < 1e-10
    assert ou_coefficients(h, 2.0, "variance")[2] == pytest.approx(math.sqrt(h))


# ----------------------------------------------------------------------------- the kernels
def _reference(cfg, tissue, sched, D, sigma):
    nz = cfg.noise
    return reference.integrate(tissue, sched, cfg.integration.steps, cfg.integration.dt, cfg.cell,
                               cfg.control, D, sigma=sigma, noise_key=int(noise_key(cfg.seed, 0)),
                               tau_n=nz.tau_n, ell_n=nz.ell_n, ou_scale=nz.ou_scale)


@pytest.mark.parametrize("tau_n, ell_n, ou_scale", [(0.7, 1.2, "intensity"), (0.0, 2.0, "intensity"),
                                                    (1.5, 0.0, "variance")])
def test_sweep_matches_reference_and_oracle_with_drive(tau_n, ell_n, ou_scale):
    """300 steps of an 8 x 8 lattice with D(t), sigma(t), a ramped gain and structured noise agree
    with the NumPy reference (the same white fields; FFT convolution there) to 1e-10, and the
    production sweep, its bands and the four-pass oracle give the same bits."""
    cfg = _cfg(tau_n=tau_n, ell_n=ell_n)
    cfg = cfg.replace(noise=cfg.noise.replace(ou_scale=ou_scale))
    sched = BurnInRamp(alpha_start=0.9, alpha_stop=0.3, t_burn=5.0, t_ramp=20.0)
    tissue = realise_tissue(cfg.tissue, member_rng(cfg.seed, 0))
    kw = {"tissues": tissue, "schedules": sched, "D_schedules": D_RAMP, "sigma_schedules": SIGMA_RAMP}
    ds = simulate(cfg, backend="sweep", **kw)
    ref = _reference(cfg, tissue, sched, D_RAMP, SIGMA_RAMP)
    got = _final(ds)
    assert np.abs(ref).max() > 0.05
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)
    # the schedules matter: a constant D, or white noise, moves the state far beyond 1e-10
    other = _reference(cfg, tissue, sched, 1.0, SIGMA_RAMP)
    assert np.abs(other - ref).max() > 1e-4
    for be in ("members", "sweep-rows"):
        np.testing.assert_array_equal(_final(simulate(cfg, backend=be, **kw)), got)


def test_fixed_L_copies_give_the_oracles_bits_with_drive():
    """L = 32 runs the fixed-L copies (the flat whole-member body, the bands): the same bits as the
    four-pass oracle with D(t), sigma(t) and structured noise."""
    cfg = _cfg(L=32, steps=40, members=2, tau_n=0.5, ell_n=3.0)
    kw = {"D_schedules": D_RAMP, "sigma_schedules": SIGMA_RAMP}
    want = simulate(cfg, backend="members", **kw)
    for be in ("sweep", "sweep-rows"):
        got = simulate(cfg, backend=be, **kw)
        for v in ("V", "g", "Vp", "mu", "power"):
            np.testing.assert_array_equal(got[v].values, want[v].values)


@pytest.mark.parametrize("backend", ["sweep", "sweep-rows", "members"])
def test_constant_tables_give_the_constant_paths_bits(backend):
    """D and sigma given as tables that hold the constant values (Tabulated, so the kernels read
    them per stage and per step) give the bits of the packed constants, deterministic and noisy."""
    flat = Tabulated((0.0, 1.0), (1.0, 1.0))
    for sigma in (0.0, 0.05):
        cfg = _cfg(steps=120, members=2, tau_n=0.0, ell_n=0.0, sigma=sigma)
        want = simulate(cfg, backend=backend)
        got = simulate(cfg, backend=backend, D_schedules=flat,
                       sigma_schedules=Tabulated((0.0, 1.0), (sigma, sigma)))
        assert "D_schedules" in got.attrs and "D_schedules" not in want.attrs
        for v in ("V", "g", "Vp", "mu", "power", "mu2_mean"):
            np.testing.assert_array_equal(got[v].values, want[v].values)


def test_same_bits_whatever_the_batch_split_and_chunks():
    """Per-member D(t), sigma(t) and the OU state carried in the packed buffer: members run in one
    batch, split in two, or in 7-step chunks give the same bits."""
    cfg = _cfg(steps=200, members=4, tau_n=0.9, ell_n=1.5)
    Ds = [D_RAMP, Tabulated((0.0, 10.0), (1.2, 0.3)), D_RAMP, Tabulated((0.0,), (0.7,))]
    full = simulate(cfg, D_schedules=Ds, sigma_schedules=SIGMA_RAMP)
    parts = [simulate(cfg, member_ids=ids, D_schedules=Ds[ids[0]:ids[-1] + 1], sigma_schedules=SIGMA_RAMP)
             for ids in ([0, 1], [2, 3])]
    chunked = simulate(cfg, D_schedules=Ds, sigma_schedules=SIGMA_RAMP, chunk=7)
    for v in ("V", "g", "Vp", "mu", "power"):
        np.testing.assert_array_equal(np.concatenate([p[v].values for p in parts]), full[v].values)
        np.testing.assert_array_equal(chunked[v].values, full[v].values)
    assert not np.array_equal(full.V.values[0], full.V.values[2])  # own tissue and noise per member


def test_tau_n_to_zero_is_the_white_noise():
    """tau_n = 1e-9 (rho = 0, c = 1 - 5e-9) reproduces the white-noise run to 1e-9."""
    white = simulate(_cfg(steps=200, tau_n=0.0, ell_n=0.0))
    ou = simulate(_cfg(steps=200, tau_n=1e-9, ell_n=0.0))
    np.testing.assert_allclose(_final(ou), _final(white), rtol=0, atol=1e-9)


def test_single_cell_with_structured_noise_runs_on_the_oracle():
    """L = 1: ``"auto"`` passes the cell kernel by (it has no OU noise) and the oracle's run equals
    the reference; the cell kernel named refuses."""
    cfg = _cfg(L=1, steps=200, tau_n=2.0, ell_n=0.0)
    tissue = realise_tissue(cfg.tissue, member_rng(cfg.seed, 0))
    sched = BurnInRamp(alpha_start=0.9, alpha_stop=0.3, t_burn=5.0, t_ramp=20.0)
    ds = simulate(cfg, tissues=tissue, schedules=sched)
    ref = _reference(cfg, tissue, sched, 1.0, cfg.noise.sigma)
    np.testing.assert_allclose(_final(ds), ref, rtol=0, atol=1e-10)
    with pytest.raises(UnsupportedModelError, match="tau_n"):
        simulate(cfg, backend="cells")


# ----------------------------------------------------------------------------- refusals
class _Dip(AbstractSchedule):
    """A user schedule that dips below zero between t = 5 and 6."""

    kind = "dip"

    def alpha(self, t):
        t = np.asarray(t, dtype=float)
        return np.where((t > 5.0) & (t < 6.0), -0.25, 1.0)

    def to_dict(self):
        return {"kind": self.kind}


def test_refusals_name_the_parameter_the_range_and_the_value():
    with pytest.raises(ParameterError, match=r"tau_n must be in \[0, .*got -0.5"):
        NoiseParams(tau_n=-0.5)
    with pytest.raises(ParameterError, match=r"ell_n must be in \[0, .*got -1"):
        NoiseParams(ell_n=-1.0)
    with pytest.raises(ParameterError, match="ou_scale"):
        NoiseParams(ou_scale="amplitude")
    cfg = _cfg(steps=100)
    with pytest.raises(ParameterError, match=r"D\(t\) must be >= 0 .*-0.25 at t = 5.05"):
        simulate(cfg, D_schedules=_Dip())
    with pytest.raises(ParameterError, match=r"sigma\(t\) must be in \[0, 100\] .*-0.25 at t = 5.05"):
        simulate(cfg, sigma_schedules=_Dip())
    # D(t) above the RK4 bound: refused before the run, with the largest stable D printed
    with pytest.raises(ParameterError, match=r"D\(t\) must be in \[0, ") as e:
        simulate(cfg, D_schedules=Tabulated((0.0, 8.0), (1.0, 20.0)))
    assert "20 at t = 8" in str(e.value) and "RK4 stability bound" in str(e.value)
    d_max = float(e.value.rule.split(",")[1].split("]")[0])
    tissue = realise_tissue(cfg.tissue, member_rng(cfg.seed, 0))
    n_p = np.unique(tissue.n_p)
    bound = lambda D: max_stable_dt(cfg.cell, D, n_p, 0.6, 1.0)
    assert bound(d_max * (1 - 1e-3)) >= 0.1 > bound(d_max * (1 + 1e-2))
    # the same D as a table within the bound runs
    simulate(cfg, D_schedules=Tabulated((0.0, 8.0), (1.0, 0.98 * d_max)))


def test_backends_without_the_features_refuse():
    cfg = _cfg(steps=20)
    with pytest.raises(UnsupportedModelError, match=r"'cuda' does not integrate D\(t\), ell_n, tau_n"):
        simulate(cfg, backend="cuda", D_schedules=D_RAMP)
    with pytest.raises(UnsupportedModelError, match=r"sigma\(t\)"):
        simulate(cfg.replace(noise=NoiseParams(sigma=0.05)), backend="cuda", sigma_schedules=SIGMA_RAMP)


def test_cli_options_and_config_round_trip(tmp_path, capsys):
    out = tmp_path / "run.nc"
    rc = main(["simulate", "--L", "8", "--steps", "150", "--sigma", "0.05", "--tau-n", "0.8", "--ell-n",
               "1.5", "--D-schedule", "0:0.5,10:1.5", "--sigma-schedule", "0:0.02,10:0.06", "--out",
               str(out), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    import xarray as xr

    ds = xr.open_dataset(out, engine="h5netcdf")
    cfg = SimulationConfig.from_dict(json.loads(ds.attrs["config"]))
    assert cfg.noise.tau_n == 0.8 and cfg.noise.ell_n == 1.5
    assert cfg.D_schedule == Tabulated((0.0, 10.0), (0.5, 1.5))
    direct = simulate(cfg)
    np.testing.assert_array_equal(ds.V.values, direct.V.values)
    assert res["f_o"] == float(direct.f_o.values[0])
    # white-noise defaults leave the config record (and hence the store's keys) as they were
    assert "tau_n" not in SimulationConfig().to_dict()["noise"] and "D_schedule" not in SimulationConfig().to_dict()
    for args, name in ((["--tau-n", "-1"], "tau_n"), (["--D-schedule", "0:1,5"], "--D-schedule"),
                       (["--sigma-schedule", "0:0.1,5:-0.1"], "--sigma-schedule")):
        rc = main(["simulate", "--L", "8", "--steps", "10", *args])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and name in err[0]
