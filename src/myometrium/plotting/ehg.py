"""Figures EHG1 (cluster-size exponent seen by electrode grids) and EHG2 (sentinel AUC per electrode
over a fundus-cervix gradient of control); data from :mod:`myometrium.experiments.ehg`."""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import OKABE_ITO, new_figure

__all__ = ["plot_fundal", "plot_undersampling"]


def plot_undersampling(ds: xr.Dataset):
    """(a) CCDFs of cluster sizes: lattice wave clusters and electrode clusters per grid; (b) tail
    exponent against electrodes per side, with the lattice's exponent and its 2-sigma band."""
    fig, (a, b) = new_figure(1, 2, width=3.3, height=2.6)
    for i, s in enumerate(ds["source"].values):
        x, y = ds["ccdf_x"].values[i], ds["ccdf_y"].values[i]
        ok = np.isfinite(x) & np.isfinite(y) & (y > 0)
        if ok.any():
            a.loglog(x[ok], y[ok], drawstyle="steps-post", color=OKABE_ITO[i % len(OKABE_ITO)],
                     label="lattice (sites)" if s == "lattice" else
                     f"{s[4:]}x{s[4:]} electrodes" + (" (one per site)" if int(s[4:]) == ds.attrs["L"] else ""))
    a.set_xlabel("cluster size C")
    a.set_ylabel("P(size >= C)")
    a.legend(fontsize=6)
    al, sg = ds["tail_alpha"].values, ds["tail_sigma"].values
    n = ds["electrodes_per_side"].values
    if np.isfinite(al[0]):
        b.axhspan(al[0] - 2 * sg[0], al[0] + 2 * sg[0], color="0.85", label="lattice +- 2 sigma")
        b.axhline(al[0], color="k", lw=0.8)
    ok = np.isfinite(al[1:])
    b.errorbar(n[1:][ok], al[1:][ok], yerr=2 * sg[1:][ok], fmt="o", color=OKABE_ITO[1], label="electrode grids")
    b.set_xscale("log", base=2)
    b.set_xlabel("electrodes per side")
    b.set_ylabel("tail exponent alpha")
    b.set_title(f"L = {ds.attrs['L']}, n_c = {ds.attrs['nc']:g}, alpha = {ds.attrs['alpha']:.3f}", fontsize=7)
    b.legend(fontsize=6)
    fig.tight_layout()
    return fig


def plot_fundal(ds: xr.Dataset):
    """(a) AUC (avgpower, end of ramp) of every electrode of the 4x4 grid over the n_c gradient,
    fundus on top; (b) AUC by grid row (fundus -> cervix) at each evaluation time; (c) the AUC map of
    the mosaic tissue (uniform n_c, lognormal gain sensitivities), where it was computed."""
    mosaic = "auc_mosaic" in ds
    fig, axes = new_figure(1, 3 if mosaic else 2, width=3.3, height=2.6)
    a, b = axes[0], axes[1]
    auc = ds["auc"].sel(kind="avgpower")

    def grid_map(ax, values, title):
        last = values.reshape(4, 4)
        im = ax.imshow(last, vmin=0.0, vmax=1.0, cmap="viridis")
        for r in range(4):
            for c in range(4):
                ax.text(c, r, f"{last[r, c]:.2f}", ha="center", va="center", fontsize=6, color="w")
        ax.set_xticks([])
        ax.set_title(title, fontsize=7)
        fig.colorbar(im, ax=ax, shrink=0.8)

    grid_map(a, auc.isel(fraction=-1).values, "AUC per electrode (fundus on top)")
    nc_rows = ds["nc_under"].values.reshape(4, 4)[:, 0]
    a.set_yticks(range(4), [f"n_c {v:.2f}" for v in nc_rows])
    rows = ds["grid_row"].values
    for i, f in enumerate(ds["fraction"].values):
        v = auc.sel(fraction=f).values
        b.plot(range(4), [np.nanmean(v[rows == r]) for r in range(4)], "o-", color=OKABE_ITO[i],
               label=f"at {f:.0%} of the ramp")
    b.set_xticks(range(4), ["fundal", "2", "3", "cervical"])
    b.set_ylabel("sentinel AUC (avgpower)")
    b.set_ylim(0, 1.02)
    b.axhline(0.5, color="0.6", lw=0.8, ls=":")
    b.legend(fontsize=6)
    b.set_title(f"L = {ds.attrs['L']}, n_c = {ds.attrs['nc']:g} +- {ds.attrs['gradient'] / 2:g}", fontsize=7)
    if mosaic:
        c = axes[2]
        grid_map(c, ds["auc_mosaic"].sel(kind="avgpower").isel(fraction=-1).values,
                 f"mosaic: alpha_i = alpha s_i, CV(s) = {ds.attrs['mosaic_cv']:g}")
        c.set_yticks([])
    fig.tight_layout()
    return fig
