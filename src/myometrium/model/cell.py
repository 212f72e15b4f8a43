"""The single controlled cell: right-hand side, fixed points, Jacobian, characteristic polynomial.

The isolated cell of Eq. (3) (the lattice of Eq. 1 with D = 0 and no noise) has state
``(V, g, Vp, mu)``::

    dV/dt  = A V (V - omega)(1 - V) - g + n_p C_r (Vp - V) - mu
    dg/dt  = eps (V - g)
    dVp/dt = K (VpR - Vp) - C_r (Vp - V)
    dmu/dt = gamma (alpha (V(t - tau) - V_T) - mu)

``n_p`` may be any real >= 0 here (the lattice draws integers; the mean-field units and the
(C_r, n_p) diagram of Fig. A1 use real values).

At a fixed point g* = V*, mu* = alpha (V* - V_T), (K + C_r) Vp* = K VpR + C_r V*, and V* is a real
root of the cubic of Eq. (4) (the paper's V* equation)::

    G(V) - alpha (V - V_T) = 0,   G(V) = A V (V - omega)(1 - V) - V + n_p Ct (VpR - V),
    Ct = K C_r / (K + C_r).

Equation numbers follow LaTeX's numbering of the paper source: main text (1) lattice, (2) bimodal
gains, (3) isolated cell, (4) V* equation, (5) f_o, (6) mu_bar, (7) the ramp alpha(t), (8) the
integral balance; SI (A1) isolated cell, (A2) f_V, (A3) Jacobian, (A4) delayed control, (A5)
linearised DDE, (A6) characteristic equation, (A7) Hopf conditions, (A8) two-cell mean field.

References
----------
Ferro, Somazzi & Sornette, Eqs. (3)-(4) and the steady-state error estimate of Sec. 3.1;
SI Eq. (A1) (isolated cell), Eq. (A2) (f_V) and Eq. (A3) (Jacobian).
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as P

from ..errors import ParameterError, UnsupportedModelError
from ..params import CellParams
from ..validate import finite_real
from . import equations as eq

__all__ = [
    "G",
    "G_prime",
    "char_poly",
    "char_poly_split",
    "controlled_fixed_point",
    "controlled_fixed_points",
    "f_V",
    "fixed_points",
    "jacobian",
    "rhs",
    "steady_state_error",
]

_DEFAULT_CELL = CellParams()


def _check_np(n_p: float) -> float:
    return finite_real("n_p", n_p, lo=0.0)


def _check_gamma(gamma: float) -> float:
    return finite_real("gamma", gamma, lo=0.0, strict=True)


def _check_alpha(alpha: float) -> float:
    return finite_real("alpha", alpha)


def f_V(V, cell: CellParams = _DEFAULT_CELL):
    """f_V(V) = A (-3 V^2 + 2 (1 + omega) V - omega) (SI Eq. A2; :func:`.equations.f_V`)."""
    return eq.f_V(np.asarray(V, dtype=float), cell.A, cell.omega)


def _ct(cell: CellParams) -> float:
    """Effective passive coupling Ct = K C_r / (K + C_r) (Eq. 4); 0 when K + C_r = 0."""
    return eq.passive_conductance(cell.K, cell.Cr)


def G(V, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0):
    """G(V) = A V (V - omega)(1 - V) - V + n_p Ct (VpR - V) (Sec. 3.1)."""
    V = np.asarray(V, dtype=float)
    return eq.cubic(V, cell.A, cell.omega) - V + n_p * _ct(cell) * (cell.VpR - V)


def G_prime(V, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0):
    """G'(V) = f_V(V) - 1 - n_p Ct (Sec. 3.1)."""
    return f_V(V, cell) - 1.0 - n_p * _ct(cell)


