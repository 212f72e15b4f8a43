"""The bistable-window experiment: its alpha_lin, alpha_c and alpha_off obey the ordering the
linear analysis implies (checked against an independent bisection from alpha = 0), and its report
rows follow the measured windows."""

from __future__ import annotations

import numpy as np
import xarray as xr

from myometrium.analysis.phase_boundary import critical_gain_bisection
from myometrium.claims.bistable import claims_BISTABLE
from myometrium.experiments import bistable as B
from myometrium.experiments.base import Profile


def _args(m):
    return B._task_args(B.scale(Profile("tiny")), 1.0, 0.7, m)


def test_window_task_orders_alpha_lin_alpha_c_and_the_ramps():
    a = _args(1)
    ds = B.window_task(a)
    a_lin, tol = float(ds["alpha_lin"]), float(a["tol"])
    assert ds["alpha_lin_status"].item() == "ok" and ds["crossing"].item() == "hopf"
    # the simulated alpha_c from the paper's initial state, bracket [0, alpha_max] (not alpha_lin):
    # the quiescent state is unstable below alpha_lin, so f_o > 0 there and alpha_c >= alpha_lin - tol
    cfg = B._config(a)
    ref = critical_gain_bisection(B._tissue(a, cfg), cfg, 0.0, float(a["alpha_max"]), tol, k=3)
    assert ref.alpha_c >= a_lin - tol
    assert abs(float(ds["alpha_c"]) - ref.alpha_c) <= 2 * tol + 1e-12
    d = ds["dalpha"].values
    # below alpha_lin the oscillation reached on the way down survives (no stable fixed point)
    assert (ds["fo_up"].values[d < 0] > 0).all()
    # at the top of the down ramp the lattice sits at its stable fixed point
    assert ds["fo_down"].values[-1] == 0.0
    assert float(ds["alpha_off"]) > a_lin or int(ds["alpha_off_censored"]) == 1


def _fake(windows, tol=0.01):
    w = np.asarray(windows, dtype=float)[None, None, :]
    lin = np.full(w.shape, 0.2)
    return xr.Dataset(
        {"alpha_lin": (("D", "nc", "realisation"), lin), "window_c": (("D", "nc", "realisation"), np.zeros(w.shape)),
         "window": (("D", "nc", "realisation"), w),
         "has_window": (("D", "nc", "realisation"), (w > tol).astype(np.int8)),
         "n_window": (("D", "nc"), (w > tol).sum(-1)), "window_max": (("D", "nc"), w.max(-1))},
        coords={"D": [1.0], "nc": [0.7], "realisation": np.arange(w.shape[-1])}, attrs={"tol": tol})


def test_claims_follow_the_windows():
    rows = {r["claim"]: r for r in claims_BISTABLE(_fake([0.0, 0.005, 0.002]))}
    sup = rows["the onset in f_o is supercritical (continuous)"]
    assert sup["verdict"] == "holds" and "0/3" in sup["measured"]
    rows = {r["claim"]: r for r in claims_BISTABLE(_fake([0.0, 0.05, 0.002]))}
    sup = rows["the onset in f_o is supercritical (continuous)"]
    assert sup["verdict"].startswith("does not hold") and "1/3" in sup["measured"] and "0.050" in sup["measured"]


def test_claims_not_measurable_when_windows_are_below_the_resolution():
    ds = _fake([0.0, 0.05, 0.002]).assign(window_resolution=(("D", "nc", "realisation"), np.full((1, 1, 3), 0.1)))
    ds["has_window"][:] = 0  # 0.05 < resolution 0.1: not counted
    ds["n_window"][:] = 0
    sup = {r["claim"]: r for r in claims_BISTABLE(ds)}["the onset in f_o is supercritical (continuous)"]
    assert sup["verdict"] == "not measurable at this scale" and "0.100" in sup["measured"]
