"""Two-cell heterogeneous mean-field model (SI A9) and its Hopf threshold alpha_c^(2cell)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize

from myometrium.analysis.hopf import critical_gain
from myometrium.analysis.meanfield import (
    DEFAULT_NP,
    alpha_c_two_cell,
    alpha_c_two_cell_curve,
    meanfield_spectral_abscissa,
)
from myometrium.errors import ParameterError
from myometrium.model import cell as mc
from myometrium.model import meanfield as mf
from myometrium.params import CellParams


@pytest.mark.parametrize("alpha,D,nc,n_p", [(0.3, 1.0, 0.7, 0.7), (2.0, 0.5, 0.2, 1.0), (0.0, 0.7, 1.0, 1.8)])
def test_jacobian_matches_finite_differences(fd_jacobian, alpha, D, nc, n_p):
    cell = CellParams(Cr=0.9)
    rng = np.random.default_rng(7)
    for x in [mf.controlled_fixed_point(alpha, D, nc, cell, n_p), rng.uniform(-0.2, 1.1, 7)]:
        J = mf.jacobian(x, alpha, D, nc, cell, n_p, 1.3)
        Jfd = fd_jacobian(lambda s: mf.rhs(s, alpha, D, nc, cell, n_p, 1.3, VT=0.05), x)
        # central differences (h = 1e-6) of cubic polynomials: truncation ~1e-11, rounding ~1e-10
        np.testing.assert_allclose(J, Jfd, atol=1e-8)


def test_fixed_point_solves_the_seven_equations_and_matches_fsolve():
    for alpha, D, nc in [(0.3, 1.0, 0.7), (1.5, 0.5, 0.1), (0.05, 0.7, 0.0), (0.2, 0.0, 0.5)]:
        fps = mf.fixed_points(alpha, D, nc)
        assert fps.shape == (1, 7)  # unique for the paper's A, omega (P-matrix argument)
        np.testing.assert_allclose(mf.rhs(fps[0], alpha, D, nc), 0.0, atol=1e-12)
        ref = optimize.fsolve(lambda s, a=alpha, d=D, n=nc: mf.rhs(s, a, d, n), np.full(7, 0.2), xtol=1e-12)
        np.testing.assert_allclose(fps[0], ref, atol=1e-10)


def test_batched_fixed_points_match_scalar():
    a = np.linspace(0.0, 5.0, 23)
    for D, nc in [(1.0, 0.7), (0.5, 0.2), (0.7, 1.0), (1.0, 0.0)]:
        batch = mf.controlled_fixed_points(a, D, nc)
        ref = np.array([mf.controlled_fixed_point(x, D, nc) for x in a])
        # two root finders (batched companion eigenvalues vs numpy polyroots), both Newton-polished
        np.testing.assert_allclose(batch, ref, atol=1e-12)


def test_reduces_to_single_cell_when_units_decouple():
    # alpha = 0: two identical units, symmetric rest state = the single cell's, spectrum contains it
    for D, nc in [(1.0, 0.7), (0.5, 0.3)]:
        x = mf.controlled_fixed_point(0.0, D, nc, n_p=DEFAULT_NP)
        x1 = mc.controlled_fixed_point(0.0, n_p=DEFAULT_NP)
        np.testing.assert_allclose(x[:4], x1, atol=1e-13)
        np.testing.assert_allclose(x[4:], x1[:3], atol=1e-13)
    # n_c = 1: unit 1 feels no coupling and unit 2 is driven one way, so the 7x7 spectrum is the
    # union of the controlled single cell's and a damped free cell's; with D = 1 the free unit is
    # stable, so alpha_c^(2cell) equals the single-cell alpha_c(n_p)
    for n_p in (0.7, 1.0):
        assert alpha_c_two_cell(1.0, 1.0, n_p=n_p) == pytest.approx(critical_gain(n_p=n_p).alpha_c, abs=1e-9)
        x = mf.controlled_fixed_point(0.5, 1.0, 1.0, n_p=n_p)
        J1 = mc.jacobian(x[:4], 0.5, n_p=n_p)
        J2 = mc.jacobian(np.r_[x[4:], 0.0], 0.0, n_p=n_p)[:3, :3]
        J2[0, 0] -= 1.0  # the free unit's extra leak D n_c = 1
        union = np.sort_complex(np.r_[np.linalg.eigvals(J1), np.linalg.eigvals(J2)])
        full = np.sort_complex(np.linalg.eigvals(mf.jacobian(x, 0.5, 1.0, 1.0, n_p=n_p)))
        np.testing.assert_allclose(full, union, atol=1e-10)  # eigenvalues of O(1) matrices


def test_alpha_c_two_cell_is_a_hopf_point_and_decreases_with_coverage():
    ac = alpha_c_two_cell(1.0, 0.7)
    assert 0 < ac < 1
    # root of max Re lambda: zero there, stable just above, unstable just below
    assert abs(meanfield_spectral_abscissa(ac, 1.0, 0.7)) < 1e-9
    assert meanfield_spectral_abscissa(ac * 1.01, 1.0, 0.7) < 0 < meanfield_spectral_abscissa(ac * 0.99, 1.0, 0.7)
    # the crossing eigenvalue is a complex pair (Hopf, not a real fold)
    x = mf.controlled_fixed_point(ac, 1.0, 0.7)
    ev = np.linalg.eigvals(mf.jacobian(x, ac, 1.0, 0.7, n_p=DEFAULT_NP))
    lead = ev[np.argmax(ev.real)]
    assert abs(lead.imag) > 0.05
    curve = alpha_c_two_cell_curve([0.5, 1.0], [0.3, 0.5, 0.7, 0.9])
    assert np.all(np.diff(curve.values, axis=1) < 0)  # more control coverage -> lower threshold
    # n_c = 0: the free unit is isolated and oscillates (n_p = 0.7 > Hopf load); no control reaches it
    assert np.isnan(alpha_c_two_cell(1.0, 0.0))
    # no passive load: nothing oscillates, no control needed
    assert alpha_c_two_cell(1.0, 0.5, n_p=0.0) == 0.0
    with pytest.raises(ParameterError):
        alpha_c_two_cell(1.0, 1.5)


def test_cli_meanfield_hopf_json(capsys):
    import json

    from myometrium.cli import main

    assert main(["meanfield", "hopf", "--D", "1", "--nc", "0.7", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["np"] == DEFAULT_NP
    assert out["alpha_c"] == pytest.approx(alpha_c_two_cell(1.0, 0.7), abs=1e-12)
    assert main(["meanfield", "hopf", "--D", "1", "--nc", "0.7", "--np", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["alpha_c"] == pytest.approx(alpha_c_two_cell(1.0, 0.7, n_p=1.0))
    assert main(["meanfield", "hopf", "--D", "1", "--nc", "0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["alpha_c"] is None  # NaN -> null: no Hopf point
    assert main(["meanfield", "hopf", "--D", "1", "--nc", "1.5", "--json"]) == 2
