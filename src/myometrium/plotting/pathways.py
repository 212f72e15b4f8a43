"""Figs. PW1 and PW2: pathways to loss of quiescence (data: :mod:`myometrium.experiments.pathways`).

PW1, four panels: (a) the (n_c, alpha) plane with the linear boundary alpha_lin(n_c; D) and the
paths of the n_c, noise and re-engagement pathways (arrows; the n_c pathway's linear crossings
marked); (b) the (D, alpha) plane with alpha_lin(D; n_c) and the two D pathways; (c) onset times
per pathway, noise on and off, against the linear crossing times, the ramp's end dashed;
(d) hysteresis: each deterministic member's coordinate at onset (way out) and at offset (way back),
in units of the pathway's span, 0 its start and 1 its end.

PW2, two panels: the sentinel's AUC and FNR @ FPR < 0.1 per pathway (rows) and metric x subset
(columns), as heat maps with their values.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (Fig. 5), Sec. 4 (other pathways).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import OKABE_ITO, new_figure, style

__all__ = ["plot_paths", "plot_sentinel"]


def _span(ds: xr.Dataset, p: str, v: np.ndarray) -> np.ndarray:
    """Coordinate values as the fraction of the pathway's span (0: start, 1: end)."""
    s = ds.sel(pathway=p)
    a0, a1 = float(s["start"]), float(s["end"])
    if str(s["kind"].values) == "reengage":  # alpha: start/end relative to the member's alpha_lin
        a0, a1 = 0.2, float(s["alpha_path"].mean() - s["alpha_lin_start"].mean())
        v = v - s["alpha_lin_start"].values[None, :]
    return (v - a0) / (a1 - a0)


def plot_paths(ds: xr.Dataset):
    """The four panels of Fig. PW1 (module docstring)."""
    fig, axes = new_figure(2, 2, width=3.9, height=3.0)
    ax = axes.ravel()
    names = [str(p) for p in ds["pathway"].values]
    kinds = [str(k) for k in ds["kind"].values]
    colors = {p: OKABE_ITO[i % len(OKABE_ITO)] for i, p in enumerate(names)}
    with style():
        # (a) n_c - alpha plane
        a = ax[0]
        a.plot(ds["b_nc"].values, ds["boundary_nc"].values, "k-", lw=1.2, label=r"$\alpha_{lin}(n_c)$")
        nc0 = float(ds.attrs["nc"])
        for p, k in zip(names, kinds):
            s = ds.sel(pathway=p)
            al = float(s["alpha_path"].mean())
            if k == "nc":
                a.annotate("", xy=(float(s["end"]), al), xytext=(nc0, al),
                           arrowprops={"arrowstyle": "->", "color": colors[p]})
                x = s["cross_position"].values
                a.plot(x, s["alpha_path"].values, "x", color=colors[p], label=f"{p}: crossing")
                a.plot([], [], color=colors[p], label=p)
            elif k == "reengage":
                al0 = float(s["alpha_lin_start"].mean())
                a.annotate("", xy=(nc0 + 0.01, al), xytext=(nc0 + 0.01, al0 + 0.2),
                           arrowprops={"arrowstyle": "->", "color": colors[p]})
                a.plot([], [], color=colors[p], label=p)
            elif k == "noise":
                a.plot([nc0 - 0.01], [al], "o", color=colors[p], label=f"{p} (fixed point)")
        top = [float(np.nanmax(ds["boundary_nc"].values))]
        top += [float(ds.sel(pathway=p)["alpha_lin_start"].mean()) + 0.2 for p, k in zip(names, kinds) if k == "reengage"]
        a.set_ylim(top=1.08 * max(top))
        a.set_xlabel(r"$n_c$")
        a.set_ylabel(r"$\alpha$")
        a.set_title(f"(a) paths over the boundary (D = {float(ds.attrs['D']):g})", fontsize=8)
        a.legend(fontsize=5.5, loc="upper right")
        # (b) D - alpha plane
        a = ax[1]
        a.plot(ds["b_D"].values, ds["boundary_D"].values, "k-", lw=1.2, label=r"$\alpha_{lin}(D)$")
        for p, k in zip(names, kinds):
            if k != "D":
                continue
            s = ds.sel(pathway=p)
            al = float(s["alpha_path"].mean())
            a.annotate("", xy=(float(s["end"]), al), xytext=(float(s["start"]), al),
                       arrowprops={"arrowstyle": "->", "color": colors[p]})
            a.plot([], [], color=colors[p], label=p)
            x = s["cross_position"].values
            if np.isfinite(x).any():
                a.plot(x, s["alpha_path"].values, "x", color=colors[p])
        a.set_xlabel("$D$")
        a.set_ylabel(r"$\alpha$")
        a.set_title(f"(b) the coupling pathways (n_c = {nc0:g})", fontsize=8)
        a.legend(fontsize=6)
        # (c) onset times
        a = ax[2]
        t_end = float(ds.attrs["t_ramp_end"])
        for i, p in enumerate(names):
            s = ds.sel(pathway=p)
            on = s["t_on"].sel(cls="transition").values
            y = np.full(on.shape, i + 0.15)
            a.plot(on, y, "o", ms=3, color=colors[p], alpha=0.7)
            off = s["det_t_on"].sel(noise="off").values
            a.plot(np.minimum(off, t_end), np.full(off.shape, i - 0.15), "s", ms=3, mfc="none", color=colors[p])
            a.plot(s["cross_time"].values, np.full(s.sizes["member_det"], i), "kx", ms=4)
            n_none = int((~np.isfinite(on)).sum())
            a.text(t_end * 1.02, i, f"{n_none}/{on.size} none", fontsize=5, va="center")
        a.axvline(t_end, color="0.5", ls="--", lw=0.8)
        a.set_yticks(range(len(names)), names, fontsize=6)
        a.set_xlabel("time")
        a.set_title("(c) onset: noise on (o), off (□), linear crossing (×)", fontsize=8)
        # (d) hysteresis
        a = ax[3]
        for i, p in enumerate(names):
            s = ds.sel(pathway=p)
            for n, mk in (("on", "o"), ("off", "s")):
                pon = _span(ds, p, s["det_p_on"].sel(noise=n).values[None, :])[0]
                poff = _span(ds, p, s["det_p_off"].sel(noise=n).values[None, :])[0]
                y = i + (0.15 if n == "on" else -0.15)
                for x0, x1 in zip(pon, poff):
                    if np.isfinite(x0):
                        a.plot([x0, x1 if np.isfinite(x1) else 0.0], [y, y], "-" if np.isfinite(x1) else ":",
                               color=colors[p], lw=1)
                a.plot(pon, np.full(pon.shape, y), mk, ms=3, color=colors[p])
                a.plot(poff, np.full(poff.shape, y), mk, ms=3, mfc="none", color=colors[p])
        a.axvline(0.0, color="0.5", lw=0.6)
        a.axvline(1.0, color="0.5", lw=0.6, ls="--")
        a.set_yticks(range(len(names)), names, fontsize=6)
        a.set_xlabel("position along the path (0: start, 1: end)")
        a.set_title("(d) onset (filled) and offset on the way back (open); dotted: none", fontsize=7)
        fig.suptitle(f"Pathways to loss of quiescence, L = {int(ds.attrs['L'])}, {int(ds.attrs['members'])} "
                     f"members per class ({ds.attrs['profile']})", fontsize=9)
        fig.tight_layout()
    return fig


