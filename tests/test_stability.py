"""The RK4 step bound (model/stability.py) against independent references: the classical RK4
stability limits on the real and imaginary axes, and the bound's defining property checked on the
frozen-coefficient Jacobians built here, with every eigenvalue and R(z) as a NumPy polynomial."""

from __future__ import annotations

import numpy as np
import pytest

from myometrium.model import stability
from myometrium.params import CellParams

R = np.polynomial.Polynomial([1.0, 1.0, 1 / 2, 1 / 6, 1 / 24])  # RK4's amplification factor


def test_ray_limits_match_the_classical_rk4_axis_limits():
    # real axis: R(-s) = 1 at s > 0 where s^3 - 4 s^2 + 12 s - 24 = 0 (R(-s) - 1 = -s (...))
    real = [r.real for r in np.roots([1.0, -4.0, 12.0, -24.0]) if abs(r.imag) < 1e-12]
    assert len(real) == 1
    # imaginary axis: |R(iy)|^2 = 1 - y^6/72 + y^8/576, = 1 at y = 2 sqrt(2)
    lim = stability._ray_limits(np.array([-1.0, -4.0, 1j, 0.5j]))
    np.testing.assert_allclose(lim, [real[0], real[0] / 4, 2 * np.sqrt(2), 4 * np.sqrt(2)],
                               rtol=1e-9)
    assert real[0] == pytest.approx(2.785293563405282, rel=1e-12)


def _eigenvalues(cell, D, n_p, ca, gamma):
    """Every eigenvalue of the site Jacobian (module docstring of model.stability) over the V range
    and the Laplacian spectrum, built here independently."""
    out = []
    for V in np.linspace(*stability.V_RANGE, 31):
        fV = cell.A * (-3 * V**2 + 2 * (1 + cell.omega) * V - cell.omega)
        for lam in np.linspace(-8.0, 0.0, 9):
            J = np.array([
                [fV - n_p * cell.Cr + D * lam, -1.0, n_p * cell.Cr, -1.0],
                [cell.eps, -cell.eps, 0.0, 0.0],
                [cell.Cr, 0.0, -(cell.K + cell.Cr), 0.0],
                [ca * gamma, 0.0, 0.0, -gamma],
            ])
            out.append(np.linalg.eigvals(J))
    ev = np.concatenate(out)
    return ev[ev.real < -1e-12]


@pytest.mark.parametrize("D, n_p, alpha", [(1.0, (0, 1, 2, 3, 4, 5, 6), 0.3), (2.5, (0, 2), 1.5),
                                           (0.0, (0, 1), 0.0)])
def test_bound_is_the_largest_step_keeping_every_decaying_mode_stable(D, n_p, alpha):
    cell = CellParams()
    h = stability.max_stable_dt(cell, D, n_p, alpha, 1.0)
    ev = np.concatenate([_eigenvalues(cell, D, k, ca, 1.0) for k in n_p for ca in (0.0, alpha)])
    assert np.abs(R(h * (1 - 1e-6) * ev)).max() <= 1.0 + 1e-9
    assert np.abs(R(h * (1 + 1e-4) * ev)).max() > 1.0


def test_bound_of_a_set_is_the_least_bound_of_its_kinds():
    """The bound of a batch holding several site kinds is the minimum of their bounds, whatever
    was computed (and cached) before."""
    cell = CellParams()
    alone = [stability.max_stable_dt(cell, 1.7, [k], 0.4, 1.0) for k in range(6)]
    assert stability.max_stable_dt(cell, 1.7, [5, 0, 2, 1, 4, 3], 0.4, 1.0) == min(alone)
    assert alone[5] < alone[0]  # more passive cells, a stiffer site
