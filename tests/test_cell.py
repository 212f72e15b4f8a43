"""Single controlled cell: fixed points, Jacobian, critical gain, steady-state error (Sec. 3.1, SI A1)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from myometrium.analysis.delay import delay_oscillates
from myometrium.analysis.hopf import (
    alpha_c_grid,
    critical_gain,
    critical_gain_routh_hurwitz,
    hurwitz_determinants,
    leading_eigenvalue,
    predicted_onset,
    q_of_alpha,
    spectral_abscissa,
)
from myometrium.errors import ParameterError
from myometrium.model import cell as mc
from myometrium.params import CellParams


@pytest.mark.parametrize("Cr,n_p,alpha,gamma", [(1.0, 1.0, 0.3, 1.0), (0.4, 2.3, 1.7, 0.5), (2.5, 0.7, 0.0, 3.0)])
def test_jacobian_matches_finite_differences(fd_jacobian, Cr, n_p, alpha, gamma):
    cell = CellParams(Cr=Cr)
    rng = np.random.default_rng(1)
    for x in [mc.controlled_fixed_point(alpha, cell, n_p), rng.uniform(-0.3, 1.2, 4)]:
        J = mc.jacobian(x, alpha, cell, n_p, gamma)
        Jfd = fd_jacobian(lambda s: mc.rhs(s, alpha, cell, n_p, gamma, VT=0.1), x)
        # central differences with h = 1e-6 on a cubic: truncation ~ A h^2 ~ 3e-12, rounding ~ 1e-10
        np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_fixed_points_are_zeros_of_rhs_and_batch_agrees():
    for Cr, n_p, VT in [(1.0, 1.0, 0.0), (0.3, 3.5, 0.2), (2.0, 0.0, -0.1)]:
        cell = CellParams(Cr=Cr)
        alphas = np.array([0.0, 0.1, 1.0, 37.0])
        batch = mc.controlled_fixed_points(alphas, cell, n_p, VT)
        for a, xb in zip(alphas, batch):
            fps = mc.fixed_points(a, cell, n_p, VT)
            # A = 3, omega = 0.2: the cubic of Eq. 4 is strictly monotone, one fixed point
            assert fps.shape == (1, 4)
            # residual of a Newton-polished root of an O(1) cubic: rounding level
            np.testing.assert_allclose(mc.rhs(fps[0], a, cell, n_p, 1.0, VT), 0.0, atol=1e-13)
            np.testing.assert_allclose(xb, fps[0], atol=1e-14)


def test_three_fixed_points_when_the_cubic_folds():
    # a steep cubic (A = 30) with a weak leak has three rest states at alpha = 0
    cell = CellParams(A=30.0, Cr=0.1)
    fps = mc.fixed_points(0.0, cell, 0.2)
    assert fps.shape == (3, 4)
    for x in fps:
        np.testing.assert_allclose(mc.rhs(x, 0.0, cell, 0.2), 0.0, atol=1e-11)


def test_closed_form_characteristic_polynomial_matches_eigenvalues():
    cell = CellParams(Cr=0.8)
    x = mc.controlled_fixed_point(0.4, cell, 1.3)
    J = mc.jacobian(x, 0.4, cell, 1.3, 0.7)
    # np.poly builds the polynomial from numerically computed eigenvalues: agreement to ~1e-13
    np.testing.assert_allclose(mc.char_poly(x, 0.4, cell, 1.3, 0.7), np.poly(J), atol=1e-12)
    # the hand-expanded coefficients equal the polynomial products of char_poly_split
    p0, r = mc.char_poly_split(x[0], cell, 1.3, 0.7)
    full = p0 + 0.4 * np.r_[r, 0.0, 0.0]
    np.testing.assert_allclose(mc.char_poly(x, 0.4, cell, 1.3, 0.7), full[::-1], atol=1e-14)


# (1.0, 1.7): stable at alpha = 0 but destabilised by weak control -- both methods take the upper root
@pytest.mark.parametrize("Cr,n_p", [(1.0, 1.0), (1.0, 0.7), (0.5, 1.0), (2.0, 0.8), (0.1, 2.0), (0.25, 1.6), (1.0, 1.7)])
def test_alpha_c_two_methods_agree(Cr, n_p):
    cell = CellParams(Cr=Cr)
    a = critical_gain(cell, n_p)
    b = critical_gain_routh_hurwitz(cell, n_p)
    assert a.status == b.status == "critical"
    assert spectral_abscissa(a.alpha_c * 1.001, cell, n_p) < 0 < spectral_abscissa(a.alpha_c * 0.999, cell, n_p)
    # both refine a simple root with Brent to xtol = 1e-13: agreement far inside 1e-8
    assert abs(a.alpha_c - b.alpha_c) < 1e-8
    assert abs(spectral_abscissa(a.alpha_c, cell, n_p)) < 1e-10
    assert abs(hurwitz_determinants(b.alpha_c, cell, n_p)["Delta3"]) < 1e-10
    # at a Hopf point the critical pair is +- i omega with omega^2 = a3/a1
    assert abs(a.omega_c - b.omega_c) < 1e-6
    assert abs(leading_eigenvalue(a.alpha_c, cell, n_p).imag - a.omega_c) < 1e-12


def test_paper_cell_statuses():
    ref = critical_gain()
    assert ref.status == "critical" and 0.2 < ref.alpha_c < 0.23  # 0.21606..., Sec. 3.1 cell
    assert spectral_abscissa(0.0) > 0  # the uncontrolled cell oscillates (Sec. 3.1)
    # no passive cell: the cell rests at V = 0, stable without control
    r0 = critical_gain(n_p=0.0)
    assert r0.status == "no_control_needed" and np.isnan(r0.alpha_c)
    # target inside the excitable range with slow control: the feedback cannot win
    # (large-alpha asymptote centroid (f_V(V_T) - n_p C_r - gamma)/2 > 0 for V_T = 0.6, n_p = 0, gamma = 0.1)
    r1 = critical_gain(n_p=0.0, gamma=0.1, VT=0.6, alpha_max=50.0)
    r2 = critical_gain_routh_hurwitz(n_p=0.0, gamma=0.1, VT=0.6, alpha_max=50.0)
    assert r1.status == r2.status == "not_stabilisable"


def test_alpha_c_grid_matches_pointwise():
    ds = alpha_c_grid([0.5, 1.0], [0.0, 1.0])
    assert ds.status.sel(Cr=1.0, n_p=0.0) == 1
    assert ds.alpha_c.sel(Cr=1.0, n_p=1.0) == pytest.approx(critical_gain().alpha_c, abs=1e-9)


def _late_early_var(alpha, T=2000.0):
    """Reference integration with SciPy's DOP853 (tight tolerances) of Eq. (3), written out here
    independently of :func:`myometrium.model.cell.rhs`, from the perturbed fixed point."""
    A, om, eps, K, VpR, Cr, n_p, gam = 3.0, 0.2, 0.08, 0.25, 1.5, 1.0, 1.0, 1.0

    def f(_t, s):
        V, g, Vp, mu = s
        return [A * V * (V - om) * (1 - V) - g + n_p * Cr * (Vp - V) - mu, eps * (V - g),
                K * (VpR - Vp) - Cr * (Vp - V), gam * (alpha * V - mu)]

    x0 = mc.controlled_fixed_point(alpha).copy()
    x0[0] += 1e-3
    t = np.linspace(0, T, 4001)
    sol = solve_ivp(f, (0, T), x0, t_eval=t, rtol=1e-9, atol=1e-12, method="DOP853")
    V = sol.y[0]
    n = V.size
    return np.var(V[3 * n // 4 :]), np.var(V[n // 2 : 3 * n // 4])


def test_direct_integration_damps_above_and_oscillates_below_alpha_c():
    a_c = critical_gain().alpha_c
    # q'(alpha_c) ~ -0.6, so alpha_c -+ 0.02 gives growth/decay rates ~ +-0.012: e^{+-12} over
    # the 1000 time units between windows, unambiguous for the window-variance criterion.
    osc_above, r_above = delay_oscillates(a_c + 0.02, 0.0, dt=0.1, T=2000.0)
    osc_below, r_below = delay_oscillates(a_c - 0.02, 0.0, dt=0.1, T=2000.0)
    assert not osc_above and r_above < 1e-3
    assert osc_below and r_below > 0.95
    # independent integrator: the same verdicts
    late, early = _late_early_var(a_c + 0.02)
    # var(V) starts ~ 1e-7 (perturbation 1e-3) and decays by ~e^{-24} into the solver's atol floor
    assert late < 1e-14 and early < 1e-12
    late, early = _late_early_var(a_c - 0.02)
    assert late / early > 0.95 and late > 1e-6


def test_steady_state_error_decays_as_one_over_alpha():
    alphas = np.geomspace(100.0, 1.0e4, 15)
    exact, lin = mc.steady_state_error(alphas, n_p=1.0, VT=0.05)
    slope = np.polyfit(np.log(alphas), np.log(np.abs(exact)), 1)[0]
    slope_lin = np.polyfit(np.log(alphas), np.log(np.abs(lin)), 1)[0]
    # e ~ G(V_T)/(alpha - G'), G'(0.05) = -1.46: local slope d ln e/d ln alpha = -alpha/(alpha - G')
    # = -1 + 0.0146 at alpha = 100 and -1 + 0.00015 at 1e4; the fit over the range lies within 0.01
    assert abs(slope + 1) < 0.01 and abs(slope_lin + 1) < 0.01
    # the linearised estimate is second-order accurate: relative gap O(1/alpha)
    rel = np.abs(exact - lin) / np.abs(exact)
    assert rel[-1] < 1e-3 and rel[-1] < rel[0]
    # G(V_T) = 0 => V* = V_T exactly: choose V_T at the uncontrolled rest state
    v0 = mc.fixed_points(0.0)[0, 0]
    e, _ = mc.steady_state_error(5.0, VT=v0)
    assert abs(e) < 1e-13


def test_q_of_alpha_vectorised_and_onset_balance():
    a_c = critical_gain().alpha_c
    a = np.linspace(0, 1, 7)
    np.testing.assert_allclose(q_of_alpha(a), [spectral_abscissa(x) for x in a], atol=1e-14)
    assert isinstance(q_of_alpha(0.3), float)
    # near alpha_c, q is linear, so Eq. 8 gives the symmetric delay alpha_c - alpha_on = alpha0 - alpha_c
    # (Baer et al.) up to O(delta^2) curvature terms: delta = 0.005 -> error ~ 1e-5
    d = 0.005
    on = predicted_onset(a_c + d)
    assert abs((a_c - on) - d) < 5e-5
    # independent check of the balance with a fine trapezoid rule
    alpha0 = a_c + 0.08
    on = predicted_onset(alpha0, rate=1e-4)
    g1 = np.linspace(on, a_c, 4001)
    g2 = np.linspace(a_c, alpha0, 4001)
    lhs = np.trapezoid(q_of_alpha(g1), g1)
    rhs = np.trapezoid(-q_of_alpha(g2), g2)
    assert lhs == pytest.approx(rhs, rel=1e-5)
    assert on < a_c - 0.0
    with pytest.raises(ParameterError):
        predicted_onset(a_c - 0.01)
    with pytest.raises(ParameterError):
        predicted_onset(a_c + 0.1, rate=-1.0)


def test_cli_cell_hopf_json(capsys):
    import json

    from myometrium.cli import main

    assert main(["cell", "hopf", "--Cr", "1", "--np", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "critical"
    assert out["alpha_c"] == pytest.approx(critical_gain().alpha_c, abs=1e-12)
    assert set(out["fixed_point"]) == {"V", "g", "Vp", "mu"}
    assert out["fixed_point"]["mu"] == pytest.approx(out["alpha_c"] * out["fixed_point"]["V"], rel=1e-12)
    assert main(["cell", "hopf", "--np", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "no_control_needed" and out["alpha_c"] is None
    assert main(["cell", "hopf", "--np", "-1", "--json"]) == 2  # bad input: exit 2, one line on stderr
    assert "n_p must be" in capsys.readouterr().err


def test_fig_A1_tiny_compute_plot_claims(tmp_path):
    from myometrium.experiments.base import Profile, RunContext
    from myometrium.experiments.single_cell import FIGURES
    from myometrium.plotting.common import save_figure

    ctx = RunContext(out=tmp_path, executor="serial", progress=False)
    spec = FIGURES["A1"]
    ds = spec.compute(Profile("tiny"), ctx)
    assert ds.alpha_c.shape == (8, 8)
    crit = ds.status.values == 0
    assert np.isfinite(ds.alpha_c.values[crit]).all() and np.isnan(ds.alpha_c.values[~crit]).all()
    rows = spec.claims(ds)
    assert [r["verdict"] for r in rows] == ["holds"] * 4
    png, pdf = save_figure(spec.plot(ds), tmp_path, "A1")
    assert png.stat().st_size > 10_000 and pdf.stat().st_size > 5_000
    # the store makes a rerun free: same numbers back
    ds2 = spec.compute(Profile("tiny"), ctx)
    np.testing.assert_array_equal(ds2.alpha_c.values, ds.alpha_c.values)
