"""Claims of Fig. CL1 (the sentinel with the loop closed): report rows from its Dataset.

The paper states the closed loop as its future work (Sec. 4): a pulse fired when tau_K > theta
"would allow us to test whether timely pulses can arrest or reverse the drift toward oscillations
while quantifying the associated control costs", and the term trigger is "an active release of the
brake". The rows here are those tests, measured.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Sec. 4 (Discussion and "Limitations and future directions").
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import row

__all__ = ["claims_CL1", "claims_CL2", "claims_CL3"]


def _default(ds: xr.Dataset) -> int:
    """Index of the default closed-loop variant (the first after the open loop)."""
    return 1


def claim_protection(ds: xr.Dataset) -> dict[str, str]:
    """Closed loop (default sentinel): fewer transition members reach global oscillation than open,
    or, where all still do, they reach it later (median time gained > 0)."""
    claim = ("Timely pulses arrest the drift: with the loop closed fewer transition members reach "
             "global oscillation, or later, than with it open (Sec. 4)")
    fo = float(ds["frac_reached"].isel(variant=0))
    fc = float(ds["frac_reached"].isel(variant=_default(ds)))
    g = float(ds["time_gained"].isel(variant=_default(ds)))
    n = int(ds.sizes["member"])
    measured = f"reached: open {fo:.2f}, closed {fc:.2f} of {n}; median time gained {g:.4g}"
    if fo == 0:
        return row(claim, measured + " (the open loop never oscillates here)", None)
    return row(claim, measured, fc < fo or (np.isfinite(g) and g > 0))


def claim_false_alarms_fall_with_theta(ds: xr.Dataset) -> dict[str, str]:
    """Among the variants that differ from the default in theta only, the fraction of null members
    pulsed does not increase with theta, and the largest theta pulses fewer null members than the
    smallest (strictly, unless both are 0)."""
    claim = "Raising theta trades protection for fewer false pulses in the null ensemble"
    d = _default(ds)
    same = [i for i in _tau_variants(ds)
            if float(ds["kappa"][i]) == float(ds["kappa"][d]) and float(ds["width"][i]) == float(ds["width"][d])]
    th = np.array([float(ds["theta"][i]) for i in same])
    if th.size < 2:
        return row(claim, "one theta only", None)
    order = np.argsort(th)
    fp = np.array([float(ds["false_pulse_frac"][same[i]]) for i in order])
    fr = np.array([float(ds["frac_reached"][same[i]]) for i in order])
    measured = "; ".join(f"theta={th[order][j]:g}: false {fp[j]:.2f}, reached {fr[j]:.2f}" for j in range(th.size))
    ok = bool(np.all(np.diff(fp) <= 1e-12)) and (fp[-1] < fp[0] or fp[0] == 0)
    return row(claim, measured, ok)


def claim_effort_measured(ds: xr.Dataset) -> dict[str, str]:
    """The control cost of the closed loop: the default sentinel's mean effort on the null ensemble
    (where no pulse should be needed) stays within 10 % of the open loop's."""
    claim = "False pulses cost little: null-ensemble effort closed vs open within 10 %"
    eo = float(ds["effort_null"].isel(variant=0))
    ec = float(ds["effort_null"].isel(variant=_default(ds)))
    et_o = float(ds["effort_transition"].isel(variant=0))
    et_c = float(ds["effort_transition"].isel(variant=_default(ds)))
    measured = (f"int mu_bar dt, null: open {eo:.4g}, closed {ec:.4g}; transition: open {et_o:.4g}, "
                f"closed {et_c:.4g}")
    if not (np.isfinite(eo) and eo > 0):
        return row(claim, measured, None)
    return row(claim, measured, abs(ec - eo) <= 0.1 * eo)


def _tau_variants(ds: xr.Dataset) -> list[int]:
    """The closed-loop variants triggered by tau_K (the combined trigger's variant excluded)."""
    trig = ds["trigger"].values if "trigger" in ds.coords else np.full(ds.sizes["variant"], "tau")
    return [i for i in range(1, ds.sizes["variant"]) if str(trig[i]) == "tau"]


