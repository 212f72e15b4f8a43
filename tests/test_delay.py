"""Delay margin of the single cell (SI "Control in the presence of observation delay", Fig. A2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

from myometrium.analysis.delay import delay_margin, delay_margin_simulated, delay_oscillates
from myometrium.analysis.hopf import critical_gain
from myometrium.model.cell import controlled_fixed_point
from myometrium.model.delay import (
    characteristic_function,
    characteristic_function_det,
    delay_matrices,
)
from myometrium.params import CellParams

ALPHA = 1.0  # well above alpha_c = 0.216; tau_max = 2.029 (period 2 pi/theta ~ 10)


def test_closed_form_characteristic_function_matches_determinant():
    rng = np.random.default_rng(3)
    cell = CellParams(Cr=0.7)
    for lam in rng.normal(size=5) + 1j * rng.normal(size=5):
        a = characteristic_function(lam, 1.3, 0.8, cell, 1.4, 0.6)
        b = characteristic_function_det(lam, 1.3, 0.8, cell, 1.4, 0.6)
        assert abs(a - b) < 1e-12 * max(1.0, abs(b))  # 4x4 LU determinant: rounding level
    A0, A1 = delay_matrices(0.8)
    assert np.count_nonzero(A1) == 1 and A1[3, 0] == pytest.approx(0.8)
    assert A0[3, 0] == 0.0


def _root_near(lam0, tau, alpha):
    """Newton/hybr on (Re, Im) of the characteristic function from lam0."""

    def F(z):
        v = characteristic_function(z[0] + 1j * z[1], tau, alpha)
        return [v.real, v.imag]

    z = optimize.fsolve(F, [lam0.real, lam0.imag], xtol=1e-13)
    return z[0] + 1j * z[1]


@pytest.mark.parametrize("alpha", [0.3, ALPHA, 4.0])
def test_hopf_conditions_hold_and_crossing_is_destabilising(alpha):
    tau, th = delay_margin(alpha)
    assert 0 < tau < np.inf and th > 0
    # Re and Im of det[i theta I - A0 - A1 e^{-i theta tau}] vanish (SI Eq. A7)
    d = characteristic_function_det(1j * th, tau, alpha)
    assert abs(d.real) < 1e-12 and abs(d.imag) < 1e-12
    # the root on the axis moves right as tau grows (transversality): follow it to tau -+ 1%
    lo = _root_near(1j * th, 0.99 * tau, alpha)
    hi = _root_near(1j * th, 1.01 * tau, alpha)
    assert lo.real < 0 < hi.real
    assert abs(characteristic_function(hi, 1.01 * tau, alpha)) < 1e-10


def test_delay_margin_edge_cases():
    a_c = critical_gain().alpha_c
    assert delay_margin(0.9 * a_c) == (0.0, pytest.approx(np.nan, nan_ok=True))
    # just above alpha_c the margin vanishes continuously
    assert delay_margin(a_c * 1.001)[0] < delay_margin(a_c * 1.05)[0] < delay_margin(0.5)[0]
    # strong feedback: the margin shrinks with alpha (Fig. A2)
    taus = [delay_margin(a)[0] for a in (0.6, 1.0, 2.0, 5.0, 10.0)]
    assert np.all(np.diff(taus) < 0)


def test_engine_simulation_agrees_with_hopf_prediction():
    tau_th, _ = delay_margin(ALPHA)
    taus = np.round(np.arange(1.7, 2.45, 0.1), 10)
    sim = delay_margin_simulated(ALPHA, taus, refine=2)
    # final bracket: 0.1 / 2^2 = 0.025 wide, midpoint returned; the rho = 0.95 criterion biases it
    # low by ln(1/0.95)/1500 / (dRe lambda/dtau ~ 0.05) ~ 7e-4. Tolerance: the bracket width.
    assert abs(sim - tau_th) <= 0.025


def test_engine_delay_verdicts_on_both_sides():
    tau_th, _ = delay_margin(ALPHA)
    assert not delay_oscillates(ALPHA, 0.95 * tau_th)[0]
    assert delay_oscillates(ALPHA, 1.05 * tau_th)[0]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_jitcdde_scan_brackets_the_prediction():
    jitcdde = pytest.importorskip("jitcdde")
    import symengine

    y, t = jitcdde.y, jitcdde.t
    c = CellParams()
    n_p, gamma, alpha = 1.0, 1.0, ALPHA
    tau_s = symengine.Symbol("tau")
    f = [
        c.A * y(0) * (y(0) - c.omega) * (1 - y(0)) - y(1) + n_p * c.Cr * (y(2) - y(0)) - y(3),
        c.eps * (y(0) - y(1)),
        c.K * (c.VpR - y(2)) - c.Cr * (y(2) - y(0)),
        gamma * (alpha * y(0, t - tau_s) - y(3)),
    ]
    dde = jitcdde.jitcdde(f, control_pars=[tau_s], max_delay=3.0, verbose=False)
    # simplify=False: symengine's simplify needs sympy, which the project does not install
    dde.compile_C(verbose=False, simplify=False)
    x0 = controlled_fixed_point(alpha).copy()
    x0[0] += 1e-3

    def oscillates(tau):
        dde.purge_past()
        dde.constant_past(x0, time=0.0)
        dde.set_parameters(tau)
        dde.set_integration_parameters(atol=1e-12, rtol=1e-10)
        dde.adjust_diff()
        ts = np.arange(dde.t + 0.5, 2000.0, 0.5)
        V = np.array([dde.integrate(s)[0] for s in ts])
        n = V.size
        v1, v2 = np.var(V[n // 2 : 3 * n // 4]), np.var(V[3 * n // 4 :])
        # the engine scan's criterion: not decayed a millionfold (var floor (1e-6 * 1e-3)^2; the
        # integrator's own floor with atol 1e-12 is ~1e-22) and late/early variance >= 0.95
        return v2 > 1e-18 and v2 >= 0.95 * v1

    tau_th, _ = delay_margin(alpha)
    taus = np.array([1.9, 2.0, 2.1])
    verdict = [oscillates(tau) for tau in taus]
    assert verdict == sorted(verdict) and any(verdict) and not all(verdict)
    k = verdict.index(True)
    assert taus[k - 1] < tau_th <= taus[k]  # the jitcdde scan brackets the Hopf prediction (step 0.1)
    # and the engine's scan of the same delays finds the same bracket
    sim = delay_margin_simulated(alpha, taus, refine=0, T=2000.0)
    assert taus[k - 1] <= sim <= taus[k]


def test_cli_delay_margin_json(capsys):
    import json

    from myometrium.cli import main

    assert main(["cell", "delay-margin", "--alpha", "1.0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    tau, th = delay_margin(1.0)
    assert out == {"alpha": 1.0, "tau_max": pytest.approx(tau, abs=1e-12), "theta": pytest.approx(th, abs=1e-12),
                   "tau_max_simulated": None}
    assert main(["cell", "delay-margin", "--alpha", "2", "--np", "0.5", "--simulate", "--json"]) == 2


def test_fig_A2_plot_and_claims_on_theory_points(tmp_path):
    import xarray as xr

    from myometrium.analysis.delay import delay_margin_curve
    from myometrium.plotting.common import save_figure
    from myometrium.claims.single_cell import claims_A2
    from myometrium.plotting.single_cell import plot_A2

    a_c = critical_gain().alpha_c
    a = np.linspace(1.001 * a_c, 5.0, 80)
    t, th = delay_margin_curve(a)
    pts = np.array([0.5, 2.0])
    tp = delay_margin_curve(pts)[0]
    ds = xr.Dataset(
        {"tau_max": (("alpha",), t), "theta": (("alpha",), th), "tau_sim": (("alpha_sim",), tp + 0.01),
         "tau_sim_res": (("alpha_sim",), [0.0125, 0.0125]), "tau_theory_at_sim": (("alpha_sim",), tp)},
        coords={"alpha": a, "alpha_sim": pts}, attrs={"alpha_c": a_c, "dt": 0.05, "T": 3000.0},
    )
    rows = claims_A2(ds)
    assert [r["verdict"] for r in rows] == ["holds", "holds"]
    bad = ds.assign(tau_sim=ds.tau_sim + 0.1)  # off by more than the resolution: the claim must fail
    assert claims_A2(bad)[1]["verdict"] == "does not hold"
    png, _ = save_figure(plot_A2(ds), tmp_path, "A2")
    assert png.stat().st_size > 10_000
