"""Fig. A1 (alpha_c heat map over (C_r, n_p)) and Fig. A2 (delay margin); claims in :mod:`myometrium.claims.single_cell`.

References
----------
Ferro, Somazzi & Sornette, SI Figs. A1 and A2, Sec. 3.1.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from matplotlib.colors import ListedColormap

from .common import OKABE_ITO, new_figure, style

__all__ = ["plot_A1", "plot_A2"]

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
