"""Fig. A1 (single-cell bifurcation diagram) and Fig. A2 (delay margin) of the SI.

What each figure dataset holds
------------------------------
* **A1** alpha_c(C_r, n_p) on a grid (root of Lambda_max = 0; status: critical / no control needed /
  not stabilisable; Lambda_max at alpha = 0), the Routh--Hurwitz alpha_c on a sub-grid as a
  cross-check, the paper's cell (C_r = 1, n_p = 1: alpha_c, omega_c, number of fixed points) and the
  steady-state error V* - V_T, exact and linearised, over alpha (Sec. 3.1, O(1/alpha) decay).
* **A2** tau_max(alpha) from the Hopf conditions on a dense alpha grid (the curve) and from direct
  simulation of the nonlinear delayed cell with the engine (the points): for each alpha of the
  point set, tau is scanned upwards in steps of ``step`` until the cell oscillates and the bracket
  is bisected ``refine`` times (:func:`myometrium.analysis.delay.delay_margin_simulated`).
  Each simulated alpha is one runtime task.

Scales (``Profile``)
--------------------
* ``tiny``: A1 on 8 x 8, A2 with 2 simulated points, tau step 0.25, T = 1500: seconds.
* ``quick``: A1 on 41 x 41, A2 with 6 points, tau step 0.1, 3 bisections, T = 3000.
* ``paper``: A1 on 101 x 101, A2 with 12 points, tau step 0.05, 4 bisections, T = 4000.

References
----------
Ferro, Somazzi & Sornette, SI A1 (Fig. A1), SI "Control in the presence of observation delay"
(Fig. A2), Sec. 3.1 (steady-state error).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..analysis.delay import delay_margin, delay_margin_curve, delay_margin_simulated
from ..analysis.hopf import (
    STATUSES,
    alpha_c_grid,
    critical_gain,
    critical_gain_routh_hurwitz,
    spectral_abscissa,
)
from ..model.cell import fixed_points, steady_state_error
from ..params import CellParams
from ..runtime import Task, run_tasks
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = ["FIGURES", "a1_rows_task", "a2_point_task", "compute_A1", "compute_A2"]

#: Fig. A1 axes: the oscillatory tongue of the uncontrolled cell lies at n_p Ct ~ 0.2 - 0.4
#: (Ct = K C_r/(K + C_r)); this window shows it whole, with the stable grey on both sides.
A1_CR = (0.1, 3.0)
A1_NP = (0.0, 5.0)
#: Fig. A2 alpha range: from just above alpha_c (tau_max -> 0 there) to 5 (tau_max ~ 0.5).
A2_ALPHA_MAX = 5.0


# ----------------------------------------------------------------------------- tasks


def a1_rows_task(args: dict) -> xr.Dataset:
    """alpha_c on the rows ``args["Cr"]`` x ``args["n_p"]`` of the Fig. A1 grid (one runtime task)."""
    return alpha_c_grid(np.asarray(args["Cr"]), np.asarray(args["n_p"]), gamma=float(args["gamma"]))


def a2_point_task(args: dict) -> xr.Dataset:
    """Simulated tau_max at one alpha (one runtime task); the scan runs from ``step`` to ``tau_stop``."""
    alpha = float(args["alpha"])
    step = float(args["step"])
    taus = np.round(np.arange(step, float(args["tau_stop"]) + 0.5 * step, step), 12)
    tau = delay_margin_simulated(
        alpha, taus, n_p=1, gamma=float(args["gamma"]), refine=int(args["refine"]),
        dt=float(args["dt"]), T=float(args["T"]),
    )
    return xr.Dataset(
        {
            "tau_sim": ((), tau, {"long_name": "tau_max from engine simulation"}),
            "tau_sim_res": ((), step / 2 ** int(args["refine"]), {"long_name": "final bracket width"}),
        },
        attrs={"alpha": alpha},
    )


# ----------------------------------------------------------------------------- compute


def compute_A1(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Dataset of Fig. A1 (see the module docstring)."""
    n = profile.pick(8, 41, 101)
    Cr = np.linspace(*A1_CR, n)
    n_p = np.linspace(*A1_NP, n)
    rows = profile.pick(4, 6, 10)
    tasks = [
        Task(a1_rows_task, {"Cr": [float(c) for c in chunk], "n_p": [float(v) for v in n_p], "gamma": 1.0},
             name=f"A1 Cr[{chunk[0]:.3g}..{chunk[-1]:.3g}]")
        for chunk in np.array_split(Cr, max(1, n // rows))
    ]
    grid = xr.concat(run_tasks(tasks, ctx, label="fig A1"), dim="Cr")

    # Routh--Hurwitz cross-check on every k-th critical cell (independent of the eigenvalue solver)
    k = profile.pick(1, 4, 8)
    sub_Cr, sub_np, d = [], [], []
    for i in range(0, n, k):
        for j in range(0, n, k):
            if grid.status.values[i, j] == 0:
                c = CellParams(Cr=float(Cr[i]))
                rh = critical_gain_routh_hurwitz(c, float(n_p[j]))
                ref = critical_gain(c, float(n_p[j]))
                sub_Cr.append(Cr[i])
                sub_np.append(n_p[j])
                d.append(abs(rh.alpha_c - ref.alpha_c))

    paper = critical_gain(CellParams(Cr=1.0), 1.0)
    ss_alpha = np.geomspace(0.5, 1.0e4, 40)
    VT_ss = 0.05  # a target with G(V_T) != 0 (for V_T = 0 the error is G(0)/alpha as well)
    ss_exact, ss_lin = steady_state_error(ss_alpha, CellParams(), 1.0, VT_ss)
    ds = grid.assign(
        rh_abs_diff=(("check",), np.asarray(d, dtype=float), {"long_name": "|alpha_c(RH) - alpha_c(Lambda_max)|"}),
        rh_Cr=(("check",), np.asarray(sub_Cr, dtype=float)),
        rh_np=(("check",), np.asarray(sub_np, dtype=float)),
        ss_exact=(("ss_alpha",), np.abs(ss_exact), {"long_name": "|V* - V_T| (exact)"}),
        ss_linear=(("ss_alpha",), np.abs(ss_lin), {"long_name": "|G(V_T)/(alpha - G'(V_T))|"}),
    ).assign_coords(ss_alpha=ss_alpha)
    ds.attrs.update(
        {
            "paper_alpha_c": paper.alpha_c,
            "paper_omega_c": paper.omega_c,
            "paper_Lambda0": spectral_abscissa(0.0, CellParams(), 1.0),
            "paper_n_fixed_points": int(fixed_points(0.0, CellParams(), 1.0).shape[0]),
            "ss_VT": VT_ss,
            "statuses": " ".join(STATUSES),
            "profile": profile.name,
        }
    )
    return ds


def compute_A2(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Dataset of Fig. A2 (see the module docstring)."""
    a_c = critical_gain().alpha_c
    alpha = np.concatenate([a_c * (1.0 + np.geomspace(1e-4, 0.5, 40)), np.linspace(1.5 * a_c, A2_ALPHA_MAX, 160)])
    tau_th, theta = delay_margin_curve(alpha)
    pts = profile.pick(
        [0.5, 2.0],
        [0.3, 0.5, 1.0, 2.0, 3.0, 5.0],
        [0.25, 0.3, 0.4, 0.5, 0.7, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0],
    )
    step, refine, T, dt = profile.pick((0.25, 1, 1500.0, 0.05), (0.1, 3, 3000.0, 0.05), (0.05, 4, 4000.0, 0.05))
    tau_stop = float(np.nanmax(tau_th)) + 1.0
    tasks = [
        Task(a2_point_task, {"alpha": float(a), "step": step, "refine": refine, "T": T, "dt": dt,
                             "tau_stop": round(tau_stop, 3), "gamma": 1.0}, name=f"A2 alpha={a:g}")
        for a in pts
    ]
    res = run_tasks(tasks, ctx, label="fig A2")
    tau_sim = np.array([float(r.tau_sim) for r in res])
    res_w = np.array([float(r.tau_sim_res) for r in res])
    tau_pts = np.array([delay_margin(a)[0] for a in pts])
    return xr.Dataset(
        {
            "tau_max": (("alpha",), tau_th, {"long_name": "tau_max from the Hopf conditions (SI Eq. A7)"}),
            "theta": (("alpha",), theta, {"long_name": "Hopf frequency at tau_max"}),
            "tau_sim": (("alpha_sim",), tau_sim, {"long_name": "tau_max from engine simulation"}),
            "tau_sim_res": (("alpha_sim",), res_w, {"long_name": "final bisection bracket width"}),
            "tau_theory_at_sim": (("alpha_sim",), tau_pts),
        },
        coords={"alpha": alpha, "alpha_sim": np.asarray(pts, dtype=float)},
        attrs={"alpha_c": a_c, "dt": dt, "T": T, "scan_step": step, "refine": refine, "profile": profile.name},
    )


FIGURES = {
    "A1": FigureSpec(
        id="A1",
        title="Single-cell bifurcation diagram: alpha_c over (C_r, n_p) (SI A1)",
        compute=compute_A1,
        plot=lazy("plotting.single_cell", "plot_A1"),
        claims=lazy("claims.single_cell", "claims_A1"),
    ),
    "A2": FigureSpec(
        id="A2",
        title="Delay margin tau_max(alpha) of the single cell: Hopf conditions vs simulation (SI)",
        compute=compute_A2,
        plot=lazy("plotting.single_cell", "plot_A2"),
        claims=lazy("claims.single_cell", "claims_A2"),
    ),
}
