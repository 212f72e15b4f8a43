"""Claims of the bistable-window figure BISTABLE: report rows from the Dataset of
:mod:`myometrium.experiments.bistable`.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 ("the transition is continuous", Fig. 2a-b).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import FAILS, HOLDS, NA

__all__ = ["claims_BISTABLE"]



def claims_BISTABLE(ds: xr.Dataset) -> list[dict[str, str]]:
    """Report rows: alpha_c >= alpha_lin, and the paper's 'the onset in f_o is supercritical'."""
    tol = float(ds.attrs.get("tol", np.nan))
    rows = []
    wc = ds["window_c"].values
    ok = np.isfinite(wc)
    below = int((wc[ok] < -tol).sum())
    rows.append({"claim": "the simulated alpha_c is never below alpha_lin (linear instability below alpha_lin)",
                 "measured": f"alpha_c - alpha_lin in [{np.nanmin(wc):.4f}, {np.nanmax(wc):.4f}] over {int(ok.sum())} "
                             f"realisations; {below} below -tol (tol {tol:g})" if ok.any() else "no realisation",
                 "verdict": (HOLDS if below == 0 else FAILS) if ok.any() else NA})
    has = ds["has_window"].values.astype(bool)
    n = int(np.isfinite(ds["alpha_lin"].values).sum())
    parts = []
    for D in ds["D"].values:
        for nc in ds["nc"].values:
            s = ds.sel(D=D, nc=nc)
            k = int(s["n_window"])
            if k:
                parts.append(f"D={D:g}, n_c={nc:g}: {k}/{s.sizes['realisation']} (max width "
                             f"{float(s['window_max']):.3f})")
    res = ds["window_resolution"].values if "window_resolution" in ds else np.full(has.shape, np.nan)
    res_txt = f", resolvable width {np.nanmin(res):.3f}-{np.nanmax(res):.3f}" if np.isfinite(res).any() else ""
    wall = ds["window"].values
    meas = (f"windows alpha_off - alpha_lin > max(tol={tol:g}, resolvable width) in {int(has.sum())}/{n} "
            f"realisations (all widths: {np.nanmin(wall):.3f}-{np.nanmax(wall):.3f}{res_txt})"
            + (": " + "; ".join(parts) if parts else ""))
    if n == 0:
        verdict = NA
    elif has.any():
        verdict = FAILS + " (subcritical onset with hysteresis in some realisations)"
    elif np.nanmax(wall) > tol:
        # windows wider than tol but within the width the run length resolves: slow relaxation of a
        # continuous onset and a narrow coexistence window cannot be told apart here
        verdict = NA
    else:
        verdict = HOLDS
    rows.append({"claim": "the onset in f_o is supercritical (continuous)", "measured": meas, "verdict": verdict})
    return rows
