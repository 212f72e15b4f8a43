"""``myometrium cell hopf|delay-margin`` and ``myometrium meanfield hopf``: the linear analysis.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1; SI A1, SI "Control in the presence of observation delay",
SI "Two-cell heterogeneous mean-field model".
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
import typer

from ..errors import ParameterError
from .common import emit_json

Opt = typer.Option

__all__ = ["cell_app", "meanfield_app", "register"]

cell_app = typer.Typer(name="cell", help="Single controlled cell: Hopf threshold and delay margin (Sec. 3.1, SI A1-A2).",
                       no_args_is_help=True, add_completion=False)
meanfield_app = typer.Typer(name="meanfield", help="Two-cell heterogeneous mean-field model (SI).",
                            no_args_is_help=True, add_completion=False)


def _cell(Cr: float):
    from ..params import CellParams

    return CellParams(Cr=Cr)


def _echo(res: dict, as_json: bool) -> None:
    if as_json:
        emit_json(res)
        return
    for k, v in res.items():
        typer.echo(f"{k}: {v}")


@cell_app.command("hopf")
def cell_hopf(
    Cr: Annotated[float, Opt("--Cr", help="active-passive coupling C_r")] = 1.0,
    n_p: Annotated[float, Opt("--np", help="number of passive cells (real >= 0)")] = 1.0,
    VT: Annotated[float, Opt("--VT", help="target voltage V_T")] = 0.0,
    gamma: Annotated[float, Opt("--gamma", help="control rate gamma")] = 1.0,
    as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
) -> None:
    """Critical gain alpha_c of the isolated cell (root of Lambda_max = 0)."""
    from ..analysis.hopf import critical_gain

    if gamma <= 0:
        raise ParameterError("--gamma", "> 0", gamma)
    r = critical_gain(_cell(Cr), n_p, gamma, VT)
    res = r.to_dict()
    res.update({"Cr": Cr, "np": n_p, "VT": VT, "gamma": gamma})
    _echo(res, as_json)


@cell_app.command("delay-margin")
def cell_delay_margin(
    alpha: Annotated[float, Opt("--alpha", help="control gain alpha")],
    Cr: Annotated[float, Opt("--Cr", help="active-passive coupling C_r")] = 1.0,
    n_p: Annotated[float, Opt("--np", help="number of passive cells (an integer with --simulate)")] = 1.0,
    gamma: Annotated[float, Opt("--gamma", help="control rate gamma")] = 1.0,
    simulate: Annotated[bool, Opt("--simulate", help="also measure tau_max by direct simulation (engine, L=1)")] = False,
    step: Annotated[float, Opt("--step", help="tau scan step of the simulation")] = 0.1,
    refine: Annotated[int, Opt("--refine", help="bisection steps after the scan")] = 3,
    T: Annotated[float, Opt("--T", help="simulated time per tau")] = 3000.0,
    as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
) -> None:
    """Maximal feedback delay tau_max(alpha) from the Hopf conditions (SI Eq. A7)."""
    from ..analysis.delay import delay_margin, delay_margin_simulated

    if alpha < 0:
        raise ParameterError("--alpha", ">= 0", alpha)
    if gamma <= 0:
        raise ParameterError("--gamma", "> 0", gamma)
    cell = _cell(Cr)
    tau, theta = delay_margin(alpha, cell, n_p, gamma)
    sim = None
    if simulate:
        if n_p != int(n_p):
            raise ParameterError("--np", "an integer with --simulate (the engine's cells carry integer n_p)", n_p)
        if step <= 0:
            raise ParameterError("--step", "> 0", step)
        if refine < 0:
            raise ParameterError("--refine", ">= 0", refine)
        stop = (tau if np.isfinite(tau) else 10.0) + 1.0
        taus = np.round(np.arange(step, stop + 0.5 * step, step), 12)
        sim = delay_margin_simulated(alpha, taus, cell, int(n_p), gamma, refine=refine, T=T)
    _echo({"alpha": alpha, "tau_max": tau, "theta": theta, "tau_max_simulated": sim}, as_json)


@meanfield_app.command("hopf")
def meanfield_hopf(
    D: Annotated[float, Opt("--D", help="diffusive coupling D")],
    nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")],
    n_p: Annotated[float, Opt("--np", help="passive cells per mean-field unit (default: the mean load f = 0.7)")] = 0.7,
    Cr: Annotated[float, Opt("--Cr", help="active-passive coupling C_r")] = 1.0,
    gamma: Annotated[float, Opt("--gamma", help="control rate gamma")] = 1.0,
    as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
) -> None:
    """Hopf threshold alpha_c^(2cell)(D, n_c) of the two-cell mean-field model (null if none)."""
    from ..analysis.meanfield import alpha_c_two_cell

    if gamma <= 0:
        raise ParameterError("--gamma", "> 0", gamma)
    ac = alpha_c_two_cell(D, nc, n_p, _cell(Cr), gamma)
    _echo({"alpha_c": ac, "np": n_p, "D": D, "nc": nc}, as_json)


def register(app: typer.Typer) -> None:
    app.add_typer(cell_app, name="cell")
    app.add_typer(meanfield_app, name="meanfield")
