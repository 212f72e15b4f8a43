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


def test_the_half_disk_the_scan_skips_lies_inside_the_rk4_region():
    """The scan starts at s = _R_INSIDE because the closed left half-disk of that radius is inside
    the region: |R| on its boundary (semicircle and imaginary segment) is <= 1, so by the
    maximum-modulus principle everywhere on it."""
    r0 = stability._R_INSIDE
    th = np.linspace(np.pi / 2, 3 * np.pi / 2, 100_001)
    assert np.abs(R(r0 * np.exp(1j * th))).max() < 0.9
    y = np.linspace(-r0, r0, 100_001)
    assert np.abs(R(1j * y)).max() <= 1.0 + 1e-15
    assert r0 < 2 * np.sqrt(2)  # where |R(iy)| = 1 again


def test_blocked_scan_gives_the_full_scans_bits():
    """The blocked scan returns exactly what the whole-grid scan returned: on the eigenvalues of
    site kinds over a range of D, n_p and gain, and on 2,000 random directions of the closed left
    half-plane (the imaginary axis and directions next to it included); a set with a direction of
    the right half-plane falls back to the whole scan."""
    cell = CellParams()
    rng = np.random.default_rng(7)
    ev = [_eigenvalues(cell, D, k, ca, 1.0) for D in (0.0, 0.5, 1.0, 3.0) for k in (0, 1, 4, 9)
          for ca in (0.0, 0.8)]
    edge = np.array([0.0, 1e-9, 1e-4, 1e-2])
    u = np.concatenate([np.exp(1j * rng.uniform(np.pi / 2, 3 * np.pi / 2, 1992)),
                        -np.sin(edge) + 1j * np.cos(edge), -np.sin(edge) - 1j * np.cos(edge)])
    ev.append(rng.uniform(0.01, 50.0, u.size) * u)
    lams = np.concatenate(ev)
    assert (lams.real <= 0).all()
    old = stability._ray_limits_full_scan(lams)
    assert np.isfinite(old).all()
    np.testing.assert_array_equal(stability._ray_limits(lams), old)
    right = np.append(lams[:50], np.exp(1j * (np.pi / 2 - 1e-3)))
    np.testing.assert_array_equal(stability._ray_limits(right), stability._ray_limits_full_scan(right))
