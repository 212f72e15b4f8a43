"""The two-cell heterogeneous mean-field model (SI, "Two-cell heterogeneous mean-field model").

A "controlled" unit 1 and a "free" unit 2, each an active cell with n_p passive cells, coupled
diffusively with the effective weights D (1 - n_c) (what unit 1 feels from the free bulk) and
D n_c (what unit 2 feels from the controlled bulk). State (7 variables)::

    x = (V1, g1, Vp1, mu1, V2, g2, Vp2)

    dV1  = A V1 (V1 - omega)(1 - V1) - g1 + n_p C_r (Vp1 - V1) - mu1 + D (1 - n_c)(V2 - V1)
    dg1  = eps (V1 - g1)
    dVp1 = K (VpR - Vp1) - C_r (Vp1 - V1)
    dmu1 = gamma (alpha (V1 - V_T) - mu1)
    dV2  = A V2 (V2 - omega)(1 - V2) - g2 + n_p C_r (Vp2 - V2) + D n_c (V1 - V2)
    dg2  = eps (V2 - g2)
    dVp2 = K (VpR - Vp2) - C_r (Vp2 - V2)

(The SI writes the excitation threshold as eta; it is the omega of Eq. 1. V_T = 0 in the SI.)

The right-hand side is assembled from the terms of :mod:`myometrium.model.equations`. The
fixed-point polynomials substitute the linear control law's rest value mu1* = alpha (V1 - V_T)
(:func:`~myometrium.model.equations.control_rest`); ``tests/test_equations.py`` checks them and the
Jacobian against the compiled drift.

Which n_p the units carry is not stated in the paper. We expose it; the analysis layer defaults to
the mean passive load f = 0.7 (see :mod:`myometrium.analysis.meanfield`).

References
----------
Ferro, Somazzi & Sornette, SI Eq. (A8) and Sec. "Robust control onset estimator".
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as P

from ..errors import ParameterError
from ..params import CellParams
from ..validate import finite_real
from . import equations as eq
from .cell import _real_roots, f_V

__all__ = ["N_VARS", "controlled_fixed_point", "fixed_points", "jacobian", "rhs"]

N_VARS = 7
_DEFAULT_CELL = CellParams()


def _check(D: float, nc: float) -> None:
    finite_real("D", D, lo=0.0)
    finite_real("n_c", nc, lo=0.0, hi=1.0, allowed="in [0, 1]")


def rhs(
    state,
    alpha: float,
    D: float,
    nc: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 0.7,
    gamma: float = 1.0,
    VT: float = 0.0,
) -> np.ndarray:
    """Right-hand side of SI Eq. (A8) for states of shape (..., 7)."""
    x = np.asarray(state, dtype=float)
    if x.shape[-1] != N_VARS:
        raise ParameterError("state", "an array whose last axis has length 7", x.shape)
    V1, g1, Vp1, mu1, V2, g2, Vp2 = np.moveaxis(x, -1, 0)
    c = cell
    npc = n_p * c.Cr
    out = np.stack(
        [
            eq.voltage_drift(V1, g1, Vp1, mu1, npc, c.A, c.omega) + D * (1.0 - nc) * (V2 - V1),
            eq.recovery(V1, g1, c.eps),
            eq.passive_drift(V1, Vp1, c.K, c.VpR, c.Cr),
            eq.control_drift(V1, mu1, alpha, gamma, VT),
            eq.voltage_drift(V2, g2, Vp2, 0.0, npc, c.A, c.omega) + D * nc * (V1 - V2),
            eq.recovery(V2, g2, c.eps),
            eq.passive_drift(V2, Vp2, c.K, c.VpR, c.Cr),
        ],
        axis=-1,
    )
    return out


def _G_poly(cell: CellParams, n_p: float) -> np.ndarray:
    """G(V) as coefficients in increasing powers: Eq. (4)'s polynomial without control."""
    return eq.rest_polynomial(0.0, cell, n_p)


def _full_state(V1, V2, alpha, cell, VT):
    c = cell

    def vp(V):
        return eq.passive_rest(V, c.K, c.VpR, c.Cr)

    return np.stack([V1, V1, vp(V1), eq.control_rest(V1, alpha, VT), V2, V2, vp(V2)], axis=-1)


def fixed_points(
    alpha: float,
    D: float,
    nc: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 0.7,
    VT: float = 0.0,
) -> np.ndarray:
    """All fixed points of SI Eq. (A8), shape (k, 7), sorted by V1.

    At rest g_i = V_i, Vp_i = (K VpR + C_r V_i)/(K + C_r), mu1 = alpha (V1 - V_T), and (V1, V2) solve

        G(V1) - alpha (V1 - V_T) + D (1 - n_c)(V2 - V1) = 0,    G(V2) + D n_c (V1 - V2) = 0.

    For D n_c > 0 the second gives V1 = V2 - G(V2)/(D n_c), a cubic in V2; substituting into the first
    leaves one polynomial of degree 9 in V2, whose real roots are all the fixed points. For D n_c = 0
    the free unit is uncoupled: V2 solves G(V2) = 0 and V1 a cubic for each V2.
    (For the paper's A, omega, G' < 0 everywhere, the 2x2 Jacobian of these equations is a P-matrix
    and the fixed point is unique.)
    """
    _check(D, nc)
    g = _G_poly(cell, n_p)
    a, b = D * (1.0 - nc), D * nc
    if b > 0:
        v1 = P.polysub(np.array([0.0, 1.0]), g / b)  # V1(V2)
        gv1 = _compose(g, v1)
        poly = P.polysub(gv1, alpha * P.polysub(v1, [VT]))
        poly = P.polyadd(poly, a * P.polysub(np.array([0.0, 1.0]), v1))
        V2 = _real_roots(P.polytrim(poly, 0.0))
        V1 = P.polyval(V2, v1)
    else:
        V1s, V2s = [], []
        for v2 in _real_roots(g):
            poly = P.polysub(g, alpha * np.array([-VT, 1.0]))
            poly = P.polyadd(poly, a * np.array([v2, -1.0]))
            for v1 in _real_roots(poly):
                V1s.append(v1)
                V2s.append(v2)
        V1, V2 = np.array(V1s), np.array(V2s)
    order = np.argsort(V1)
    return _full_state(V1[order], V2[order], alpha, cell, VT)


