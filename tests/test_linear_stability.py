"""The lattice fixed point, its sparse Jacobian and alpha_lin against independent references.

References used: the NumPy right-hand side of Eq. (1) in ``myometrium.reference`` (residual of the
full state; central finite differences for the Jacobian), ``scipy.sparse.linalg.spsolve`` of
J - sigma I (for the Schur-complement solve), ``scipy.linalg.eigvals`` of the dense J (for the
shift-invert Arnoldi eigenvalues), the single-cell Hopf analysis (``analysis.hopf.critical_gain``)
for the homogeneous lattice, and the engine's own time integration for the stability verdicts.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from myometrium import reference
from myometrium.analysis.hopf import critical_gain
from myometrium.analysis.linear_stability import (
    linear_critical_gain,
    mode_diagnostics,
    rightmost_eigenvalues,
)
from myometrium.errors import ParameterError
from myometrium.model.lattice_fixed_point import (
    LatticeLinearisation,
    fixed_point_residual,
    follow_fixed_point,
    lattice_fixed_point,
    periodic_laplacian,
)
from myometrium.params import CellParams, ControlParams, TissueParams
from myometrium.tissue import Tissue, member_rng, realise_tissue

CELL = CellParams()
CTRL = ControlParams()


def _tissue(L, nc, m, D=1.0, seed=7):
    return realise_tissue(TissueParams(L=L, D=D, nc=nc), member_rng(seed, m))


def _full_state_vector(state, tissue):
    ci = np.flatnonzero(tissue.controlled.ravel())
    return np.concatenate([state[0].ravel(), state[1].ravel(), state[2].ravel(), state[3].ravel()[ci]])


def test_periodic_laplacian_matches_the_roll_stencil():
    rng = np.random.default_rng(0)
    for L in (1, 2, 3, 7):
        V = rng.normal(size=(L, L))
        np.testing.assert_allclose((periodic_laplacian(L) @ V.ravel()).reshape(L, L), reference.laplacian(V),
                                   atol=1e-14)


@pytest.mark.parametrize("L,nc,D,alpha", [(8, 0.7, 1.0, 0.05), (12, 0.2, 0.5, 0.6), (16, 0.5, 0.7, 0.0),
                                          (10, 1.0, 1.0, 0.3), (9, 0.0, 0.5, 1.0)])
def test_fixed_point_residual_of_the_full_right_hand_side(L, nc, D, alpha):
    t = _tissue(L, nc, 1, D)
    p = lattice_fixed_point(t, D, alpha)
    assert p.converged and p.residual <= 1e-12
    # the whole state is a fixed point of Eq. (1) as the NumPy oracle writes it (mu = 0 off C)
    r = reference.rhs(p.state, alpha, t, CELL, CTRL, D)
    assert np.abs(r).max() <= 1e-12
    assert fixed_point_residual(p.V, t, D, alpha) == pytest.approx(p.residual, abs=1e-15)


def test_fully_controlled_homogeneous_lattice_has_the_single_cell_fixed_point():
    from myometrium.model.cell import controlled_fixed_point

    t = Tissue.homogeneous(L=6, n_p=2, controlled=True)
    for alpha in (0.0, 0.2, 1.5):
        p = lattice_fixed_point(t, 1.0, alpha)
        np.testing.assert_allclose(p.state[:, 0, 0], controlled_fixed_point(alpha, CELL, 2.0), atol=1e-13)
        assert np.ptp(p.V) <= 1e-13


def test_branch_followed_down_from_a_large_gain_matches_direct_newton():
    t = _tissue(12, 0.5, 3)
    br = follow_fixed_point(t, 1.0, 0.0, 5.0, max_step=0.5)
    assert br.status == "ok"
    a = [p.alpha for p in br.points]
    assert a[0] == 5.0 and a[-1] == 0.0 and all(np.diff(a) < 0)
    for p in br.points:
        q = lattice_fixed_point(t, 1.0, p.alpha)
        np.testing.assert_allclose(p.V, q.V, atol=1e-12)


def test_jacobian_matches_central_differences_of_the_reference_rhs():
    t = _tissue(6, 0.5, 2)
    D, alpha = 0.7, 0.3
    p = lattice_fixed_point(t, D, alpha)
    lin = LatticeLinearisation(t, p)
    J = lin.jacobian().toarray()
    ci = np.flatnonzero(t.controlled.ravel())
    n = t.L**2
    x0 = _full_state_vector(p.state, t)
    mu_free = p.state[3].copy()

    def f(x):
        st = np.empty((4, t.L, t.L))
        st[0], st[1], st[2] = (x[i * n:(i + 1) * n].reshape(t.L, t.L) for i in range(3))
        st[3] = mu_free
        st[3].ravel()[ci] = x[3 * n:]
        return _full_state_vector(reference.rhs(st, alpha, t, CELL, CTRL, D), t)

    h = 1e-6
    Jfd = np.stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(x0.size)], axis=1)
    # central differences of a cubic: truncation error A h^2 ~ 3e-12, round-off ~1e-16 / h ~ 1e-10
    np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_schur_complement_solve_matches_a_direct_sparse_solve():
    t = _tissue(8, 0.6, 4)
    p = lattice_fixed_point(t, 1.0, 0.15)
    lin = LatticeLinearisation(t, p)
    J = lin.jacobian().tocsc().astype(complex)
    b = np.random.default_rng(1).normal(size=lin.size) + 1j * np.random.default_rng(2).normal(size=lin.size)
    for sigma in (0.21j, 0.05 + 0.1j, 0.3):
        y_ref = sla.spsolve(J - sigma * sp.identity(lin.size, format="csc"), b)
        np.testing.assert_allclose(lin.shift_invert(sigma).matvec(b), y_ref, rtol=1e-10, atol=1e-12)


def test_sparse_rightmost_eigenvalue_equals_the_dense_one():
    """>= 20 random (realisation, gain) pairs on L <= 12, several n_c and D."""
    cases = []
    rng = np.random.default_rng(11)
    for i in range(22):
        L = int(rng.choice([6, 8, 10, 12]))
        nc = float(rng.choice([0.2, 0.5, 0.7, 0.9]))
        D = float(rng.choice([0.5, 0.7, 1.0]))
        alpha = float(rng.uniform(0.0, 0.6))
        cases.append((L, nc, D, alpha, i))
    for L, nc, D, alpha, m in cases:
        t = _tissue(L, nc, m, D, seed=99)
        p = lattice_fixed_point(t, D, alpha)
        lin = LatticeLinearisation(t, p)
        spec = rightmost_eigenvalues(lin)
        ev = la.eigvals(lin.jacobian().toarray())
        top = ev[np.argmax(ev.real)]
        assert spec.abscissa == pytest.approx(top.real, abs=1e-8), (L, nc, D, alpha)
        assert abs(spec.eigenvalues[0] - (top.real + 1j * abs(top.imag))) <= 1e-8
        # the real shift: F_V's largest eigenvalue (no real eigenvalue of J at or right of 0)
        assert spec.fold_eig < 0 and np.linalg.eigvalsh(lin.reduced().toarray()).max() == pytest.approx(
            spec.fold_eig, abs=1e-10)


def test_homogeneous_fully_controlled_lattice_has_the_single_cell_critical_gain():
    t = Tissue.homogeneous(L=6, n_p=1, controlled=True)
    ref = critical_gain(CELL, 1.0)
    r = linear_critical_gain(t, 1.0, alpha_max=2.0, tol=1e-6)
    assert r.status == "ok" and r.crossing == "hopf"
    assert r.alpha_lin == pytest.approx(ref.alpha_c, abs=2e-6)
    assert r.omega == pytest.approx(ref.omega_c, abs=1e-4)
    # the uniform mode: every site carries the same weight
    assert r.participation_fraction == pytest.approx(1.0, abs=1e-6)


def test_alpha_lin_brackets_a_sign_change_of_the_dense_abscissa():
    t = _tissue(10, 0.7, 5)
    r = linear_critical_gain(t, 1.0)
    assert r.status == "ok" and r.crossing == "hopf" and r.bracket[1] - r.bracket[0] <= 1e-4 + 1e-12

    def dense_abscissa(a):
        lin = LatticeLinearisation(t, lattice_fixed_point(t, 1.0, a))
        return la.eigvals(lin.jacobian().toarray()).real.max()

    assert dense_abscissa(r.bracket[0]) > 0 > dense_abscissa(r.bracket[1])
    # and it is the largest crossing: stable on a grid above it, up to alpha_max
    assert max(dense_abscissa(a) for a in np.linspace(r.bracket[1], 2.0, 9)) < 0


def test_mode_diagnostics_on_hand_made_weights():
    n_p = np.zeros((6, 6), dtype=int)
    ctrl = np.ones((6, 6))
    n_p[1, 1:4] = 1  # S_max: three uncontrolled n_p = 1 sites in a row
    ctrl[1, 1:4] = 0
    n_p[4, 4] = 1  # a lone U site
    ctrl[4, 4] = 0
    t = Tissue(n_p, ctrl, np.zeros((4, 6, 6)))
    w = np.zeros((6, 6))
    w[1, 1:4] = 0.25
    w[4, 4] = 0.25
    d = mode_diagnostics(w, t)
    assert d["participation"] == pytest.approx(4.0) and d["participation_fraction"] == pytest.approx(4 / 36)
    assert d["smax_overlap"] == pytest.approx(0.75) and d["u_overlap"] == pytest.approx(1.0)
    assert d["smax_size"] == 3 and d["peak_in_smax"]


def test_nonzero_tau_is_refused():
    t = _tissue(6, 0.5, 0)
    with pytest.raises(ParameterError, match="tau"):
        linear_critical_gain(t, 1.0, control=ControlParams(tau=1.0))


def test_a_run_near_the_fixed_point_settles_above_alpha_lin_and_leaves_below():
    """L = 16: started 1e-4 from the fixed point, the engine's run decays at alpha_lin + 0.01 and
    grows into an oscillation at alpha_lin - 0.01 (|Re lambda| ~ 3e-3 there: e^{+-9} over 3,000
    time units)."""
    from myometrium.engine import simulate
    from myometrium.params import Constant, IntegrationParams, SimulationConfig

    t = _tissue(16, 0.7, 0)
    r = linear_critical_gain(t, 1.0)
    assert r.status == "ok"
    gains = [r.alpha_lin + 0.01, r.alpha_lin - 0.01]
    rng = np.random.default_rng(5)
    tissues, fps = [], []
    for a in gains:
        p = lattice_fixed_point(t, 1.0, a)
        init = p.state.copy()
        init[0] += 1e-4 * rng.uniform(-1, 1, size=(16, 16))
        tissues.append(Tissue(t.n_p, t.ctrl, init))
        fps.append(p)
    cfg = SimulationConfig(tissue=TissueParams(L=16, D=1.0, nc=0.7), integration=IntegrationParams(steps=30_000))
    ds = simulate(cfg, tissues=tissues, schedules=[Constant(a) for a in gains], member_ids=[0, 1])
    dev = [float(np.abs(ds["V"].values[i] - fps[i].V).max()) for i in range(2)]
    assert dev[0] < 1e-6 and ds["f_o"].values[0] == 0.0  # settled
    assert dev[1] > 1e-2 and ds["f_o"].values[1] > 0.0  # left the fixed point: oscillating


def test_a_folding_branch_is_reported_at_the_analytic_fold_gain():
    """With a steep cubic (A = 12) and two passive cells per site, the homogeneous controlled rest
    equation F(V; alpha) = A V (V - omega)(1 - V) - V + n_p C_r (V_p*(V) - V) - alpha (V - V_T) = 0,
    V_p*(V) = (K V_p^R + C_r V) / (K + C_r), has a turning point in alpha: the branch created by a
    large gain ends where F = F_V = 0 (solved here with scipy.optimize.fsolve). The continuation
    must stop there with status "fold" (to within its smallest step), and linear_critical_gain must
    call the crossing a fold."""
    from scipy.optimize import fsolve

    cell = CellParams(A=12.0)
    A, w, K, VpR, Cr, VT, n_p = cell.A, cell.omega, cell.K, cell.VpR, cell.Cr, CTRL.VT, 2.0

    def F(v, a):
        return A * v * (v - w) * (1 - v) - v + n_p * Cr * ((K * VpR + Cr * v) / (K + Cr) - v) - a * (v - VT)

    def FV(v, a):
        return A * (-3 * v * v + 2 * (1 + w) * v - w) - 1 + n_p * Cr * (Cr / (K + Cr) - 1) - a

    v_f, a_f = fsolve(lambda x: [F(x[0], x[1]), FV(x[0], x[1])], [0.27, 1.43], xtol=1e-14)
    assert abs(F(v_f, a_f)) < 1e-12 and abs(FV(v_f, a_f)) < 1e-10 and 1.0 < a_f < 2.0
    t = Tissue.homogeneous(L=4, n_p=2, controlled=True)
    br = follow_fixed_point(t, 1.0, 0.0, 3.0, cell, VT, max_step=0.1, min_step=1e-7)
    assert br.status == "fold"
    assert br.points[-1].alpha == pytest.approx(a_f, abs=1e-5)
    assert br.points[-1].V.mean() == pytest.approx(v_f, abs=1e-2)  # V ~ sqrt(alpha - alpha_f) near a fold
    r = linear_critical_gain(t, 1.0, cell, alpha_max=3.0, tol=1e-5)
    assert r.crossing == "fold"
    assert r.alpha_lin == pytest.approx(a_f, abs=1e-4)