def _grid(ds: xr.Dataset) -> list[int]:
    """Variants of the joint kappa x w sweep: the default theta, closed (the thetas' variants excluded)."""
    d = _default(ds)
    return [i for i in _tau_variants(ds) if float(ds["theta"][i]) == float(ds["theta"][d])]


def claim_combined_trigger(ds: xr.Dataset) -> dict[str, str]:
    """The combined sentinel as the trigger (default pulse): it protects at least as well as the
    tau_K sentinel (median time gained not smaller) with no more false alarms (fraction of null
    members pulsed not larger)."""
    claim = ("The combined sentinel as trigger protects at least as well as the single-metric tau_K "
             "sentinel, with no more false alarms (Sec. 4)")
    trig = ds["trigger"].values if "trigger" in ds.coords else np.array([])
    if "combined" not in [str(t) for t in trig]:
        return row(claim, "no combined-trigger variant in this run", None)
    c = [str(t) for t in trig].index("combined")
    d = _default(ds)
    vals = {k: (float(ds[k][d]), float(ds[k][c])) for k in
            ("frac_reached", "time_gained", "false_pulse_frac", "effort_transition", "effort_null")}
    measured = "; ".join(f"{k.replace('_', ' ')}: tau_K {a:.4g}, combined {b:.4g}" for k, (a, b) in vals.items())
    g, f = vals["time_gained"], vals["false_pulse_frac"]
    if not (np.isfinite(g[0]) and np.isfinite(g[1])):
        return row(claim, measured, None)
    return row(claim, measured, g[1] >= g[0] and f[1] <= f[0])


def claim_tradeoff(ds: xr.Dataset) -> dict[str, str]:
    """The joint kappa x w sweep: a larger pulse lift kappa w buys protection at a price in effort --
    over the grid, Kendall's tau between the lift and the median time gained is > 0 and between the
    lift and the transition ensemble's mean effort is > 0."""
    claim = ("Pulse height and length trade protection for effort: across the joint kappa x w sweep "
             "a larger lift kappa w gains more time and costs more effort (Sec. 4)")
    from scipy.stats import kendalltau

    g = _grid(ds)
    lift = np.array([float(ds["lift"][i]) for i in g]) if "lift" in ds else \
        np.array([float(ds["kappa"][i] * ds["width"][i]) for i in g])
    if np.unique(lift).size < 3:
        return row(claim, f"{np.unique(lift).size} distinct lifts (need 3 for a trend)", None)
    gain = np.array([float(ds["time_gained"][i]) for i in g])
    eff = np.array([float(ds["effort_transition"][i]) for i in g])
    fal = np.array([float(ds["false_pulse_frac"][i]) for i in g])
    tg = kendalltau(lift, gain).statistic
    te = kendalltau(lift, eff).statistic
    order = np.argsort(lift, kind="stable")
    pts = "; ".join(f"kappa w={lift[j]:.3g} (kappa={float(ds['kappa'][g[j]]):.3g}, w={float(ds['width'][g[j]]):g}): "
                    f"gained {gain[j]:.4g}, false {fal[j]:.2f}, effort {eff[j]:.4g}" for j in order)
    measured = f"tau(lift, time gained) = {tg:+.2f}, tau(lift, effort) = {te:+.2f} over {len(g)} points; {pts}"
    if not np.isfinite(gain).any():
        return row(claim, measured, None)
    return row(claim, measured, bool(np.isfinite(tg) and tg > 0 and np.isfinite(te) and te > 0))


