"""The bistable-window figure (Dataset -> Figure).

Reads :func:`myometrium.experiments.bistable.window_sweep`'s Dataset.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2a-b (the continuity of the onset in f_o).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import OKABE_ITO, new_figure

__all__ = ["plot_bistable"]


def plot_bistable(ds: xr.Dataset):
    """Left: f_o(alpha - alpha_lin) down from quiescence and up from an oscillation, per realisation,
    at (fig_D, fig_nc), with alpha_c and alpha_off marked. Right: the window alpha_off - alpha_lin
    (and alpha_c - alpha_lin) against n_c for each D."""
    D0 = float(ds.attrs.get("fig_D", 1.0))
    nc0 = float(ds.attrs.get("fig_nc", 0.7))
    s = ds.sel(D=D0, nc=nc0, method="nearest")
    fig, (ax, bx) = new_figure(1, 2, width=3.6, height=2.8)
    x = s["dalpha"].values
    for m in s["realisation"].values:
        r = s.sel(realisation=m)
        lab_d = "down from quiescence" if m == 0 else None
        lab_u = "up from oscillation" if m == 0 else None
        ax.plot(x, r["fo_down"].values, color=OKABE_ITO[0], alpha=0.7, marker="v", ms=2.5, lw=0.9, label=lab_d)
        ax.plot(x, r["fo_up"].values, color=OKABE_ITO[1], alpha=0.7, marker="^", ms=2.5, lw=0.9, label=lab_u)
        for var, col, mk in (("alpha_c", OKABE_ITO[2], "o"), ("alpha_off", OKABE_ITO[1], "x")):
            v = float(r[var]) - float(r["alpha_lin"])
            if np.isfinite(v):
                ax.plot([v], [1.03], marker=mk, color=col, ms=4, clip_on=False,
                        label=({"alpha_c": r"$\alpha_c$ (paper's initial state)",
                                "alpha_off": r"$\alpha_{off}$"}[var] if m == 0 else None))
    ax.axvline(0.0, color="k", lw=0.8, ls="--", label=r"$\alpha_{lin}$")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_xlabel(r"$\alpha - \alpha_{lin}$ (per realisation)")
    ax.set_ylabel(r"$f_o$")
    ax.set_title(f"D = {float(s['D']):g}, $n_c$ = {float(s['nc']):g}, L = {ds.attrs.get('L')}")
    ax.legend(loc="upper right", fontsize=6)
    for i, D in enumerate(ds["D"].values):
        d = ds.sel(D=D)
        nc = d["nc"].values
        w = d["window"].values  # (nc, realisation)
        col = OKABE_ITO[i % len(OKABE_ITO)]
        for j in range(nc.size):
            bx.plot(np.full(w.shape[1], nc[j]) + 0.01 * (i - (ds.sizes['D'] - 1) / 2), w[j], ".", color=col, alpha=0.6, ms=3)
        bx.plot(nc, np.nanmean(w, axis=1), "o-", ms=3, color=col, label=f"D = {D:g}: " + r"$\alpha_{off}-\alpha_{lin}$")
        bx.plot(nc, np.nanmean(d["window_c"].values, axis=1), "s:", ms=3, mfc="none", color=col,
                label=f"D = {D:g}: " + r"$\alpha_c-\alpha_{lin}$")
        if "window_resolution" in d:
            bx.plot(nc, np.nanmean(d["window_resolution"].values, axis=1), "_-", ms=10, lw=0.6, color=col, alpha=0.5,
                    label=f"D = {D:g}: resolvable width")
    bx.axhline(float(ds.attrs.get("tol", 0.0)), color="0.5", lw=0.8, ls="--", label="bisection tol")
    bx.set_xlabel(r"$n_c$")
    bx.set_ylabel("window width")
    bx.legend(fontsize=6, loc="lower right")
    bx.set_ylim(bottom=0.0)
    fig.tight_layout()
    return fig
