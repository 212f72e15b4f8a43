"""Fig. A1 (alpha_c heat map over (C_r, n_p)) and Fig. A2 (delay margin), with their report claims.

References
----------
Ferro, Somazzi & Sornette, SI Figs. A1 and A2, Sec. 3.1.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.colors import ListedColormap

from .common import OKABE_ITO, new_figure, style

__all__ = ["claims_A1", "claims_A2", "plot_A1", "plot_A2"]

_GREY = "#bdbdbd"
_BLACK = "#303030"


def plot_A1(ds: xr.Dataset):
    """Heat map of alpha_c(C_r, n_p); grey: linearly stable at alpha = 0 (no control needed, the
    paper's convention); thin white contours; hatched: stable at alpha = 0 but destabilised by weak
    control (alpha_c there is the upper root of Lambda_max); the paper's cell (C_r = 1, n_p = 1)
    marked."""
    with style():
        fig, ax = new_figure(width=4.2, height=3.3)
        Cr, n_p = ds.Cr.values, ds.n_p.values
        lam0 = ds.Lambda0.values.T  # (n_p, Cr): n_p on the y axis
        status = ds.status.values.T
        ac = np.where(lam0 >= 0, ds.alpha_c.values.T, np.nan)
        grey = lam0 < 0
        ax.pcolormesh(Cr, n_p, np.where(grey, 1.0, np.nan), cmap=ListedColormap([_GREY]),
                      shading="nearest", rasterized=True)
        if (status == 2).any():
            ax.pcolormesh(Cr, n_p, np.where(status == 2, 1.0, np.nan), cmap=ListedColormap([_BLACK]),
                          shading="nearest", rasterized=True)
        m = ax.pcolormesh(Cr, n_p, np.ma.masked_invalid(ac), cmap="viridis", shading="nearest", rasterized=True)
        if np.isfinite(ac).sum() > 4:
            lv = np.linspace(np.nanmin(ac), np.nanmax(ac), 8)[1:-1]
            cs = ax.contour(Cr, n_p, np.ma.masked_invalid(ac), levels=lv, colors="white", linewidths=0.5)
            ax.clabel(cs, fmt="%.2f", fontsize=6)
        if "destabilised_by_control" in ds and ds.destabilised_by_control.values.any():
            dz = ds.destabilised_by_control.values.T.astype(float)
            ax.contourf(Cr, n_p, dz, levels=[0.5, 1.5], colors="none", hatches=["////"])
            ax.plot([], [], color=_GREY, lw=0, marker="s", markersize=7, markeredgecolor="0.4",
                    label="stable at $\\alpha=0$, destabilised\nby weak control (hatched)")
        fig.colorbar(m, ax=ax, label=r"$\alpha_c$")
        ax.plot([1.0], [1.0], marker="*", color=OKABE_ITO[1], markersize=9, markeredgecolor="white",
                linestyle="none", label=rf"paper cell, $\alpha_c$={ds.attrs.get('paper_alpha_c', np.nan):.3f}")
        ax.set_xlabel(r"$C_r$")
        ax.set_ylabel(r"$n_p$")
        ax.set_title(r"Single cell: $\alpha_c$ from $\Lambda_{\max}=0$ (grey: no control needed)")
        ax.legend(loc="upper right", fontsize=6.5, frameon=True)
        ax.spines[["top", "right"]].set_visible(True)
    return fig


def plot_A2(ds: xr.Dataset):
    """tau_max(alpha): Hopf curve (red), simulated points (blue), stable (green) / unstable (salmon)."""
    with style():
        fig, ax = new_figure(width=4.2, height=3.0)
        a = ds.alpha.values
        t = ds.tau_max.values
        top = 1.15 * float(np.nanmax(np.r_[t, ds.tau_sim.values]))
        a_c = float(ds.attrs["alpha_c"])
        ax.fill_between(a, 0, t, color="#b7e4c7", alpha=0.8, lw=0, label="stable")
        ax.fill_between(a, t, top, color="salmon", alpha=0.45, lw=0, label="sustained oscillations")
        ax.axvspan(0, a_c, color="salmon", alpha=0.45, lw=0)
        ax.plot(a, t, color="#c0392b", lw=1.6, label=r"Hopf boundary (SI Eq. A7)")
        ax.errorbar(ds.alpha_sim.values, ds.tau_sim.values, yerr=ds.tau_sim_res.values / 2, fmt="o",
                    color=OKABE_ITO[0], mfc="none", ms=5, capsize=2, label="simulation (engine)")
        ax.axvline(a_c, color="0.3", lw=0.8, ls="--")
        ax.text(a_c, top * 0.97, r" $\alpha_c$", va="top", fontsize=8)
        ax.set_xlim(0, float(a.max()))
        ax.set_ylim(0, top)
        ax.set_xlabel(r"feedback gain $\alpha$")
        ax.set_ylabel(r"maximal delay $\tau_{\max}$")
        ax.legend(loc="upper right", fontsize=7)
    return fig


def _row(claim: str, measured: str, ok: bool | None) -> dict[str, str]:
    verdict = "not measurable at this scale" if ok is None else ("holds" if ok else "does not hold")
    return {"claim": claim, "measured": measured, "verdict": verdict}


def claims_A1(ds: xr.Dataset) -> list[dict[str, str]]:
    """Report rows of Fig. A1 and Sec. 3.1."""
    rows = []
    lam0 = float(ds.attrs["paper_Lambda0"])
    nfp = int(ds.attrs["paper_n_fixed_points"])
    rows.append(_row(
        "C_r = 1, n_p = 1: unique steady state, and the cell oscillates without control (Sec. 3.1)",
        f"{nfp} fixed point(s); Lambda_max(alpha=0) = {lam0:.4f}; alpha_c = {ds.attrs['paper_alpha_c']:.6f}, "
        f"Hopf frequency {ds.attrs['paper_omega_c']:.4f}",
        nfp == 1 and lam0 > 0,
    ))
    d = ds.rh_abs_diff.values
    rows.append(_row(
        "alpha_c from Lambda_max = 0 equals the Routh-Hurwitz Delta_3 = 0 threshold (SI A1)",
        f"max |difference| = {np.max(d):.2e} over {d.size} grid cells" if d.size else "no critical cell checked",
        bool(d.size and np.max(d) < 1e-8) if d.size else None,
    ))
    st = ds.status.values
    lam0 = ds.Lambda0.values
    frac_grey = float((lam0 < 0).mean())
    destab = float(ds.destabilised_by_control.values.mean()) if "destabilised_by_control" in ds else float("nan")
    rows.append(_row(
        "part of the (C_r, n_p) plane is linearly stable without control (grey in Fig. A1)",
        f"{100 * frac_grey:.0f}% of the grid is stable at alpha = 0 (of which {100 * destab:.1f}% of the grid is "
        f"destabilised by weak control and restabilised above an upper alpha_c); "
        f"{100 * (lam0 >= 0).mean():.0f}% oscillates without control; {100 * (st == 2).mean():.0f}% not stabilisable",
        0 < frac_grey < 1,
    ))
    a = ds.ss_alpha.values
    big = a >= 100
    slope = float(np.polyfit(np.log(a[big]), np.log(ds.ss_exact.values[big]), 1)[0])
    rel = float(abs(ds.ss_exact.values[-1] - ds.ss_linear.values[-1]) / ds.ss_exact.values[-1])
    rows.append(_row(
        "the steady-state error |V* - V_T| decays as O(1/alpha), matching G(V_T)/(alpha - G'(V_T)) (Sec. 3.1)",
        f"log-log slope {slope:.4f} for alpha in [100, 1e4] (V_T = {ds.attrs['ss_VT']}); "
        f"exact vs linearised at alpha = 1e4: relative gap {rel:.1e}",
        abs(slope + 1) < 0.01 and rel < 1e-3,
    ))
    return rows


def claims_A2(ds: xr.Dataset) -> list[dict[str, str]]:
    """Report rows of Fig. A2."""
    a, t = ds.alpha.values, ds.tau_max.values
    ipk = int(np.nanargmax(t))
    a_pk = float(a[ipk])
    dec = bool(np.all(np.diff(t[ipk:]) < 0))
    rows = [_row(
        "stronger feedback is more sensitive to delay: tau_max decreases with alpha (SI, Fig. A2)",
        f"tau_max falls monotonically from {t[ipk]:.3f} at alpha = {a_pk:.3f} to {t[-1]:.3f} at alpha = {a[-1]:.3g}; "
        f"below alpha = {a_pk:.3f} it rises from 0 at alpha_c = {ds.attrs['alpha_c']:.4f} (not shown in the paper's text)",
        dec,
    )]
    err = np.abs(ds.tau_sim.values - ds.tau_theory_at_sim.values)
    tol = ds.tau_sim_res.values  # the final bisection bracket: the resolution of the scan
    ok = bool(np.all(np.isfinite(err)) and np.all(err <= tol))
    rows.append(_row(
        "direct simulation of the nonlinear delayed cell agrees with the Hopf prediction (SI, Fig. A2)",
        f"max |tau_sim - tau_theory| = {np.nanmax(err):.4f} over {err.size} gains "
        f"(scan resolution {float(np.max(tol)):.4f}; engine RK4 dt = {ds.attrs['dt']}, T = {ds.attrs['T']:g})",
        ok,
    ))
    return rows
