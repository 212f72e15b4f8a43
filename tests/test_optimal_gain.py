"""The cost functional J = lambda P + mu_bar and its minimiser, against analytic references, and
``myometrium optimal-gain`` end to end (the measured P and mu_bar against the engine's own output)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from myometrium.analysis.cost import cost, grid_minimiser
from myometrium.errors import ParameterError


def test_parabolic_refinement_is_exact_for_a_quadratic():
    a = np.round(np.arange(0.0, 0.81, 0.05), 10)
    J = 3.0 * (a - 0.237) ** 2 + 0.1
    x, j, i = grid_minimiser(a, J, refine=True)
    assert i == int(np.argmin(J)) and x == pytest.approx(0.237, abs=1e-12) and j == pytest.approx(0.1, abs=1e-12)
    x0, j0, _ = grid_minimiser(a, J)
    assert x0 == a[i] and j0 == J[i]


def test_refinement_converges_at_second_order_on_a_smooth_cost():
    # J = lambda e^{-k alpha} + c alpha^2: alpha* solves lambda k e^{-k a} = 2 c a (scipy brentq)
    from scipy.optimize import brentq

    lam, k, c = 2.0, 6.0, 1.0
    ref = brentq(lambda x: lam * k * np.exp(-k * x) - 2 * c * x, 0.0, 1.0)
    errs = []
    for h in (0.04, 0.02, 0.01):
        a = np.arange(0.0, 1.0 + h / 2, h)
        x, _, _ = grid_minimiser(a, cost(np.exp(-k * a), c * a * a, lam), refine=True)
        errs.append(abs(x - ref))
    order = np.polyfit(np.log([0.04, 0.02, 0.01]), np.log(errs), 1)[0]
    assert order > 1.8


def test_cost_rejects_negative_lambda():
    with pytest.raises(ParameterError, match="lambda"):
        cost([1.0], [1.0], -1.0)


def test_cli_optimal_gain(tmp_path, capsys):
    from myometrium.cli import main
    from myometrium.engine import simulate
    from myometrium.experiments.noise import _config

    rc = main(["optimal-gain", "--nc", "0.7", "--L", "8", "--alpha-grid", "0:0.4:0.1", "--steps", "1000",
               "--lambda", "0,5", "--alpha-c", "0.15", "--json", "--out", str(tmp_path)])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and (tmp_path / "optimal_gain.nc").exists()
    # P and mu_bar of one grid point against a direct engine run of the same configuration
    ds = simulate(_config({"L": 8, "D": 1.0, "nc": 0.7, "alpha": 0.3, "sigma": 0.05, "dt": 0.1, "steps": 1000,
                           "eq": 500, "seed": 0, "M": 1}))
    assert res["mu_bar"][0][3] == float(ds["mu_bar"][0])
    assert res["power"][0][3] == float(ds["power"][0].mean())
    # lambda = 0: the cheapest gain is no control at all; alpha* is a grid point, distance = alpha* - alpha_c
    assert res["alpha_star"][0][0] == 0.0
    J = 5.0 * np.asarray(res["power"][0]) + np.asarray(res["mu_bar"][0])
    assert res["alpha_star"][1][0] == res["alpha"][int(np.argmin(J))]
    assert res["distance"][1][0] == pytest.approx(res["alpha_star"][1][0] - 0.15)


@pytest.mark.parametrize("bad", [["--lambda", "-1"], ["--alpha-grid", "0,0.1"], ["--nc", "1.5"]])
def test_cli_optimal_gain_bad_input(bad, tmp_path, capsys):
    from myometrium.cli import main

    args = ["optimal-gain", "--nc", "0.7", "--L", "8", "--out", str(tmp_path / "o"), "--json", *bad]
    rc = main(args)
    cap = capsys.readouterr()
    assert rc == 2 and cap.out == "" and len(cap.err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_claims_cl2_on_a_constructed_optimum():
    import xarray as xr

    from myometrium.claims.closed_loop import claims_CL2
    from myometrium.claims.common import FAILS, HOLDS
    from myometrium.experiments.optimal_gain import optimum

    # J minimised 0.1 above a boundary alpha_c(n_c) = 0.5 - 0.3 n_c (power falls off right of it);
    # the n_c whose alpha_c (0.95) lies beyond the grid is left out of the verdict
    als = np.round(np.arange(0.0, 0.81, 0.05), 10)
    ncs = np.array([0.2, 0.5, 0.8, -1.5])  # the last: alpha_c = 0.95
    ac = 0.5 - 0.3 * ncs
    P = np.where(als[None, :] < ac[:, None] + 0.1, 1.0, 0.0)
    mu = 0.01 * als[None, :] * np.ones((ncs.size, 1))
    ds = xr.Dataset({"power": (("nc", "alpha", "realisation"), P[..., None]),
                     "mu_bar": (("nc", "alpha", "realisation"), mu[..., None])},
                    coords={"nc": ncs, "alpha": als})
    out = optimum(ds, [1.0, 2.0], dict(zip(ncs.tolist(), ac.tolist())))
    d = out["distance"].values
    assert np.all(d[:, :3] >= 0.1 - 1e-9) and np.all(d[:, :3] <= 0.15 + 1e-9)
    rows = claims_CL2(out)
    assert rows[0]["verdict"] == HOLDS  # right of the boundary, within 0.15
    assert rows[1]["verdict"] == FAILS  # the distance does not grow with lambda here