def claim_term_not_blocked(ds: xr.Dataset, loop: str = "closed") -> dict[str, str]:
    """Term: with control withdrawn fast, every member reaches global oscillation with the loop
    closed as with it open (the sentinel does not block labour). ``loop``: "closed" (the term
    experiment's pulse law) or "closed-<law>" (the other law, side by side)."""
    law = str(ds["term_law"].sel(loop=loop).values) if "term_law" in ds.coords else "rate"
    claim = ("The sentinel does not block labour: a fast withdrawal of control gives global "
             f"oscillation with the loop closed ({law} pulses; Sec. 4, the active release of the brake)")
    ro = ds["term_reached"].sel(loop="open").values
    rc = ds["term_reached"].sel(loop=loop).values
    o = ds["term_onset_time"].sel(loop="open").values
    c = ds["term_onset_time"].sel(loop=loop).values
    delay = np.nanmedian(c - o) if np.isfinite(c - o).any() else np.nan
    pulses = float(ds["term_n_pulses"].sel(loop=loop).mean())
    a_end = float(np.median(ds["term_alpha"].sel(loop=loop).values[:, -1])) if "term_alpha" in ds else np.nan
    ac = float(ds.attrs.get("alpha_c", np.nan))
    measured = (f"reached: open {ro.mean():.2f}, closed {rc.mean():.2f} ({int(rc.sum())}/{rc.size}); median "
                f"delay of onset {delay:.4g} time units; {pulses:.2f} pulses per member; median alpha at the "
                f"run's end {a_end:.3g} (alpha_c {ac:.3g})")
    if not ro.any():
        return row(claim, measured + " (no onset even with the loop open)", None)
    return row(claim, measured, bool(rc.mean() >= ro.mean()))


def claims_CL1(ds: xr.Dataset) -> list[dict[str, str]]:
    """All claims of Fig. CL1 (one term row per closed-loop pulse law)."""
    loops = [str(v) for v in ds["loop"].values if str(v) != "open"]
    return [claim_protection(ds), claim_false_alarms_fall_with_theta(ds), claim_tradeoff(ds),
            claim_effort_measured(ds), claim_combined_trigger(ds)] + [claim_term_not_blocked(ds, lp) for lp in loops]


def _coarse(ds: xr.Dataset) -> bool:
    """An alpha grid of fewer than 5 points or steps above 0.1 cannot resolve alpha* - alpha_c."""
    a = np.asarray(ds["alpha"].values, float)
    return a.size < 5 or float(np.max(np.diff(a))) > 0.1 + 1e-9


def _placeable(ds: xr.Dataset) -> np.ndarray:
    """alpha* - alpha_c (lambda, nc), NaN where alpha_c lies beyond the grid's last interval (no grid
    point to its right: alpha* cannot be placed right of that boundary)."""
    a = np.asarray(ds["alpha"].values, float)
    ac = np.asarray(ds["alpha_c"].values, float)
    d = np.array(ds["distance"].values, dtype=float, copy=True)
    d[:, ~(ac < a[-2])] = np.nan
    return d


def claim_hovers_right_of_boundary(ds: xr.Dataset) -> dict[str, str]:
    """"The controller operates near its own stability boundary": for every n_c with a boundary inside
    the alpha grid and every lambda, alpha* >= alpha_c (to the right of the boundary), and at the smallest lambda
    alpha* - alpha_c is at most 0.15 (within three grid steps of 0.05) for most n_c."""
    claim = ("The cost-optimal controller hovers just to the right of the boundary: alpha* >= alpha_c, "
             "close to it at a low price of power (Sec. 4)")
    d = _placeable(ds)
    ok = np.isfinite(d)
    if not ok.any():
        return row(claim, "no n_c with a boundary inside the alpha grid", None)
    if _coarse(ds):
        return row(claim, f"alpha grid {ds['alpha'].values.tolist()} too coarse to place alpha*", None)
    lam = ds["lambda"].values
    right = bool((d[ok] >= -1e-9).all())
    near = d[0][np.isfinite(d[0])]
    frac_near = float((near <= 0.15 + 1e-9).mean()) if near.size else float("nan")
    med = [float(np.nanmedian(d[i])) for i in range(d.shape[0])]
    measured = ("median alpha* - alpha_c over n_c: " + ", ".join(f"lambda={lam[i]:g}: {med[i]:+.3f}" for i in range(len(lam)))
                + f"; right of the boundary everywhere: {right}; within 0.15 at lambda={lam[0]:g}: {frac_near:.2f} of n_c")
    return row(claim, measured, right and frac_near > 0.5)


