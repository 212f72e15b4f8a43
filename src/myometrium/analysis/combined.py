"""A combined sentinel: the 12 metric x subset tau_K statistics of Sec. 3.3 joined by a classifier.

The paper notes that "a single aggregated metric ... might be overly simple" (Sec. 4). Here every
trajectory is described by its 12 Kendall tau_K values (:data:`~.ews.METRICS` x
:data:`~.ews.SUBSETS`, the ``tau`` of :func:`myometrium.experiments.ews.evaluate`), optionally
joined by the tau_K trends of the spatial statistics of the power map (:data:`~.spatial.SPATIAL`:
Moran's I and the spatial variance; :func:`sentinel_features` names the 14 features), and a
standardised L2-regularised logistic regression (scikit-learn) turns them into one score. The score
of every trajectory is out-of-fold: the folds run over *members* (transition member k and null
member k, which share nothing but their index, fall in the same fold; scikit-learn's
``StratifiedGroupKFold``), so no trajectory is scored by a model that saw it. AUC and FNR at
FPR < 0.1 of the combined score (:func:`~.ews.auc`, :func:`~.ews.fnr_at_fpr`) sit beside those of
the best single statistic.

A model fitted once on a training ensemble (:func:`fit_combined`) is frozen into a
:class:`CombinedModel` (plain tuples: hashable, picklable, a store key), whose :meth:`~CombinedModel.score`
is the closed loop's trigger statistic (:class:`myometrium.analysis.combined_sentinel.CombinedSentinelController`).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Fig. 5, Sec. 4; Pedregosa et al., JMLR 12 (2011) 2825.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import ParameterError
from .ews import METRICS, SUBSETS, auc, fnr_at_fpr, kendall_tau
from .spatial import SPATIAL

__all__ = ["FEATURES", "CombinedModel", "combined_features", "combined_sentinel", "fit_combined",
           "out_of_fold_scores", "sentinel_features"]

#: the combined sentinel's features: tau_K of the 12 metric x subset curves, then of the spatial statistics
FEATURES = tuple(f"{m}/{s}" for m in METRICS for s in SUBSETS) + tuple(f"{q}/all" for q in SPATIAL)


def sentinel_features(ews: np.ndarray, spatial: np.ndarray | None = None) -> np.ndarray:
    """The features of windows of EWS curves: tau_K over *all* the windows given.

    Parameters
    ----------
    ews : (..., W, metrics, subsets) array
        The rolling metrics (``ews`` of :class:`~.ews.RollingEWS`), the last W windows.
    spatial : (..., W, len(SPATIAL)) array, optional
        The spatial statistics of the same windows (:class:`~.spatial.RollingSpatialEWS`).

    Returns
    -------
    (..., 12) or (..., 14) array in the order of :data:`FEATURES`.
    """
    e = np.asarray(ews, dtype=float)
    lead = e.shape[:-3]
    cols = e.reshape(*lead, e.shape[-3], -1)
    if spatial is not None:
        cols = np.concatenate([cols, np.asarray(spatial, dtype=float)], axis=-1)
    return kendall_tau(cols, axis=-2)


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


def combined_sentinel(tau: xr.DataArray, folds: int = 5, max_fpr: float = 0.1, seed: int = 0,
                      spatial_tau: xr.DataArray | None = None) -> xr.Dataset:
    """AUC and FNR @ FPR < ``max_fpr`` of the combined score and of the best single statistic, per n_c.

    Parameters
    ----------
    tau : DataArray (nc, cls, member, metric, subset) or (nc, cls, member, feature)
        The Fig. 5 sentinel scores (``cls`` labels "transition" and "null"), or the features of
        :func:`combined_features` already joined.
    spatial_tau : DataArray (nc, cls, member, spatial), optional
        tau_K of the spatial statistics (:data:`~.spatial.SPATIAL`), joined as two more features.

    Returns
    -------
    xarray.Dataset
        ``auc_combined``, ``fnr_combined``, ``auc_best_single``, ``fnr_best_single`` (nc),
        ``best_single`` (nc: the feature name, "metric/subset", of the largest single AUC),
        ``auc_single`` and ``fnr_single`` (nc, feature), ``scores`` (nc, cls, member).
    """
    if "feature" in tau.dims:
        F = tau
    else:
        need = {"nc", "cls", "member", "metric", "subset"}
        if not need <= set(tau.dims):
            raise ParameterError("tau", f"a DataArray with dims {sorted(need)} or a 'feature' dim", tau.dims)
        F = combined_features(tau, spatial_tau)
    need = {"nc", "cls", "member", "feature"}
    if not need <= set(F.dims):
        raise ParameterError("tau", f"a DataArray with dims {sorted(need)}", F.dims)
    t = F.transpose("nc", "cls", "member", "feature")
    names = [str(x) for x in t["feature"].values]
    M = t.sizes["member"]
    out = {k: [] for k in ("auc_combined", "fnr_combined", "auc_best_single", "fnr_best_single", "best_single")}
    scores = np.full((t.sizes["nc"], 2, M), np.nan)
    a_single = np.full((t.sizes["nc"], len(names)), np.nan)
    f_single = np.full((t.sizes["nc"], len(names)), np.nan)
    for i in range(t.sizes["nc"]):
        pos = t.isel(nc=i).sel(cls="transition").values
        neg = t.isel(nc=i).sel(cls="null").values
        X = np.concatenate([pos, neg])
        y = np.r_[np.ones(M, int), np.zeros(M, int)]
        groups = np.r_[np.arange(M), np.arange(M)]
        ok = np.isfinite(X).all(axis=0)  # an empty subset (NaN column) carries no information
        s = out_of_fold_scores(X[:, ok], y, groups, folds=folds, seed=seed)
        scores[i, 0], scores[i, 1] = s[:M], s[M:]
        out["auc_combined"].append(auc(s[:M], s[M:]))
        out["fnr_combined"].append(fnr_at_fpr(s[:M], s[M:], max_fpr))
        for j in np.flatnonzero(ok):
            a_single[i, j] = auc(pos[:, j], neg[:, j])
            f_single[i, j] = fnr_at_fpr(pos[:, j], neg[:, j], max_fpr)
        j = int(np.nanargmax(a_single[i]))
        out["auc_best_single"].append(a_single[i, j])
        out["fnr_best_single"].append(f_single[i, j])
        out["best_single"].append(names[j])
    ds = xr.Dataset({k: (("nc",), np.asarray(v)) for k, v in out.items()},
                    coords={"nc": t["nc"].values, "feature": names})
    ds["auc_single"] = (("nc", "feature"), a_single, {"long_name": "AUC of each feature alone"})
    ds["fnr_single"] = (("nc", "feature"), f_single, {"long_name": f"FNR at FPR < {max_fpr:g}, each feature alone"})
    ds["scores"] = (("nc", "cls", "member"), scores, {"long_name": "out-of-fold combined score"})
    ds = ds.assign_coords(cls=["transition", "null"])
    ds.attrs = {"folds": int(folds), "max_fpr": max_fpr, "classifier": "standardised L2 logistic regression"}
    return ds


def combined_features(tau: xr.DataArray, spatial_tau: xr.DataArray | None = None) -> xr.DataArray:
    """The (..., feature) feature array from ``tau`` (..., metric, subset) and, optionally, the spatial
    statistics' tau_K ``spatial_tau`` (..., spatial); ``feature`` coordinate: :data:`FEATURES` (or
    its first 12)."""
    t = tau.transpose(..., "metric", "subset")
    lead = [d for d in t.dims if d not in ("metric", "subset")]
    f = t.stack(feature=("metric", "subset")).drop_vars(["feature", "metric", "subset"])
    parts = [f]
    if spatial_tau is not None:
        parts.append(spatial_tau.transpose(*lead, "spatial").rename(spatial="feature").drop_vars(
            "feature", errors="ignore"))
    F = xr.concat(parts, dim="feature") if len(parts) > 1 else f
    names = [f"{m}/{s}" for m in t["metric"].values for s in t["subset"].values]
    if spatial_tau is not None:
        names += [f"{q}/all" for q in spatial_tau["spatial"].values]
    return F.assign_coords(feature=names)


@dataclass(frozen=True)
class CombinedModel:
    """A frozen standardised logistic regression: ``score(x) = sum_j coef_j (x_j - mean_j) / scale_j
    + intercept`` (the decision function; > 0 means "transition" more likely than "null").

    Attributes
    ----------
    features : names of the features, in order (a subset of :data:`FEATURES`).
    mean, scale : the standardisation fitted on the training set.
    coef, intercept : the logistic regression's weights.
    """

    features: tuple[str, ...]
    mean: tuple[float, ...]
    scale: tuple[float, ...]
    coef: tuple[float, ...]
    intercept: float

    def __post_init__(self) -> None:
        n = len(self.features)
        if not n or not all(len(v) == n for v in (self.mean, self.scale, self.coef)):
            raise ParameterError("CombinedModel", "features, mean, scale and coef of one non-zero length",
                                 (n, len(self.mean), len(self.scale), len(self.coef)))
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown:
            raise ParameterError("features", f"names from {FEATURES}", unknown)
        if not all(np.isfinite(v) for v in (*self.mean, *self.scale, *self.coef, self.intercept)):
            raise ParameterError("CombinedModel", "finite coefficients", "NaN or Inf")
        if any(v <= 0 for v in self.scale):
            raise ParameterError("scale", "> 0", self.scale)

    @property
    def index(self) -> np.ndarray:
        """Positions of :attr:`features` in :data:`FEATURES`."""
        return np.array([FEATURES.index(f) for f in self.features], dtype=np.int64)

    def score(self, x: np.ndarray) -> np.ndarray:
        """Decision score of (..., len(features)) features (NaN where any feature is NaN)."""
        x = np.asarray(x, dtype=float)
        if x.shape[-1] != len(self.features):
            raise ParameterError("x", f"an array (..., {len(self.features)})", x.shape)
        # summed feature by feature, in order: the same bits whatever the leading shape (a matrix
        # product's summation order depends on it), so a member scores alike in any batch
        out = np.full(x.shape[:-1], float(self.intercept))
        for j in range(len(self.features)):
            out = out + self.coef[j] * ((x[..., j] - self.mean[j]) / self.scale[j])
        return out

    def to_dict(self) -> dict:
        return {"features": list(self.features), "mean": list(self.mean), "scale": list(self.scale),
                "coef": list(self.coef), "intercept": self.intercept}


def fit_combined(X: np.ndarray, y: np.ndarray, features=FEATURES, C: float = 1.0) -> CombinedModel:
    """Fit the standardised L2 logistic regression on all of ``X`` (n, len(features)), labels ``y``
    (1: transition, 0: null), and freeze it. Features constant over the training set carry no
    information and are dropped (their standardisation is undefined)."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.preprocessing import StandardScaler

    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=int)
    features = tuple(features)
    if X.ndim != 2 or X.shape[1] != len(features) or y.shape != (X.shape[0],):
        raise ParameterError("X", f"an (n, {len(features)}) array with n labels", (X.shape, y.shape))
    if set(np.unique(y).tolist()) != {0, 1}:
        raise ParameterError("y", "labels of both classes (0 and 1)", np.unique(y).tolist())
    ok = np.isfinite(X).all(axis=0) & (np.ptp(np.where(np.isfinite(X), X, 0.0), axis=0) > 0)
    if not ok.any():
        raise ParameterError("X", "at least one finite, non-constant feature", "none")
    Xk = X[:, ok]
    sc = StandardScaler().fit(Xk)
    lr = LogisticRegression(C=C, max_iter=1000).fit(sc.transform(Xk), y)
    return CombinedModel(features=tuple(f for f, k in zip(features, ok) if k),
                         mean=tuple(float(v) for v in sc.mean_), scale=tuple(float(v) for v in sc.scale_),
                         coef=tuple(float(v) for v in lr.coef_[0]), intercept=float(lr.intercept_[0]))