def plot_sentinel(ds: xr.Dataset):
    """The two panels of Fig. PW2 (module docstring)."""
    names = [str(p) for p in ds["pathway"].values]
    cols = [(m, s) for m in ds["metric"].values for s in ds["subset"].values]
    fig, axes = new_figure(1, 2, width=4.6, height=0.45 * len(names) + 1.6)
    with style():
        for a, var, title, cmap in ((axes[0], "auc", "(a) AUC", "viridis"),
                                    (axes[1], "fnr_at_fpr", "(b) FNR @ FPR < 0.1", "magma_r")):
            z = np.array([[float(ds[var].sel(pathway=p, metric=m, subset=s)) for m, s in cols] for p in names])
            im = a.imshow(z, vmin=0, vmax=1, cmap=cmap, aspect="auto")
            for i in range(z.shape[0]):
                for j in range(z.shape[1]):
                    a.text(j, i, f"{z[i, j]:.2f}", ha="center", va="center", fontsize=5,
                           color="w" if (z[i, j] < 0.5) == (var == "auc") else "k")
            a.set_xticks(range(len(cols)), [f"{m}\n{s[:4]}" for m, s in cols], fontsize=5, rotation=90)
            a.set_yticks(range(len(names)), names, fontsize=6)
            a.set_title(title, fontsize=8)
            fig.colorbar(im, ax=a, fraction=0.04)
        fig.suptitle(f"Sentinel per pathway against its null (alpha + {float(ds.attrs['null_offset']):g}), "
                     f"{int(ds.attrs['members'])} + {int(ds.attrs['members'])} members, L = {int(ds.attrs['L'])}",
                     fontsize=8)
        fig.tight_layout()
    return fig