def rhs(
    state,
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
    V_delayed=None,
) -> np.ndarray:
    """Right-hand side of Eq. (3) for states of shape ``(..., 4)`` = (V, g, Vp, mu).

    Built from the terms of :mod:`myometrium.model.equations`.

    Parameters
    ----------
    state : array_like, shape (..., 4)
    alpha, gamma, VT : control gain, control rate, target voltage.
    cell : CellParams
    n_p : float
        Number (real >= 0) of passive cells attached.
    V_delayed : array_like, optional
        V(t - tau) for the delayed control (SI Eq. A4); default: the current V (tau = 0).

    Returns
    -------
    numpy.ndarray, shape (..., 4)

    References
    ----------
    Paper Eq. (3); SI Eq. (A1) and the delayed law (A4).
    """
    x = np.asarray(state, dtype=float)
    if x.shape[-1] != 4:
        raise ParameterError("state", "an array whose last axis has length 4 (V, g, Vp, mu)", x.shape)
    V, g, Vp, mu = np.moveaxis(x, -1, 0)
    Vd = V if V_delayed is None else np.asarray(V_delayed, dtype=float)
    c = cell
    dV = eq.voltage_drift(V, g, Vp, mu, n_p * c.Cr, c.A, c.omega)
    dg = eq.recovery(V, g, c.eps)
    dVp = eq.passive_drift(V, Vp, c.K, c.VpR, c.Cr)
    dmu = eq.control_drift(Vd, mu, alpha, gamma, VT)
    return np.stack([dV, dg, dVp, dmu], axis=-1)


def _vstar_poly(alpha: float, cell: CellParams, n_p: float, VT: float) -> np.ndarray:
    """Coefficients (increasing powers) of G(V) - alpha (V - V_T), the cubic of Eq. (4)."""
    return eq.rest_polynomial(alpha, cell, n_p, VT)


