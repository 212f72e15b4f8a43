"""The engine against independent references: NumPy oracle, convergence orders, SDE theory, DDE."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_lyapunov

from myometrium import reference
from myometrium.engine import simulate
from myometrium.errors import ParameterError, SimulationDiverged, UnstableTimeStepError
from myometrium.observers import MemoryRecorder, RollingPower
from myometrium.params import (
    BurnInRamp,
    CellParams,
    Constant,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.tissue import Tissue, member_rng, noise_key, realise_tissue


def _cfg(L=8, D=1.0, nc=0.5, alpha=0.6, steps=1000, dt=0.1, sigma=0.0, members=1, seed=3, **kw):
    return SimulationConfig(
        tissue=TissueParams(L=L, D=D, nc=nc, init_amplitude=0.3),
        control=ControlParams(alpha=alpha, tau=kw.pop("tau", 0.0)),
        noise=NoiseParams(sigma=sigma, sigma_obs=kw.pop("sigma_obs", 0.0)),
        integration=IntegrationParams(dt=dt, steps=steps, equilibration=kw.pop("equilibration", None)),
        seed=seed,
        members=members,
        **kw,
    )


def _final(ds, b=0):
    return np.stack([ds[v].values[b] for v in ("V", "g", "Vp", "mu")])


@pytest.mark.parametrize("sigma", [0.0, 0.05])
def test_engine_matches_numpy_reference(sigma):
    """1,000 steps of an oscillating, partly controlled 8x8 lattice (with a ramped gain) agree with
    the NumPy oracle to 1e-10: both evaluate the same floating-point expressions, so only
    re-association by the compiler could separate them (observed: ~1e-14)."""
    cfg = _cfg(sigma=sigma)
    sched = BurnInRamp(alpha_start=0.9, alpha_stop=0.3, t_burn=20.0, t_ramp=60.0)
    tissue = realise_tissue(cfg.tissue, member_rng(cfg.seed, 0))
    ds = simulate(cfg, tissues=tissue, schedules=sched)
    ref = reference.integrate(
        tissue, sched, cfg.integration.steps, cfg.integration.dt, cfg.cell, cfg.control, cfg.tissue.D,
        sigma=sigma, noise_key=int(noise_key(cfg.seed, 0)),
    )
    got = _final(ds)
    assert np.abs(ref).max() > 0.05  # non-trivial state
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


def test_rk4_fourth_order():
    """Error at T=20 against a dt=1/320 solution has log-log slope 4 +- 0.3 (ramped alpha, so the
    half-step evaluation of alpha(t) is exercised too)."""
    tissue = realise_tissue(TissueParams(L=4, D=0.7, nc=0.5, init_amplitude=0.5), 11)
    sched = BurnInRamp(alpha_start=0.8, alpha_stop=0.2, t_burn=2.0, t_ramp=15.0)
    T = 20.0

    def run(dt):
        cfg = _cfg(L=4, D=0.7, steps=int(round(T / dt)), dt=dt)
        return _final(simulate(cfg, tissues=tissue, schedules=sched))

    ref = run(1 / 320)
    dts = np.array([0.1, 0.05, 0.025, 0.0125])
    err = np.array([np.abs(run(h) - ref).max() for h in dts])
    slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert 3.7 <= slope <= 4.3, (slope, err)


def _linear_cell_params():
    # A -> 0 makes Eq. (1) linear (the cubic contributes < 1e-9 at |V| < 1); n_p = 0 decouples V_p.
    return CellParams(A=1e-9, omega=0.0, eps=0.5)


def _linear_drift_matrix(cell, alpha, gamma=1.0):
    """Drift matrix of (V, g, mu) for the linear controlled cell above (n_p = 0, D = 0)."""
    return np.array([[0.0, -1.0, -1.0], [cell.eps, -cell.eps, 0.0], [gamma * alpha, 0.0, -gamma]])


def test_noise_stationary_covariance_matches_lyapunov():
    """Linear SDE dX = M X dt + sigma e_V dW: the stationary covariance P solves
    M P + P M^T + sigma^2 e_V e_V^T = 0. 1,024 independent cells (D = 0) sampled at 40 times,
    decorrelated by 25 time units, give Var V within 6% (statistical s.e. ~2.2% for 1024*40 samples
    with residual correlation; the O(dt) bias of the scheme at dt=0.05 is ~0.5%)."""
    cell = _linear_cell_params()
    alpha, sigma = 1.5, 0.2
    L = 32
    tissue = Tissue(np.zeros((L, L), int), np.ones((L, L)), np.zeros((4, L, L)))
    cfg = SimulationConfig(
        cell=cell, tissue=TissueParams(L=L, D=0.0), control=ControlParams(alpha=alpha),
        noise=NoiseParams(sigma=sigma), integration=IntegrationParams(dt=0.05, steps=22_000), seed=5,
    )
    rec = MemoryRecorder(fields=("V", "mu"), stride=500)
    ds = simulate(cfg, tissues=tissue, observers=[rec])
    V = ds.rec_V.values[0, 4:].reshape(-1)  # skip the first 100 time units (transient)
    mu = ds.rec_mu.values[0, 4:].reshape(-1)
    P = solve_continuous_lyapunov(_linear_drift_matrix(cell, alpha), -np.diag([sigma**2, 0, 0]))
    assert abs(V.var() / P[0, 0] - 1) < 0.06
    assert abs(np.cov(V, mu)[0, 1] / P[0, 2] - 1) < 0.1
    assert abs(V.mean()) < 4 * np.sqrt(P[0, 0] / V.size * 5)


def test_noise_scheme_strong_order_one():
    """Strong error E|X_h(T) - X_ref(T)| on the linear SDE with a shared Brownian path: slope 1 +- 0.25
    (additive noise: RK4 drift + exact increment is strong order 1). 256 paths (L=16, D=0)."""
    cell = _linear_cell_params()
    L, T, sigma = 16, 4.0, 0.5
    control = ControlParams(alpha=1.5)
    tissue = Tissue(np.zeros((L, L), int), np.ones((L, L)), np.zeros((4, L, L)))
    sched = Constant(1.5)
    h_ref = 1 / 512
    n_ref = int(T / h_ref)
    rng = np.random.default_rng(0)
    xi_ref = rng.standard_normal((n_ref, L, L))

    def run(h):
        m = int(round(h / h_ref))
        xi = xi_ref.reshape(n_ref // m, m, L, L).sum(axis=1) / np.sqrt(m)
        return reference.integrate(tissue, sched, n_ref // m, h, cell, control, 0.0, sigma=sigma,
                                   increments=lambda k: xi[k])[0]

    ref = run(h_ref)
    hs = np.array([1 / 8, 1 / 16, 1 / 32, 1 / 64])
    err = np.array([np.abs(run(h) - ref).mean() for h in hs])
    slope = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 0.75 <= slope <= 1.25, (slope, err)


def test_sigma_zero_noise_equals_deterministic():
    cfg = _cfg(steps=300)
    a = simulate(cfg)
    b = simulate(cfg.replace(noise=NoiseParams(sigma=0.0, sigma_obs=0.0)), noise_keys=[12345])
    np.testing.assert_array_equal(_final(a), _final(b))


def test_delay_buffer_matches_method_of_steps():
    """Linear delayed cell x' = M0 x + M1 x(t - tau) + c solved by the method of steps (scipy, rtol
    1e-12, dense output carried from interval to interval) vs the engine at dt = 0.01: agreement to
    1e-7 (RK4 + cubic history interpolation are O(h^4) ~ 1e-8 here)."""
    cell = CellParams(A=1e-12, omega=0.0, eps=0.08)
    alpha, gamma, tau, T, n_p = 2.0, 1.0, 1.5, 9.0, 1.0
    x0 = np.array([0.3, 0.1, 0.2, 0.0])
    M0 = np.array([
        [-n_p * cell.Cr, -1.0, n_p * cell.Cr, -1.0],
        [cell.eps, -cell.eps, 0.0, 0.0],
        [cell.Cr, 0.0, -(cell.K + cell.Cr), 0.0],
        [0.0, 0.0, 0.0, -gamma],
    ])
    c = np.array([0.0, 0.0, cell.K * cell.VpR, 0.0])
    pieces = []

    def hist_V(t):
        if t <= 0:
            return x0[0]
        for t0, t1, sol in pieces:
            if t0 <= t <= t1:
                return sol(t)[0]
        raise AssertionError(t)

    t0, x = 0.0, x0.copy()
    while t0 < T - 1e-12:
        t1 = min(t0 + tau, T)

        def f(t, y):
            d = M0 @ y + c
            d[3] += gamma * alpha * hist_V(t - tau)
            return d

        sol = solve_ivp(f, (t0, t1), x, rtol=1e-12, atol=1e-14, dense_output=True, method="DOP853")
        pieces.append((t0, t1, sol.sol))
        t0, x = t1, sol.y[:, -1]
    exact = x
    dt = 0.01
    tissue = Tissue.homogeneous(L=1, n_p=1, controlled=True, init=tuple(x0))
    cfg = SimulationConfig(
        cell=cell, tissue=TissueParams(L=1, D=0.0), control=ControlParams(alpha=alpha, gamma=gamma, tau=tau),
        integration=IntegrationParams(dt=dt, steps=int(round(T / dt))),
    )
    got = _final(simulate(cfg, tissues=tissue))[:, 0, 0]
    np.testing.assert_allclose(got, exact, atol=1e-7)
    assert abs(exact[3]) > 0.05  # the delayed feedback really acted


def test_same_seed_same_bits_whatever_the_batching_and_threads():
    cfg = _cfg(L=8, steps=400, sigma=0.05, members=6, seed=9)
    full = simulate(cfg)
    parts = [simulate(cfg, member_ids=ids) for ids in ([0, 1, 2], [3], [4, 5])]
    for v in ("V", "g", "Vp", "mu", "power"):
        joined = np.concatenate([p[v].values for p in parts])
        np.testing.assert_array_equal(full[v].values, joined)
    again = simulate(cfg)
    np.testing.assert_array_equal(full.V.values, again.V.values)
    nt = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate(cfg)
    finally:
        numba.set_num_threads(nt)
    np.testing.assert_array_equal(full.V.values, one.V.values)
    rows = simulate(cfg, member_ids=[4], backend="sweep-rows")  # one member in bands of rows
    np.testing.assert_array_equal(rows.V.values[0], full.V.values[4])
    other = simulate(cfg.replace(seed=10))
    assert not np.array_equal(other.V.values, full.V.values)


def test_window_statistics_match_recorded_trajectory():
    """power, V_mean, mu2_mean and mu_bar (Eq. 4) equal the same reductions of the recorded V and mu
    over (T_eq, T]; f_o follows Eq. (3)."""
    cfg = _cfg(L=6, steps=600, equilibration=250, alpha=0.4, sigma=0.01)
    rec = MemoryRecorder(fields=("V", "mu"), stride=1)
    ds = simulate(cfg, observers=[rec], chunk=128)
    V = ds.rec_V.values[0, 250:]
    mu = ds.rec_mu.values[0, 250:]
    assert V.shape[0] == 350
    np.testing.assert_allclose(ds.power.values[0], V.var(axis=0), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(ds.V_mean.values[0], V.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(ds.mu2_mean.values[0], (mu**2).mean(axis=0), rtol=1e-12)
    assert ds.mu_bar.values[0] == pytest.approx((mu**2).mean(), rel=1e-12)
    assert ds.f_o.values[0] == pytest.approx((V.var(axis=0) > 1e-5).mean())


def test_rolling_power_matches_offline():
    cfg = _cfg(L=5, steps=700, sigma=0.02)
    rec = MemoryRecorder(fields=("V",), stride=1)
    rp = RollingPower(window=128, step=32)
    ds = simulate(cfg, observers=[rec, rp], chunk=100)
    V = ds.rec_V.values[0]
    ends = ds.window_end_step.values
    assert len(ends) == (700 - 128) // 32 + 1
    for w, e in enumerate(ends):
        seg = V[e - 128 : e]  # rec index j holds the state after step j + 1
        np.testing.assert_allclose(ds.rolling_power.values[0, w], seg.var(axis=0), rtol=1e-8, atol=1e-14)


def test_divergence_is_reported_with_member_step_site():
    tissue = realise_tissue(TissueParams(L=6), 1)
    init = np.array(tissue.init)
    init[0, 2, 3] = 80.0  # a runaway site
    bad = Tissue(tissue.n_p, tissue.ctrl, init)
    cfg = _cfg(L=6, D=0.0, steps=200, members=2)  # D = 0: the runaway stays on its site
    with pytest.raises(SimulationDiverged) as exc:
        simulate(cfg, tissues=[tissue, bad])
    assert exc.value.member == 1
    assert exc.value.site == (2, 3)
    assert "member 1" in str(exc.value) and "site (y=2, x=3)" in str(exc.value)


def test_unstable_dt_refused_with_bound():
    cfg = _cfg(dt=0.4, steps=10)
    with pytest.raises(UnstableTimeStepError) as exc:
        simulate(cfg)
    assert "dt must be <=" in str(exc.value) and "0.4" in str(exc.value)


def test_tau_below_dt_refused():
    with pytest.raises(ParameterError, match="tau"):
        simulate(_cfg(tau=0.05, steps=10))


def test_memory_does_not_grow_with_steps():
    """Peak Python-heap allocation of a run with streaming observers is the same for 2,000 and
    20,000 steps (within 10%): nothing is kept per step unless a recorder is asked for."""
    import tracemalloc

    def peak(steps):
        cfg = _cfg(L=16, steps=steps, sigma=0.02, members=2)
        tracemalloc.start()
        simulate(cfg, observers=[RollingPower(window=512, step=256, reduce="subsets")])
        _, pk = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return pk

    peak(500)  # warm caches (compiled code, imports)
    small, large = peak(2_000), peak(20_000)
    assert large < 1.1 * small + 200_000, (small, large)


@pytest.mark.parametrize("tau, sigma", [(0.0, 0.0), (0.0, 0.03), (1.25, 0.0)])
def test_cell_kernel_bit_identical_to_lattice_kernel(tau, sigma):
    """Isolated cells (L = 1): the register kernel reproduces the lattice kernel bit for bit, with
    ramps, noise, delay, recording and window accumulators."""
    cfg = SimulationConfig(
        tissue=TissueParams(L=1), control=ControlParams(alpha=0.3, tau=tau), noise=NoiseParams(sigma=sigma),
        integration=IntegrationParams(dt=0.05, steps=3000), members=3, seed=2,
    )
    tissues = [Tissue.homogeneous(L=1, n_p=n, controlled=True, init=(0.1 * n, 0.05, 0.2, 0.0)) for n in (0, 1, 2)]
    scheds = [BurnInRamp(0.5, 0.1, 20.0, 100.0), Constant(0.2), Constant(0.0)]
    runs = []
    for backend in ("cells", "members"):
        rec = MemoryRecorder(fields=("V", "mu"), stride=7)
        runs.append(simulate(cfg, tissues=tissues, schedules=scheds, observers=[rec], backend=backend))
    for v in ("V", "g", "Vp", "mu", "power", "mu2_mean", "rec_V", "rec_mu"):
        np.testing.assert_array_equal(runs[0][v].values, runs[1][v].values)
    assert np.ptp(runs[0].rec_V.values) > 0.1


def test_batch_size_from_per_member_lists_and_errors_pickle():
    import pickle

    cfg = _cfg(L=4, steps=40)
    ds = simulate(cfg, schedules=[Constant(0.1), Constant(0.2), Constant(0.3)])
    assert ds.sizes["member"] == 3
    with pytest.raises(ParameterError, match="one common length"):
        simulate(cfg, schedules=[Constant(0.1)] * 2, noise_keys=[1, 2, 3])
    e = pickle.loads(pickle.dumps(ParameterError("n_c", "in [0, 1]", 2.0, "fix it")))
    assert str(e) == "n_c must be in [0, 1]; got 2.0 (fix it)"
    d = pickle.loads(pickle.dumps(SimulationDiverged(1, 2, (3, 4), float("nan"), 1e3)))
    assert d.site == (3, 4) and "member 1" in str(d)


def test_rolling_power_block_sums_match_numpy_bit_for_bit():
    """kernels.reduce.block_sums (RollingPower's accumulation) against the NumPy expression it
    replaced: the same sums in the same order, so the same bits (blocks of 1, 17 and the rest)."""
    from myometrium.kernels.reduce import block_sums

    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 50, 5, 7)) * 0.3 + 0.1
    ref = x[:, 0] + rng.normal(size=(3, 5, 7)) * 0.01
    b1 = rng.normal(size=ref.shape)
    b2 = b1**2
    c1, c2 = b1.copy(), b2.copy()
    for j, take in ((0, 1), (1, 17), (18, 32)):
        seg = x[:, j : j + take] - ref[:, None]
        c1 += seg.sum(axis=1)
        c2 += (seg * seg).sum(axis=1)
        block_sums(x, ref, j, take, b1, b2)
    np.testing.assert_array_equal(b1, c1)
    np.testing.assert_array_equal(b2, c2)


class _ChunkSizes(MemoryRecorder):
    """A recorder that also notes how many frames each update brings."""

    def setup(self, info):
        super().setup(info)
        self.sizes = []

    def update(self, first_step, data, active):
        self.sizes.append(data["V"].shape[1])
        super().update(first_step, data, active)


def test_record_budget_bounds_the_chunk_and_keeps_a_members_bits_in_any_batch():
    """With observers, one chunk holds at most record_budget // (8 L^2) frames per member and
    field; the bound depends on L and the stride, not on the batch, so member 1 run alone or in a
    batch of three gives the same bits, and the recording is the same whatever the chunking."""
    L, stride = 12, 2
    budget = 8 * L * L * 5  # five frames: chunks of at most 10 steps
    cfg = _cfg(L=L, steps=300, sigma=0.05, members=3)
    runs = {}
    for ids in ([1], [0, 1, 2]):
        rec = _ChunkSizes(("V",), stride=stride)
        simulate(cfg, member_ids=ids, observers=[rec], record_budget=budget)
        assert rec.sizes == [5] * 30  # 300 steps in chunks of 10 steps, 5 frames each
        # with a stride-1 observer beside it, chunks of 5 steps (5 frames of stride 1)
        rec, rp = _ChunkSizes(("V",), stride=stride), RollingPower(window=8, step=4)
        ds = simulate(cfg, member_ids=ids, observers=[rec, rp], record_budget=budget)
        assert sum(rec.sizes) == 150 and max(rec.sizes) == 3
        runs[len(ids)] = (ds.rolling_power.values[ids.index(1)], rec.result().rec_V.values[ids.index(1)])
    np.testing.assert_array_equal(runs[1][0], runs[3][0])
    np.testing.assert_array_equal(runs[1][1], runs[3][1])
    # the default budget leaves this small lattice's chunk at 1024 steps: the run splits only at
    # the analysis window's start (step 150), the same recording; the rolling power's block sums
    # differ by round-off at most
    rec, rp = _ChunkSizes(("V",), stride=stride), RollingPower(window=8, step=4)
    ds = simulate(cfg, member_ids=[1], observers=[rec, rp])
    assert rec.sizes == [75, 75]
    np.testing.assert_array_equal(rec.result().rec_V.values[0], runs[1][1])
    np.testing.assert_allclose(ds.rolling_power.values[0], runs[1][0], rtol=1e-12, atol=1e-15)


def test_record_budget_is_validated():
    with pytest.raises(ParameterError, match="record_budget must be an integer >= 1"):
        simulate(_cfg(L=4, steps=10), observers=[MemoryRecorder()], record_budget=0)
