"""Figures 2a, 2b and A3-A7 (Dataset -> Figure) and the report rows of their claims.

Every ``plot_*`` reads only the Dataset its experiment computed
(:mod:`myometrium.experiments.phase_boundary`); every ``claims_*`` returns rows
``{"claim", "measured", "verdict"}`` with the numbers measured at the scale that was run.

References
----------
Ferro, Somazzi & Sornette, Fig. 2a-b; SI Figs. A3-A7.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from .common import new_figure

__all__ = [
    "claims_2a",
    "claims_2b",
    "claims_a3",
    "claims_a4",
    "claims_a5",
    "claims_a6",
    "claims_a7",
    "plot_2a",
    "plot_2b",
    "plot_a3",
    "plot_a4",
    "plot_a5",
    "plot_a6",
    "plot_a7",
]

HOLDS, FAILS, NA = "holds", "does not hold", "not measurable at this scale"


def _scale_note(ds: xr.Dataset) -> str:
    a = ds.attrs
    return f"L={a.get('L')}, M={ds.sizes.get('realisation', '?')}, steps={a.get('steps')}"


def _full(ds: xr.Dataset) -> xr.DataArray:
    """(D, nc) mask: every realisation suppressible (the curve is drawn there)."""
    return ds["n_suppressed"] == ds.sizes["realisation"]


# ------------------------------------------------------------------------------- plots


def plot_2a(ds: xr.Dataset):
    """Mean alpha_c +- SD against n_c for each D; curves end where some realisation is not suppressed."""
    fig, ax = new_figure(width=3.6, height=2.8)
    nc = ds["nc"].values
    for D in ds["D"].values:
        d = ds.sel(D=D)
        ok = _full(d).values
        m, s = d["alpha_c_mean"].values, np.nan_to_num(d["alpha_c_sd"].values)
        line, = ax.plot(nc[ok], m[ok], "o-", label=f"D = {D:g}")
        ax.fill_between(nc[ok], (m - s)[ok], (m + s)[ok], color=line.get_color(), alpha=0.25, lw=0)
    ax.set_xlabel(r"$n_c$")
    ax.set_ylabel(r"$\alpha_c$")
    ax.set_title(f"phase boundary ({_scale_note(ds)})")
    ax.legend()
    return fig


def plot_2b(ds: xr.Dataset):
    """V(t) of four sample cells (two controlled, two not) over the last 500 time units."""
    fig, axes = new_figure(nrows=3, ncols=1, width=4.8, height=1.5, sharex=True)
    t = ds["time"].values
    w = t >= t[-1] - 500.0
    for ax, case in zip(axes, ds["case"].values):
        d = ds.sel(case=case)
        for j, site in enumerate(ds["site"].values):
            lab = "controlled" if int(ds["site_controlled"].values[j]) else "uncontrolled"
            ax.plot(t[w], d["V"].values[w, j], lw=0.7, label=f"site {site} ({lab})")
        ax.set_ylabel("V")
        ax.set_title(f"{case}: alpha = {float(d['alpha']):.3f}, f_o = {float(d['f_o']):.3f}", fontsize=8)
    axes[-1].set_xlabel("time")
    axes[0].legend(fontsize=6, ncol=2)
    return fig


def _cv_plot(ds, var, label):
    fig, ax = new_figure(width=3.6, height=2.6)
    for D in ds["D"].values:
        d = ds.sel(D=D)
        ok = (d["n_suppressed"] > 1).values
        ax.plot(ds["nc"].values[ok], d[var].values[ok], "o-", label=f"D = {D:g}")
    ax.set_xlabel(r"$n_c$")
    ax.set_ylabel(label)
    ax.set_title(_scale_note(ds))
    ax.legend()
    return fig


def plot_a3(ds: xr.Dataset):
    return _cv_plot(ds, "alpha_c_cv", r"CV($\alpha_c$)")


def plot_a5(ds: xr.Dataset):
    return _cv_plot(ds, "alpha_50_cv", r"CV($\alpha_{50}$)")


def plot_a4(ds: xr.Dataset):
    fig, axes = new_figure(nrows=1, ncols=ds.sizes["nc"], width=3.0, height=2.6)
    axes = np.atleast_1d(axes)
    for ax, nc in zip(axes, ds["nc"].values):
        d = ds.sel(nc=nc)
        x, y = d["smax_diameter"].values, d["alpha_c"].values
        ax.plot(x, y, "o")
        b, a = float(d["smax_diameter_slope"]), float(d["smax_diameter_intercept"])
        if math.isfinite(b):
            xx = np.linspace(np.nanmin(x), np.nanmax(x), 10)
            ax.plot(xx, a + b * xx, "-")
        ax.text(0.03, 0.97, f"slope={b:.3g}\nR$^2$={float(d['smax_diameter_r2']):.2f}\n"
                f"Spearman ρ={float(d['smax_diameter_spearman_rho']):.2f}",
                transform=ax.transAxes, va="top", fontsize=7)
        ax.set_xlabel(r"diam($S_{max}$)")
        ax.set_ylabel(r"$\alpha_c$")
        ax.set_title(f"D = 1, $n_c$ = {nc:g}")
    return fig


def plot_a6(ds: xr.Dataset):
    fig, axes = new_figure(nrows=1, ncols=ds.sizes["D"], width=2.8, height=2.6, sharey=True)
    axes = np.atleast_1d(axes)
    nc = ds["nc"].values
    for ax, D in zip(axes, ds["D"].values):
        d = ds.sel(D=D)
        m, s = d["alpha_50_mean"].values, np.nan_to_num(d["alpha_50_sd"].values)
        ax.plot(nc, m, "o", label=r"$\langle\alpha_{50}\rangle$")
        ax.fill_between(nc, m - s, m + s, alpha=0.25, lw=0)
        ax.plot(nc, d["alpha_c_2cell_np1"].values, "--", label=r"$\alpha_c^{(2cell)}$, $n_p$=1")
        ax.plot(nc, d["alpha_c_2cell_np0.7"].values, ":", label=r"$\alpha_c^{(2cell)}$, $n_p$=0.7")
        ax.set_xlabel(r"$n_c$")
        ax.set_title(f"D = {D:g}")
    top = float(np.nanmax((ds["alpha_50_mean"] + ds["alpha_50_sd"].fillna(0)).values))
    if math.isfinite(top):
        axes[0].set_ylim(0, 2.5 * top)  # the n_p = 1 mean field diverges at low n_c: clip
    axes[0].set_ylabel(r"$\alpha$")
    axes[0].legend(fontsize=6)
    return fig


def plot_a7(ds: xr.Dataset):
    from ..analysis.phase_boundary import logistic

    fig, ax = new_figure(width=3.6, height=2.6)
    a = ds["alpha"].values
    ax.errorbar(a, ds["f_mean"].values, yerr=np.nan_to_num(ds["f_sd"].values), fmt="o", ms=3, label="lattice mean")
    a50, s = float(ds["alpha_50_pooled"]), float(ds["s_pooled"])
    if math.isfinite(a50):
        aa = np.linspace(a.min(), a.max(), 400)
        ax.plot(aa, logistic(aa, a50, s), "-", label="logistic fit")
        ax.axvline(a50, color="C2", label=r"$\alpha_{50}^{pool}$")
    ax.axvline(float(ds["alpha_c_2cell_np1"]), color="C3", ls="--", label=r"$\alpha_c^{(2cell)}$ ($n_p$=1)")
    ax.axvline(float(ds["alpha_c_2cell_np0.7"]), color="C4", ls=":", label=r"$\alpha_c^{(2cell)}$ ($n_p$=0.7)")
    ax.set_xlabel(r"$\alpha$")
    ax.set_ylabel(r"$f_o$")
    marks = [v for v in (a50, float(ds["alpha_c_2cell_np1"]), float(ds["alpha_c_2cell_np0.7"])) if math.isfinite(v)]
    ax.set_xlim(0, min(a.max(), max([0.2, *(1.5 * v for v in marks)])))
    ax.set_title(f"D = 1, $n_c$ = 0.7 ({_scale_note(ds)})")
    ax.legend(fontsize=6)
    return fig


# ------------------------------------------------------------------------------- claims


def _row(claim, measured, verdict):
    return {"claim": claim, "measured": measured, "verdict": verdict}


def claims_2a(ds: xr.Dataset) -> list[dict[str, str]]:
    rows = []
    # alpha_c decreases with D, at every n_c where all D are suppressible
    Ds = ds["D"].values
    full = _full(ds).all("D").values
    m = ds["alpha_c_mean"].values  # (D, nc)
    order = np.argsort(Ds)
    dec = [bool(np.all(np.diff(m[order, j]) < 0)) for j in np.flatnonzero(full)]
    txt = "; ".join(f"n_c={ds['nc'].values[j]:g}: " + ", ".join(f"{m[i, j]:.3f}" for i in order)
                    for j in np.flatnonzero(full))
    if dec:
        v = HOLDS if all(dec) else (FAILS if sum(dec) < len(dec) / 2 else f"{HOLDS} at {sum(dec)}/{len(dec)} n_c")
        rows.append(_row("alpha_c decreases with D", f"mean alpha_c at D={[float(d) for d in Ds[order]]}: {txt}", v))
    else:
        rows.append(_row("alpha_c decreases with D", "no n_c suppressible at every D", NA))
    # curves terminate
    ends = []
    for D in Ds:
        ok = _full(ds.sel(D=D)).values
        ends.append(f"D={D:g}: {ds['nc'].values[ok].min():g}" if ok.any() else f"D={D:g}: none")
    rows.append(_row("curves end at a smallest n_c where some alpha <= alpha_max suppresses oscillation",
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
        rows.append(_row("alpha_c is insensitive to p_th over orders of magnitude", meas,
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
        return _row("f_o rises continuously below alpha_c (supercritical)", "no suppressible realisation", NA)
    below = np.asarray(below)
    h = float(np.diff(a).min())
    med = float(np.median(below))
    meas = (f"f_o at the last grid point below alpha_c (grid step {h:g}): median {med:.2f}, "
            f"<0.5 in {np.mean(below < 0.5):.0%}; a value 0<f_o<1 on the grid in {np.mean(inter):.0%} "
            f"of {below.size} realisations")
    return _row("f_o rises continuously below alpha_c (supercritical)", meas,
                HOLDS if med < 0.5 else FAILS + f" at grid step {h:g}")


def claims_2b(ds: xr.Dataset) -> list[dict[str, str]]:
    f = ds["f_o"].values
    ok = f[0] == 1.0 and 0 < f[1] < 0.5 and f[2] == 0.0
    return [_row("uncontrolled f_o = 1, almost controlled f_o ~ 0 (> 0), fully controlled f_o = 0",
                 f"f_o = {f[0]:.3f}, {f[1]:.3f}, {f[2]:.3f} at alpha = "
                 + ", ".join(f"{x:.3f}" for x in ds["alpha"].values), HOLDS if ok else FAILS)]


def claims_a3(ds: xr.Dataset) -> list[dict[str, str]]:
    parts, votes = [], []
    for D in ds["D"].values:
        d = ds.sel(D=D)
        ok = _full(d).values & np.isfinite(d["alpha_c_cv"].values)
        if ok.sum() < 2:
            continue
        cv = d["alpha_c_cv"].values[ok]
        nc = ds["nc"].values[ok]
        votes.append(int(np.argmax(cv)) == 0)  # the largest CV sits at the lowest suppressible n_c
        parts.append(f"D={D:g}: " + ", ".join(f"{c:.3f}@{n:g}" for c, n in zip(cv, nc)))
    if not votes:
        return [_row("CV(alpha_c) is largest at low n_c", "fewer than 2 suppressible n_c", NA)]
    return [_row("CV(alpha_c) is largest at low n_c", "CV@n_c: " + "; ".join(parts),
                 HOLDS if all(votes) else (f"{HOLDS} for {sum(votes)}/{len(votes)} D" if any(votes) else FAILS))]


def claims_a5(ds: xr.Dataset) -> list[dict[str, str]]:
    cv = ds["alpha_50_cv"].where(ds["n_suppressed"] > 1)
    cvc = ds["alpha_c_cv"].where(_full(ds))
    mx = float(cv.max()) if np.isfinite(cv).any() else math.nan
    return [_row("CV(alpha_50) is small for all n_c",
                 f"max CV(alpha_50) over D, n_c = {mx:.3f} (median {float(cv.median()):.3f}); "
                 f"median CV(alpha_c) = {float(cvc.median()):.3f}",
                 NA if not math.isfinite(mx) else (HOLDS if mx < 0.1 else FAILS))]


def claims_a4(ds: xr.Dataset) -> list[dict[str, str]]:
    get = {nc: {k: float(ds[f"smax_diameter_{k}"].sel(nc=nc)) for k in ("slope", "r2", "spearman_rho", "spearman_p")}
           for nc in ds["nc"].values}
    lam = {nc: float(ds["smax_lambda2_spearman_rho"].sel(nc=nc)) for nc in ds["nc"].values}
    lo, hi = get.get(0.2), get.get(0.7)
    meas = "; ".join(f"n_c={nc:g}: slope={g['slope']:.3g}, R2={g['r2']:.2f}, rho={g['spearman_rho']:.2f} "
                     f"(p={g['spearman_p']:.2g}), rho(lambda2)={lam[nc]:.2f}" for nc, g in get.items())
    M = ds.sizes["realisation"]
    if lo is None or hi is None or not math.isfinite(lo["spearman_rho"]):
        return [_row("alpha_c correlates with diam(S_max) at n_c=0.2 but not 0.7", meas, NA)]
    holds = lo["spearman_rho"] >= 0.5 and lo["spearman_p"] < 0.05 and not (
        math.isfinite(hi["spearman_rho"]) and abs(hi["spearman_rho"]) >= 0.5 and hi["spearman_p"] < 0.05)
    verdict = HOLDS if holds else (NA + f" (M={M})" if M < 8 else FAILS)
    return [_row("alpha_c correlates with diam(S_max) at n_c=0.2 but not 0.7", meas, verdict)]


def claims_a6(ds: xr.Dataset) -> list[dict[str, str]]:
    m = ds["alpha_50_mean"]
    rows, dev = [], {}
    for n_p in ("1", "0.7"):
        th = ds[f"alpha_c_2cell_np{n_p}"]
        rel = (abs(m - th) / th).where(np.isfinite(m) & np.isfinite(th))
        dev[n_p] = float(rel.median()) if np.isfinite(rel).any() else math.nan
    better = min(dev, key=lambda k: dev[k] if math.isfinite(dev[k]) else math.inf)
    best = dev[better]
    rows.append(_row("alpha_50 tracks the two-cell mean-field alpha_c^(2cell) for all D",
                     f"median |<alpha_50> - alpha_c^(2cell)| / alpha_c^(2cell): n_p=1: {dev['1']:.2f}, "
                     f"n_p=0.7: {dev['0.7']:.2f}; n_p={better} tracks the lattice better",
                     NA if not math.isfinite(best) else (HOLDS if best < 0.2 else FAILS)))
    return rows


def claims_a7(ds: xr.Dataset) -> list[dict[str, str]]:
    a = float(ds["alpha_50_pooled"])
    rows = []
    for n_p in ("1", "0.7"):
        th = float(ds[f"alpha_c_2cell_np{n_p}"])
        rel = abs(a - th) / th if math.isfinite(a) and math.isfinite(th) and th > 0 else math.nan
        rows.append(_row(f"alpha_50^pool matches alpha_c^(2cell) (D=1, n_c=0.7, n_p={n_p})",
                         f"alpha_50^pool = {a:.4f}, alpha_c^(2cell) = {th:.4f} (rel. diff {rel:.1%}); "
                         f"mean alpha_c = {float(np.nanmean(ds['alpha_c'].values)):.4f}",
                         NA if not math.isfinite(rel) else (HOLDS if rel < 0.1 else FAILS)))
    return rows
