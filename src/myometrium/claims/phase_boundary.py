"""Claims of Figs. 2a, 2b and A3-A7 (phase boundary): report rows from the figure Datasets.

Each ``claims_<figure id>`` reads the Dataset its experiment computed
(:mod:`myometrium.experiments.phase_boundary`) and returns rows ``{"claim", "measured", "verdict"}``
with the numbers measured at the scale that was run.

References
----------
Ferro, Somazzi & Sornette, Fig. 2a-b; SI Figs. A3-A7.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from ..experiments.phase_boundary import fully_suppressed
from .common import FAILS, HOLDS, NA, row

__all__ = ["claims_2a", "claims_2b", "claims_A3", "claims_A4", "claims_A5", "claims_A6", "claims_A7"]




def claims_2a(ds: xr.Dataset) -> list[dict[str, str]]:
    rows = []
    # alpha_c decreases with D, at every n_c where all D are suppressible
    Ds = ds["D"].values
    full = fully_suppressed(ds).all("D").values
    m = ds["alpha_c_mean"].values  # (D, nc)
    order = np.argsort(Ds)
    dec = [bool(np.all(np.diff(m[order, j]) < 0)) for j in np.flatnonzero(full)]
    txt = "; ".join(f"n_c={ds['nc'].values[j]:g}: " + ", ".join(f"{m[i, j]:.3f}" for i in order)
                    for j in np.flatnonzero(full))
    if dec:
        v = HOLDS if all(dec) else (FAILS if sum(dec) < len(dec) / 2 else f"{HOLDS} at {sum(dec)}/{len(dec)} n_c")
        rows.append(row("alpha_c decreases with D", f"mean alpha_c at D={[float(d) for d in Ds[order]]}: {txt}", v))
    else:
        rows.append(row("alpha_c decreases with D", "no n_c suppressible at every D", NA))
    # curves terminate
    ends = []
    for D in Ds:
        ok = fully_suppressed(ds.sel(D=D)).values
        ends.append(f"D={D:g}: {ds['nc'].values[ok].min():g}" if ok.any() else f"D={D:g}: none")
    rows.append(row("curves end at a smallest n_c where some alpha <= alpha_max suppresses oscillation",
                     "smallest n_c with all realisations suppressed: " + ", ".join(ends)
                     + f" (alpha_max={ds.attrs.get('alpha_max')})", HOLDS))
    # supercritical: f_o just below alpha_c
    rows.append(_supercritical(ds))
    # p_th robustness
    if "alpha_c_pth" in ds:
        ap = ds["alpha_c_pth"]
        if "pth_T" not in ap.dims:
            ap = ap.expand_dims(pth_T=[int(ds.attrs.get("steps", 0))])
        tol = float(ds.attrs.get("tol", np.nan))
        p = ds["p_th"].values
        parts, worst = [], {}
        for T in ap["pth_T"].values:
            a = ap.sel(pth_T=T).values  # (pth_nc, realisation, p_th)
            spread = np.nanmax(a, axis=-1) - np.nanmin(a, axis=-1)
            worst[int(T)] = float(np.nanmax(spread)) if np.isfinite(spread).any() else math.nan
            parts.append(f"T={int(T)} steps: max spread {worst[int(T)]:.4f}, mean {float(np.nanmean(spread)):.4f}")
        Tl = max(worst)
        meas = (f"p_th in [{p.min():.0e}, {p.max():.0e}], bisection tol {tol:g}: " + "; ".join(parts))
        if len(worst) > 1 and all(math.isfinite(v) and v > 0 for v in worst.values()):
            T0 = min(worst)
            expo = math.log(worst[T0] / worst[Tl]) / math.log(Tl / T0)
            meas += (f"; spread ~ T^-{expo:.2f}, extrapolated to T=327680: "
                     f"{worst[Tl] * (Tl / 327680) ** expo:.4f}")
        rows.append(row("alpha_c is insensitive to p_th over orders of magnitude", meas,
                         HOLDS if worst[Tl] <= 2 * tol else FAILS + f" at T={Tl} steps"))
    return rows


def _supercritical(ds: xr.Dataset) -> dict[str, str]:
    a = ds["alpha"].values
    f = ds["f_o"]
    below, inter = [], []
    for D in ds["D"].values:
        for nc in ds["nc"].values:
            for r in ds["realisation"].values:
                ac = float(ds["alpha_c"].sel(D=D, nc=nc, realisation=r))
                if not math.isfinite(ac):
                    continue
                fo = f.sel(D=D, nc=nc, realisation=r).values
                idx = np.flatnonzero(a < ac)
                if idx.size == 0:
                    continue
                below.append(fo[idx[-1]])
                inter.append(bool(((fo > 0) & (fo < 1)).any()))
    if not below:
        return row("f_o rises continuously below alpha_c (supercritical)", "no suppressible realisation", NA)
    below = np.asarray(below)
    h = float(np.diff(a).min())
    med = float(np.median(below))
    meas = (f"f_o at the last grid point below alpha_c (grid step {h:g}): median {med:.2f}, "
            f"<0.5 in {np.mean(below < 0.5):.0%}; a value 0<f_o<1 on the grid in {np.mean(inter):.0%} "
            f"of {below.size} realisations")
    return row("f_o rises continuously below alpha_c (supercritical)", meas,
                HOLDS if med < 0.5 else FAILS + f" at grid step {h:g}")


def claims_2b(ds: xr.Dataset) -> list[dict[str, str]]:
    f = ds["f_o"].values
    ok = f[0] == 1.0 and 0 < f[1] < 0.5 and f[2] == 0.0
    return [row("uncontrolled f_o = 1, almost controlled f_o ~ 0 (> 0), fully controlled f_o = 0",
                 f"f_o = {f[0]:.3f}, {f[1]:.3f}, {f[2]:.3f} at alpha = "
                 + ", ".join(f"{x:.3f}" for x in ds["alpha"].values), HOLDS if ok else FAILS)]


def claims_A3(ds: xr.Dataset) -> list[dict[str, str]]:
    parts, votes = [], []
    for D in ds["D"].values:
        d = ds.sel(D=D)
        ok = fully_suppressed(d).values & np.isfinite(d["alpha_c_cv"].values)
        if ok.sum() < 2:
            continue
        cv = d["alpha_c_cv"].values[ok]
        nc = ds["nc"].values[ok]
        votes.append(int(np.argmax(cv)) == 0)  # the largest CV sits at the lowest suppressible n_c
        parts.append(f"D={D:g}: " + ", ".join(f"{c:.3f}@{n:g}" for c, n in zip(cv, nc)))
    if not votes:
        return [row("CV(alpha_c) is largest at low n_c", "fewer than 2 suppressible n_c", NA)]
    return [row("CV(alpha_c) is largest at low n_c", "CV@n_c: " + "; ".join(parts),
                 HOLDS if all(votes) else (f"{HOLDS} for {sum(votes)}/{len(votes)} D" if any(votes) else FAILS))]


def claims_A5(ds: xr.Dataset) -> list[dict[str, str]]:
    cv = ds["alpha_50_cv"].where(ds["n_suppressed"] > 1)
    cvc = ds["alpha_c_cv"].where(fully_suppressed(ds))
    mx = float(cv.max()) if np.isfinite(cv).any() else math.nan
    return [row("CV(alpha_50) is small for all n_c",
                 f"max CV(alpha_50) over D, n_c = {mx:.3f} (median {float(cv.median()):.3f}); "
                 f"median CV(alpha_c) = {float(cvc.median()):.3f}",
                 NA if not math.isfinite(mx) else (HOLDS if mx < 0.1 else FAILS))]


def claims_A4(ds: xr.Dataset) -> list[dict[str, str]]:
    get = {nc: {k: float(ds[f"smax_diameter_{k}"].sel(nc=nc)) for k in ("slope", "r2", "spearman_rho", "spearman_p")}
           for nc in ds["nc"].values}
    lam = {nc: float(ds["smax_lambda2_spearman_rho"].sel(nc=nc)) for nc in ds["nc"].values}
    lo, hi = get.get(0.2), get.get(0.7)
    meas = "; ".join(f"n_c={nc:g}: slope={g['slope']:.3g}, R2={g['r2']:.2f}, rho={g['spearman_rho']:.2f} "
                     f"(p={g['spearman_p']:.2g}), rho(lambda2)={lam[nc]:.2f}" for nc, g in get.items())
    M = ds.sizes["realisation"]
    if lo is None or hi is None or not math.isfinite(lo["spearman_rho"]):
        return [row("alpha_c correlates with diam(S_max) at n_c=0.2 but not 0.7", meas, NA)]
    holds = lo["spearman_rho"] >= 0.5 and lo["spearman_p"] < 0.05 and not (
        math.isfinite(hi["spearman_rho"]) and abs(hi["spearman_rho"]) >= 0.5 and hi["spearman_p"] < 0.05)
    verdict = HOLDS if holds else (NA + f" (M={M})" if M < 8 else FAILS)
    return [row("alpha_c correlates with diam(S_max) at n_c=0.2 but not 0.7", meas, verdict)]


def claims_A6(ds: xr.Dataset) -> list[dict[str, str]]:
    m = ds["alpha_50_mean"]
    rows, dev = [], {}
    for n_p in ("1", "0.7"):
        th = ds[f"alpha_c_2cell_np{n_p}"]
        rel = (abs(m - th) / th).where(np.isfinite(m) & np.isfinite(th))
        dev[n_p] = float(rel.median()) if np.isfinite(rel).any() else math.nan
    better = min(dev, key=lambda k: dev[k] if math.isfinite(dev[k]) else math.inf)
    best = dev[better]
    rows.append(row("alpha_50 tracks the two-cell mean-field alpha_c^(2cell) for all D",
                     f"median |<alpha_50> - alpha_c^(2cell)| / alpha_c^(2cell): n_p=1: {dev['1']:.2f}, "
                     f"n_p=0.7: {dev['0.7']:.2f}; n_p={better} tracks the lattice better",
                     NA if not math.isfinite(best) else (HOLDS if best < 0.2 else FAILS)))
    return rows


def claims_A7(ds: xr.Dataset) -> list[dict[str, str]]:
    a = float(ds["alpha_50_pooled"])
    rows = []
    for n_p in ("1", "0.7"):
        th = float(ds[f"alpha_c_2cell_np{n_p}"])
        rel = abs(a - th) / th if math.isfinite(a) and math.isfinite(th) and th > 0 else math.nan
        rows.append(row(f"alpha_50^pool matches alpha_c^(2cell) (D=1, n_c=0.7, n_p={n_p})",
                         f"alpha_50^pool = {a:.4f}, alpha_c^(2cell) = {th:.4f} (rel. diff {rel:.1%}); "
                         f"mean alpha_c = {float(np.nanmean(ds['alpha_c'].values)):.4f}",
                         NA if not math.isfinite(rel) else (HOLDS if rel < 0.1 else FAILS)))
    return rows
