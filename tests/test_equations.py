"""The analytic side against the compiled drift: one right-hand side for both (Eq. 1, SI A2-A8).

Every Jacobian the analytic modules use (single cell, delayed control, two-cell mean field, the
lattice modes of the RK4 step bound) is compared with central finite differences of
:func:`myometrium.model.equations.drift` -- the very function the kernels compile -- at random
states and parameters. A control law (or any term) changed in ``drift`` but not on the analytic
side fails here.

Tolerance: central differences with h = 1e-6. Eq. (1) is a cubic in V and linear in the rest, so
the truncation error is exactly A h^2 (<= 5e-12 for A <= 5) in the V column and 0 elsewhere; the
rounding error is ~ |f| 2^-53 / h ~ 1e-10 for the O(1) values here. 1e-8 leaves a factor 100.
"""

from __future__ import annotations

import decimal

import numpy as np
import pytest

from myometrium.model import cell as mc
from myometrium.model import delay as md
from myometrium.model import equations as eq
from myometrium.model import meanfield as mf
from myometrium.model.stability import mode_jacobian
from myometrium.params import CellParams, ControlParams, NoiseParams, TissueParams

H = 1e-6
ATOL = 1e-8


def _random_case(rng):
    cell = CellParams(
        A=rng.uniform(1.0, 5.0),
        omega=rng.uniform(0.05, 0.5),
        eps=rng.uniform(0.01, 0.5),
        K=rng.uniform(0.0, 1.0),
        VpR=rng.uniform(0.5, 2.0),
        Cr=rng.uniform(0.0, 2.5),
    )
    ctrl = ControlParams(gamma=rng.uniform(0.1, 3.0), VT=rng.uniform(-0.2, 0.3))
    D = rng.uniform(0.0, 2.0)
    prm = eq.pack_params(cell, TissueParams(L=4, D=D), ctrl, NoiseParams(), 0.1, 10.0)
    return cell, ctrl, D, prm, rng.uniform(0.0, 3.0), rng.uniform(0.0, 2.0)


def _fd(f, x, h=H):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def _cell_drift(x, r, n_p, alpha, cell, ctrl, prm):
    V, g, Vp, mu = x
    return np.array(eq.drift(V, g, Vp, mu, 0.0, n_p * cell.Cr, ctrl.gamma, alpha, r, prm))


@pytest.mark.parametrize("seed", range(6))
def test_single_cell_jacobian_and_rhs_match_the_compiled_drift(seed):
    rng = np.random.default_rng(seed)
    cell, ctrl, _, prm, n_p, alpha = _random_case(rng)
    for x in [rng.uniform(-0.3, 1.2, 4), mc.controlled_fixed_point(alpha, cell, n_p, ctrl.VT)]:
        # tau = 0: the measured error is r = V - V_T, so V enters twice
        Jfd = _fd(lambda s: _cell_drift(s, s[0] - ctrl.VT, n_p, alpha, cell, ctrl, prm), x)
        J = mc.jacobian(x, alpha, cell, n_p, ctrl.gamma)
        np.testing.assert_allclose(J, Jfd, rtol=0, atol=ATOL)
        # the right-hand sides agree to round-off (drift reorders the sums with fused multiply-adds)
        np.testing.assert_allclose(
            mc.rhs(x, alpha, cell, n_p, ctrl.gamma, ctrl.VT),
            _cell_drift(x, x[0] - ctrl.VT, n_p, alpha, cell, ctrl, prm),
            rtol=0,
            atol=1e-14,
        )


@pytest.mark.parametrize("seed", range(4))
def test_delay_matrices_split_the_drift_into_current_and_delayed_parts(seed):
    rng = np.random.default_rng(100 + seed)
    cell, ctrl, _, prm, n_p, alpha = _random_case(rng)
    x = rng.uniform(-0.3, 1.2, 4)
    Vd = rng.uniform(-0.3, 1.2)
    A0, A1 = md.delay_matrices(alpha, cell, n_p, ctrl.gamma, ctrl.VT, state=x)
    # A0: the current state with V(t - tau) held; A1: the delayed voltage alone (SI Eq. A5)
    A0fd = _fd(lambda s: _cell_drift(s, Vd - ctrl.VT, n_p, alpha, cell, ctrl, prm), x)
    a1 = _fd(lambda v: _cell_drift(x, v[0] - ctrl.VT, n_p, alpha, cell, ctrl, prm), [Vd])[:, 0]
    np.testing.assert_allclose(A0, A0fd, rtol=0, atol=ATOL)
    np.testing.assert_allclose(A1[:, 0], a1, rtol=0, atol=ATOL)
    np.testing.assert_array_equal(A1[:, 1:], 0.0)


def _meanfield_drift(x, nc, n_p, alpha, cell, ctrl, prm):
    """SI Eq. (A8) from the compiled drift: the coupling D (1 - n_c)(V2 - V1) enters as D * lap."""
    V1, g1, Vp1, mu1, V2, g2, Vp2 = x
    npc = n_p * cell.Cr
    u1 = eq.drift(V1, g1, Vp1, mu1, (1.0 - nc) * (V2 - V1), npc, ctrl.gamma, alpha, V1 - ctrl.VT, prm)
    u2 = eq.drift(V2, g2, Vp2, 0.0, nc * (V1 - V2), npc, 0.0, alpha, V2 - ctrl.VT, prm)
    return np.array([*u1, *u2[:3]])