def _compose(outer: np.ndarray, inner: np.ndarray) -> np.ndarray:
    """Coefficients of outer(inner(x)) (both in increasing powers), by Horner's scheme."""
    out = np.array([outer[-1]])
    for coef in outer[-2::-1]:
        out = P.polyadd(P.polymul(out, inner), [coef])
    return out


def controlled_fixed_point(
    alpha: float,
    D: float,
    nc: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 0.7,
    VT: float = 0.0,
) -> np.ndarray:
    """The fixed point with V1 closest to V_T (unique for the paper's parameters), shape (7,)."""
    fps = fixed_points(alpha, D, nc, cell, n_p, VT)
    return fps[int(np.argmin(np.abs(fps[:, 0] - VT)))]


def controlled_fixed_points(
    alphas,
    D: float,
    nc: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 0.7,
    VT: float = 0.0,
) -> np.ndarray:
    """:func:`controlled_fixed_point` for many gains at once, shape (n, 7).

    For D n_c > 0 the degree-9 polynomial of :func:`fixed_points` is E0(V2) + alpha E1(V2) with
    alpha-independent E0, E1, so all gains are solved by one batched companion-matrix eigenvalue
    call (then Newton-polished); otherwise this loops over :func:`controlled_fixed_point`.
    """
    _check(D, nc)
    a_arr = np.atleast_1d(np.asarray(alphas, dtype=float)).ravel()
    g = _G_poly(cell, n_p)
    a, b = D * (1.0 - nc), D * nc
    if b <= 0:
        return np.array([controlled_fixed_point(float(x), D, nc, cell, n_p, VT) for x in a_arr])
    x = np.array([0.0, 1.0])
    v1 = P.polysub(x, g / b)
    e0 = P.polyadd(_compose(g, v1), a * P.polysub(x, v1))
    e1 = -P.polysub(v1, [VT])
    deg = len(e0) - 1
    e1 = np.concatenate([e1, np.zeros(deg + 1 - len(e1))])
    coef = e0[None, :] + a_arr[:, None] * e1[None, :]  # (n, deg + 1), increasing powers
    lead = coef[:, -1:]
    comp = np.zeros((a_arr.size, deg, deg))
    comp[:, 0, :] = -(coef[:, -2::-1] / lead)
    comp[:, np.arange(1, deg), np.arange(0, deg - 1)] = 1.0
    r = np.linalg.eigvals(comp)
    scale = np.maximum(1.0, np.abs(r).max(axis=1, keepdims=True))
    real = np.abs(r.imag) <= 1e-6 * scale
    V2c = r.real
    V1c = P.polyval(V2c, v1)
    dist = np.where(real, np.abs(V1c - VT), np.inf)
    V2 = V2c[np.arange(a_arr.size), np.argmin(dist, axis=1)]
    for _ in range(4):  # Newton polish of each selected root on its own polynomial (row-wise Horner)
        f = np.zeros_like(V2)
        d = np.zeros_like(V2)
        for k in range(deg, -1, -1):
            d = d * V2 + f
            f = f * V2 + coef[:, k]
        V2 = np.where(d != 0, V2 - f / np.where(d != 0, d, 1.0), V2)
    V1 = P.polyval(V2, v1)
    return _full_state(V1, V2, a_arr, cell, VT)


def jacobian(
    state,
    alpha: float,
    D: float,
    nc: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 0.7,
    gamma: float = 1.0,
) -> np.ndarray:
    """Analytic 7x7 Jacobian of SI Eq. (A8) at ``state`` (shape (..., 7) -> (..., 7, 7))."""
    x = np.asarray(state, dtype=float)
    V1, V2 = x[..., 0], x[..., 4]
    c = cell
    a, b = D * (1.0 - nc), D * nc
    J = np.zeros(V1.shape + (N_VARS, N_VARS))
    J[..., 0, 0] = f_V(V1, c) - n_p * c.Cr - a
    J[..., 0, 1] = -1.0
    J[..., 0, 2] = n_p * c.Cr
    J[..., 0, 3] = -1.0
    J[..., 0, 4] = a
    J[..., 1, 0] = c.eps
    J[..., 1, 1] = -c.eps
    J[..., 2, 0] = c.Cr
    J[..., 2, 2] = -(c.K + c.Cr)
    J[..., 3, 0], J[..., 3, 3] = eq.control_partials(alpha, gamma)
    J[..., 4, 4] = f_V(V2, c) - n_p * c.Cr - b
    J[..., 4, 5] = -1.0
    J[..., 4, 6] = n_p * c.Cr
    J[..., 4, 0] = b
    J[..., 5, 4] = c.eps
    J[..., 5, 5] = -c.eps
    J[..., 6, 4] = c.Cr
    J[..., 6, 6] = -(c.K + c.Cr)
    return J


