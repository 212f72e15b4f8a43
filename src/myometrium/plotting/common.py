"""Shared figure style and the PNG+PDF saving helper used by every plotting module.

Each plotting module draws one figure per function (Dataset -> Figure) inside :func:`style` and
writes it with :func:`save_figure`. The style is deliberately plain: serif-free labels, thin axes,
colour-blind-safe cycle (Okabe--Ito), 300 dpi PNG next to a vector PDF.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)  # headless: figures are only ever written to files

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

__all__ = ["OKABE_ITO", "RC", "new_figure", "save_figure", "style"]

#: Okabe--Ito colour-blind-safe palette
OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")

#: rcParams of the house style
RC: dict[str, object] = {
    "figure.dpi": 100,
    "savefig.dpi": 300,
    "savefig.bbox": "tight",
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.linewidth": 0.8,
    "lines.linewidth": 1.4,
    "lines.markersize": 4,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.prop_cycle": matplotlib.cycler(color=list(OKABE_ITO)),
    "legend.frameon": False,
    "pdf.fonttype": 42,  # editable text in the PDF
}


@contextlib.contextmanager
def style() -> Iterator[None]:
    """Context manager applying the house rcParams."""
    with matplotlib.rc_context(RC):
        yield


def new_figure(nrows: int = 1, ncols: int = 1, width: float = 3.4, height: float = 2.6, **kw):
    """``plt.subplots`` in the house style; ``width``/``height`` are per panel, in inches."""
    with style():
        fig, ax = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows), **kw)
    return fig, ax


def save_figure(fig: Figure, out_dir: str | Path, fig_id: str) -> list[Path]:
    """Write ``fig`` as ``<out_dir>/fig-<fig_id>.png`` and ``.pdf`` and close it.

    Each file is written to a temporary sibling and renamed into place, so an interrupted run
    leaves no half-written figure. Returns the two paths.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    with style():
        for ext in ("png", "pdf"):
            p = out / f"fig-{fig_id}.{ext}"
            tmp = out / f".fig-{fig_id}.{ext}.tmp-{os.getpid()}"
            fig.savefig(tmp, format=ext)
            os.replace(tmp, p)
            paths.append(p)
    plt.close(fig)
    return paths
