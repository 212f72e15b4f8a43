"""Fig. CL1: the sentinel with the loop closed (claims in :mod:`myometrium.claims.closed_loop`).

Four panels: (a) alpha(t) of the transition members, loop open and closed (default sentinel), with
the pulses marked; (b) and (c) the trade-off curves of the joint kappa x w sweep: median time gained
against the fraction of null members pulsed (false alarms) and against the transition ensemble's
control effort, one curve per pulse width w through its kappas (other thetas as triangles, the
combined-sentinel trigger as a star);
(d) term: onset time of global oscillation with the loop closed against open, per member and per
pulse law (a member that never oscillates is drawn at the run's end).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 and Sec. 4.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import OKABE_ITO, new_figure, style

__all__ = ["plot_closed_loop", "plot_combined", "plot_optimal_gain"]


def plot_closed_loop(ds: xr.Dataset):
    """The four panels of Fig. CL1 from :func:`myometrium.experiments.closed_loop.compute`."""
    dt = float(ds.attrs["dt"])
    with style():
        fig, axes = new_figure(2, 2, width=3.4, height=2.6)
        ax = axes.ravel()
        t = ds["decision_step"].values * dt
        for j, (v, label) in enumerate(((0, "open"), (1, "closed"))):
            al = ds["alpha"].sel(cls="transition").isel(variant=v).values
            for m in range(al.shape[0]):
                # the open loop (one schedule for all members) is drawn on top, dashed
                ax[0].plot(t, al[m], color="k" if v == 0 else OKABE_ITO[1], lw=0.9 if v == 0 else 0.7,
                           ls="--" if v == 0 else "-", alpha=1.0 if v == 0 else 0.6, zorder=3 if v == 0 else 2,
                           label=label if m == 0 else None)
            if v:
                on = ds["pulse_on"].sel(cls="transition").isel(variant=v).values
                mm, dd = np.nonzero(on)
                ax[0].plot(t[dd], al[mm, dd], "v", color=OKABE_ITO[1], ms=3, label="pulse")
        ax[0].axhline(float(ds.attrs["alpha_c"]), color="0.5", ls=":", lw=0.8)
        ax[0].set(xlabel="t", ylabel="$\\alpha$", title="(a) transition: $\\alpha(t)$")
        ax[0].legend(loc="upper right")
        # (b), (c): trade-off curves of the joint kappa x w sweep, one curve per w through its kappas
        fp = ds["false_pulse_frac"].values
        gain = ds["time_gained"].values
        eff = ds["effort_transition"].values
        th0 = float(ds["theta"][1])
        trig = [str(t) for t in ds["trigger"].values] if "trigger" in ds.coords else ["tau"] * ds.sizes["variant"]
        grid = [i for i in range(1, ds.sizes["variant"]) if float(ds["theta"][i]) == th0 and trig[i] == "tau"]
        comb = [i for i in range(1, ds.sizes["variant"]) if trig[i] == "combined"]
        widths = sorted({float(ds["width"][i]) for i in grid})
        for c, w in enumerate(widths):
            idx = sorted((i for i in grid if float(ds["width"][i]) == w), key=lambda i: float(ds["kappa"][i]))
            col = OKABE_ITO[(c + 1) % len(OKABE_ITO)]
            ax[1].plot(fp[idx], gain[idx], "o-", color=col, ms=3, lw=0.9, label=f"w={w:g}")
            ax[2].plot(eff[idx], gain[idx], "o-", color=col, ms=3, lw=0.9, label=f"w={w:g}")
            for i in idx:
                ax[1].annotate(f"{float(ds['kappa'][i]):.2g}", (fp[i], gain[i]), fontsize=5)
        if comb:
            ax[1].plot(fp[comb], gain[comb], "*", color="k", ms=7, label="combined trigger")
            ax[2].plot(eff[comb], gain[comb], "*", color="k", ms=7)
        others = [i for i in range(1, ds.sizes["variant"]) if i not in grid and i not in comb]
        if others:
            ax[1].plot(fp[others], gain[others], "^", color="0.4", ms=4, label="other theta")
            ax[2].plot(eff[others], gain[others], "^", color="0.4", ms=4)
        ax[2].axvline(float(eff[0]), color="0.5", ls=":", lw=0.8, label="open loop")
        ax[1].axhline(0.0, color="0.5", ls=":", lw=0.8)
        ax[1].set(xlabel="null members pulsed (false alarms)", ylabel="median time gained",
                  xlim=(-0.05, 1.05), title="(b) protection vs false alarms (labels: $\\kappa$)")
        ax[1].legend(loc="best")
        ax[2].set(xlabel="effort $\\int \\bar\\mu\\,dt$ (transition)", ylabel="median time gained",
                  title="(c) protection vs effort")
        ax[2].legend(loc="best")
        o = ds["term_onset_time"].sel(loop="open").values
        tmax = float(ds["term_decision_step"].values[-1] * dt)
        allv = [o, [tmax]]
        for j, lp in enumerate(v for v in ds["loop"].values if str(v) != "open"):
            c = ds["term_onset_time"].sel(loop=lp).values
            allv.append(c)
            law = str(ds["term_law"].sel(loop=lp).values) if "term_law" in ds.coords else str(lp)
            ax[3].plot(np.nan_to_num(o, nan=tmax), np.nan_to_num(c, nan=tmax), "os"[j % 2], mfc="none",
                       color=OKABE_ITO[(j + 2) % len(OKABE_ITO)], label=f"{law} pulses")
        lo = float(np.nanmin(np.concatenate([np.asarray(v, float) for v in allv])))
        ax[3].plot([lo, tmax], [lo, tmax], color="0.6", ls=":", lw=0.8)
        ax[3].axvline(float(ds.attrs["term_t_withdraw"]), color="0.7", lw=0.8)
        ax[3].set(xlabel="onset, loop open", ylabel="onset, loop closed (never: run end)",
                  title="(d) term: withdrawal and labour")
        ax[3].legend(loc="best")
        fig.tight_layout()
    return fig


def plot_optimal_gain(ds: xr.Dataset):
    """Fig. CL2 from :func:`myometrium.experiments.optimal_gain.compute`: (a) alpha*(n_c; lambda) over
    the phase boundary alpha_c(n_c); (b) the distance alpha* - alpha_c against lambda, per n_c."""
    with style():
        fig, axes = new_figure(1, 2, width=3.4, height=2.6)
        ncs = ds["nc"].values
        lams = ds["lambda"].values
        for i, lam in enumerate(lams):
            axes[0].plot(ncs, ds["alpha_star"].values[i], "o-", color=OKABE_ITO[(i + 1) % 8], mfc="none",
                         label=f"$\\lambda$={lam:g}")
        axes[0].plot(ncs, ds["alpha_c"].values, "k--", label="$\\alpha_c(n_c)$")
        axes[0].set(xlabel="$n_c$", ylabel="$\\alpha$", title="(a) cost-optimal gain $\\alpha^*$")
        axes[0].legend(fontsize=7)
        for k, nc in enumerate(ncs):
            d = ds["distance"].values[:, k]
            if np.isfinite(d).any():
                axes[1].plot(lams, d, "o-", lw=0.8, ms=3, color=str(0.15 + 0.7 * k / max(len(ncs) - 1, 1)),
                             label=f"$n_c$={nc:g}" if k in (0, len(ncs) - 1) else None)
        axes[1].axhline(0.0, color="0.6", ls=":", lw=0.8)
        axes[1].set_xscale("log")
        axes[1].set(xlabel="$\\lambda$", ylabel="$\\alpha^* - \\alpha_c$", title="(b) distance to the boundary")
        axes[1].legend(fontsize=7)
        fig.tight_layout()
    return fig


def plot_combined(ds: xr.Dataset):
    """Fig. CL3 from :func:`myometrium.experiments.combined.compute`: (a) AUC and (b) FNR at
    FPR < 0.1 against n_c of the combined score (14 features; 12 without the spatial ones) and of the
    best single feature; (c) every feature's own AUC per n_c."""
    with style():
        fig, axes = new_figure(1, 3, width=3.0, height=2.6)
        nc = ds["nc"].values
        for key, ax, lab in (("auc", axes[0], "AUC"), ("fnr", axes[1], "FNR at FPR < 0.1")):
            ax.plot(nc, ds[f"{key}_combined"].values, "o-", color=OKABE_ITO[1], label="combined (14)")
            ax.plot(nc, ds[f"{key}_combined12"].values, "s--", color=OKABE_ITO[2], label="combined (12)")
            ax.plot(nc, ds[f"{key}_best_single"].values, "^:", color="k", label="best single")
            ax.set(xlabel="$n_c$", ylabel=lab)
        axes[0].axhline(0.5, color="0.6", lw=0.8, ls=":")
        axes[0].set(ylim=(0.4, 1.02), title="(a) AUC")
        axes[1].set(ylim=(-0.02, 1.02), title="(b) FNR")
        axes[0].legend(loc="lower right")
        feats = [str(f) for f in ds["feature"].values]
        x = np.arange(len(feats))
        for i, v in enumerate(nc):
            axes[2].plot(x, ds["auc_single"].isel(nc=i).values, "o-", ms=3, lw=0.8,
                         color=OKABE_ITO[i % len(OKABE_ITO)], label=f"$n_c$={v:g}")
        axes[2].set_xticks(x, feats, rotation=90, fontsize=5)
        axes[2].axhline(0.5, color="0.6", lw=0.8, ls=":")
        axes[2].set(ylabel="AUC, feature alone", title="(c) single features")
        axes[2].legend(loc="lower left", fontsize=6)
        fig.tight_layout()
    return fig
