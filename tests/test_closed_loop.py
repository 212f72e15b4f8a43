"""The closed loop: controllers in the engine and the sentinel controller, against independent references.

* the open-loop controller given explicitly gives the bits of the default run;
* the sentinel's online metric and tau_K equal the offline analysis (rolling_metrics on a recording
  of the same run's observed V, rolling_kendall; scipy.stats.kendalltau for the incremental count);
* the pulses equal the offline rule (tau_K > theta, refractory time) replayed on the offline tau_K;
* the engine applies the controller's alpha(t): the closed-loop run equals an open-loop run with the
  alpha(t) it produced written out as a Tabulated schedule (the rate law is piecewise linear);
* same bits whatever the batch split; bad input refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.stats

from myometrium.analysis.ews import rolling_kendall, rolling_metrics_from_recording
from myometrium.analysis.sentinel import SentinelController, SentinelParams, pulse_offset
from myometrium.controllers import ScheduleGains
from myometrium.engine import simulate
from myometrium.errors import ParameterError
from myometrium.observers import MemoryRecorder, RunInfo
from myometrium.params import (
    BurnInRamp,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)

SCHED = BurnInRamp(alpha_start=1.0, alpha_stop=0.0, t_burn=20.0, t_ramp=400.0)
P = SentinelParams(window=256, ews_stride=64, stride=64, W=6, theta=0.3, kappa=0.01, width=6.4,
                   refractory=25.6)


def _cfg(members=3, steps=5120, nc=0.5):
    return SimulationConfig(tissue=TissueParams(L=8, nc=nc), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                            integration=IntegrationParams(steps=steps, equilibration=0), members=members,
                            schedule=SCHED)


@pytest.fixture(scope="module")
def closed():
    return simulate(_cfg(), controller=SentinelController(P), observers=[MemoryRecorder(("V_obs",))])


def test_open_loop_controller_gives_the_default_bits():
    cfg = _cfg(members=2, steps=1500)
    a = simulate(cfg)
    b = simulate(cfg, controller=ScheduleGains([SCHED, SCHED], cfg.integration.dt))
    for v in ("V", "g", "mu", "power", "mu_bar"):
        assert np.array_equal(a[v].values, b[v].values, equal_nan=True)


def test_online_statistics_equal_the_offline_analysis(closed):
    off = rolling_metrics_from_recording(closed, "rec_V_obs", window=P.window, stride=P.ews_stride)
    m = off["ews"].sel(metric="avgpower", subset="controlled").values
    assert np.array_equal(off["window_end_step"].values, closed["ctrl_window_end_step"].values)
    np.testing.assert_array_equal(closed["ctrl_metric"].values, m)
    tau_off = rolling_kendall(m, P.W)
    np.testing.assert_array_equal(closed["ctrl_tau"].values, tau_off)
    # the pulses: the rule replayed offline at every decision (a window ends on each decision here)
    dt = 0.1
    for b in range(closed.sizes["member"]):
        last, expected = -np.inf, []
        for e, k in enumerate(closed["ctrl_window_end_step"].values):
            t = k * dt
            if tau_off[b, e] > P.theta and t - last >= P.refractory - 1e-12:
                expected.append(int(k))
                last = t
        got = closed["pulse_step"].values[closed["pulse_member"].values == b]
        assert got.tolist() == expected
    assert int(closed["n_pulses"].sum()) > 0  # the test exercises pulses
    # the avgpower trigger skips the FFT: every time-domain curve is the offline (FFT-computing)
    # analysis's bits, the periodogram curves are NaN
    ce = closed["ctrl_ews"]
    for metric in ("avgpower", "maxpower"):
        ref = off["ews"].sel(metric=metric).transpose("member", "window", "subset")
        np.testing.assert_array_equal(ce.sel(metric=metric).transpose("member", "ctrl_window", "subset").values,
                                      ref.values)
    assert np.isnan(ce.sel(metric=["avgpeak", "maxpeak"]).values).all()


def test_a_periodogram_trigger_computes_the_periodogram():
    cfg = _cfg(members=1, steps=1500)
    p = dataclasses.replace(P, metric="maxpeak", subset="all")
    ds = simulate(cfg, controller=SentinelController(p), observers=[MemoryRecorder(("V_obs",))])
    off = rolling_metrics_from_recording(ds, "rec_V_obs", window=p.window, stride=p.ews_stride)
    np.testing.assert_array_equal(ds["ctrl_metric"].values, off["ews"].sel(metric="maxpeak", subset="all").values)
    assert np.isfinite(ds["ctrl_metric"].values).all()


def test_incremental_kendall_equals_scipy():
    rng = np.random.default_rng(3)
    y = rng.standard_normal((2, 40)).cumsum(axis=1)
    c = SentinelController(SentinelParams(W=9))
    info = RunInfo(n_members=2, L=2, dt=0.1, steps=10, t_eq=0, controlled=np.ones((2, 2, 2), bool),
                   n_p=np.ones((2, 2, 2), int))
    c.start([SCHED, SCHED], 0.1, info)
    for e in range(40):
        tau = c._push(y[:, e])
        if e >= 8:
            for b in range(2):
                ref = scipy.stats.kendalltau(np.arange(9), y[b, e - 8: e + 1]).statistic
                assert tau[b] == pytest.approx(ref, abs=1e-15)
        else:
            assert np.isnan(tau).all()


def test_engine_applies_the_controllers_alpha(closed):
    # alpha(t) of member 0: the ramp plus kappa clip(t - t*, 0, w) per pulse -- piecewise linear
    dt = 0.1
    ts = closed["pulse_time"].values[closed["pulse_member"].values == 0]
    knots = np.unique(np.concatenate([[0.0, SCHED.t_burn, SCHED.t_burn + SCHED.t_ramp, 512.0], ts,
                                      ts + P.width]))
    vals = SCHED.alpha(knots) + sum(pulse_offset(knots - t, P) for t in ts)
    open_ = simulate(_cfg(members=1), schedules=Tabulated(times=tuple(knots), values=tuple(vals)),
                     member_ids=[0])
    np.testing.assert_allclose(open_["V"].values[0], closed["V"].values[0], rtol=0, atol=1e-9)
    # and alpha at the decisions is that piecewise-linear alpha
    d = closed["decision_step"].values * dt
    np.testing.assert_allclose(closed["ctrl_alpha"].values[0], np.interp(d, knots, vals), atol=1e-12)


def test_same_bits_whatever_the_batch_split(closed):
    parts = [simulate(_cfg(), member_ids=ids, controller=SentinelController(P)) for ids in ([0], [1, 2])]
    for b, (part, i) in enumerate([(parts[0], 0), (parts[1], 0), (parts[1], 1)]):
        for v in ("V", "mu", "ctrl_tau", "ctrl_metric", "ctrl_alpha"):
            assert np.array_equal(part[v].values[i], closed[v].values[b], equal_nan=True), v
        sel = part["pulse_member"].values == b
        assert part["pulse_step"].values[sel].tolist() == \
            closed["pulse_step"].values[closed["pulse_member"].values == b].tolist()


@pytest.mark.parametrize("kw,name", [({"theta": 1.5}, "theta"), ({"theta": -1.01}, "theta"),
                                     ({"kappa": -0.1}, "kappa"), ({"width": 0.0}, "width"),
                                     ({"stride": 100}, "stride"), ({"law": "step"}, "law"),
                                     ({"metric": "variance"}, "metric")])
def test_bad_sentinel_parameters(kw, name):
    with pytest.raises(ParameterError, match=name):
        SentinelParams(**kw)


def test_empty_subset_refused():
    with pytest.raises(ParameterError, match="subset"):
        simulate(_cfg(members=1, steps=600, nc=0.0), controller=SentinelController(P))


# ----------------------------------------------------------------------------- experiment and CLI
TINY = dict(L=8, nc=0.7, members=2, n_burn=500, n_ramp=1_500, window=256, stride=64, W=8,
            thetas=(0.3,), kappa_factors=(), width_factors=())


@pytest.fixture(scope="module")
def cl1(tmp_path_factory):
    from myometrium.experiments.base import RunContext
    from myometrium.experiments.closed_loop import LoopSetup, ensembles

    ctx = RunContext(out=tmp_path_factory.mktemp("cl1"), workers=1, executor="serial", progress=False)
    setup = LoopSetup(**TINY, combined=True, train_members=4)
    return setup, ensembles(setup, 0.125, ctx), ctx


def test_closed_loop_experiment_records(cl1):
    setup, ds = cl1[:2]
    dt = setup.dt
    assert list(ds["variant"].values)[0] == "open" and ds.sizes["variant"] == 4
    assert list(ds["trigger"].values) == ["tau", "tau", "tau", "combined"]
    # the open loop (kappa = 0) follows its schedule exactly: the transition ramp of alpha_c = 0.125
    ramp = BurnInRamp(alpha_start=0.325, alpha_stop=0.025, t_burn=setup.n_burn * dt,
                      t_ramp=setup.ramp_steps * dt)
    t = ds["decision_step"].values * dt
    np.testing.assert_allclose(ds["alpha"].sel(cls="transition").isel(variant=0).values,
                               np.broadcast_to(ramp.alpha(t), (2, t.size)), rtol=0, atol=1e-12)
    # closed: alpha = schedule + kappa w per completed pulse (rate law)
    for v in (1, 2):
        p = SentinelParams(**setup.sentinel(float(ds["theta"][v])).to_dict())
        on = ds["pulse_on"].sel(cls="transition").isel(variant=v).values
        assert (on.sum(axis=1) == ds["n_pulses"].sel(cls="transition").isel(variant=v).values).all()
        al = ds["alpha"].sel(cls="transition").isel(variant=v).values
        for m in range(2):
            exp = ramp.alpha(t) + sum(pulse_offset(t - t[d], p) for d in np.flatnonzero(on[m]))
            np.testing.assert_allclose(al[m], exp, rtol=0, atol=1e-12)
    # the summaries are those of the per-member records
    assert float(ds["false_pulse_frac"][1]) == float((ds["n_pulses"].sel(cls="null").isel(variant=1) > 0).mean())


def test_closed_loop_claims_rows(cl1):
    from myometrium.claims.closed_loop import claims_CL1
    from myometrium.claims.common import FAILS, HOLDS, NA

    rows = claims_CL1(cl1[1])
    # protection, theta, trade-off, effort, combined trigger, and one term row per pulse law (exp, rate)
    assert len(rows) == 7 and all(r["verdict"] in (HOLDS, FAILS, NA) for r in rows)
    assert "exp pulses" in rows[5]["claim"] and "rate pulses" in rows[6]["claim"]
    assert rows[2]["verdict"] == NA  # one (kappa, w) point only: no trend to measure
    assert "tau_K" in rows[4]["measured"] and "combined" in rows[4]["measured"]


def test_term_runs_both_pulse_laws(cl1):
    setup, ds = cl1[:2]
    assert list(ds["loop"].values) == ["open", "closed", "closed-rate"]
    assert list(ds["term_law"].values) == ["none", "exp", "rate"]
    dt = setup.dt
    t = ds["term_decision_step"].values * dt
    for lp in ("closed", "closed-rate"):
        p = SentinelParams(**dict(setup.sentinel(law=str(ds["term_law"].sel(loop=lp).values)).to_dict()))
        assert p.tau_p == pytest.approx(setup.lift / setup.rate) and p.lift == pytest.approx(setup.lift)
        al = ds["term_alpha"].sel(loop=lp).values
        al0 = ds["term_alpha"].sel(loop="open").values
        on = ds["term_pulse_on"].sel(loop=lp).values
        for m in range(al.shape[0]):
            exp = al0[m] + sum(pulse_offset(t - t[d], p) for d in np.flatnonzero(on[m]))
            np.testing.assert_allclose(al[m], exp, rtol=0, atol=1e-12)


def test_joint_sweep_variants_are_the_full_grid():
    import itertools

    from myometrium.experiments.closed_loop import LoopSetup

    s = LoopSetup(thetas=(0.3,), kappa_factors=(0.5, 2.0), width_factors=(0.5, 2.0))
    v = s.variants()
    k0, w0 = s.lift / (s.stride * s.dt), s.stride * s.dt
    grid = {(round(p.kappa, 15), round(p.width, 15)) for _, p in v[1:] if p.theta == s.theta}
    want = {(round(a * k0, 15), round(b * w0, 15)) for a, b in itertools.product((0.5, 1.0, 2.0), repeat=2)}
    assert grid == want and len(v) == 1 + 9 + 1
    assert v[0][1].kappa == 0.0 and v[0][1].lift == 0.0  # the open loop pulses nothing


def _tradeoff_ds(gain):
    import xarray as xr

    lift = np.array([0.0, 0.05, 0.025, 0.1, 0.05])
    n = lift.size
    return xr.Dataset({"time_gained": ("variant", np.asarray(gain, float)),
                       "effort_transition": ("variant", 1.0 + lift),
                       "false_pulse_frac": ("variant", np.zeros(n))},
                      coords={"theta": ("variant", np.full(n, 0.5)), "lift": ("variant", lift),
                              "kappa": ("variant", lift / 5), "width": ("variant", np.full(n, 5.0))})


def test_tradeoff_claim_reads_the_trend():
    from myometrium.claims.closed_loop import claim_tradeoff
    from myometrium.claims.common import FAILS, HOLDS

    assert claim_tradeoff(_tradeoff_ds([0, 100, 50, 300, 120]))["verdict"] == HOLDS
    assert claim_tradeoff(_tradeoff_ds([0, 100, 150, 20, 90]))["verdict"] == FAILS


def _cli(args, capsys):
    from myometrium.cli import main

    rc = main(["closed-loop", *args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("bad", [["--theta", "1.5"], ["--theta", "-2"], ["--kappa", "-1"], ["--width", "0"],
                                 ["--width", "-3"], ["--decision-stride", "100"], ["--decision-stride", "0"],
                                 ["--nc", "0", "--subset", "controlled"], ["--nc", "1", "--subset", "uncontrolled"],
                                 ["--law", "step"], ["--term-law", "pulse"], ["--kappa-factors", "0.5,-1"],
                                 ["--width-factors", "0"], ["--W", "2"], ["--term-tail", "0"]])
def test_cli_bad_input_one_line_exit_2_nothing_written(bad, tmp_path, capsys):
    out = tmp_path / "o"
    args = ["--nc", "0.5", "--L", "8", "--alpha-c", "0.1", "--out", str(out), "--json", *bad]
    if bad[0] == "--nc":
        args = args[2:]
    rc, so, se = _cli(args, capsys)
    assert rc == 2 and so == "" and len(se.strip().splitlines()) == 1 and not out.exists()


def test_cli_closed_loop_json(tmp_path, capsys):
    import json

    rc, so, _ = _cli(["--nc", "0.7", "--L", "8", "--members", "1", "--alpha-c", "0.125", "--n-win", "256",
                      "--stride", "64", "--n-burn", "500", "--n-ramp", "1500", "--W", "8", "--theta", "0.3",
                      "--json", "--out", str(tmp_path)], capsys)
    assert rc == 0
    res = json.loads(so)
    assert (tmp_path / "closed_loop.nc").exists()
    for loop in ("open", "closed"):
        r = res[loop]
        assert len(r["n_pulses_transition"]) == 1 and len(r["term_onset_time"]) == 1
        assert len(r["pulse_times_transition"][0]) == r["n_pulses_transition"][0]
    assert res["sentinel"]["theta"] == 0.3 and res["sentinel"]["kappa"] == pytest.approx(0.05 / 6.4)


def test_exponential_law_alpha():
    import dataclasses

    p = dataclasses.replace(P, law="exp", delta_alpha=0.08, tau_p=30.0)
    ds = simulate(_cfg(members=2, steps=3072), controller=SentinelController(p))
    t = ds["decision_step"].values * 0.1
    assert int(ds["n_pulses"].sum()) > 0
    for b in range(2):
        ts = ds["pulse_time"].values[ds["pulse_member"].values == b]
        exp = SCHED.alpha(t) + sum(np.where(t >= s, 0.08 * np.exp(-(t - s) / 30.0), 0.0) for s in ts)
        np.testing.assert_allclose(ds["ctrl_alpha"].values[b], exp, rtol=0, atol=1e-12)


def test_closed_loop_figure_draws_every_term_law(cl1):
    import matplotlib

    matplotlib.use("Agg")
    from myometrium.plotting.closed_loop import plot_closed_loop

    fig = plot_closed_loop(cl1[1])
    labels = [t.get_text() for t in fig.axes[3].get_legend().get_texts()]
    assert labels == ["exp pulses", "rate pulses"]
    # panel (b): one trade-off curve per width, through the grid's points at the default theta
    line = fig.axes[1].get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), cl1[1]["false_pulse_frac"].values[[1]])


def test_combined_trigger_is_trained_on_the_open_loop_ensembles(cl1):
    import json

    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    from myometrium.analysis.ews import sentinel_tau
    from myometrium.experiments.combined import spatial_ensemble
    from myometrium.experiments.ews import EwsSetup

    setup, ds, ctx = cl1
    m = json.loads(ds.attrs["combined_model"])
    # the training ensembles read back from the store, their features by the offline path (xarray
    # sentinel_tau over the last W windows), fitted by scikit-learn directly
    es = EwsSetup(L=8, ncs=(0.7,), members=4, n_burn=500, n_ramp=1_500, window=256, stride=64)
    ens = spatial_ensemble(es, {0.7: 0.125}, ctx)
    tail = ens.isel(window=slice(-setup.W, None))
    tau = sentinel_tau(tail["ews"], dim="window").isel(nc=0)
    stau = sentinel_tau(tail["spatial_ews"], dim="window").isel(nc=0)
    cols = {f"{q}/{s_}": tau.sel(metric=q, subset=s_).values for q in tau["metric"].values
            for s_ in tau["subset"].values}
    cols.update({f"{q}/all": stau.sel(spatial=q).values for q in stau["spatial"].values})
    X = np.stack([np.concatenate([cols[f][0], cols[f][1]]) for f in m["features"]], axis=1)
    y = np.r_[np.ones(4), np.zeros(4)]
    sc = StandardScaler().fit(X)
    lr = LogisticRegression(max_iter=1000).fit(sc.transform(X), y)
    np.testing.assert_allclose(m["coef"], lr.coef_[0], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(m["mean"], sc.mean_, rtol=1e-12)
    # the combined variant's pulses are those its trigger fired, as for every variant
    v = list(ds["variant"].values).index("combined")
    assert (ds["pulse_on"].isel(variant=v).sum("decision") == ds["n_pulses"].isel(variant=v)).all()