def claim_distance_grows_with_lambda(ds: xr.Dataset) -> dict[str, str]:
    """A higher price of oscillatory power moves alpha* away from the boundary: the median distance
    over n_c does not decrease with lambda, and rises from the smallest to the largest lambda."""
    claim = "alpha* - alpha_c grows with the price lambda of oscillatory power"
    d = _placeable(ds)
    if not np.isfinite(d).any() or d.shape[0] < 2:
        return row(claim, "no distance measured", None)
    if _coarse(ds):
        return row(claim, f"alpha grid {ds['alpha'].values.tolist()} too coarse to place alpha*", None)
    med = np.array([np.nanmedian(d[i]) for i in range(d.shape[0])])
    measured = "median distance: " + ", ".join(f"{x:+.3f}" for x in med)
    return row(claim, measured, bool(np.all(np.diff(med) >= -1e-9) and med[-1] > med[0]))


def claims_CL2(ds: xr.Dataset) -> list[dict[str, str]]:
    """All claims of Fig. CL2."""
    return [claim_hovers_right_of_boundary(ds), claim_distance_grows_with_lambda(ds)]


def claim_combined_beats_single(ds: xr.Dataset) -> dict[str, str]:
    """Fig. CL3: the combined score (12 metric trends + 2 spatial trends, out of fold) detects the
    approach at least as well as the best single feature: its AUC is within the sampling error
    (twice the Hanley-McNeil standard error) of the best single AUC or above it at every n_c, and
    above it on average over n_c. The best single feature is picked in-sample, so the comparison
    favours it."""
    from .ews import auc_se

    claim = ("A combined sentinel (12 metric trends plus Moran's I and spatial variance of the power map) "
             "detects the approach at least as well as the best single metric (Sec. 4: a single metric "
             "might be overly simple)")
    nc = ds["nc"].values
    M = int(ds.sizes["member"])
    ac = ds["auc_combined"].values
    ab = ds["auc_best_single"].values
    fc = ds["fnr_combined"].values
    fb = ds["fnr_best_single"].values
    a12 = ds["auc_combined12"].values if "auc_combined12" in ds else np.full(nc.size, np.nan)
    parts = [f"n_c={nc[i]:g}: AUC {ac[i]:.3f} (12 only {a12[i]:.3f}) vs best single {ab[i]:.3f} "
             f"({ds['best_single'].values[i]}); FNR {fc[i]:.2f} vs {fb[i]:.2f}" for i in range(nc.size)]
    measured = "; ".join(parts) + f" ({M} + {M} trajectories per n_c, out-of-fold)"
    ok = np.isfinite(ac) & np.isfinite(ab)
    if not ok.any():
        return row(claim, measured, None)
    se = np.array([auc_se(float(ab[i]), M, M) if ok[i] else np.nan for i in range(nc.size)])
    within = bool(np.all(ac[ok] >= ab[ok] - 2 * se[ok]))
    return row(claim, measured, within and float(np.mean(ac[ok] - ab[ok])) >= 0)


def claim_spatial_adds(ds: xr.Dataset) -> dict[str, str]:
    """Fig. CL3: the spatial trends add information: the 14-feature combined AUC is at least the
    12-feature one averaged over n_c."""
    claim = "Spatial statistics of the power map add to the 12 EWS trends (combined AUC, 14 vs 12 features)"
    ac = ds["auc_combined"].values
    a12 = ds["auc_combined12"].values
    sp = [f"{f}: {float(ds['auc_single'].isel(nc=i).sel(feature=f)):.3f}"
          for i in range(ds.sizes["nc"]) for f in ("moran/all", "spatial_var/all")]
    measured = (f"mean AUC 14 features {np.nanmean(ac):.3f}, 12 features {np.nanmean(a12):.3f}; "
                f"single spatial AUCs per n_c: " + ", ".join(sp))
    if not (np.isfinite(ac).any() and np.isfinite(a12).any()):
        return row(claim, measured, None)
    return row(claim, measured, bool(np.nanmean(ac) >= np.nanmean(a12)))


def claims_CL3(ds: xr.Dataset) -> list[dict[str, str]]:
    """All claims of Fig. CL3."""
    return [claim_combined_beats_single(ds), claim_spatial_adds(ds)]
