"""The physics of Eq. (1), written once: the compiled drift and the terms the analytic side uses.

Two forms of the same right-hand side live here and nowhere else:

* :func:`drift`, a scalar function Numba compiles and the kernels (:mod:`myometrium.kernels`) inline
  into the RK4 integrator, the noise and the delay buffer;
* the terms of Eq. (1) as plain arithmetic (:func:`cubic`, :func:`f_V`, :func:`recovery`,
  :func:`passive_drift`, :func:`passive_rest`, the control law :func:`control_drift`, its rest
  value :func:`control_rest` and its partial derivatives :func:`control_partials`), which the
  analytic modules (:mod:`.cell`, :mod:`.meanfield`, :mod:`.delay`, :mod:`.stability`, the slow
  passage theory and its reference integrators) call instead of retyping Eq. (1). They use only
  ``+ - * /`` and integer literals, so they accept Python floats, NumPy arrays (broadcasting) and
  :class:`decimal.Decimal` alike.

The two forms are tied by ``tests/test_equations.py``: the analytic Jacobians of :mod:`.cell`,
:mod:`.meanfield`, :mod:`.delay` and :mod:`.stability` are compared with central finite differences
of :func:`drift` itself. A control law changed in :func:`drift` but not in the terms below (or
not in the Jacobians built from them) fails there.

The control law is linear, d mu/dt = gamma (alpha r - mu) with r = V(t - tau) - V_T. The fixed-point
polynomial :func:`rest_polynomial` needs the law's rest value mu*(V) to be a polynomial in V; the
linear law gives degree 1.

Per-site control (:class:`~myometrium.params.ControlMapParams`). At site i the law is

    d mu_i/dt = c_i gamma (alpha(t) s_i(t) r_i - mu_i)      outside a refractory interval,
    d mu_i/dt = 0                                          inside one,

with s_i(t) = s_i (the gain sensitivity, alpha_i = alpha s_i of the paper's remark after Eq. 2)
before the site's release time t_i and s_i(t) = 0 from it on, so that a released site's mu relaxes
to zero, mu_i(t) = mu_i(t_i) exp(-c_i gamma (t - t_i)). A refractory interval of length t_r opens
when V_i crosses V_r upward. The kernels hand :func:`drift` the site's effective gain alpha s_i(t)
as ``alpha`` and its effective rate (c_i gamma, or 0 inside a refractory interval) as ``cg``;
release and crossings are switched at step boundaries (:mod:`myometrium.kernels.control`). With the
defaults (s_i = 1, t_i = inf, t_r = 0) alpha * 1.0 is alpha exactly and every result keeps its bits.

References
----------
Ferro, Somazzi & Sornette, Eq. (1), Eq. (4) and SI Eqs. (A2)-(A3); cell kinetics of Singh et al.
(2012).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .._numerics import fma
from ..params import CellParams, ControlParams, NoiseParams, TissueParams

# Indices of the packed parameter record handed to kernels (one float64 array instead of many
# positional scalars).
P_A, P_OMEGA, P_EPS, P_K, P_VPR, P_CR, P_D, P_GAMMA, P_VT, P_DT, P_SIGMA, P_VMAX = range(12)
N_PARAMS = 12


def pack_params(
    cell: CellParams, tissue: TissueParams, control: ControlParams, noise: NoiseParams, dt: float, vmax: float
) -> np.ndarray:
    """Pack the scalar parameters into the record the kernels read."""
    p = np.empty(N_PARAMS)
    p[P_A], p[P_OMEGA], p[P_EPS] = cell.A, cell.omega, cell.eps
    p[P_K], p[P_VPR], p[P_CR] = cell.K, cell.VpR, cell.Cr
    p[P_D], p[P_GAMMA], p[P_VT] = tissue.D, control.gamma, control.VT
    p[P_DT], p[P_SIGMA], p[P_VMAX] = dt, noise.sigma, vmax
    return p


@njit(inline="always", cache=True)
def drift(V, g, Vp, mu, lap, npc, cg, alpha, r, prm):
    """Right-hand side of Eq. (1) at one site.

    ``lap`` is the discrete Laplacian (sum of the four neighbours minus 4V), ``r`` the measured
    error V(t - tau) - V_T, ``npc`` = n_p C_r the site's passive coupling and ``cg`` = c gamma its
    control rate (c = 1 in C, 0 outside; the engine stores both products per site). ``alpha`` is
    the site's effective gain alpha s_i(t) and ``cg`` is 0 inside a refractory interval (the
    per-site law of the module docstring).
    Returns (dV, dg, dVp, dmu) of

        dV  = A V (V - omega)(1 - V) - g + n_p C_r (Vp - V) + D lap - mu
        dg  = eps (V - g)
        dVp = K (V_p^R - Vp) - C_r (Vp - V)
        dmu = c gamma (alpha r - mu)

    evaluated as: dV = (cubic - (g + mu)) + (D lap + n_p C_r (Vp - V)) with cubic = V (V (A (1 + omega)
    - A V) - A omega) (Horner; two independent chains, for instruction-level parallelism), dVp =
    K V_p^R - (K + C_r) Vp + C_r V, with the multiply-adds as exact IEEE fused multiply-adds (:func:`myometrium._numerics.fma`;
    deterministic, not fast-math). This halves the additions, which bound the kernels' speed; the
    results differ from the textbook order (``myometrium.reference``) only by round-off (tests:
    < 1e-10 over 1,000 steps).
    """
    A = prm[P_A]
    Cr = prm[P_CR]
    K = prm[P_K]
    cubic = V * fma(V, fma(-A, V, A * (1.0 + prm[P_OMEGA])), -A * prm[P_OMEGA])
    dV = (cubic - (g + mu)) + fma(prm[P_D], lap, npc * (Vp - V))
    dg = prm[P_EPS] * (V - g)
    dVp = fma(Cr, V, fma(-(K + Cr), Vp, K * prm[P_VPR]))
    dmu = cg * fma(alpha, r, -mu)
    return dV, dg, dVp, dmu


# --------------------------------------------------------------------------- terms of Eq. (1)
# Each is written in the textbook order of Eq. (1); the compiled drift above reorders the same
# terms for speed (fused multiply-adds), which changes results only by round-off.


def cubic(V, A: float = 3.0, omega: float = 0.2):
    """The active cell's excitable term A V (V - omega)(1 - V) (Eq. 1, first line)."""
    return A * V * (V - omega) * (1 - V)


