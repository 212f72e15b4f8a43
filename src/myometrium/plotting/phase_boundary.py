"""Figures 2a, 2b and A3-A7 (Dataset -> Figure).

Every ``plot_*`` reads only the Dataset its experiment computed
(:mod:`myometrium.experiments.phase_boundary`); the claims are in
:mod:`myometrium.claims.phase_boundary`.

References
----------
Ferro, Somazzi & Sornette, Fig. 2a-b; SI Figs. A3-A7.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from ..experiments.phase_boundary import fully_suppressed
from .common import new_figure

__all__ = [
    "plot_2a",
    "plot_2b",
    "plot_a3",
    "plot_a4",
    "plot_a5",
    "plot_a6",
    "plot_a7",
]

def _scale_note(ds: xr.Dataset) -> str:
    a = ds.attrs
    return f"L={a.get('L')}, M={ds.sizes.get('realisation', '?')}, steps={a.get('steps')}"


# ------------------------------------------------------------------------------- plots


def plot_2a(ds: xr.Dataset):
    """Mean alpha_c +- SD against n_c for each D; curves end where some realisation is not suppressed."""
    fig, ax = new_figure(width=3.6, height=2.8)
    nc = ds["nc"].values
    for D in ds["D"].values:
        d = ds.sel(D=D)
        ok = fully_suppressed(d).values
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
