"""Fig. 5 (avgpower) and Fig. A8 (maxpeak): the sentinel as a classifier (claims in :mod:`myometrium.claims.ews`).

Four panels per figure: (a) AUC against n_c for the three observed subsets, (b) FNR at FPR < 0.1
against n_c, (c)-(d) box plots of tau_K for the controlled and the uncontrolled subset, transition
and null class side by side at each n_c.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Fig. 5a-d; SI "Alternative metrics", Fig. A8a-d.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import OKABE_ITO, new_figure, save_figure, style

__all__ = [
    "plot_fig5",
    "plot_figA8",
    "plot_sentinel",
    "save_figure",
]

_SUBSET_LABEL = {"controlled": "controlled $\\mathcal{C}$", "uncontrolled": "uncontrolled $\\mathcal{U}$",
                 "all": "all $\\mathcal{L}$"}
_CLASS_COLOR = {"transition": OKABE_ITO[1], "null": OKABE_ITO[0]}


def plot_sentinel(ds: xr.Dataset, metric: str = "avgpower"):
    """The four panels of Fig. 5 (``metric="avgpower"``) or Fig. A8 (``metric="maxpeak"``).

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`myometrium.experiments.ews.compute`: ``auc``, ``fnr_at_fpr``
        (nc, metric, subset) and ``tau`` (nc, cls, member, metric, subset).
    metric : str
        One of the metrics of :data:`myometrium.analysis.ews.METRICS`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ncs = np.asarray(ds["nc"].values, dtype=float)
    with style():
        fig, axes = new_figure(2, 2, width=3.4, height=2.6)
        ax = axes.ravel()
        # distinct markers and dashes: the three curves often coincide (e.g. AUC = 1)
        styles = (("o", "-"), ("s", "--"), ("^", ":"))
        for j, s in enumerate(("controlled", "uncontrolled", "all")):
            a = ds["auc"].sel(metric=metric, subset=s).values
            f = ds["fnr_at_fpr"].sel(metric=metric, subset=s).values
            mk, ls = styles[j]
            kw = {"color": OKABE_ITO[j], "marker": mk, "ls": ls, "mfc": "none", "label": _SUBSET_LABEL[s]}
            ax[0].plot(ncs, a, **kw)
            ax[1].plot(ncs, f, **kw)
        ax[0].axhline(0.5, color="0.6", lw=0.8, ls=":")
        ax[0].set(xlabel="$n_c$", ylabel="AUC", title=f"(a) AUC, {metric}", ylim=(0.0, 1.05))
        ax[1].set(xlabel="$n_c$", ylabel="FNR @ FPR < {:g}".format(ds.attrs.get("max_fpr", 0.1)),
                  title="(b) false-negative rate", ylim=(-0.05, 1.05))
        ax[0].legend(loc="lower right")
        width = 0.35
        pos = np.arange(ncs.size)
        for p, s, title in ((2, "controlled", "(c) $\\tau_K$, controlled cells"),
                            (3, "uncontrolled", "(d) $\\tau_K$, uncontrolled cells")):
            for c, (cls, off) in enumerate((("transition", -0.2), ("null", 0.2))):
                data = [np.asarray(ds["tau"].sel(metric=metric, subset=s, cls=cls, nc=nc).values, float)
                        for nc in ds["nc"].values]
                data = [d[np.isfinite(d)] for d in data]
                keep = [i for i, d in enumerate(data) if d.size]
                if not keep:
                    continue
                bp = ax[p].boxplot([data[i] for i in keep], positions=pos[keep] + off, widths=width,
                                   patch_artist=True, manage_ticks=False,
                                   medianprops={"color": "k", "lw": 1.0},
                                   flierprops={"markersize": 2})
                for b in bp["boxes"]:
                    b.set_facecolor(_CLASS_COLOR[cls])
                    b.set_alpha(0.7)
                ax[p].plot([], [], "s", color=_CLASS_COLOR[cls],
                           label="approaching parturition" if cls == "transition" else "quiescent")
            ax[p].set_xticks(pos)
            ax[p].set_xticklabels([f"{v:g}" for v in ncs])
            ax[p].axhline(0.0, color="0.6", lw=0.8, ls=":")
            ax[p].set(xlabel="$n_c$", ylabel="$\\tau_K$", title=title, ylim=(-1.05, 1.05))
        ax[2].legend(loc="lower left")
        fig.suptitle(f"Sentinel with {metric}: L={ds.attrs.get('L')}, N={ds.attrs.get('members')} per class, "
                     f"W={ds.attrs.get('W')} windows", fontsize=9)
        fig.tight_layout()
    return fig


def plot_fig5(ds: xr.Dataset):
    """Fig. 5: the sentinel with avgpower."""
    return plot_sentinel(ds, "avgpower")


def plot_figA8(ds: xr.Dataset):
    """Fig. A8: the sentinel with maxpeak."""
    return plot_sentinel(ds, "maxpeak")
