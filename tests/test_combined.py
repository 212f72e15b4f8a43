"""The combined sentinel against the analytic AUC of the optimal linear discriminant.

Twelve independent Gaussian statistics, each shifted by d = 0.5 standard deviations between the
classes: one alone has AUC Phi(d / sqrt 2) = 0.638; the optimal linear combination (Fisher's
discriminant, which logistic regression approaches for equal-covariance Gaussians) has
d' = d sqrt(12) and AUC Phi(d' / sqrt 2) = 0.889. The cross-validated combined score must reach
the latter within its sampling error, and the best single statistic stay near the former.
"""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scipy.stats import norm

from myometrium.analysis.combined import combined_sentinel, out_of_fold_scores
from myometrium.analysis.ews import METRICS, SUBSETS
from myometrium.errors import ParameterError


def _tau(M=300, d=0.5, seed=1):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((1, 2, M, 4, 3))
    x[:, 0] += d
    return xr.DataArray(x, dims=("nc", "cls", "member", "metric", "subset"),
                        coords={"nc": [0.7], "cls": ["transition", "null"], "metric": list(METRICS),
                                "subset": list(SUBSETS)})


def test_combined_reaches_the_fisher_discriminant_auc():
    ds = combined_sentinel(_tau(), folds=5)
    a_opt = norm.cdf(0.5 * np.sqrt(12) / np.sqrt(2))
    a_one = norm.cdf(0.5 / np.sqrt(2))
    # Hanley-McNeil standard error at AUC 0.89 with 300 + 300: ~0.013
    assert float(ds["auc_combined"][0]) == pytest.approx(a_opt, abs=0.04)
    assert float(ds["auc_best_single"][0]) < a_one + 0.08
    assert float(ds["fnr_combined"][0]) < float(ds["fnr_best_single"][0])


def test_scores_are_out_of_fold():
    # pure noise: an in-sample fit would score its own training labels above chance; out-of-fold
    # scores of label-independent features have AUC ~ 0.5
    ds = combined_sentinel(_tau(M=200, d=0.0, seed=4), folds=5)
    assert abs(float(ds["auc_combined"][0]) - 0.5) < 0.08


def test_bad_folds():
    X = np.zeros((6, 2))
    with pytest.raises(ParameterError, match="folds"):
        out_of_fold_scores(X, np.r_[np.ones(3), np.zeros(3)], np.r_[0, 1, 2, 0, 1, 2], folds=4)


def test_spatial_features_join_the_twelve():
    # the signal sits in the two spatial features only (d = 1 each): the best single feature is one of
    # them, with AUC Phi(1 / sqrt 2) = 0.760, and the combination reaches Phi(sqrt 2 / sqrt 2) = 0.841
    from myometrium.analysis.combined import FEATURES
    from myometrium.analysis.spatial import SPATIAL

    rng = np.random.default_rng(7)
    M = 300
    sp = rng.standard_normal((1, 2, M, 2))
    sp[:, 0] += 1.0
    sp = xr.DataArray(sp, dims=("nc", "cls", "member", "spatial"),
                      coords={"nc": [0.7], "cls": ["transition", "null"], "spatial": list(SPATIAL)})
    ds = combined_sentinel(_tau(M=M, d=0.0, seed=8), spatial_tau=sp, folds=5)
    assert list(ds["feature"].values) == list(FEATURES)
    assert str(ds["best_single"].values[0]) in ("moran/all", "spatial_var/all")
    assert float(ds["auc_best_single"][0]) == pytest.approx(norm.cdf(1 / np.sqrt(2)), abs=0.05)
    assert float(ds["auc_combined"][0]) == pytest.approx(norm.cdf(1.0), abs=0.05)


def test_frozen_model_scores_as_sklearn():
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    from myometrium.analysis.combined import FEATURES, fit_combined

    rng = np.random.default_rng(5)
    X = rng.standard_normal((80, 14)) * np.linspace(0.5, 3, 14) + np.linspace(-1, 1, 14)
    y = (X[:, 0] + 0.5 * X[:, 12] + rng.standard_normal(80) > 0).astype(int)
    X[:, 3] = 0.25  # a constant feature is dropped
    m = fit_combined(X, y)
    assert FEATURES[3] not in m.features and len(m.features) == 13
    keep = [FEATURES.index(f) for f in m.features]
    ref = make_pipeline(StandardScaler(), LogisticRegression(max_iter=1000)).fit(X[:, keep], y)
    Xt = rng.standard_normal((20, 14))
    np.testing.assert_allclose(m.score(Xt[:, m.index]), ref.decision_function(Xt[:, keep]), rtol=1e-10, atol=1e-10)
    assert hash(m) == hash(fit_combined(X, y))  # frozen and deterministic: a store key


def test_features_are_kendall_taus_of_the_curves():
    from myometrium.analysis.combined import sentinel_features

    rng = np.random.default_rng(9)
    ews = rng.standard_normal((3, 10, 4, 3))
    sp = rng.standard_normal((3, 10, 2))
    f = sentinel_features(ews, sp)
    import scipy.stats

    for b in range(3):
        for j in range(12):
            ref = scipy.stats.kendalltau(np.arange(10), ews[b, :, j // 3, j % 3]).statistic
            assert f[b, j] == pytest.approx(ref, abs=1e-15)
        for q in range(2):
            assert f[b, 12 + q] == pytest.approx(scipy.stats.kendalltau(np.arange(10), sp[b, :, q]).statistic,
                                                 abs=1e-15)


def test_cl3_experiment_on_a_small_ensemble(tmp_path):
    from sklearn.metrics import roc_auc_score

    from myometrium.claims.closed_loop import claims_CL3
    from myometrium.experiments.base import RunContext
    from myometrium.experiments.combined import evaluate, spatial_ensemble
    from myometrium.experiments.ews import EwsSetup, run_trajectory, trajectory_tasks

    setup = EwsSetup(L=8, ncs=(0.7,), members=4, n_burn=500, n_ramp=1_500, window=256, stride=64)
    ctx = RunContext(out=tmp_path, workers=1, executor="serial", progress=False)
    ens = spatial_ensemble(setup, {0.7: 0.125}, ctx)
    # the same trajectories as Fig. 5: the 12 curves of member 1 of the null class are Fig. 5's bits
    t = trajectory_tasks(setup, {0.7: 0.125})[setup.members + 1]
    assert t.args.cls == "null" and t.args.member == 1
    np.testing.assert_array_equal(ens["ews"].sel(cls="null").isel(nc=0, member=1).values,
                                  run_trajectory(t.args)["ews"].isel(member=0).values)
    # ... and the same stored results: Fig. 5's ensemble computes nothing after CL3's
    from myometrium.experiments.ews import ensemble

    done = ctx.extra["task_stats"]["computed"]
    fig5 = ensemble(setup, {0.7: 0.125}, ctx)
    assert ctx.extra["task_stats"]["computed"] == done == 2 * setup.members
    np.testing.assert_array_equal(fig5["ews"].values, ens["ews"].values)
    ds = evaluate(ens)
    # W: the windows [64 w, 64 w + 256) that start inside the ramp (step >= 500)
    assert ds.sizes["feature"] == 14 and ds.attrs["W"] == sum(64 * w >= 500 for w in range((2000 - 256) // 64 + 1))
    for f in ("avgpower/uncontrolled", "maxpeak/all", "moran/all", "spatial_var/all"):
        q, sub = f.split("/")
        x = (ds["tau"].sel(metric=q, subset=sub) if q in METRICS else ds["spatial_tau"].sel(spatial=q)).isel(nc=0)
        y = np.r_[np.ones(4), np.zeros(4)]
        ref = roc_auc_score(y, np.r_[x.sel(cls="transition").values, x.sel(cls="null").values])
        assert float(ds["auc_single"].isel(nc=0).sel(feature=f)) == pytest.approx(ref, abs=1e-12)
    rows = claims_CL3(ds)
    assert len(rows) == 2 and all(r["verdict"] in ("holds", "does not hold") for r in rows)
    import matplotlib

    matplotlib.use("Agg")
    from myometrium.plotting.closed_loop import plot_combined

    fig = plot_combined(ds)
    np.testing.assert_array_equal(fig.axes[0].get_lines()[0].get_ydata(), ds["auc_combined"].values)
