"""A combined sentinel: the 12 metric x subset tau_K statistics of Sec. 3.3 joined by a classifier.

The paper notes that "a single aggregated metric ... might be overly simple" (Sec. 4). Here every
trajectory is described by its 12 Kendall tau_K values (:data:`~.ews.METRICS` x
:data:`~.ews.SUBSETS`, the ``tau`` of :func:`myometrium.experiments.ews.evaluate`) and a
standardised L2-regularised logistic regression (scikit-learn) turns them into one score. The score
of every trajectory is out-of-fold: the folds run over *members* (transition member k and null
member k, which share nothing but their index, fall in the same fold; scikit-learn's
``StratifiedGroupKFold``), so no trajectory is scored by a model that saw it. AUC and FNR at
FPR < 0.1 of the combined score (:func:`~.ews.auc`, :func:`~.ews.fnr_at_fpr`) sit beside those of
the best single statistic.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Fig. 5, Sec. 4; Pedregosa et al., JMLR 12 (2011) 2825.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..errors import ParameterError
from .ews import auc, fnr_at_fpr

__all__ = ["combined_sentinel", "out_of_fold_scores"]


def out_of_fold_scores(X: np.ndarray, y: np.ndarray, groups: np.ndarray, folds: int = 5, C: float = 1.0,
                       seed: int = 0) -> np.ndarray:
    """Out-of-fold decision scores of a standardised logistic regression.

    Parameters
    ----------
    X : (n, features) array. y : (n,) 0/1 labels. groups : (n,) fold groups (the member index).
    folds : number of folds (at most the number of groups). C : inverse L2 strength. seed : fold shuffle.
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedGroupKFold
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=int)
    groups = np.asarray(groups)
    ng = np.unique(groups).size
    if isinstance(folds, bool) or not isinstance(folds, (int, np.integer)) or not 2 <= folds <= ng:
        raise ParameterError("folds", f"an integer in [2, {ng}] (the number of members)", folds)
    if not np.isfinite(X).all():
        raise ParameterError("X", "finite features", "NaN or Inf present")
    scores = np.empty(y.size)
    cv = StratifiedGroupKFold(n_splits=int(folds), shuffle=True, random_state=seed)
    for tr, te in cv.split(X, y, groups):
        model = make_pipeline(StandardScaler(), LogisticRegression(C=C, max_iter=1000))
        model.fit(X[tr], y[tr])
        scores[te] = model.decision_function(X[te])
    return scores


def combined_sentinel(tau: xr.DataArray, folds: int = 5, max_fpr: float = 0.1, seed: int = 0) -> xr.Dataset:
    """AUC and FNR @ FPR < ``max_fpr`` of the combined score and of the best single statistic, per n_c.

    Parameters
    ----------
    tau : DataArray (nc, cls, member, metric, subset)
        The Fig. 5 sentinel scores (``cls`` labels "transition" and "null").

    Returns
    -------
    xarray.Dataset
        ``auc_combined``, ``fnr_combined``, ``auc_best_single``, ``fnr_best_single`` (nc),
        ``best_single`` (nc: "metric/subset" of the largest single AUC), ``scores`` (nc, cls, member).
    """
    need = {"nc", "cls", "member", "metric", "subset"}
    if not need <= set(tau.dims):
        raise ParameterError("tau", f"a DataArray with dims {sorted(need)}", tau.dims)
    t = tau.transpose("nc", "cls", "member", "metric", "subset")
    M = t.sizes["member"]
    out = {k: [] for k in ("auc_combined", "fnr_combined", "auc_best_single", "fnr_best_single", "best_single")}
    scores = np.full((t.sizes["nc"], 2, M), np.nan)
    for i in range(t.sizes["nc"]):
        pos = t.isel(nc=i).sel(cls="transition").values.reshape(M, -1)
        neg = t.isel(nc=i).sel(cls="null").values.reshape(M, -1)
        X = np.concatenate([pos, neg])
        y = np.r_[np.ones(M, int), np.zeros(M, int)]
        groups = np.r_[np.arange(M), np.arange(M)]
        ok = np.isfinite(X).all(axis=0)  # an empty subset (NaN column) carries no information
        s = out_of_fold_scores(X[:, ok], y, groups, folds=folds, seed=seed)
        scores[i, 0], scores[i, 1] = s[:M], s[M:]
        out["auc_combined"].append(auc(s[:M], s[M:]))
        out["fnr_combined"].append(fnr_at_fpr(s[:M], s[M:], max_fpr))
        singles = [auc(pos[:, j], neg[:, j]) if ok[j] else np.nan for j in range(X.shape[1])]
        j = int(np.nanargmax(singles))
        out["auc_best_single"].append(singles[j])
        out["fnr_best_single"].append(fnr_at_fpr(pos[:, j], neg[:, j], max_fpr))
        names = [f"{m}/{s_}" for m in t["metric"].values for s_ in t["subset"].values]
        out["best_single"].append(names[j])
    ds = xr.Dataset({k: (("nc",), np.asarray(v)) for k, v in out.items()},
                    coords={"nc": t["nc"].values})
    ds["scores"] = (("nc", "cls", "member"), scores, {"long_name": "out-of-fold combined score"})
    ds = ds.assign_coords(cls=["transition", "null"])
    ds.attrs = {"folds": int(folds), "max_fpr": max_fpr, "classifier": "standardised L2 logistic regression"}
    return ds
