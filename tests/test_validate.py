"""The shared validators (myometrium.validate) and the callers that use them keep their messages."""

from __future__ import annotations

import math

import numpy as np
import pytest

from myometrium import validate as v
from myometrium.errors import ParameterError


def _rule(fn, *args, **kw) -> str:
    with pytest.raises(ParameterError) as e:
        fn(*args, **kw)
    return e.value.rule


def test_accepted_values_come_back_as_plain_python_numbers():
    assert v.finite_real("x", np.float32(0.5), lo=0.0) == 0.5 and type(v.finite_real("x", 1, lo=0)) is float
    assert v.int_at_least("n", np.int64(3)) == 3 and type(v.int_at_least("n", np.int64(3))) is int
    assert v.in_range("n_c", 1.0, 0.0, 1.0) == 1.0  # closed ends are inside
    assert v.integer("L", 4096, 1, 4096) == 4096


@pytest.mark.parametrize("bad", [True, np.bool_(False), "1", None, [1.0], np.array([1.0])])
def test_non_numbers_and_booleans_are_refused(bad):
    assert _rule(v.finite_real, "x", bad) == "a finite real"
    assert _rule(v.finite, "x", bad) == "a real number"
    with pytest.raises(ParameterError):
        v.int_at_least("n", bad)


def test_rules_name_the_interval_or_the_bound():
    assert _rule(v.finite, "x", math.inf) == "finite"
    assert _rule(v.in_range, "gamma", 0.0, 0.0, lo_open=True) == "in (0, inf]"
    assert _rule(v.in_range, "n_c", 1.5, 0.0, 1.0) == "in [0, 1]"
    assert _rule(v.in_range, "t", 5.0, None, 5.0, hi_open=True) == "in [-inf, 5)"
    assert v.in_range("t", -1.0, None, 5.0, hi_open=True) == -1.0
    assert _rule(v.finite_real, "n_p", -1e-12, lo=0.0) == "a finite real >= 0"
    assert _rule(v.finite_real, "gamma", 0.0, lo=0.0, strict=True) == "a finite real > 0"
    assert _rule(v.finite_real, "n_c", math.nan, lo=0, hi=1, allowed="in [0, 1]") == "in [0, 1]"
    assert _rule(v.int_at_least, "window", 3, 4) == "an integer >= 4"
    assert _rule(v.integer, "L", 0, 1, 4096) == "an integer in [1, 4096]"
    assert _rule(v.integer, "L", 2.0) == "an integer"


def test_callers_keep_their_messages():
    from myometrium.analysis.onset import OnsetCriterion
    from myometrium.model import cell as mc
    from myometrium.model import meanfield as mf
    from myometrium.params import CellParams, ControlParams

    assert _rule(mc.fixed_points, 0.1, CellParams(), -1.0) == "a finite real >= 0"
    assert _rule(mc.fixed_points, math.nan) == "a finite real"
    assert _rule(mf.fixed_points, 0.1, 1.0, 1.2) == "in [0, 1]"
    assert _rule(mf.fixed_points, 0.1, -1.0, 0.5) == "a finite real >= 0"
    assert _rule(OnsetCriterion, window=0.0) == "> 0 (time units)"
    assert _rule(OnsetCriterion, k=0) == "an integer >= 1"
    assert _rule(ControlParams, gamma=0.0) == "in (0, inf]"
    assert _rule(CellParams, omega=math.nan) == "finite"
