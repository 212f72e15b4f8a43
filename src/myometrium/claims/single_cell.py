"""Claims of Fig. A1 (alpha_c over (C_r, n_p)) and Fig. A2 (delay margin), and of Sec. 3.1.

Each ``claims_<figure id>`` reads the Dataset of :mod:`myometrium.experiments.single_cell`.

References
----------
Ferro, Somazzi & Sornette, SI Figs. A1 and A2, Sec. 3.1.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import row

__all__ = ["claims_A1", "claims_A2"]


def claims_A1(ds: xr.Dataset) -> list[dict[str, str]]:
    """Report rows of Fig. A1 and Sec. 3.1."""
    rows = []
    lam0 = float(ds.attrs["paper_Lambda0"])
    nfp = int(ds.attrs["paper_n_fixed_points"])
    rows.append(row(
        "C_r = 1, n_p = 1: unique steady state, and the cell oscillates without control (Sec. 3.1)",
        f"{nfp} fixed point(s); Lambda_max(alpha=0) = {lam0:.4f}; alpha_c = {ds.attrs['paper_alpha_c']:.6f}, "
        f"Hopf frequency {ds.attrs['paper_omega_c']:.4f}",
        nfp == 1 and lam0 > 0,
    ))
    d = ds.rh_abs_diff.values
    rows.append(row(
        "alpha_c from Lambda_max = 0 equals the Routh-Hurwitz Delta_3 = 0 threshold (SI A1)",
        f"max |difference| = {np.max(d):.2e} over {d.size} grid cells" if d.size else "no critical cell checked",
        bool(d.size and np.max(d) < 1e-8) if d.size else None,
    ))
    st = ds.status.values
    lam0 = ds.Lambda0.values
    frac_grey = float((lam0 < 0).mean())
    destab = float(ds.destabilised_by_control.values.mean()) if "destabilised_by_control" in ds else float("nan")
    rows.append(row(
        "part of the (C_r, n_p) plane is linearly stable without control (grey in Fig. A1)",
        f"{100 * frac_grey:.0f}% of the grid is stable at alpha = 0 (of which {100 * destab:.1f}% of the grid is "
        f"destabilised by weak control and restabilised above an upper alpha_c); "
        f"{100 * (lam0 >= 0).mean():.0f}% oscillates without control; {100 * (st == 2).mean():.0f}% not stabilisable",
        0 < frac_grey < 1,
    ))
    a = ds.ss_alpha.values
    big = a >= 100
    slope = float(np.polyfit(np.log(a[big]), np.log(ds.ss_exact.values[big]), 1)[0])
    rel = float(abs(ds.ss_exact.values[-1] - ds.ss_linear.values[-1]) / ds.ss_exact.values[-1])
    rows.append(row(
        "the steady-state error |V* - V_T| decays as O(1/alpha), matching G(V_T)/(alpha - G'(V_T)) (Sec. 3.1)",
        f"log-log slope {slope:.4f} for alpha in [100, 1e4] (V_T = {ds.attrs['ss_VT']}); "
        f"exact vs linearised at alpha = 1e4: relative gap {rel:.1e}",
        abs(slope + 1) < 0.01 and rel < 1e-3,
    ))
    return rows


def claims_A2(ds: xr.Dataset) -> list[dict[str, str]]:
    """Report rows of Fig. A2."""
    a, t = ds.alpha.values, ds.tau_max.values
    ipk = int(np.nanargmax(t))
    a_pk = float(a[ipk])
    dec = bool(np.all(np.diff(t[ipk:]) < 0))
    rows = [row(
        "stronger feedback is more sensitive to delay: tau_max decreases with alpha (SI, Fig. A2)",
        f"tau_max falls monotonically from {t[ipk]:.3f} at alpha = {a_pk:.3f} to {t[-1]:.3f} at alpha = {a[-1]:.3g}; "
        f"below alpha = {a_pk:.3f} it rises from 0 at alpha_c = {ds.attrs['alpha_c']:.4f} (not shown in the paper's text)",
        dec,
    )]
    err = np.abs(ds.tau_sim.values - ds.tau_theory_at_sim.values)
    tol = ds.tau_sim_res.values  # the final bisection bracket: the resolution of the scan
    ok = bool(np.all(np.isfinite(err)) and np.all(err <= tol))
    rows.append(row(
        "direct simulation of the nonlinear delayed cell agrees with the Hopf prediction (SI, Fig. A2)",
        f"max |tau_sim - tau_theory| = {np.nanmax(err):.4f} over {err.size} gains "
        f"(scan resolution {float(np.max(tol)):.4f}; engine RK4 dt = {ds.attrs['dt']}, T = {ds.attrs['T']:g})",
        ok,
    ))
    return rows