@pytest.mark.parametrize("seed", range(4))
def test_meanfield_jacobian_and_rhs_match_the_compiled_drift(seed):
    rng = np.random.default_rng(200 + seed)
    cell, ctrl, D, prm, n_p, alpha = _random_case(rng)
    nc = rng.uniform(0.0, 1.0)
    for x in [rng.uniform(-0.3, 1.2, 7), mf.controlled_fixed_point(alpha, D, nc, cell, n_p, ctrl.VT)]:
        Jfd = _fd(lambda s: _meanfield_drift(s, nc, n_p, alpha, cell, ctrl, prm), x)
        J = mf.jacobian(x, alpha, D, nc, cell, n_p, ctrl.gamma)
        np.testing.assert_allclose(J, Jfd, rtol=0, atol=ATOL)
        np.testing.assert_allclose(
            mf.rhs(x, alpha, D, nc, cell, n_p, ctrl.gamma, ctrl.VT),
            _meanfield_drift(x, nc, n_p, alpha, cell, ctrl, prm),
            rtol=0,
            atol=1e-14,
        )


def _lattice_drift(X, n_p, c, alpha, cell, ctrl, prm):
    """Eq. (1) on an L x L periodic lattice from the compiled drift; X has shape (4, L, L)."""
    V = X[0]
    lap = np.roll(V, 1, 0) + np.roll(V, -1, 0) + np.roll(V, 1, 1) + np.roll(V, -1, 1) - 4.0 * V
    out = np.empty_like(X)
    L = V.shape[0]
    for i in range(L):
        for j in range(L):
            out[:, i, j] = eq.drift(
                X[0, i, j], X[1, i, j], X[2, i, j], X[3, i, j], lap[i, j],
                n_p * cell.Cr, c * ctrl.gamma, alpha, X[0, i, j] - ctrl.VT, prm,
            )
    return out


@pytest.mark.parametrize("c", [1.0, 0.0])
def test_step_bound_mode_jacobian_matches_the_lattice_drift(c):
    """On a homogeneous lattice state every Fourier mode v e_k is mapped by the lattice Jacobian to
    (J_mode(lambda_k) v) e_k, with lambda_k = -4 sin^2(pi k_x / L) - 4 sin^2(pi k_y / L)."""
    rng = np.random.default_rng(7)
    cell, ctrl, D, prm, n_p, alpha = _random_case(rng)
    L = 4
    x0 = rng.uniform(-0.2, 1.1, 4)
    X0 = np.broadcast_to(x0[:, None, None], (4, L, L)).copy()
    iy, ix = np.meshgrid(np.arange(L), np.arange(L), indexing="ij")
    for kx in range(L):
        for ky in range(L):
            e_k = np.cos(2 * np.pi * (kx * ix + ky * iy) / L)
            lam = -4 * np.sin(np.pi * kx / L) ** 2 - 4 * np.sin(np.pi * ky / L) ** 2
            v = rng.normal(size=4)
            direction = v[:, None, None] * e_k[None]
            # directional central difference of the lattice drift along v e_k
            jv = (
                _lattice_drift(X0 + H * direction, n_p, c, alpha, cell, ctrl, prm)
                - _lattice_drift(X0 - H * direction, n_p, c, alpha, cell, ctrl, prm)
            ) / (2 * H)
            Jm = mode_jacobian([x0[0]], [lam], cell, n_p, c * alpha, ctrl.gamma, D)[0, 0]
            if c == 0.0:
                # an uncontrolled site's mu never moves (its drift is 0); the bound keeps the decay
                # -gamma of the controlled law there, an extra stable eigenvalue that only makes the
                # bound more cautious. That entry is the only difference.
                assert Jm[3, 3] == -ctrl.gamma
                Jm = Jm.copy()
                Jm[3, 3] = 0.0
            np.testing.assert_allclose(jv, (Jm @ v)[:, None, None] * e_k[None], rtol=0, atol=ATOL * 10)


def test_terms_accept_decimal_arithmetic():
    """The NumPy terms use integer literals only, so the 100-digit reference integrators can call
    them with Decimals; at 50 digits they agree with float64 to float64 round-off."""
    cell = CellParams()
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        Vd = decimal.Decimal("0.123456789")
        A, om = decimal.Decimal(repr(cell.A)), decimal.Decimal(repr(cell.omega))
        assert float(eq.cubic(Vd, A, om)) == pytest.approx(eq.cubic(0.123456789, cell.A, cell.omega), rel=1e-15)
        assert float(eq.f_V(Vd, A, om)) == pytest.approx(eq.f_V(0.123456789, cell.A, cell.omega), rel=1e-15)


def test_fixed_point_polynomial_roots_are_rest_states_of_the_drift():
    rng = np.random.default_rng(3)
    for _ in range(5):
        cell, ctrl, _, prm, n_p, alpha = _random_case(rng)
        x = mc.controlled_fixed_point(alpha, cell, n_p, ctrl.VT)
        np.testing.assert_allclose(_cell_drift(x, x[0] - ctrl.VT, n_p, alpha, cell, ctrl, prm), 0.0, atol=1e-12)
