"""Figures 2c and 2d (Dataset -> Figure); their claims are in :mod:`myometrium.claims.noise`.

``plot_2c`` reads :func:`myometrium.experiments.noise.compute_2c`'s Dataset, ``plot_2d`` that of
:func:`~myometrium.experiments.noise.compute_2d`.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1, Fig. 2c-d.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from ..analysis.tails import ccdf
from ..experiments.noise import pooled_sizes
from .common import new_figure

__all__ = ["plot_2c", "plot_2d", "pooled_sizes"]

# ------------------------------------------------------------------------------- plots


def plot_2c(ds: xr.Dataset):
    """Filled contours of mu_bar over (n_c, alpha), the deterministic alpha_c(n_c) as a white dashed line."""
    fig, ax = new_figure(width=3.8, height=3.0)
    nc, al = ds["nc"].values, ds["alpha"].values
    z = ds["mu_bar_mean"].transpose("alpha", "nc").values
    if nc.size >= 2 and al.size >= 2:
        cs = ax.contourf(nc, al, z, levels=14, cmap="viridis")
    else:  # a degenerate grid: show the points
        cs = ax.scatter(np.repeat(nc, al.size), np.tile(al, nc.size), c=z.T.ravel(), cmap="viridis")
    cb = fig.colorbar(cs, ax=ax)
    cb.set_label(r"$\bar\mu$ (Eq. 6)")
    if "alpha_c_mean" in ds:
        ncb, ac = ds["nc_boundary"].values, ds["alpha_c_mean"].values
        ok = np.isfinite(ac)
        ax.plot(ncb[ok], ac[ok], ls="--", color="white", lw=1.8, label=r"$\alpha_c(n_c; D=1)$")
        ax.legend(loc="upper right", labelcolor="white", frameon=False)
    ax.set_xlim(nc.min(), nc.max())
    ax.set_ylim(al.min(), al.max())
    ax.set_xlabel(r"$n_c$")
    ax.set_ylabel(r"$\alpha$")
    a = ds.attrs
    ax.set_title(f"D={a.get('D')}, sigma={a.get('sigma')}, L={a.get('L')}, T={a.get('steps')} steps", fontsize=8)
    return fig


def plot_2d(ds: xr.Dataset):
    """Left: CCDF P(C >= x) per n_c at the main threshold with the fitted power-law tails.
    Right: fitted tail exponent against the activity threshold, one line per n_c."""
    own = "size_value_own" in ds
    fig, axes = new_figure(ncols=3 if own else 2, width=3.3, height=2.8)
    ax, bx = axes[0], axes[1]
    th = float(ds.attrs.get("threshold", ds["activity_threshold"].values[0]))
    th = float(ds["activity_threshold"].sel(activity_threshold=th, method="nearest"))
    for nc in ds["nc"].values:
        s = pooled_sizes(ds, nc, th)
        if s.size == 0:
            continue
        x, p = ccdf(s)
        line, = ax.loglog(x, p, drawstyle="steps-post", label=f"$n_c$={nc:g}")
        f = ds.sel(nc=nc, activity_threshold=th)
        a, xmin = float(f["tail_alpha"]), float(f["tail_xmin"])
        if math.isfinite(a) and math.isfinite(xmin):
            p0 = float(np.mean(s >= xmin))
            xx = np.geomspace(xmin, float(f["tail_xmax"]) if "tail_xmax" in f else x.max(), 30)  # fitted range only
            ax.loglog(xx, p0 * (xx / xmin) ** (1.0 - a), ls=":", color=line.get_color(), lw=1.2)
    ax.set_xlabel("wave-cluster size $C$ (site-steps)")
    ax.set_ylabel(r"$P(C \geq x)$")
    ax.set_title(rf"$\alpha=\alpha_c(n_c)+{ds.attrs.get('delta', 0.01)}$, threshold {th:g} (dotted: fits)"
                 + (f"\nleft out: {int(ds['oscillating'].sum())} runs below their own $\\alpha_c$, "
                    f"{int(ds['n_giant'].sel(activity_threshold=th).sum())} spanning clusters"
                    if "n_oscillating" in ds else ""), fontsize=8)
    ax.legend(fontsize=7, loc="lower left")
    ths = ds["activity_threshold"].values
    for nc in ds["nc"].values:
        d = ds.sel(nc=nc)
        bx.errorbar(ths, d["tail_alpha"].values, yerr=d["tail_sigma"].values, marker="o", ms=3, capsize=2,
                    label=f"$n_c$={nc:g}")
    bx.set_xlabel("activity threshold")
    bx.set_ylabel(r"tail exponent $\alpha$ ($P(C)\sim C^{-\alpha}$)")
    bx.legend(fontsize=7)
    bx.set_title(f"L={ds.attrs.get('L')}, M={ds.sizes.get('realisation')}, T={ds.attrs.get('steps')}", fontsize=8)
    if own:
        cx = axes[2]
        for nc in ds["nc"].values:
            sz = pooled_sizes(ds, nc, None, suffix="_own")
            if sz.size:
                x, p = ccdf(sz)
                cx.loglog(x, p, drawstyle="steps-post", label=f"$n_c$={nc:g}")
        cx.set_xlabel("wave-cluster size $C$ (site-steps)")
        cx.set_ylabel(r"$P(C \geq x)$")
        cx.set_title(r"variant: each tissue at its own $\alpha_c^{(m)}+0.01$", fontsize=8)
        cx.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig
