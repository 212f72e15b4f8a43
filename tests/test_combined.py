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
