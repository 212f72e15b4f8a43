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
def drift(V, g, Vp, mu, lap, n_p, ctrl, alpha, r, prm):
    """Right-hand side of Eq. (1) at one site.

    ``lap`` is the discrete Laplacian (sum of the four neighbours minus 4V), ``r`` the measured
    error V(t - tau) - V_T, ``ctrl`` the site's control weight (1 in C, 0 outside).
    Returns (dV, dg, dVp, dmu).
    """
    A = prm[P_A]
    Cr = prm[P_CR]
    dV = A * V * (V - prm[P_OMEGA]) * (1.0 - V) - g + n_p * Cr * (Vp - V) + prm[P_D] * lap - mu
    dg = prm[P_EPS] * (V - g)
    dVp = prm[P_K] * (prm[P_VPR] - Vp) - Cr * (Vp - V)
    dmu = ctrl * prm[P_GAMMA] * (alpha * r - mu)
    return dV, dg, dVp, dmu


def f_V(V, A: float = 3.0, omega: float = 0.2):
    """d/dV of the cubic A V (V - omega)(1 - V) (SI Eq. A2)."""
    return A * (-3.0 * V**2 + 2.0 * (1.0 + omega) * V - omega)
