"""Fig. 3a-3d: dynamic bifurcations (Dataset -> Figure, one function per panel).

Inputs are the datasets of :mod:`myometrium.experiments.slow_passage` (``compute_3a`` ..
``compute_3d``); nothing is recomputed here.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2 and Fig. 3.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

from .common import OKABE_ITO, new_figure, style

__all__ = ["plot_3a", "plot_3b", "plot_3c", "plot_3d"]


def plot_3a(ds: xr.Dataset) -> Figure:
    """V(t) of one cell with alpha ramped down and back up; static alpha_c, onset and offset marked
    (Fig. 3a). The upper axis-free strip shows alpha(t)."""
    with style():
        fig, (ax0, ax) = new_figure(
            2, 1, width=6.0, height=1.6, sharex=True, gridspec_kw={"height_ratios": [1, 2.2]}
        )
        t = ds["time"].values
        a = ds["alpha"].values
        ac = float(ds.attrs["alpha_c"])
        ax0.plot(t, a, color=OKABE_ITO[7], lw=1.0)
        ax0.axhline(ac, color=OKABE_ITO[0], ls=":", lw=0.8)
        ax0.set_ylabel(r"$\alpha(t)$")
        ax.plot(t, ds["V"].values, color=OKABE_ITO[7], lw=0.5)
        # the time alpha crosses alpha_c on the way down
        t_c = float(t[np.argmax(a <= ac)]) if (a <= ac).any() else np.nan
        marks = [
            (t_c, OKABE_ITO[0], rf"static $\alpha_c$ = {ac:.3f}"),
            (
                float(ds["onset_time"]),
                OKABE_ITO[1],
                rf"onset $\alpha$ = {float(ds['onset_alpha']):.3f}",
            ),
            (
                float(ds["offset_time"]),
                OKABE_ITO[2],
                rf"offset $\alpha$ = {float(ds['offset_alpha']):.3f}",
            ),
        ]
        for tm, c, lab in marks:
            if np.isfinite(tm):
                for x in (ax, ax0):
                    x.axvline(tm, color=c, ls="--", lw=1.0, label=lab if x is ax else None)
        ax.set_xlabel("time")
        ax.set_ylabel("V")
        ax.legend(loc="upper left", fontsize=7)
        fig.suptitle(
            rf"slow passage, $r$ = {ds.attrs['rate']:g}, $\alpha_0$ = {ds.attrs['alpha0']:g}; "
            rf"Eq. (7) predicts onset at {float(ds['alpha_onset_predicted']):.3f}",
            fontsize=8,
        )
    return fig


def plot_3b(ds: xr.Dataset) -> Figure:
    """Left: sliding-window power of V against alpha, down (solid) and back up (dashed), for several
    alpha0 (Fig. 3b). Right: alpha_c - alpha_onset against alpha0 - alpha_c for each r, with the
    BER diagonal and Eq. (7)."""
    with style():
        fig, (ax, bx) = new_figure(1, 2, width=3.4, height=2.8)
        ac = float(ds.attrs["alpha_c"])
        for i, a0 in enumerate(ds["ramp_alpha0"].values):
            c = OKABE_ITO[i % len(OKABE_ITO)]
            al = ds["window_alpha"].values[i]
            p = ds["power"].values[i]
            turn = int(np.nanargmin(np.where(np.isfinite(p), al, np.inf)))
            ax.semilogy(al[: turn + 1], p[: turn + 1], color=c, label=rf"$\alpha_0$ = {a0:g}")
            ax.semilogy(al[turn:], p[turn:], color=c, ls="--")
        ax.axvline(ac, color="k", ls=":", lw=0.8, label=r"static $\alpha_c$")
        ax.set_ylim(bottom=max(1e-12, 0.1 * float(np.nanmin(ds["power"].values))))
        ax.set_xlabel(r"$\alpha$")
        ax.set_ylabel("sliding-window power of V")
        ax.set_title(rf"$r$ = {ds.attrs['rate_ramps']:g}; solid: down, dashed: up")
        ax.legend(fontsize=6)
        x = ds["alpha0"].values - ac
        bx.plot(x, x, color="k", lw=0.8, label="BER: $\\alpha_c-\\alpha_{on}=\\alpha_0-\\alpha_c$")
        bx.plot(x, ac - ds["predicted_onset_alpha"].values, color="k", ls=":", label="Eq. (7)")
        for i, r in enumerate(ds["rate"].values):
            bx.plot(
                x,
                ac - ds["scan_onset_alpha"].values[i],
                "o-",
                color=OKABE_ITO[i + 1],
                ms=3,
                label=f"r = {r:g}",
            )
        if "prec_onset_alpha" in ds:
            xp = float(ds.attrs["prec_alpha0"]) - ac
            yp = ac - ds["prec_onset_alpha"].values
            bx.plot(
                np.full(yp.size, xp),
                yp,
                "k*",
                ms=5,
                label=f"r = {ds.attrs['prec_rate']:g}, decimal RK4 (digits marked)",
            )
            for d, y in zip(ds["digits"].values, yp):
                if np.isfinite(y):
                    bx.annotate(
                        str(int(d)), (xp, y), textcoords="offset points", xytext=(4, -2), fontsize=6
                    )
        bx.set_xlabel(r"$\alpha_0 - \alpha_c$")
        bx.set_ylabel(r"$\alpha_c - \alpha_{\rm onset}$")
        bx.set_title("delay against theory")
        bx.legend(fontsize=6)
    return fig


def plot_3c(ds: xr.Dataset) -> Figure:
    """(Delta alpha)^2 against sigma (log axis), error bars 2|Delta alpha| SD, linear fit in ln sigma
    with R^2, the Berglund--Gentz slope through the data's centre, and the sigma = 0 level (Fig. 3c)."""
    with style():
        fig, ax = new_figure(1, 1, width=4.2, height=3.0)
        a = ds.attrs
        sig = ds["sigma"].values
        fit = ds["in_fit"].values.astype(bool)
        pos = sig > 0
        d2 = ds["delta2"].values
        err = ds["delta2_err"].values
        ax.errorbar(
            sig[fit],
            d2[fit],
            yerr=err[fit],
            fmt="o",
            color=OKABE_ITO[0],
            ms=4,
            capsize=2,
            label=f"{int(ds['n_onset'].max())} realisations per $\\sigma$",
        )
        ro = pos & ~fit
        if ro.any():
            ax.errorbar(
                sig[ro],
                d2[ro],
                yerr=err[ro],
                fmt="s",
                color=OKABE_ITO[4],
                ms=3,
                capsize=2,
                label="round-off grid (not fitted)",
            )
        xs = np.geomspace(sig[pos].min(), sig[pos].max(), 50)
        ax.plot(
            xs,
            a["fit_intercept"] + a["fit_slope"] * np.log(xs),
            color=OKABE_ITO[1],
            label=f"fit: slope {a['fit_slope']:.2e}, $R^2$ = {a['fit_r2']:.3f}",
        )
        xm = np.exp(np.mean(np.log(sig[fit])))
        ym = a["fit_intercept"] + a["fit_slope"] * np.log(xm)
        ax.plot(
            xs,
            ym + a["bg_slope"] * (np.log(xs) - np.log(xm)),
            color=OKABE_ITO[2],
            ls="--",
            label=f"Berglund-Gentz $-2r/|q'|$ = {a['bg_slope']:.2e}",
        )
        if np.isfinite(a.get("delta2_deterministic", np.nan)):
            ax.axhline(
                a["delta2_deterministic"],
                color="k",
                ls=":",
                lw=0.8,
                label=rf"$\sigma$ = 0 (float64), $\sigma_{{eff}}$ = {a['sigma_eff']:.0e}",
            )
        if "ref_delta2" in ds:
            ax.axhline(
                float(ds["ref_delta2"].values[1]),
                color=OKABE_ITO[3],
                ls=":",
                lw=0.8,
                label="$\\sigma$ = 0, shifted coordinates",
            )
        ax.set_xscale("log")
        ax.set_xlabel(r"noise amplitude $\sigma$")
        ax.set_ylabel(r"$(\Delta\alpha)^2$")
        ax.set_title(rf"$r$ = {a['rate']:g}, $\alpha_0$ = {a['alpha0']:g}", fontsize=8)
        ax.legend(fontsize=6)
    return fig