def _real_roots(coef: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """Real roots of a polynomial (increasing powers), each polished by Newton steps, sorted."""
    r = P.polyroots(coef)
    scale = max(1.0, float(np.max(np.abs(r)))) if r.size else 1.0
    r = np.sort(r[np.abs(r.imag) <= tol * scale].real)
    d = P.polyder(coef)
    for _ in range(4):  # Newton polish: the companion-matrix roots carry ~1e-13 relative error
        dp = P.polyval(r, d)
        ok = dp != 0
        r = np.where(ok, r - P.polyval(r, coef) / np.where(ok, dp, 1.0), r)
    # a double root may appear twice after polishing; keep distinct values
    if r.size > 1:
        keep = np.concatenate([[True], np.diff(r) > 1e-10 * scale])
        r = r[keep]
    return r


def _state_from_V(V: np.ndarray, alpha, cell: CellParams, VT: float) -> np.ndarray:
    """The rest state (V*, g*, Vp*, mu*) above each V*: g* = V*, Vp* the passive rest, mu* the law's."""
    V = np.asarray(V, dtype=float)
    Vp = eq.passive_rest(V, cell.K, cell.VpR, cell.Cr)
    return np.stack([V, V, Vp, eq.control_rest(V, alpha, VT)], axis=-1)


def fixed_points(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, VT: float = 0.0
) -> np.ndarray:
    """All fixed points (V*, g*, Vp*, mu*) of the controlled cell at gain ``alpha``.

    V* runs over every real root of the cubic of Eq. (4); the other coordinates follow from
    g* = V*, mu* = alpha (V* - V_T), (K + C_r) Vp* = K VpR + C_r V*.

    Returns
    -------
    numpy.ndarray, shape (k, 4), rows sorted by V*; k is 1 or 3 (for the paper's A = 3, omega = 0.2
    the cubic is strictly decreasing -- its derivative has negative discriminant -- so k = 1 for
    every alpha >= 0, n_p >= 0, C_r >= 0).

    References
    ----------
    Paper Eq. (4) and the relations above it.
    """
    alpha = _check_alpha(alpha)
    n_p = _check_np(n_p)
    V = _real_roots(_vstar_poly(alpha, cell, n_p, float(VT)))
    return _state_from_V(V, alpha, cell, float(VT))


def controlled_fixed_point(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, VT: float = 0.0
) -> np.ndarray:
    """The fixed point the control acts on: the one with V* closest to V_T.

    For the paper's parameters the fixed point is unique (see :func:`fixed_points`); where several
    exist (other A, omega) we take the one nearest the target, the branch that the control creates
    and keeps (it is the only one left as alpha -> infinity). Shape (4,). Computed by
    :func:`controlled_fixed_points` (the same roots as :func:`fixed_points`, faster).
    """
    return controlled_fixed_points(_check_alpha(alpha), cell, n_p, VT)[0]


def controlled_fixed_points(
    alphas, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, VT: float = 0.0
) -> np.ndarray:
    """:func:`controlled_fixed_point` for many gains at once, shape (n, 4).

    The cubics' roots come from batched companion-matrix eigenvalues and are Newton-polished, so
    the result equals the scalar function's to rounding.
    """
    a = np.atleast_1d(np.asarray(alphas, dtype=float)).ravel()
    n_p = _check_np(n_p)
    # Eq. (4) for every gain: G minus the control law's rest polynomial, made monic
    # (V^3 + b2 V^2 + b1 V + b0)
    g0 = eq.rest_polynomial(0.0, cell, n_p, VT)
    mu = eq.control_rest_polynomial(a, VT)
    if len(mu) > 2:  # the companion matrix below is that of a cubic
        raise UnsupportedModelError("controlled_fixed_points needs a control law whose rest value is linear in V")
    lead = g0[3]
    b2 = np.full_like(a, g0[2] / lead)
    b1 = (g0[1] - mu[1]) / lead
    b0 = (g0[0] - mu[0]) / lead
    comp = np.zeros((a.size, 3, 3))
    comp[:, 0, :] = -np.stack([b2, b1, b0], axis=-1)
    comp[:, 1, 0] = 1.0
    comp[:, 2, 1] = 1.0
    r = np.linalg.eigvals(comp)
    scale = np.maximum(1.0, np.abs(r).max(axis=1, keepdims=True))
    real = np.abs(r.imag) <= 1e-7 * scale
    dist = np.where(real, np.abs(r.real - VT), np.inf)
    V = r.real[np.arange(a.size), np.argmin(dist, axis=1)]
    for _ in range(4):
        f = ((V + b2) * V + b1) * V + b0
        d = (3.0 * V + 2.0 * b2) * V + b1
        V = np.where(d != 0, V - f / np.where(d != 0, d, 1.0), V)
    return _state_from_V(V, a, cell, VT)


def jacobian(
    state,
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
) -> np.ndarray:
    """Analytic Jacobian of Eq. (3) at ``state`` (tau = 0), SI Eq. (A3)::

        [[f_V(V) - n_p C_r, -1,   n_p C_r,    -1    ],
         [eps,              -eps, 0,          0     ],
         [C_r,              0,    -(K + C_r), 0     ],
         [gamma alpha,      0,    0,          -gamma]]

    ``state`` may have shape (..., 4); the result has shape (..., 4, 4). Only V enters.
    """
    x = np.asarray(state, dtype=float)
    V = x[..., 0]
    c = cell
    J = np.zeros(V.shape + (4, 4))
    J[..., 0, 0] = f_V(V, c) - n_p * c.Cr
    J[..., 0, 1] = -1.0
    J[..., 0, 2] = n_p * c.Cr
    J[..., 0, 3] = -1.0
    J[..., 1, 0] = c.eps
    J[..., 1, 1] = -c.eps
    J[..., 2, 0] = c.Cr
    J[..., 2, 2] = -(c.K + c.Cr)
    J[..., 3, 0], J[..., 3, 3] = eq.control_partials(alpha, gamma)
    return J


def char_poly_split(
    V: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """The two polynomials (increasing powers of lambda) with det(lambda I - J) = P0 + alpha R.

    J is arrowhead-shaped (the V row and column plus a diagonal), so its characteristic polynomial
    follows in closed form without any eigenvalue solver::

        P0(l) = (l - a)(l + eps)(l + c)(l + gamma) + eps (l + c)(l + gamma) - n_p C_r^2 (l + eps)(l + gamma)
        R(l)  = gamma (l + eps)(l + c),     a = f_V(V) - n_p C_r,  c = K + C_r.

    With the delayed control of SI Eq. (A4) the characteristic function of the linearised DDE is
    P0(l) + alpha e^{-l tau} R(l) (SI Eq. A6): only the V -> mu entry carries the delay.

    The control law's partials (:func:`.equations.control_partials`) give the mu row: gamma is
    minus d(dmu/dt)/dmu, and the split into P0 + alpha R needs d(dmu/dt)/dV to be alpha times a
    constant (gamma), which holds for the linear law.
    """
    c = cell
    a = float(f_V(V, c)) - n_p * c.Cr
    per_alpha, mu_mu = eq.control_partials(1.0, gamma)
    le = np.array([c.eps, 1.0])
    lc = np.array([c.K + c.Cr, 1.0])
    lg = np.array([-mu_mu, 1.0])
    la = np.array([-a, 1.0])
    p0 = P.polymul(P.polymul(la, le), P.polymul(lc, lg))
    p0 = P.polyadd(p0, c.eps * P.polymul(lc, lg))
    p0 = P.polysub(p0, n_p * c.Cr**2 * P.polymul(le, lg))
    r = per_alpha * P.polymul(le, lc)
    return p0, r


def char_poly(
    state, alpha, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0
) -> np.ndarray:
    """Coefficients (1, a1, a2, a3, a4) of det(lambda I - J) = l^4 + a1 l^3 + a2 l^2 + a3 l + a4.

    Closed form of :func:`char_poly_split` expanded by hand: with s = (-a, eps, c, gamma),
    a = f_V(V) - n_p C_r, c = K + C_r, and e_k the elementary symmetric polynomials of s,

        a1 = e1
        a2 = e2 + eps - n_p C_r^2 + gamma alpha
        a3 = e3 + eps (c + gamma) - n_p C_r^2 (eps + gamma) + gamma alpha (eps + c)
        a4 = e4 + eps c gamma - n_p C_r^2 eps gamma + gamma alpha eps c

    Vectorised: ``state`` of shape (..., 4) and ``alpha`` broadcastable give (..., 5). Used by the
    Routh--Hurwitz test of SI A1. The mu row comes from :func:`.equations.control_partials`
    (gamma alpha and -gamma for the linear law).
    """
    x = np.asarray(state, dtype=float)
    V = x[..., 0]
    alpha = np.asarray(alpha, dtype=float)
    c_ = cell
    a = f_V(V, c_) - n_p * c_.Cr
    ga, mu_mu = eq.control_partials(alpha, gamma)
    eps, c, g = c_.eps, c_.K + c_.Cr, -mu_mu
    s1, s2, s3, s4 = -a, eps, c, g
    e1 = s1 + s2 + s3 + s4
    e2 = s1 * s2 + s1 * s3 + s1 * s4 + s2 * s3 + s2 * s4 + s3 * s4
    e3 = s1 * s2 * s3 + s1 * s2 * s4 + s1 * s3 * s4 + s2 * s3 * s4
    e4 = s1 * s2 * s3 * s4
    q = n_p * c_.Cr**2
    a1 = e1
    a2 = e2 + eps - q + ga
    a3 = e3 + eps * (c + g) - q * (eps + g) + ga * (eps + c)
    a4 = e4 + eps * c * g - q * eps * g + ga * eps * c
    a1, a2, a3, a4 = np.broadcast_arrays(a1, a2, a3, a4)
    return np.stack([np.ones_like(a1), a1, a2, a3, a4], axis=-1)


def steady_state_error(
    alpha,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    VT: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state error e = V* - V_T, exact and linearised, over gains ``alpha``.

    Returns
    -------
    exact : ndarray
        V* - V_T for the controlled fixed point (:func:`controlled_fixed_point`).
    linear : ndarray
        The estimate G(V_T) / (alpha - G'(V_T)) of Sec. 3.1 (NaN where alpha <= G'(V_T)).

    Both decay as O(1/alpha) at large alpha; e = 0 exactly when G(V_T) = 0.

    References
    ----------
    Paper, Sec. 3.1, steady-state error estimate below Eq. (4).
    """
    a = np.atleast_1d(np.asarray(alpha, dtype=float))
    exact = np.array([controlled_fixed_point(float(x), cell, n_p, VT)[0] - VT for x in a])
    g0 = float(G(VT, cell, n_p))
    g1 = float(G_prime(VT, cell, n_p))
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = np.where(a > g1, g0 / (a - g1), np.nan)
    if np.ndim(alpha) == 0:
        return exact[0], lin[0]
    return exact, lin
