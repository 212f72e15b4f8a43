"""Fig. CL3: the combined sentinel -- 12 metric trends and 2 spatial trends joined by a classifier.

The Fig. 5 ensembles (:mod:`.ews`: the same tasks, so the same stored results) carry, beside every
window's 12 metrics, Moran's I and the spatial variance of its per-cell power map
(:class:`myometrium.analysis.spatial.RollingSpatialEWS`). Each trajectory becomes 14
features, Kendall's tau_K over the last W windows of each curve (W: the windows inside the ramp, as
Fig. 5), and :func:`myometrium.analysis.combined.combined_sentinel` scores them out of fold (folds
over members). Reported per n_c: AUC and FNR at FPR < 0.1 of the combined score (14 features, and
the 12 of Fig. 5 alone) beside the best single feature.

Profiles: those of Fig. 5 (:func:`.ews.setup_for`). ``quick``: L = 16, 16 members per class,
n_c in {0.5, 0.7, 0.9}; ``paper``: the SI's L = 64, 100 members per class, n_c = 0.1 .. 0.9 (defined
here); the trajectories are Fig. 5's, so CL3 costs only its evaluation once Fig. 5 has run.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (rising spatial correlations), Fig. 5, Sec. 4 ("a single
aggregated metric ... might be overly simple").
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..analysis.combined import combined_sentinel
from ..analysis.ews import METRICS, SUBSETS, sentinel_tau
from ..analysis.spatial import SPATIAL
from .base import FigureSpec, Profile, RunContext, lazy, run
from .ews import CLASSES, EwsSetup, defined_setup, setup_for, trajectory_tasks

__all__ = ["FIGURES", "compute", "evaluate", "spatial_ensemble"]


def spatial_ensemble(setup: EwsSetup, alpha_c: dict[float, float], ctx: RunContext,
                     label: str = "combined sentinel") -> xr.Dataset:
    """Every trajectory of the Fig. 5 ensembles of ``setup`` with its spatial statistics.

    Returns ``ews`` (nc, cls, member, window, metric, subset), ``spatial_ews`` (nc, cls, member,
    window, spatial), ``alpha_c`` (nc)."""
    res = run(trajectory_tasks(setup, alpha_c), ctx, label)  # Fig. 5's tasks: one stored ensemble for both
    nc, M, nw = len(setup.ncs), setup.members, setup.n_windows
    ews = np.full((nc, 2, M, nw, len(METRICS), len(SUBSETS)), np.nan)
    sp = np.full((nc, 2, M, nw, len(SPATIAL)), np.nan)
    it = iter(res)
    for a in range(nc):
        for c in range(2):
            for k in range(M):
                r = next(it)
                ews[a, c, k] = r["ews"].isel(member=0).transpose("window", "metric", "subset").values
                sp[a, c, k] = r["spatial_ews"].isel(member=0).transpose("window", "spatial").values
    ends = res[0]["window_end_step"].values
    dims = ("nc", "cls", "member", "window")
    return xr.Dataset(
        {"ews": (dims + ("metric", "subset"), ews, {"long_name": "rolling EWS metric"}),
         "spatial_ews": (dims + ("spatial",), sp, {"long_name": "spatial statistic of the power map"}),
         "alpha_c": (("nc",), np.array([alpha_c[x] for x in setup.ncs]))},
        coords={"nc": list(setup.ncs), "cls": list(CLASSES), "member": np.arange(M), "metric": list(METRICS),
                "subset": list(SUBSETS), "spatial": list(SPATIAL), "window_end_step": ("window", ends)},
        attrs={"L": setup.L, "members": M, "n_burn": setup.n_burn, "n_ramp": setup.n_ramp,
               "window_steps": setup.window, "stride_steps": setup.stride, "sigma": setup.sigma,
               "sigma_obs": setup.sigma_obs,
               "task_sim_wall_s_total": float(sum(float(r.attrs.get("sim_wall_s", 0.0)) for r in res))},
    )


def evaluate(ens: xr.Dataset, W: int | None = None, folds: int = 5, max_fpr: float = 0.1) -> xr.Dataset:
    """Features and the combined sentinel's performance of a :func:`spatial_ensemble` result.

    ``W`` defaults to the windows inside the ramp (Fig. 5's choice); ``folds`` is capped at the
    number of members. Returns ``tau`` (nc, cls,
    member, metric, subset), ``spatial_tau`` (nc, cls, member, spatial), the 14-feature results of
    :func:`~myometrium.analysis.combined.combined_sentinel` (``auc_combined``, ``fnr_combined``,
    ``auc_best_single``, ``fnr_best_single``, ``best_single``, ``auc_single``, ``fnr_single``,
    ``scores``) and the 12-feature combination's ``auc_combined12``, ``fnr_combined12``."""
    from .ews import _ramp_windows

    W = _ramp_windows(ens) if W is None else int(W)
    folds = min(int(folds), int(ens.sizes["member"]))  # at most one fold per member (tiny ensembles)
    tau = sentinel_tau(ens["ews"], W=W, dim="window")
    stau = sentinel_tau(ens["spatial_ews"], W=W, dim="window")
    res = combined_sentinel(tau, folds=folds, max_fpr=max_fpr, spatial_tau=stau)
    r12 = combined_sentinel(tau, folds=folds, max_fpr=max_fpr)
    out = xr.merge([res, xr.Dataset({"tau": tau, "spatial_tau": stau})], compat="override")
    out["auc_combined12"] = r12["auc_combined"]
    out["fnr_combined12"] = r12["fnr_combined"]
    out.attrs = {**ens.attrs, **res.attrs, "W": W}
    return out


def compute(profile: Profile, ctx: RunContext, setup: EwsSetup | None = None) -> xr.Dataset:
    """Fig. CL3 data at ``profile`` (the Fig. 5 setup of that profile)."""
    setup = setup if setup is not None else setup_for(profile)
    setup, ac, missing = defined_setup(profile, ctx, setup)
    out = evaluate(spatial_ensemble(setup, ac, ctx, label=f"combined sentinel ({profile.name})"))
    out.attrs["profile"] = profile.name
    out.attrs["nc_without_alpha_c"] = missing
    return out


def _compute(profile: Profile, ctx: RunContext) -> xr.Dataset:
    return compute(profile, ctx)


FIGURES = {
    "CL3": FigureSpec(
        id="CL3",
        title="Combined sentinel: 12 metric trends plus Moran's I and spatial variance of the power map, "
              "AUC and FNR@FPR<0.1 vs the best single metric (Sec. 3.3, Sec. 4)",
        compute=_compute,
        plot=lazy("plotting.closed_loop", "plot_combined"),
        claims=lazy("claims.closed_loop", "claims_CL3"),
        depends=("2a",),
    ),
}
