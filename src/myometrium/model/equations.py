"""The physics of Eq. (1), written once as scalar functions that Numba compiles.

The kernels (:mod:`myometrium.kernels`) build the RK4 integrator, the noise and the delay buffer
from these functions; analysis code (fixed points, Jacobians) uses the same formulas in NumPy.

References
----------
Ferro, Somazzi & Sornette, Eq. (1); cell kinetics of Singh et al. (2012).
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
    control rate (c = 1 in C, 0 outside; the engine stores both products per site).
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


def f_V(V, A: float = 3.0, omega: float = 0.2):
    """d/dV of the cubic A V (V - omega)(1 - V) (SI Eq. A2)."""
    return A * (-3.0 * V**2 + 2.0 * (1.0 + omega) * V - omega)