def f_V(V, A: float = 3.0, omega: float = 0.2):
    """f_V(V) = d/dV of :func:`cubic` = A (-3 V^2 + 2 (1 + omega) V - omega) (SI Eq. A2).

    V^2 is formed as V * V, not V**2: for Python floats ``**`` calls pow(), which is not always
    correctly rounded (NumPy squares exactly, so for arrays the two agree).
    """
    return A * (-3 * (V * V) + 2 * (1 + omega) * V - omega)


def cubic_taylor(V0, omega: float = 0.2):
    """Taylor coefficients (f1, f2) of the cubic about V0 per unit A::

        cubic(V0 + u) = cubic(V0) + A (f1 u + f2 u^2 - u^3),
        f1 = -3 V0^2 + 2 (1 + omega) V0 - omega,   f2 = 1 + omega - 3 V0,

    exact (the cubic has no higher terms); A f1 is f_V(V0) up to rounding. f1 is evaluated as
    ((-3 V0) V0 + ...), an order the reference integrators of :mod:`myometrium.reference_mp` are
    fixed to: their round-off is what they measure (Fig. 3b/3c), so it must not move.
    """
    f1 = -3 * V0 * V0 + 2 * (1 + omega) * V0 - omega
    f2 = 1 + omega - 3 * V0
    return f1, f2


