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


def _args(m, truncate=False):
    from myometrium.experiments import phase_boundary as PB

    prof = Profile("tiny")
    pb = PB.scale(prof)
    pa = PB._task_args(pb, 1.0, 0.7, m)
    r = PB.realisation_task(pa)
    sc = B.scale(prof)
    a = B._task_args(sc, pb, 1.0, 0.7, m, float(r["alpha_lin"]))
    a["truncate"] = truncate
    return a, pa, r


def test_window_task_orders_alpha_lin_alpha_c_and_the_ramps():
    a, pa, r = _args(1)
    ds = B.window_task(a)
    a_lin, tol = float(r["alpha_lin"]), float(pa["tol"])
    assert r["alpha_lin_status"].item() == "ok" and r["crossing"].item() == "hopf"
    # the simulated alpha_c from the paper's initial state, bracket [0, alpha_max] (not alpha_lin):
    # the quiescent state is unstable below alpha_lin, so f_o > 0 there and alpha_c >= alpha_lin - tol
    cfg = PB_config(pa)
    ref = critical_gain_bisection(B._tissue(a, cfg), cfg, 0.0, float(pa["alpha_max"]), tol, k=3)
    assert ref.alpha_c >= a_lin - tol
    # the bisection bracketed from alpha_lin finds the same transition as the one from [0, alpha_max]
    assert abs(float(r["alpha_c"]) - ref.alpha_c) <= tol + 1e-12
    d = ds["dalpha"].values
    # below alpha_lin the oscillation reached on the way down survives (no stable fixed point)
    assert (ds["fo_up"].values[d < 0] > 0).all()
    # at the top of the down ramp the lattice sits at its stable fixed point
    assert ds["fo_down"].values[-1] == 0.0
    assert float(ds["alpha_off"]) > a_lin or int(ds["alpha_off_censored"]) == 1


def PB_config(pa):
    from myometrium.experiments import phase_boundary as PB

    return PB._config(pa)


def test_truncated_ramps_agree_with_the_full_ramps_where_they_run():
    a, _, _ = _args(0)
    full = B.window_task(a)
    a["truncate"] = True
    cut = B.window_task(a)
    np.testing.assert_equal(float(cut["alpha_off"]), float(full["alpha_off"]))  # NaN == NaN here
    # the up ramp's values after its first settled gain (set to 0, not run) match the full ramp
    np.testing.assert_array_equal(cut["fo_up"].values, full["fo_up"].values)
    # the down ramp, where it ran, is the full ramp's (it starts at a lower top gain, so compare decisions)
    ran = np.isfinite(cut["fo_down"].values)
    assert ((cut["fo_down"].values[ran] > 0) == (full["fo_down"].values[ran] > 0)).all()
    np.testing.assert_equal(float(cut["alpha_on"]), float(full["alpha_on"]))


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
