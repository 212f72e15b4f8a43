"""Early-warning signals against independent references.

scipy.signal / numpy.fft per-cell reference of the window metrics; scipy.stats.kendalltau for tau_K;
sklearn.metrics for ROC/AUC; the exact Kendall null against scipy's exact p-values and against the
false-positive rate measured on white noise; streamed (observer) vs offline (recorded) metrics on an
engine run; ewstools' rolling variance + Kendall tau where its definitions coincide with ours.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import scipy.stats
import xarray as xr
from sklearn.metrics import roc_auc_score
from sklearn.metrics import roc_curve as sk_roc_curve

from myometrium.analysis.ews import (
    METRICS,
    SUBSETS,
    Preprocessing,
    RollingEWS,
    auc,
    evaluate_classifier,
    fnr_at_fpr,
    hann,
    kendall_null_pmf,
    kendall_null_sf,
    kendall_tau,
    kendall_threshold,
    roc_curve,
    rolling_kendall,
    rolling_metrics,
    rolling_metrics_from_recording,
    sentinel_decision,
    sentinel_tau,
    window_cell_stats,
    window_metrics,
)
from myometrium.engine import simulate
from myometrium.errors import ParameterError
from myometrium.observers import MemoryRecorder
from myometrium.params import (
    BurnInRamp,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)

# ----------------------------------------------------------------------------- window metrics


def _reference_cell(x, prep: Preprocessing):
    """Straightforward one-cell implementation with scipy.signal / numpy.fft (independent code)."""
    N = x.size
    y = np.asarray(x, dtype=float)
    if prep.detrend:
        y = scipy.signal.detrend(y, type="linear")
    elif prep.demean:
        y = y - y.mean()
    w = scipy.signal.windows.hann(N, sym=True) if prep.taper else np.ones(N)
    Ew = np.mean(w**2)
    power = np.mean((w * y) ** 2) / Ew
    z = w * y
    if prep.standardize:
        z = z / z.std()
    P = 2.0 / N**2 * np.abs(np.fft.rfft(z)) ** 2
    return power, P[1 : N // 2 + 1].max()


@pytest.mark.parametrize(
    "prep",
    [
        Preprocessing(),
        Preprocessing(detrend=False),
        Preprocessing(taper=False),
        Preprocessing(standardize=False),
        Preprocessing(demean=False, detrend=False, taper=False, standardize=False),
    ],
)
@pytest.mark.parametrize("N", [256, 257])  # even and odd N (the Nyquist bin exists only for even N)
def test_window_stats_match_reference(prep, N):
    rng = np.random.default_rng(1)
    t = np.arange(N)
    # trend + offset + a sinusoid + noise, different per cell
    x = (0.3 + 1e-3 * t[None, :] * rng.normal(size=(7, 1)) + np.sin(2 * np.pi * 0.05 * t)[None, :]
         * rng.random((7, 1)) + 0.1 * rng.normal(size=(7, N)))
    power, peak = window_cell_stats(x, prep, block=3)  # block=3: exercises the cell batching
    for i in range(7):
        p_ref, k_ref = _reference_cell(x[i], prep)
        # float64 round-off of O(N) sums: 1e-10 relative is ~1e6 ulps of headroom
        assert power[i] == pytest.approx(p_ref, rel=1e-10)
        assert peak[i] == pytest.approx(k_ref, rel=1e-10)


def test_hann_matches_scipy_symmetric():
    np.testing.assert_allclose(hann(33), scipy.signal.windows.hann(33, sym=True), atol=1e-15)


def test_window_metrics_subset_reductions_and_paper_power():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(10, 128)) * np.arange(1, 11)[:, None]
    ctrl = np.array([1, 0, 1, 0, 1, 1, 0, 0, 1, 1], dtype=bool)
    m = window_metrics(x, ctrl)
    power, peak = window_cell_stats(x)
    for j, mask in enumerate((ctrl, ~ctrl, np.ones(10, bool))):
        np.testing.assert_allclose(m[:, j], [power[mask].mean(), power[mask].max(),
                                             peak[mask].mean(), peak[mask].max()], rtol=1e-14)
    # with detrend and taper off, avgpower is the paper's p_i = mean square of mean-removed V (Sec. 3.3)
    m0 = window_metrics(x, ctrl, Preprocessing(detrend=False, taper=False))
    np.testing.assert_allclose(m0[0, 2], x.var(axis=1).mean(), rtol=1e-12)
    # an empty subset (n_c = 1) gives NaN, not an error
    assert np.isnan(window_metrics(x, np.ones(10, bool))[:, 1]).all()
    # a cell constant up to round-off has no standardised spectrum: NaN, left out of avg/max peak
    x2 = x.copy()
    x2[0] = 0.37 + 1e-17 * rng.normal(size=128)
    _, pk = window_cell_stats(x2)
    assert np.isnan(pk[0]) and np.isfinite(pk[1:]).all()
    m2 = window_metrics(x2, ctrl)
    np.testing.assert_allclose(m2[2, 0], pk[ctrl & (np.arange(10) > 0)].mean(), rtol=1e-14)


def test_standardised_peak_of_pure_tone_is_its_spectral_share():
    # unit-variance sinusoid on an exact Fourier bin, no taper, no detrend: the one-sided periodogram holds all
    # of the variance in that bin, 2/N^2 |X_k|^2 = 1 (Parseval)
    N, k = 512, 20
    x = np.sin(2 * np.pi * k * np.arange(N) / N)[None, :]
    _, peak = window_cell_stats(x, Preprocessing(detrend=False, taper=False))
    assert peak[0] == pytest.approx(1.0, rel=1e-12)


def test_rolling_metrics_windows_and_bad_input():
    rng = np.random.default_rng(3)
    traj = rng.normal(size=(1000, 3, 3))
    da = rolling_metrics(traj, np.zeros((3, 3), bool), window=256, stride=100)
    assert da.sizes["window"] == (1000 - 256) // 100 + 1
    np.testing.assert_array_equal(da["window_end_index"], 255 + 100 * np.arange(da.sizes["window"]))
    np.testing.assert_allclose(da.isel(window=2).values,
                               window_metrics(traj[200:456].reshape(256, -1).T, np.zeros(9, bool)))
    with pytest.raises(ParameterError):
        rolling_metrics(traj, np.zeros((3, 3), bool), window=2)
    with pytest.raises(ParameterError):
        Preprocessing(taper="yes")


# ----------------------------------------------------------------------------- streaming vs offline


def test_streamed_metrics_equal_offline_metrics_of_recording():
    """Run the engine once with RollingEWS and a MemoryRecorder of V_obs; the metrics must agree.

    chunk=100 with window=300, stride=70 makes windows straddle chunk boundaries and ring-buffer
    wrap-arounds at every phase.
    """
    L, steps = 6, 1200
    sched = BurnInRamp(alpha_start=1.2, alpha_stop=0.9, t_burn=20.0, t_ramp=80.0)
    cfg = SimulationConfig(
        tissue=TissueParams(L=L, nc=0.5, init_amplitude=0.3),
        noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
        integration=IntegrationParams(dt=0.1, steps=steps),
        schedule=sched, seed=11, members=2,
    )
    obs = RollingEWS(window=300, stride=70, schedules=sched)
    rec = MemoryRecorder(fields=("V_obs",))
    ds = simulate(cfg, observers=[obs, rec], chunk=100)
    off = rolling_metrics_from_recording(ds, "rec_V_obs", window=300, stride=70)
    n_w = (steps - 300) // 70 + 1
    assert ds.sizes["window"] == n_w
    np.testing.assert_array_equal(ds["window_end_step"], off["window_end_step"])
    # same samples, same arithmetic up to the order of the ring-buffer copy: equal to round-off
    np.testing.assert_allclose(ds["ews"].values, off["ews"].values, rtol=1e-12, atol=0)
    # window end times and alpha there
    np.testing.assert_allclose(ds["window_end_time"], ds["window_end_step"] * 0.1)
    np.testing.assert_allclose(ds["alpha_end"].isel(member=1), sched.alpha(ds["window_end_time"].values))
    # V_obs carries the observation noise: its power exceeds that of V by ~sigma_obs^2
    assert float(ds["ews"].sel(metric="avgpower", subset="all").min()) > 0.5 * 0.1**2


# ----------------------------------------------------------------------------- Kendall tau


def test_kendall_tau_equals_scipy():
    rng = np.random.default_rng(4)
    y = rng.normal(size=(50, 40)) + 0.03 * np.arange(40)
    ours = kendall_tau(y)
    for i in range(50):
        # continuous values: no ties, so tau-a (ours, the paper's formula) == tau-b (scipy default)
        ref = scipy.stats.kendalltau(np.arange(40), y[i]).statistic
        assert ours[i] == pytest.approx(ref, abs=1e-14)


def test_kendall_tau_a_with_ties_relates_to_scipy_tau_b():
    # with ties only in y: tau_a = tau_b * sqrt((n0 - n_y) / n0), n0 = C(W, 2), n_y = tied y pairs
    y = np.array([1, 2, 2, 3, 1, 5, 5, 5, 0, 4], dtype=float)
    W = y.size
    n0 = W * (W - 1) / 2
    ny = sum(c * (c - 1) / 2 for c in np.unique(y, return_counts=True)[1])
    tb = scipy.stats.kendalltau(np.arange(W), y, variant="b").statistic
    assert kendall_tau(y) == pytest.approx(tb * np.sqrt((n0 - ny) / n0), abs=1e-14)
    assert np.isnan(kendall_tau(np.array([1.0, np.nan, 2.0])))


def test_rolling_kendall_and_sentinel_tau():
    rng = np.random.default_rng(5)
    y = rng.normal(size=(3, 30))
    r = rolling_kendall(y, 10)
    assert np.isnan(r[:, :9]).all()
    np.testing.assert_allclose(r[:, 29], kendall_tau(y[:, 20:]), atol=0)
    da = xr.DataArray(y, dims=("member", "window"))
    np.testing.assert_allclose(sentinel_tau(da, W=10).values, kendall_tau(y[:, 20:]))
    np.testing.assert_allclose(sentinel_tau(da).values, kendall_tau(y))
    with pytest.raises(ParameterError):
        sentinel_tau(da, W=31)


def test_kendall_null_matches_scipy_exact_pvalues():
    for W in (5, 9, 14):
        tau, p = kendall_null_pmf(W)
        assert p.sum() == pytest.approx(1.0, abs=1e-13)
        # scipy's exact one-sided p-value P(tau >= t) at every support point
        y = np.arange(W, dtype=float)
        for t_idx in range(0, tau.size, 3):
            # a permutation with the wanted number of inversions: swap adjacent pairs greedily
            d = round((1 - tau[t_idx]) * W * (W - 1) / 4)
            perm = list(range(W))
            k = 0
            for i in range(W):
                for j in range(W - 1 - i):
                    if k < d:
                        perm[j], perm[j + 1] = perm[j + 1], perm[j]
                        k += 1
            assert kendall_tau(np.array(perm, float)) == pytest.approx(tau[t_idx], abs=1e-12)
            ref = scipy.stats.kendalltau(y, perm, method="exact", alternative="greater").pvalue
            assert p[t_idx:].sum() == pytest.approx(ref, rel=1e-9, abs=1e-15)


def test_sentinel_false_positive_rate_on_white_noise_and_detection_of_trend():
    """Stationary series are flagged at the Kendall null rate; a planted upward trend is flagged."""
    rng = np.random.default_rng(6)
    W, n = 25, 4000
    theta = kendall_threshold(W, 0.05)
    alpha_exact = kendall_null_sf(W, theta)
    assert alpha_exact <= 0.05
    flagged = sentinel_decision(kendall_tau(rng.normal(size=(n, W))), theta)
    se = np.sqrt(alpha_exact * (1 - alpha_exact) / n)
    # 4 binomial standard errors: a false failure has probability ~6e-5
    assert abs(flagged.mean() - alpha_exact) < 4 * se
    # planted trend, signal-to-noise 0.2 per step: mean tau ~ 0.8, essentially always flagged
    trend = 0.2 * np.arange(W) + rng.normal(size=(n, W))
    assert sentinel_decision(kendall_tau(trend), theta).mean() > 0.99


# ----------------------------------------------------------------------------- ROC / AUC


def test_auc_and_roc_equal_sklearn():
    rng = np.random.default_rng(7)
    pos = rng.normal(0.6, 1.0, size=80)
    neg = rng.normal(0.0, 1.0, size=70)
    # with ties (rounded scores): Mann-Whitney with mid-ranks == trapezoidal AUC
    for p, q in ((pos, neg), (np.round(pos, 1), np.round(neg, 1))):
        y = np.r_[np.ones(p.size), np.zeros(q.size)]
        s = np.r_[p, q]
        assert auc(p, q) == pytest.approx(roc_auc_score(y, s), abs=1e-14)
        fpr, tpr, _ = roc_curve(p, q)
        f2, t2, _ = sk_roc_curve(y, s, drop_intermediate=False)
        pts = {(round(a, 12), round(b, 12)) for a, b in zip(fpr, tpr)}
        pts2 = {(round(a, 12), round(b, 12)) for a, b in zip(f2, t2)}
        assert pts == pts2


def test_fnr_at_fpr_brute_force():
    rng = np.random.default_rng(8)
    pos = rng.normal(1.0, 1.0, size=40)
    neg = rng.normal(0.0, 1.0, size=50)
    best = 1.0
    for th in np.r_[np.concatenate([pos, neg]), -np.inf]:
        if (neg > th).mean() < 0.1:
            best = min(best, 1 - (pos > th).mean())
    assert fnr_at_fpr(pos, neg, 0.1) == pytest.approx(best, abs=1e-15)
    assert np.isnan(auc([np.nan, 1.0], [0.0]))


def test_evaluate_classifier_layout():
    rng = np.random.default_rng(9)
    tau = xr.DataArray(rng.normal(size=(2, 30, 4, 3)), dims=("cls", "member", "metric", "subset"),
                       coords={"cls": ["transition", "null"], "metric": list(METRICS),
                               "subset": list(SUBSETS)})
    tau[0] += 1.0
    ev = evaluate_classifier(tau)
    assert ev["auc"].dims == ("metric", "subset")
    p = tau.sel(cls="transition", metric="maxpeak", subset="all").values
    q = tau.sel(cls="null", metric="maxpeak", subset="all").values
    assert float(ev["auc"].sel(metric="maxpeak", subset="all")) == pytest.approx(
        roc_auc_score(np.r_[np.ones(30), np.zeros(30)], np.r_[p, q]), abs=1e-14)
    assert float(ev["fnr_at_fpr"].sel(metric="maxpeak", subset="all")) == fnr_at_fpr(p, q)
    # the stored ROC curve: at FPR <= f the best TPR; its value just below 0.1 is 1 - FNR@FPR<0.1
    roc = ev["roc_tpr"].sel(metric="maxpeak", subset="all")
    fpr, tpr, _ = sk_roc_curve(np.r_[np.ones(30), np.zeros(30)], np.r_[p, q])
    assert float(roc.sel(fpr=0.5)) == pytest.approx(tpr[fpr <= 0.5].max())
    assert float(roc.sel(fpr=0.09)) == pytest.approx(1 - fnr_at_fpr(p, q))  # 30 negatives: < 0.1 <=> <= 2/30


# ----------------------------------------------------------------------------- ewstools


def test_ewstools_kendall_tau_of_rolling_variance():
    """ewstools: rolling variance (pandas var, ddof=1, stride 1) of the raw state, then pandas Kendall
    tau-b against time. Ours with one cell, DC removal only (no detrend, no taper), stride 1, is the
    ddof=0 variance = (N-1)/N x theirs, and Kendall tau is invariant under that scaling."""
    ewstools = pytest.importorskip("ewstools")
    rng = np.random.default_rng(10)
    n, N = 400, 100
    x = np.cumsum(rng.normal(size=n)) * 0.05 + rng.normal(size=n) * np.linspace(1.0, 1.5, n)
    ts = ewstools.TimeSeries(x)
    ts.compute_var(rolling_window=N)
    ts.compute_ktau()
    ours = rolling_metrics(x[:, None], np.zeros(1, bool), window=N, stride=1,
                           prep=Preprocessing(detrend=False, taper=False))
    var = ours.sel(metric="avgpower", subset="all").values
    ref_var = ts.ews["variance"].dropna().values
    np.testing.assert_allclose(var, ref_var * (N - 1) / N, rtol=1e-9)  # pandas' rolling sums: ~1e-12
    assert kendall_tau(var) == pytest.approx(ts.ktau["variance"], abs=1e-12)


# ----------------------------------------------------------------------------- experiment, CLI, claims


def _small_setup():
    from myometrium.experiments.ews import EwsSetup

    return EwsSetup(L=6, ncs=(0.7,), members=3, n_burn=50, n_ramp=600, window=128, stride=32)


def test_experiment_end_to_end_small(tmp_path):
    from myometrium.experiments.base import RunContext
    from myometrium.experiments.ews import ensemble, evaluate, trajectory_tasks

    setup = _small_setup()
    ctx = RunContext(out=tmp_path, workers=1, executor="serial", progress=False)
    ens = ensemble(setup, {0.7: 0.12}, ctx)
    # 650 steps, windows of 128 every 32: 17 windows; those starting at step >= 50: w >= 2 -> 15
    assert ens.sizes["window"] == (650 - 128) // 32 + 1 == setup.n_windows
    assert setup.ramp_windows == 15
    ev = evaluate(ens)
    assert ev.attrs["W"] == 15
    x = ens["ews"].sel(nc=0.7, cls="null", member=1, metric="avgpower", subset="all").values
    assert float(ev["tau"].sel(nc=0.7, cls="null", member=1, metric="avgpower", subset="all")) == \
        pytest.approx(scipy.stats.kendalltau(np.arange(15), x[-15:]).statistic, abs=1e-14)
    p = ev["tau"].sel(nc=0.7, cls="transition", metric="maxpeak", subset="uncontrolled").values
    q = ev["tau"].sel(nc=0.7, cls="null", metric="maxpeak", subset="uncontrolled").values
    assert float(ev["auc"].sel(nc=0.7, metric="maxpeak", subset="uncontrolled")) == pytest.approx(
        roc_auc_score(np.r_[np.ones(3), np.zeros(3)], np.r_[p, q]), abs=1e-14)
    # ramps as the SI prescribes: transition alpha_c + 0.2 -> alpha_c, null alpha_c + 0.6 -> + 0.4
    a = ens["alpha_end"].sel(nc=0.7)
    # recorded sample j is the state after step j + 1: the last window ends at step 16 * 32 + 128
    assert int(ens["window_end_step"][-1]) == 16 * 32 + 128
    # ... at t = 64.0: alpha = 0.32 - 0.2 (64 - 5) / 60
    assert float(a.sel(cls="transition").isel(member=0, window=-1)) == pytest.approx(
        0.32 - 0.2 * (64.0 - 5.0) / 60.0, abs=1e-12)
    t_end = ens["window_end_time"].values
    np.testing.assert_allclose(a.sel(cls="null").isel(member=2).values,
                               0.72 - 0.2 * np.clip((t_end - 5.0) / 60.0, 0, 1), atol=1e-12)
    # the stored task results hold only the metric curves, never the trajectory
    from myometrium.runtime import ResultStore

    store = ResultStore(ctx.store_dir)
    for t in trajectory_tasks(setup, {0.7: 0.12}):
        assert set(store.load(t.key).data_vars) == {"ews", "spatial_ews", "alpha_end"}
    # resuming: a second call finds every task in the store (same numbers)
    ens2 = ensemble(setup, {0.7: 0.12}, ctx)
    np.testing.assert_array_equal(ens2["ews"].values, ens["ews"].values)


def _fake_boundary(values):
    """A phase boundary alpha_c_mean(n_c) with the given values (NaN: no gain suppresses there)."""
    ncs = sorted(values)
    return xr.Dataset({"alpha_c_mean": ("nc", [values[n] for n in ncs])}, coords={"nc": ncs})


def test_ensembles_run_only_where_alpha_c_exists(tmp_path, monkeypatch):
    """At paper scale the smallest n_c has no alpha_c (Fig. 2a's curves end there): Fig. 5 runs its
    ensembles at the other n_c and reports the one left out, instead of failing."""
    import dataclasses

    from myometrium.claims.ews import claim_auc_grows
    from myometrium.errors import MyometriumError
    from myometrium.experiments import phase_boundary
    from myometrium.experiments.base import Profile, RunContext
    from myometrium.experiments.ews import compute, defined_setup, resolve_alpha_c
    from myometrium.runtime.store import read_netcdf, write_netcdf

    vals = {0.1: np.nan, 0.4: 0.30, 0.7: 0.12}
    monkeypatch.setattr(phase_boundary, "boundary", lambda profile, ctx, D=1.0: _fake_boundary(vals))
    ctx = RunContext(out=tmp_path, workers=1, executor="serial", progress=False)
    setup = dataclasses.replace(_small_setup(), ncs=(0.1, 0.55, 0.7))
    got, ac, missing = defined_setup(Profile("tiny"), ctx, setup)
    assert got.ncs == (0.55, 0.7) and missing == [0.1]
    assert ac == {0.55: pytest.approx(0.21, abs=1e-12), 0.7: 0.12}  # linear in n_c between 0.4 and 0.7
    with pytest.raises(MyometriumError, match="n_c = 0.1"):  # asked for explicitly: refused
        resolve_alpha_c(Profile("tiny"), ctx, (0.1,))
    ds = compute(Profile("tiny"), ctx, setup=dataclasses.replace(setup, ncs=(0.1, 0.7)))
    assert list(ds["nc"].values) == [0.7] and ds.attrs["nc_without_alpha_c"] == [0.1]
    assert "n_c without alpha_c at this scale, not run: 0.1" in claim_auc_grows(ds)["measured"]
    write_netcdf(ds, tmp_path / "fig5.nc")  # as a redraw reads it back (one value: a scalar attribute)
    assert "not run: 0.1" in claim_auc_grows(read_netcdf(tmp_path / "fig5.nc"))["measured"]
    monkeypatch.setattr(phase_boundary, "boundary", lambda profile, ctx, D=1.0: _fake_boundary({0.1: np.nan}))
    with pytest.raises(MyometriumError, match="exists at none"):
        defined_setup(Profile("tiny"), ctx, setup)


def test_cli_ews_json(tmp_path, capsys):
    import json

    from myometrium.cli import main

    rc = main(["ews", "--nc", "0.7", "--members", "2", "--L", "6", "--alpha-c", "0.12", "--n-win", "128",
               "--stride", "32", "--n-burn", "50", "--n-ramp", "600", "--out", str(tmp_path), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(res["auc"]) == set(METRICS) and set(res["auc"]["avgpower"]) == set(SUBSETS)
    assert all(0.0 <= res["auc"][m][s] <= 1.0 for m in METRICS for s in SUBSETS)
    assert set(res["fnr_at_fpr_0.1"]) == set(METRICS)
    assert res["W"] == 15
    assert main(["ews", "--nc", "1.5", "--alpha-c", "0.1", "--json"]) == 2


def _claims_ds(auc_by_subset):
    ncs = [0.5, 0.6, 0.7, 0.8, 0.9]
    auc_arr = np.zeros((5, len(METRICS), 3))
    for j, s in enumerate(SUBSETS):
        auc_arr[:, :, j] = np.asarray(auc_by_subset[s])[:, None]
    rng = np.random.default_rng(0)
    tau = rng.normal(size=(5, 2, 100, len(METRICS), 3))
    return xr.Dataset(
        {"auc": (("nc", "metric", "subset"), auc_arr), "fnr_at_fpr": (("nc", "metric", "subset"), 1 - auc_arr),
         "tau": (("nc", "cls", "member", "metric", "subset"), tau)},
        coords={"nc": ncs, "metric": list(METRICS), "subset": list(SUBSETS), "cls": ["transition", "null"]},
        attrs={"L": 64, "members": 100, "W": 71, "max_fpr": 0.1},
    )


def test_claims_verdicts_on_planted_patterns(tmp_path):
    from myometrium.claims.ews import claims_A8, claims_sec33
    from myometrium.plotting.ews import plot_sentinel, save_figure

    up = {"controlled": [0.55, 0.6, 0.7, 0.8, 0.85], "uncontrolled": [0.6, 0.7, 0.8, 0.9, 0.95],
          "all": [0.58, 0.65, 0.75, 0.85, 0.9]}
    rows = claims_sec33(_claims_ds(up))
    assert [r["verdict"] for r in rows[:2]] == ["holds", "holds"]
    assert rows[2]["verdict"] == "does not hold"  # monotone: the maximum is at the edge
    peak = {s: [0.6, 0.7, 0.8, 0.95, 0.7] for s in SUBSETS}
    assert claims_A8(_claims_ds(peak))[1]["verdict"] == "holds"
    down = {s: list(reversed(v)) for s, v in up.items()}
    assert claims_sec33(_claims_ds(down))[0]["verdict"] == "does not hold"
    swapped = {"controlled": up["uncontrolled"], "uncontrolled": up["controlled"], "all": up["all"]}
    assert claims_sec33(_claims_ds(swapped))[1]["verdict"] == "does not hold"
    paths = save_figure(plot_sentinel(_claims_ds(up), "maxpeak"), tmp_path, "A8")
    assert all(p.stat().st_size > 1000 for p in paths)


def test_cli_ews_takes_alpha_c_from_linear_stability_at_its_own_lattice(tmp_path, capsys):
    """Without --alpha-c the ramps end at the mean alpha_lin of 10 realisations of the Fig. 2a seed
    at the command's L and D, computed here directly from linear_critical_gain."""
    import json

    from myometrium.analysis.linear_stability import linear_critical_gain
    from myometrium.cli import main
    from myometrium.params import TissueParams
    from myometrium.tissue import member_rng, realise_tissue

    rc = main(["ews", "--nc", "0.7", "--members", "2", "--L", "6", "--n-win", "128", "--stride", "32",
               "--n-burn", "50", "--n-ramp", "600", "--out", str(tmp_path), "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    tp = TissueParams(L=6, D=1.0, nc=0.7)
    lin = [linear_critical_gain(realise_tissue(tp, member_rng(20260101, m)), 1.0).alpha_lin for m in range(10)]
    assert res["alpha_c"] == pytest.approx(float(np.nanmean(lin)), rel=0, abs=1e-12)
    assert res["alpha_c_source"].startswith("mean alpha_lin")
    assert main(["ews", "--nc", "0.7", "--boundary-profile", "huge", "--json"]) == 2
