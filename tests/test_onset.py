"""Onset detection on slowly ramped runs (analysis/onset.py) and the slow-passage experiment pieces.

References: planted onsets in synthetic signals; the linear Hopf normal form with a linear ramp
(analytic amplitude, and scipy's solve_ivp for a nonlinear q); numpy lstsq per block; the
integral balance Eq. (7) (hopf.predicted_onset); the Berglund--Gentz slope on a simulated stochastic
normal form; an independent scalar RK4 of the cell (plain and shifted coordinates).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from myometrium.analysis.hopf import critical_gain, predicted_onset, q_of_alpha
from myometrium.analysis.onset import (
    OnsetCriterion,
    OnsetObserver,
    block_amplitude,
    detect_onset,
)
from myometrium.errors import ParameterError
from myometrium.analysis import slow_passage as sp_theory
from myometrium.experiments import slow_passage as sp
from myometrium.model.cell import controlled_fixed_point
from myometrium.observers import RunInfo
from myometrium.params import CellParams

DT = 0.1


def _planted(t_on, t_off, n=40_000, a=0.3, omega=0.22, noise=1e-4, seed=1):
    t = DT * np.arange(1, n + 1)
    rng = np.random.default_rng(seed)
    trend = 0.2 + 2e-6 * t - 1e-10 * t**2  # slowly moving equilibrium
    amp = np.where((t >= t_on) & (t < t_off), a, 0.0)
    return t, trend + amp * np.sin(omega * t) + noise * rng.standard_normal(n)


def test_block_amplitude_matches_lstsq_reference():
    rng = np.random.default_rng(0)
    v = rng.standard_normal((3, 900)).cumsum(axis=1)
    tc, amp = block_amplitude(v, DT, 3.0)  # 30 samples per block
    assert amp.shape == (3, 30)
    ref = np.empty_like(amp)
    j = np.arange(30)
    for b in range(30):
        seg = v[:, 30 * b : 30 * (b + 1)]
        for i in range(3):
            p = np.polyfit(j, seg[i], 1)
            ref[i, b] = math.sqrt(2 * np.mean((seg[i] - np.polyval(p, j)) ** 2))
    # same least-squares residual; sums of O(10) values: agreement to ~1e-12 relative
    np.testing.assert_allclose(amp, ref, rtol=1e-9)
    np.testing.assert_allclose(tc, DT * (30 * np.arange(30) + 14.5))


def test_block_amplitude_of_sine_plus_trend_is_the_amplitude():
    # 28 samples per period, blocks of exactly 2 periods, a cosine even about each block centre: it
    # is orthogonal to the fitted line, so sqrt(2) RMS(residual) = a exactly (to round-off)
    j = np.arange(5600)
    v = 0.7 + 0.001 * j + 0.05 * np.cos(2 * np.pi * ((j % 56) - 27.5) / 28)
    _, amp = block_amplitude(v, DT, 5.6)
    np.testing.assert_allclose(amp, 0.05, rtol=1e-9)


@pytest.mark.parametrize("t_on", [1234.0, 2000.0])
def test_planted_onset_and_offset_found(t_on):
    t_off = 3100.0
    _t, v = _planted(t_on, t_off)
    res = detect_onset(v, DT, OnsetCriterion(), t0=DT)
    # a step onset inside a block: the log-interpolated crossing lies within one block (30 units)
    assert abs(res.onset_time - t_on) <= 30.0
    assert abs(res.offset_time - t_off) <= 30.0


def test_transient_burst_needs_k_blocks():
    t, v = _planted(2000.0, 3100.0)
    burst = (t > 1000) & (t < 1040)  # ~1.3 blocks of oscillation, then quiet again
    v = v + np.where(burst, 0.3 * np.sin(0.22 * t), 0.0)
    k1 = detect_onset(v, DT, OnsetCriterion(k=1), t0=DT)
    k3 = detect_onset(v, DT, OnsetCriterion(k=3), t0=DT)
    assert abs(k1.onset_time - 1000.0) <= 30.0
    assert abs(k3.onset_time - 2000.0) <= 30.0


def test_baseline_floor_raises_the_threshold():
    _t, v = _planted(2000.0, 3100.0, noise=0.02)  # noise floor amplitude ~0.03 > threshold 1e-2
    plain = detect_onset(v, DT, OnsetCriterion(), t0=DT)
    assert plain.onset_time < 100.0  # the floor alone already "oscillates"
    based = detect_onset(v, DT, OnsetCriterion(baseline_blocks=10, baseline_factor=3.0), t0=DT)
    assert abs(based.onset_time - 2000.0) <= 30.0
    assert 0.05 < float(based.threshold) < 0.15  # 3 x floor (sqrt(2) * 0.02 * ~1)


def test_streaming_observer_equals_recorded_detection():
    _t, v = _planted(1500.0, 3000.0)
    x = np.stack([v, 0.5 * v, v[::-1]])  # 3 "sites" on a 1 x 1 lattice for 3 members
    crit = OnsetCriterion()
    obs = OnsetObserver(crit, stride=1)
    obs.setup(
        RunInfo(
            n_members=3,
            L=1,
            dt=DT,
            steps=x.shape[1],
            t_eq=0,
            controlled=np.ones((3, 1, 1), bool),
            n_p=np.ones((3, 1, 1), int),
        )
    )
    rng = np.random.default_rng(3)
    i, step = 0, 1
    while i < x.shape[1]:  # chunks of random length, as the engine hands them over
        n = int(rng.integers(1, 700))
        obs.update(step, {"V": x[:, i : i + n, None, None]}, np.ones(3, bool))
        i += n
        step += n
    ds = obs.result()
    rec = detect_onset(x, DT, crit, t0=DT)
    # identical block sums up to summation order: times agree to round-off
    np.testing.assert_allclose(ds["onset_time"].values.ravel(), rec.onset_time, rtol=1e-9)
    np.testing.assert_allclose(ds["offset_time"].values.ravel(), rec.offset_time, rtol=1e-9)


def test_criterion_validation():
    with pytest.raises(ParameterError):
        OnsetCriterion(k=0)
    with pytest.raises(ParameterError):
        OnsetCriterion(threshold=-1.0)
    with pytest.raises(ParameterError):
        OnsetCriterion(window=0.2).block_steps(DT)


# ------------------------------------------------------------------ linear normal form, Eq. (7)


def _normal_form_signal(alpha0, rate, q, omega, z0, t_end):
    """Re z of dz/dt = (q(alpha(t)) + i omega) z, alpha = alpha0 - r t: |z| = z0 exp(int q)."""
    t = DT * np.arange(1, int(t_end / DT) + 1)
    tt = np.concatenate([[0.0], t])
    qa = q(alpha0 - rate * tt)
    phi = integrate.cumulative_trapezoid(qa, tt, initial=0.0)[1:]
    return t, z0 * np.exp(phi) * np.cos(omega * t)


def test_normal_form_linear_q_onset_is_the_integral_balance():
    # q = c (alpha_c - alpha): Eq. (7) gives alpha_onset = 2 alpha_c - alpha0 exactly (BER), when the
    # detection threshold equals the starting amplitude (balance of growth and decay)
    ac, c, a0, r, om = 0.2, 0.6, 0.28, 1e-4, 0.22
    z0 = 1e-2
    _t, v = _normal_form_signal(a0, r, lambda a: c * (ac - a), om, z0, 2.0 * (a0 - ac) / r + 500)
    res = detect_onset(v, DT, OnsetCriterion(threshold=z0), t0=DT)
    a_on = a0 - r * res.onset_time
    # block amplitude of a growing sine is its mid-block amplitude to O((q W)^2); the residual error
    # is a fraction of a block: r * window = 3e-3 in alpha
    assert abs(a_on - (2 * ac - a0)) < 1.5e-3
    # with a threshold 10x the start the balance is int q dt = ln 10
    res10 = detect_onset(v, DT, OnsetCriterion(threshold=10 * z0), t0=DT)
    a10 = a0 - r * res10.onset_time
    pred10 = ac - math.sqrt((a0 - ac) ** 2 + 2 * r * math.log(10) / c)
    assert abs(a10 - pred10) < 1.5e-3


def test_normal_form_nonlinear_q_solve_ivp_against_quadrature_balance():
    # q(alpha) = tanh(3 (alpha_c - alpha)) / 3; integrate the complex ODE with solve_ivp (independent
    # of the trapezoid signal above) and compare with the integral balance by quad + brentq
    ac, a0, r, om, z0 = 0.25, 0.35, 2e-4, 0.3, 1e-2

    def q(a):
        return np.tanh(3 * (ac - a)) / 3

    def f(t, y):
        qq = q(a0 - r * t)
        return [qq * y[0] - om * y[1], om * y[0] + qq * y[1]]

    T = 2.2 * (a0 - ac) / r
    t = DT * np.arange(1, int(T / DT) + 1)
    sol = integrate.solve_ivp(
        f, (0.0, t[-1]), [z0, 0.0], t_eval=t, rtol=1e-10, atol=1e-14, method="DOP853"
    )
    res = detect_onset(sol.y[0], DT, OnsetCriterion(threshold=z0), t0=DT)
    debt = integrate.quad(lambda a: -q(a), ac, a0)[0]
    a_pred = optimize.brentq(lambda a: integrate.quad(q, a, ac)[0] - debt, 0.0, ac)
    assert abs((a0 - r * res.onset_time) - a_pred) < 3e-3  # r * window = 6e-3: half a block


def test_normal_form_with_cell_q_matches_hopf_predicted_onset():
    # the Hopf mode of the real cell: q(alpha) from hopf.q_of_alpha; Eq. (7) by hopf.predicted_onset
    cell = CellParams()
    a0, r = 0.27, 1e-4
    hr = critical_gain(cell, 1.0, 1.0, 0.0)
    _t, v = _normal_form_signal(
        a0,
        r,
        lambda a: q_of_alpha(a, cell, 1.0, 1.0, 0.0),
        hr.omega_c,
        1e-2,
        2.2 * (a0 - hr.alpha_c) / r,
    )
    res = detect_onset(v, DT, OnsetCriterion(threshold=1e-2), t0=DT)
    pred = predicted_onset(a0, r, cell, 1.0, 1.0, 0.0)
    assert abs((a0 - r * res.onset_time) - pred) < 1.5e-3  # half a block (r * window = 3e-3)


def test_berglund_gentz_slope_on_stochastic_normal_form():
    # dz = (c r s + i omega) z ds + sigma dW (complex), from z = 0 at s = -s0: (Delta alpha)^2 against
    # ln sigma has slope -2 r / c (the function used for Fig. 3c)
    c, r, om, dt = 1.0, 1e-3, 1.0, 0.05
    rng = np.random.default_rng(7)
    sigmas = np.array([1e-9, 1e-7, 1e-5])
    n_real, s0 = 200, 60.0
    n = int((s0 + 260.0) / dt)
    s = -s0 + dt * np.arange(1, n + 1)
    d2 = []
    for sig in sigmas:
        z = np.zeros(n_real, complex)
        first = np.full(n_real, np.nan)
        for k in range(n):
            z = z * np.exp((c * r * (s[k] - dt) + 1j * om) * dt) + sig * math.sqrt(dt / 2) * (
                rng.standard_normal(n_real) + 1j * rng.standard_normal(n_real)
            )
            hit = np.isnan(first) & (np.abs(z) > 1e-2)
            first[hit] = s[k]
        assert np.isfinite(first).all()
        d2.append((r * first.mean()) ** 2)
    slope = np.polyfit(np.log(sigmas), d2, 1)[0]
    pred = sp_theory.berglund_gentz_slope(r, -c)
    # the law is asymptotic (log corrections in the constant only): 10% over 4 decades
    assert abs(slope / pred - 1) < 0.1


# ------------------------------------------------------------------ the cell through the engine


def test_sigma_zero_equals_deterministic_and_early_stop_keeps_the_onset():
    base = {"rate": 1e-3, "alpha_min": 0.0, "seed": 5, "dt": DT}
    det = sp.cell_task(sp.CellTask(**base, alpha0=(0.27, 0.27, 0.27), sigma=0.0, member0=0, stop=None))
    other = sp.cell_task(sp.CellTask(**base, alpha0=(0.27,), sigma=0.0, member0=17, stop=None))
    # zero noise: every member (different noise keys) is the deterministic run, bit for bit
    assert len(set(det["onset_time"].values.tolist() + other["onset_time"].values.tolist())) == 1
    stopped = sp.cell_task(sp.CellTask(**base, alpha0=(0.27,), sigma=0.0, member0=0, stop="onset"))
    assert float(stopped["onset_time"][0]) == float(det["onset_time"][0])
    assert int(stopped["steps_done"][0]) < int(det["steps_done"][0])
    # an independent integrator of the same ODE (the scalar RK4 of reference_mp): same onset; at
    # r = 1e-3 the delay is not round-off limited, so two different float64 codes must agree
    ref = sp_theory.reference_onset(0.27, 1e-3, 0.0, shifted=False)
    assert abs(ref["onset_alpha"] - float(det["onset_alpha"][0])) < 2e-4
    # noise switched on but far below one ulp of V (1e-300 * sqrt(dt) * xi): the noisy code path
    # (counter-based normals drawn and added every step) reproduces the deterministic run exactly
    faint = sp.cell_task(sp.CellTask(**base, alpha0=(0.27,) * 2, sigma=1e-300, member0=0, stop="onset"))
    assert np.all(faint["onset_time"].values == float(det["onset_time"][0]))


def test_engine_onset_against_solve_ivp():
    cell = CellParams()
    a0, r = 0.27, 1e-3
    x0 = controlled_fixed_point(a0, cell, 1, 0.0)
    A, om, eps, K, VpR, Cr = cell.A, cell.omega, cell.eps, cell.K, cell.VpR, cell.Cr

    def f(t, y):
        V, g, Vp, mu = y
        al = a0 - r * t
        return [
            A * V * (V - om) * (1 - V) - g + Cr * (Vp - V) - mu,
            eps * (V - g),
            K * (VpR - Vp) - Cr * (Vp - V),
            al * V - mu,
        ]

    T = a0 / r
    t = DT * np.arange(1, int(T / DT) + 1)
    sol = integrate.solve_ivp(f, (0, t[-1]), x0, t_eval=t, rtol=1e-11, atol=1e-13, method="DOP853")
    res = detect_onset(sol.y[0], DT, OnsetCriterion(), t0=DT)
    eng = sp.cell_task(sp.CellTask(alpha0=(a0,), rate=r, alpha_min=0.0, sigma=0.0, member0=0, seed=0, dt=DT))
    # RK4 at dt = 0.1 vs DOP853 at 1e-11: onset times agree to a small fraction of a block
    assert abs(a0 - r * res.onset_time - float(eng["onset_alpha"][0])) < 2e-4


def test_shifted_formulation_is_the_same_physics():
    # at r = 1e-3 the delay is far from the round-off cap: plain and shifted coordinates must agree
    a = sp_theory.reference_onset(0.27, 1e-3, 0.0, shifted=False)
    b = sp_theory.reference_onset(0.27, 1e-3, 0.0, shifted=True)
    assert abs(a["onset_alpha"] - b["onset_alpha"]) < 2e-4


def test_effective_noise_inverts_the_fit():
    icpt, slope = 2e-4, -3e-5
    sig = 1e-16
    d2 = icpt + slope * math.log(sig)
    assert sp_theory.effective_noise(d2, icpt, slope) == pytest.approx(sig, rel=1e-9)


# ------------------------------------------------------------------ CLI


def test_cli_slow_passage_json(capsys):
    import json

    from myometrium.cli import main

    rc = main(
        ["slow-passage", "--alpha0", "0.27", "--rate", "1e-3", "--realizations", "2", "--json"]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    hr = critical_gain(CellParams(), 1.0, 1.0, 0.0)
    assert out["alpha_c"] == pytest.approx(hr.alpha_c, abs=1e-12)
    assert out["alpha_onset_predicted"] == pytest.approx(predicted_onset(0.27, 1e-3), abs=1e-12)
    # sigma = 0: both realisations are the deterministic run; the onset lies past alpha_c, and the
    # offset on the way back lies above alpha_c (the limit cycle decays only once alpha > alpha_c)
    assert len(out["alpha_onset"]) == 2 and out["alpha_onset"][0] == out["alpha_onset"][1]
    assert out["alpha_onset"][0] < hr.alpha_c < out["alpha_offset"]
    assert main(["slow-passage", "--alpha0", "0.1", "--json"]) == 2  # below alpha_c: refused


def test_decimal_reference_removes_the_roundoff_cap():
    # uncapped (r = 1e-3): 30-digit decimal RK4 and the float64 engine give the same onset
    eng = sp.cell_task(sp.CellTask(alpha0=(0.27,), rate=1e-3, alpha_min=0.0, sigma=0.0, member0=0, seed=0, dt=DT))
    dec = sp_theory.reference_onset_decimal(0.27, 1e-3, 0.0, 30)
    assert abs(dec["onset_alpha"] - float(eng["onset_alpha"][0])) < 1e-9  # same scheme, same blocks
    # capped (r = 2.5e-4, alpha0 = 0.40: ~42 e-folds of decay before alpha_c): float64 stops short
    # of Eq. (7), 40 digits reaches it (to the threshold term r ln(a_th / a_0) / |q|, a few 1e-3)
    a0, r = 0.40, 2.5e-4
    pred = predicted_onset(a0, r)
    f64 = sp_theory.reference_onset(a0, r, 0.0, shifted=False)["onset_alpha"]
    d40 = sp_theory.reference_onset_decimal(a0, r, 0.0, 40)["onset_alpha"]
    assert f64 - pred > 0.02
    assert abs(d40 - pred) < 5e-3