def cubic_coefficients(A: float = 3.0, omega: float = 0.2) -> np.ndarray:
    """Coefficients of :func:`cubic` in increasing powers of V: (0, -A omega, A (1 + omega), -A)."""
    return np.array([0.0, -(A * omega), A * (1.0 + omega), -A])


def recovery(V, g, eps: float = 0.08):
    """dg/dt = eps (V - g) (Eq. 1, second line)."""
    return eps * (V - g)


def passive_drift(V, Vp, K: float = 0.25, VpR: float = 1.5, Cr: float = 1.0):
    """dVp/dt = K (V_p^R - Vp) - C_r (Vp - V) (Eq. 1, third line)."""
    return K * (VpR - Vp) - Cr * (Vp - V)


def passive_rest(V, K: float = 0.25, VpR: float = 1.5, Cr: float = 1.0):
    """The passive cell's rest potential beside an active cell held at V: (K V_p^R + C_r V)/(K + C_r).

    V_p^R (broadcast to V's shape) when K + C_r = 0: nothing moves Vp then, it keeps its rest value.
    """
    if K + Cr > 0:
        return (K * VpR + Cr * V) / (K + Cr)
    return VpR * np.ones_like(V)


def passive_conductance(K: float = 0.25, Cr: float = 1.0) -> float:
    """Effective leak Ct = K C_r / (K + C_r) of one passive cell at rest (Eq. 4); 0 when K + C_r = 0."""
    s = K + Cr
    return K * Cr / s if s > 0 else 0.0


def voltage_drift(V, g, Vp, mu, npc, A: float = 3.0, omega: float = 0.2):
    """dV/dt of one active cell without diffusion: cubic - g + n_p C_r (Vp - V) - mu (Eq. 1).

    ``npc`` is the product n_p C_r; the diffusive (or mean-field) coupling is added by the caller.
    """
    return cubic(V, A, omega) - g + npc * (Vp - V) - mu


def control_drift(V_delayed, mu, alpha, gamma: float = 1.0, VT: float = 0.0):
    """The control law d mu/dt = gamma (alpha (V(t - tau) - V_T) - mu) (Eq. 1, last line; SI Eq. A4)."""
    return gamma * (alpha * (V_delayed - VT) - mu)


def control_rest(V, alpha, VT: float = 0.0):
    """The control law's rest value mu*(V) (d mu/dt = 0 with V(t - tau) = V): alpha (V - V_T)."""
    return alpha * (V - VT)


def control_rest_polynomial(alpha: float, VT: float = 0.0) -> np.ndarray:
    """:func:`control_rest` as coefficients in increasing powers of V: (-alpha V_T, alpha)."""
    return np.array([-(alpha * VT), alpha])


def control_rest_slope(alpha):
    """d mu*/dV of :func:`control_rest`: alpha."""
    return alpha


def control_partials(alpha, gamma: float = 1.0):
    """(d/dV(t - tau), d/dmu) of :func:`control_drift`: (gamma alpha, -gamma) (SI Eq. A3's last row).

    With a delay the first entry multiplies the delayed perturbation (SI Eq. A5).
    """
    return gamma * alpha, -gamma


def rest_polynomial(alpha: float, cell: CellParams, n_p: float, VT: float = 0.0) -> np.ndarray:
    """Coefficients (increasing powers) of the V* equation of Eq. (4)::

        G(V) - mu*(V) = 0,   G(V) = cubic(V) - V + n_p Ct (V_p^R - V),

    with the leak -V of g* = V*, Ct of :func:`passive_conductance` and mu*(V) of
    :func:`control_rest_polynomial`. At alpha = 0 it is G itself.
    """
    ct = passive_conductance(cell.K, cell.Cr)
    g = cubic_coefficients(cell.A, cell.omega)
    g = g + np.array([0.0, -1.0, 0.0, 0.0])
    g = g + np.array([n_p * ct * cell.VpR, -(n_p * ct), 0.0, 0.0])
    mu = control_rest_polynomial(alpha, VT)
    return g - np.concatenate([mu, np.zeros(len(g) - len(mu))])
