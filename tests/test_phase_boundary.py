"""Phase-boundary analysis: f_o metrics, the early-stop criterion, the k-section for alpha_c and
the logistic fit, each against an independent reference (full-length runs, brute-force scans,
known synthetic parameters)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from myometrium.analysis.phase_boundary import (
    VERDICT_OSCILLATING,
    VERDICT_SETTLED,
    SettleOrOscillate,
    alpha50_pooled,
    classify,
    critical_gain_bisection,
    fit_logistic,
    logistic,
    power_metrics,
    run_gains,
)
from myometrium.engine import simulate
from myometrium.observers import RunInfo
from myometrium.params import Constant, IntegrationParams, SimulationConfig, TissueParams
from myometrium.tissue import Tissue, member_rng, realise_tissue

STEPS = 6000  # 600 time units: ~15 oscillation periods, T_eq = 300


def _cfg(L, nc, steps=STEPS, D=1.0):
    return SimulationConfig(tissue=TissueParams(L=L, D=D, nc=nc), integration=IntegrationParams(steps=steps))


# small realisations (seed 7) whose f_o(alpha) takes intermediate values (checked by the scans below)
CASES = [(10, 0.3, 2), (10, 0.6, 3)]


@pytest.fixture(scope="module")
def scans():
    """Brute-force f_o(alpha) scans at full length (no early stopping), one batched call each."""
    out = {}
    alphas = np.round(np.arange(0.0, 0.4001, 0.02), 3)
    for L, nc, m in CASES:
        cfg = _cfg(L, nc)
        t = realise_tissue(cfg.tissue, member_rng(7, m))
        out[(L, nc, m)] = (cfg, t, run_gains(t, cfg, alphas, early_stop=None))
    return out


# ----------------------------------------------------------------------------- metrics


def test_fully_controlled_and_uncontrolled_synchronised():
    cfg = _cfg(8, 1.0, steps=4000)
    init = (0.05, 0.0, 0.0, 0.0)
    controlled = Tissue.homogeneous(L=8, n_p=1, controlled=True, init=init)
    free = Tissue.homogeneous(L=8, n_p=1, controlled=False, init=init)
    ds = simulate(cfg, tissues=[controlled, free], schedules=[Constant(2.0), Constant(2.0)], member_ids=[0, 1])
    m = power_metrics(ds)
    # an isolated n_p = 1 cell oscillates (p ~ 1e-2) and is suppressed by alpha = 2 (p -> 0)
    assert m["f_o"].values.tolist() == [0.0, 1.0]
    assert m["p"].values[1].min() > 1e-3
    assert m["p"].values[0].max() < 1e-12
    # mu_bar: zero without control; mu* = alpha V* with V* != 0 under control
    assert m["mu_bar"].values[1] == 0.0 and m["mu_bar"].values[0] > 0
    np.testing.assert_allclose(m["mu_bar"].values, ds["mu2_mean"].mean(("y", "x")).values, rtol=1e-12)
    # with the stop criterion the same classification comes out, decided early
    es = run_gains(controlled, cfg, [2.0], early_stop="all")
    assert es["f_o"].values.tolist() == [0.0] and es["verdict"].values[0] == VERDICT_SETTLED
    es = run_gains(free, cfg, [2.0], early_stop="all")
    assert es["f_o"].values.tolist() == [1.0] and es["verdict"].values[0] == VERDICT_OSCILLATING
    assert es["steps_done"].values[0] < 4000


def test_power_metrics_threshold_is_eq3():
    cfg = _cfg(8, 0.3, steps=3000)
    t = realise_tissue(cfg.tissue, member_rng(1, 0))
    ds = simulate(cfg, tissues=t, schedules=[Constant(0.2), Constant(0.0)], member_ids=[0, 1])
    for p_th in (1e-9, 1e-5, 1e-2):
        ref = (ds["power"].values > p_th).mean(axis=(1, 2))  # Eq. (3), written out
        np.testing.assert_array_equal(power_metrics(ds, p_th)["f_o"].values, ref)


# ----------------------------------------------------------------------------- early stopping


@pytest.mark.parametrize("case", CASES)
def test_early_stop_equals_full_length(scans, case):
    cfg, t, full = scans[case]
    f = full["f_o"].values
    assert ((f > 0) & (f < 1)).any(), "case should include a partially oscillating lattice"
    alphas = full["alpha"].values
    es_all = run_gains(t, cfg, alphas, early_stop="all")
    es_any = run_gains(t, cfg, alphas, early_stop="any")
    np.testing.assert_array_equal(es_all["f_o"].values, f)  # exact f_o, not just the class
    np.testing.assert_array_equal(es_any["oscillating"].values, f > 0)
    # and it is actually early for most members
    assert (es_any["steps_done"].values < STEPS).mean() > 0.5


def _feed(obs, V, steps, t_eq, stride):
    B, n, L, _ = V.shape
    obs.setup(RunInfo(n_members=B, L=L, dt=0.1, steps=steps, t_eq=t_eq,
                      controlled=np.zeros((B, L, L), bool), n_p=np.ones((B, L, L), int)))
    chunk = 50
    active = np.ones(B, bool)
    for i in range(0, n, chunk):
        obs.update(stride * (i + 1), {"V": V[:, i:i + chunk]}, active)
        active &= ~obs.finished()


def test_observer_bounds_on_synthetic_signals():
    # member 0: sustained oscillation; 1: geometrically decaying oscillation; 2: slowly decaying
    # oscillation whose full-window power still exceeds p_th (must never be called settled)
    stride, steps, t_eq = 10, 20000, 10000
    t = stride * np.arange(1, steps // stride + 1) * 0.1
    V = np.zeros((3, t.size, 2, 2))
    V[0] = 0.3 * np.sin(2 * np.pi * t / 40)[:, None, None]
    V[1] = (0.3 * np.exp(-t / 30) * np.sin(2 * np.pi * t / 40))[:, None, None]
    V[2] = (0.3 * np.exp(-t / 3000) * np.sin(2 * np.pi * t / 40))[:, None, None]
    obs = SettleOrOscillate(p_th=1e-5, mode="all", stride=stride, block=1000)
    _feed(obs, V, steps, t_eq, stride)
    w = slice(t_eq // stride, None)
    full_p = V[:, w].var(axis=1).max(axis=(1, 2))  # the full-window power of each member
    assert full_p[0] > 1e-5 and full_p[1] < 1e-5 and full_p[2] > 1e-5
    assert obs.verdict.tolist() == [VERDICT_OSCILLATING, VERDICT_SETTLED, VERDICT_OSCILLATING]
    # the decaying member settles long before the window; the oscillating ones right after T_eq
    assert obs.step[1] < t_eq < obs.step[0] <= t_eq + 1000


def test_classify_refuses_other_pth():
    cfg = _cfg(8, 0.5, steps=2000)
    t = realise_tissue(cfg.tissue, member_rng(0, 0))
    ds = simulate(cfg, tissues=t, until=SettleOrOscillate(p_th=1e-5))
    from myometrium.errors import ParameterError

    with pytest.raises(ParameterError):
        classify(ds, 1e-3)


# ----------------------------------------------------------------------------- bisection


@pytest.mark.parametrize("case", CASES)
def test_bisection_matches_bruteforce_scan(scans, case):
    cfg, t, full = scans[case]
    a, f = full["alpha"].values, full["f_o"].values
    first0 = int(np.argmax(f == 0))
    assert f[0] > 0 and first0 > 0 and (f[first0:] == 0).all()  # monotone scan, one transition
    a_osc, a_set = a[first0 - 1], a[first0]
    tol = 0.005
    r = critical_gain_bisection(t, cfg, 0.0, 1.0, tol, k=3)
    assert r.status == "ok"
    lo, hi = r.bracket
    assert hi - lo <= tol + 1e-12 and hi == r.alpha_c
    # the scan puts the transition in (a_osc, a_set]; the bracket (lo, hi] must overlap it
    assert a_osc < r.alpha_c <= a_set + tol
    assert lo < a_set
    # early stopping does not change a single decision: same bracket as full-length runs
    r_full = critical_gain_bisection(t, cfg, 0.0, 1.0, tol, k=3, early_stop=False)
    assert r_full.bracket == r.bracket
    assert r.site_steps < r_full.site_steps


def test_bisection_edge_statuses():
    cfg = _cfg(8, 1.0, steps=3000)
    free = Tissue.homogeneous(L=8, n_p=1, controlled=False, init=(0.05, 0, 0, 0))
    r = critical_gain_bisection(free, cfg, 0.0, 1.0, 0.1, k=2)  # nothing controlled: never suppressed
    assert r.status == "none" and math.isnan(r.alpha_c)
    quiet = Tissue.homogeneous(L=8, n_p=0, controlled=True)  # n_p = 0 cells rest: f_o(0) = 0
    r = critical_gain_bisection(quiet, cfg, 0.0, 1.0, 0.1, k=2)
    assert r.status == "below" and r.alpha_c == 0.0


# ----------------------------------------------------------------------------- logistic


def test_logistic_fit_recovers_known_parameters():
    rng = np.random.default_rng(42)
    alpha = np.round(np.arange(0.0, 1.0001, 0.02), 3)
    for a50, s in ((0.37, 25.0), (0.62, 8.0)):
        f = logistic(alpha, a50, s) + rng.normal(scale=0.01, size=alpha.size)
        fa, fs, sea, ses = fit_logistic(alpha, f)
        # noise 0.01 on 51 points: standard errors ~1e-3 in alpha_50 and a few % in s; allow 5 SE
        assert abs(fa - a50) < max(5 * sea, 2e-3)
        assert abs(fs - s) < max(5 * ses, 0.05 * s)
    # noiseless data: exact to the solver's tolerance
    fa, fs, _, _ = fit_logistic(alpha, logistic(alpha, 0.5, 12.0))
    assert fa == pytest.approx(0.5, abs=1e-6) and fs == pytest.approx(12.0, rel=1e-5)
    # no transition in the data: no alpha_50
    assert all(math.isnan(v) for v in fit_logistic(alpha, np.zeros_like(alpha)))


def test_pooled_fit_is_fit_of_mean():
    import xarray as xr

    alpha = np.round(np.arange(0.0, 1.0001, 0.05), 3)
    curves = xr.DataArray(np.stack([logistic(alpha, c, 20.0) for c in (0.3, 0.4, 0.5)]),
                          dims=("realisation", "alpha"), coords={"alpha": alpha})
    pool = alpha50_pooled(curves)
    ref = fit_logistic(alpha, curves.mean("realisation").values)
    assert float(pool["alpha_50"]) == pytest.approx(ref[0], rel=1e-12)
    # point-symmetric ensemble of logistics: the pooled inflection is the middle one (the grid
    # [0, 1] is not symmetric about 0.4 and the mean is not itself a logistic: allow 1e-4)
    assert float(pool["alpha_50"]) == pytest.approx(0.4, abs=1e-4)


# ----------------------------------------------------------------------------- CLI


def test_cli_phase_boundary_json(capsys):
    from myometrium.cli import main

    rc = main(["phase-boundary", "--D", "1.0", "--nc", "0.6", "--realizations", "2", "--L", "8",
               "--steps", "3000", "--seed", "5", "--tol", "0.02", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["alpha_c"]) == 2 and len(out["alpha_50"]) == 2
    ac = np.array([np.nan if v is None else v for v in out["alpha_c"]], float)
    assert out["mean"] == pytest.approx(np.nanmean(ac)) if np.isfinite(ac).any() else out["mean"] is None
    assert out["alpha_c_2cell"] is None or out["alpha_c_2cell"] > 0
    assert main(["phase-boundary", "--D", "1.0", "--nc", "1.5", "--realizations", "2", "--json"]) == 2


# ----------------------------------------------------------------------------- experiment entry


def test_boundary_tiny_profile_and_resume(tmp_path):
    from myometrium.experiments.base import Profile, RunContext
    from myometrium.experiments.phase_boundary import FIGURES, boundary, scale

    ctx = RunContext(out=tmp_path, executor="serial", progress=False)
    b = boundary(Profile("tiny"), ctx, D=1.0)
    sc = scale(Profile("tiny"))
    assert b["alpha_c"].dims == ("realisation", "nc") and b.sizes["realisation"] == sc.M
    ac = b["alpha_c"].values
    np.testing.assert_allclose(b["alpha_c_mean"].values, np.nanmean(ac, axis=0))
    np.testing.assert_allclose(b["alpha_c_sd"].values, np.nanstd(ac, axis=0, ddof=1))
    assert (b["alpha_c_lo"].values <= ac).all()
    files = sorted(p.name for p in (tmp_path / "store").rglob("*.nc"))
    assert len(files) == sc.M * len(sc.nc_values)
    b2 = boundary(Profile("tiny"), ctx, D=1.0)  # second call: every task comes from the store
    assert sorted(p.name for p in (tmp_path / "store").rglob("*.nc")) == files
    np.testing.assert_array_equal(b2["alpha_c"].values, ac)
    assert set(FIGURES) == {"2a", "2b", "A3", "A4", "A5", "A6", "A7"}


def _pb_args(prof, D, nc, m, **kw):
    import dataclasses

    from myometrium.experiments.base import Profile
    from myometrium.experiments.phase_boundary import _task_args, scale

    return _task_args(dataclasses.replace(scale(Profile(prof)), **kw), D, nc, m)


def _same(a, b):
    for v in a.data_vars:
        if "wall" in v:
            continue
        x, y = a[v].values, b[v].values
        assert (np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)), v


def test_realisations_batched_give_the_bits_of_one_task_each():
    """The lockstep driver (one simulate call per round for every realisation) asks for the same
    gains as the per-realisation task, so on the CPU every result is the same bits."""
    from myometrium.experiments.phase_boundary import realisation_task, realisations_task

    for D, nc in ((1.0, 0.7), (0.5, 0.2)):
        a = _pb_args("tiny", D, nc, 0)
        a.pop("m")
        many = realisations_task({**a, "ms": [0, 1], "max_members": 3})
        for m in range(2):
            _same(realisation_task(_pb_args("tiny", D, nc, m)), many.isel(realisation=m))


def test_saturated_f_o_points_equal_the_simulated_ones():
    """Below fo_saturate consecutive gains with f_o = 1 the grid is set to 1 without running: the
    whole grid simulated gives 1 there too, and the rest of the grid is the same."""
    from myometrium.experiments.phase_boundary import realisation_task

    n_sat = 0
    for D, nc, m in ((1.0, 0.7, 1), (0.5, 0.2, 0), (1.0, 0.2, 1)):
        cut = realisation_task(_pb_args("tiny", D, nc, m, fo_saturate=1, fo_batch=1))
        full = realisation_task(_pb_args("tiny", D, nc, m, fo_saturate=0, fo_batch=1))
        sat = cut["fo_run"].values == 2
        n_sat += int(sat.sum())
        np.testing.assert_array_equal(full["f_o"].values[sat], 1.0)
        np.testing.assert_array_equal(cut["f_o"].values, full["f_o"].values)
        assert float(cut["alpha_c"]) == float(full["alpha_c"])
    assert n_sat > 0  # the rule was exercised


def test_bracket_from_alpha_lin_finds_the_transition_of_the_full_k_section():
    """critical_gain_from_linear and the k-section from [0, alpha_max] bracket the same transition:
    their alpha_c differ by at most one tolerance, and each final bracket oscillates at its lower
    end and settles at its upper end."""
    from myometrium.experiments.phase_boundary import realisation_task

    for D, nc, m in ((1.0, 0.7, 1), (0.5, 0.2, 1)):
        lin = realisation_task(_pb_args("tiny", D, nc, m, bracket="linear"))
        full = realisation_task(_pb_args("tiny", D, nc, m, bracket="full"))
        tol = float(lin["alpha_c"].attrs["tol"])
        assert abs(float(lin["alpha_c"]) - float(full["alpha_c"])) <= tol + 1e-12
        assert float(lin["alpha_c"]) - float(lin["alpha_c_lo"]) <= tol + 1e-12
        assert float(lin["alpha_c"]) >= float(lin["alpha_lin"]) - tol


def test_alpha_lin_is_the_same_bits_on_every_call():
    from myometrium.analysis.linear_stability import linear_critical_gain

    t = _tissue_for_lin()
    r = [linear_critical_gain(t, 1.0) for _ in range(2)]
    assert r[0].alpha_lin == r[1].alpha_lin and r[0].eigenvalue == r[1].eigenvalue


def _tissue_for_lin():
    from myometrium.params import TissueParams
    from myometrium.tissue import member_rng, realise_tissue

    return realise_tissue(TissueParams(L=12, D=1.0, nc=0.7), member_rng(3, 1))


def test_the_batched_sweep_equals_the_per_realisation_sweep(tmp_path):
    """sweep() with the simulations batched per (D, n_c) (the GPU path, here on the CPU) gives the
    per-realisation sweep's values: alpha_lin from linear_task, the searches from realisations_task."""
    from myometrium.experiments.base import Profile, RunContext
    from myometrium.experiments.phase_boundary import sweep

    one = sweep(Profile("tiny"), RunContext(out=tmp_path / "a", workers=1, executor="serial", progress=False))
    ctx = RunContext(out=tmp_path / "b", workers=1, executor="serial", progress=False, extra={"pb_batch": True})
    many = sweep(Profile("tiny"), ctx)
    for v in one.data_vars:
        if "wall" in v:
            continue
        x, y = one[v].values, many[v].transpose(*one[v].dims).values
        assert (np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else np.array_equal(x, y)), v
