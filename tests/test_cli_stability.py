"""``myometrium stability`` and ``phase-boundary --method``: output checked against the library
calls it wraps, and bad input refused with one line and exit status 2."""

from __future__ import annotations

import json

import pytest

from myometrium.analysis.linear_stability import linear_critical_gain
from myometrium.cli import main
from myometrium.params import TissueParams
from myometrium.tissue import member_rng, realise_tissue


def _json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_stability_json_matches_the_library(capsys):
    assert main(["stability", "--L", "10", "--D", "1", "--nc", "0.7", "--alpha", "0.3", "--seed", "3",
                 "--realization", "2", "--alpha-lin", "--json"]) == 0
    out = _json(capsys)
    t = realise_tissue(TissueParams(L=10, D=1.0, nc=0.7), member_rng(3, 2))
    r = linear_critical_gain(t, 1.0)
    assert out["alpha_lin"]["alpha_lin"] == pytest.approx(r.alpha_lin, abs=1e-12)
    assert out["fixed_point"]["residual"] <= 1e-12
    # alpha = 0.3 lies above alpha_lin: the abscissa is negative and the state stable
    assert (out["spectral_abscissa"] < 0) == (0.3 > r.alpha_lin) and out["stable"] == (0.3 > r.alpha_lin)
    lead = out["leading_eigenvalues"][0]
    assert lead[0] == pytest.approx(out["spectral_abscissa"])


@pytest.mark.parametrize("argv", [
    ["stability", "--L", "8", "--tau", "2"],
    ["stability", "--L", "8", "--nc", "1.5"],
    ["stability", "--L", "8", "--realization", "-1"],
    ["phase-boundary", "--L", "8", "--method", "linear", "--tau", "1"],
    ["phase-boundary", "--L", "8", "--method", "exact"],
])
def test_bad_input_is_one_line_and_exit_2(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len([line for line in err if line.startswith("error:")]) == 1


def test_phase_boundary_linear_method(capsys):
    assert main(["phase-boundary", "--L", "8", "--D", "1", "--nc", "0.7", "--realizations", "2", "--seed", "4",
                 "--method", "linear", "--json"]) == 0
    out = _json(capsys)
    for m in range(2):
        t = realise_tissue(TissueParams(L=8, D=1.0, nc=0.7), member_rng(4, m))
        assert out["alpha_lin"][m] == pytest.approx(linear_critical_gain(t, 1.0).alpha_lin, abs=1e-12)
