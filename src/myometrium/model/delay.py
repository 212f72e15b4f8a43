"""Linearisation of the single cell with delayed control (SI "Control in the presence of observation delay").

With d mu/dt = gamma (alpha (V(t - tau) - V_T) - mu) (SI Eq. A4) the perturbation
x = (dV, dg, dVp, dmu) of the fixed point obeys the linear DDE (SI Eq. A5)

    x'(t) = A0 x(t) + A1 x(t - tau),

where A0 is the Jacobian of SI Eq. (A3) with its gamma alpha entry removed and A1 holds only that
entry. Its characteristic function is (SI Eq. A6)

    Delta(lambda; tau) = det[lambda I - A0 - A1 e^{-lambda tau}] = P0(lambda) + alpha e^{-lambda tau} R(lambda),

with the polynomials P0, R of :func:`myometrium.model.cell.char_poly_split`. The fixed point does not
depend on tau.

References
----------
Ferro, Somazzi & Sornette, SI Eqs. (A4)-(A7).
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as P

from ..params import CellParams
from .cell import char_poly_split, controlled_fixed_point, jacobian

__all__ = ["characteristic_function", "characteristic_function_det", "delay_matrices"]

_DEFAULT_CELL = CellParams()


def delay_matrices(
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
    state=None,
) -> tuple[np.ndarray, np.ndarray]:
    """(A0, A1) of the linearised DDE (SI Eq. A5) at the controlled fixed point (or at ``state``)."""
    x = controlled_fixed_point(alpha, cell, n_p, VT) if state is None else np.asarray(state, dtype=float)
    J = jacobian(x, alpha, cell, n_p, gamma)
    A1 = np.zeros((4, 4))
    A1[3, 0] = J[3, 0]
    A0 = J.copy()
    A0[3, 0] = 0.0
    return A0, A1


def characteristic_function(
    lam,
    tau: float,
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
):
    """Delta(lambda; tau) = P0(lambda) + alpha e^{-lambda tau} R(lambda) (SI Eq. A6), vectorised in lambda."""
    V = controlled_fixed_point(alpha, cell, n_p, VT)[0]
    p0, r = char_poly_split(V, cell, n_p, gamma)
    lam = np.asarray(lam, dtype=complex)
    return P.polyval(lam, p0) + alpha * np.exp(-lam * tau) * P.polyval(lam, r)


def characteristic_function_det(
    lam: complex,
    tau: float,
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
) -> complex:
    """det[lambda I - A0 - A1 e^{-lambda tau}] by a dense determinant (a check of the closed form)."""
    A0, A1 = delay_matrices(alpha, cell, n_p, gamma, VT)
    M = lam * np.eye(4) - A0 - A1 * np.exp(-lam * tau)
    return complex(np.linalg.det(M))