def plot_3d(ds: xr.Dataset) -> Figure:
    """Left: site-mean sliding-window power per cell against alpha, down (solid) and up (dashed),
    with and without noise (mean over realisations). Right: histograms of per-site onset times on
    the decreasing branch, with and without noise (Fig. 3d)."""
    with style():
        fig, (ax, bx) = new_figure(1, 2, width=3.4, height=2.8, layout="constrained")
        al = ds["window_alpha"].values
        ramp = (
            ds["window_ramp"].values.astype(bool) if "window_ramp" in ds else np.ones(al.size, bool)
        )
        down = ds["window_down"].values.astype(bool) & ramp
        up = ~ds["window_down"].values.astype(bool) & ramp
        ac = ds["alpha_c_static"].values
        t_turn = float(ds.attrs["t_turn"])
        for i, s in enumerate(ds["sigma"].values):
            c = OKABE_ITO[2 * i]
            p = np.maximum(ds["power"].sel(subset="all").values[i].mean(axis=0), 1e-30)
            lab = "no noise" if s == 0 else rf"$\sigma$ = {s:g}"
            ax.semilogy(al[down], p[down], color=c, label=lab)
            ax.semilogy(al[up], p[up], color=c, ls="--")
            on = ds["site_onset_time"].values[i].ravel()
            on = on[np.isfinite(on) & (on <= t_turn)]
            if on.size:
                bx.hist(on, bins=30, color=c, alpha=0.6, label=lab, density=True)
        if np.isfinite(ac).any():
            ax.axvline(
                np.nanmean(ac), color="k", ls=":", lw=0.8, label=r"static $\alpha_c$ (bisection)"
            )
        ax.set_xlabel(r"$\alpha$")
        ax.set_ylabel("mean power per cell")
        ax.set_title(
            f"L = {ds.attrs['L']}, $n_c$ = {ds.attrs['nc']:g}, D = {ds.attrs['D']:g}, "
            f"r = {ds.attrs['rate']:g}",
            fontsize=8,
        )
        ax.legend(fontsize=6)
        # when the ramp crosses the mean static alpha_c, and where it turns back up
        a0, r, tb = float(ds.attrs["alpha0"]), float(ds.attrs["rate"]), float(ds.attrs["t_burn"])
        if np.isfinite(ac).any():
            bx.axvline(
                tb + (a0 - np.nanmean(ac)) / r,
                color="k",
                ls=":",
                lw=0.8,
                label=r"$\alpha(t)$ = static $\alpha_c$",
            )
        bx.axvline(t_turn, color="k", ls="-.", lw=0.8, label="ramp turns back up")
        bx.set_xlabel("onset time of sites (decreasing branch)")
        bx.set_ylabel("density")
        bx.set_title(f"{ds.sizes['realisation']} realisations")
        bx.legend(fontsize=6)
    return fig
