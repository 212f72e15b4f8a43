"""``myometrium phase-boundary``: alpha_c, alpha_50 and the two-cell threshold at one (D, n_c)."""

from __future__ import annotations

from typing import Annotated

import typer

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("phase-boundary")
    def phase_boundary_cmd(
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")] = 0.7,
        realizations: Annotated[int, Opt("--realizations", help="independent tissue realisations M")] = 10,
        L: Annotated[int, Opt("--L", help="lattice side")] = 32,
        seed: Annotated[int, Opt("--seed", help="master seed (realisation m uses stream (seed, m))")] = 0,
        steps: Annotated[int, Opt("--steps", help="RK4 steps of each run (T_eq = steps/2)")] = 20_000,
        dt: Annotated[float, Opt("--dt", help="RK4 time step")] = 0.1,
        tol: Annotated[float, Opt("--tol", help="bisection tolerance on alpha_c")] = 5e-3,
        alpha_max: Annotated[float, Opt("--alpha-max", help="largest gain tried (alpha_c = null above)")] = 2.0,
        grid_step: Annotated[float, Opt("--grid-step", help="spacing of the f_o(alpha) grid for alpha_50")] = 0.02,
        k: Annotated[int, Opt("--k", help="gains per batched call in the k-section")] = 3,
        p_th: Annotated[float, Opt("--p-th", help="oscillation threshold on p_i")] = 1e-5,
        np_2cell: Annotated[float, Opt("--np-2cell", help="passive cells per two-cell mean-field unit (0.7 = the lattice mean f tracked alpha_50 better than 1 in our sweeps)")] = 0.7,
        method: Annotated[str, Opt("--method", help="simulate (bisection), linear (alpha_lin, tau = 0) or both (the bisection starts at alpha_lin)")] = "simulate",
        tau: Annotated[float, Opt("--tau", help="feedback delay (only 0 is supported here)")] = 0.0,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """alpha_c per realisation (bisection), its mean and SD, alpha_50 (logistic fit of f_o(alpha)),
        the pooled alpha_50 and the two-cell mean-field alpha_c at (D, n_c) (Sec. 3.1, SI A2)."""
        import numpy as np
        import xarray as xr

        from ..analysis.meanfield import alpha_c_two_cell
        from ..analysis.phase_boundary import alpha50_pooled
        from ..errors import ParameterError
        from ..experiments.phase_boundary import realisation_task
        from ..params import IntegrationParams, TissueParams
        from .common import emit_json

        TissueParams(L=L, D=D, nc=nc)  # validates L, D, n_c
        IntegrationParams(dt=dt, steps=steps)
        if realizations < 1:
            raise ParameterError("realizations", "an integer >= 1", realizations)
        if not (0 < tol and 0 < grid_step and 0 < alpha_max):
            raise ParameterError("tol, grid-step, alpha-max", "> 0", (tol, grid_step, alpha_max))
        from .stability import check_tau, linear_boundary

        check_tau(tau)
        if method not in ("simulate", "linear", "both"):
            raise ParameterError("--method", "one of simulate, linear, both", method)
        lin = linear_boundary(L, D, nc, seed, realizations, alpha_max) if method != "simulate" else None
        if method == "linear":
            return emit_json(lin) if as_json else typer.echo(lin["summary"])
        args = {"L": L, "D": D, "nc": nc, "steps": steps, "dt": dt, "tol": tol, "k": k, "alpha_max": alpha_max,
                "grid_step": grid_step, "p_th": p_th, "seed": seed}
        # with alpha_lin known the bisection starts at it (critical_gain_from_linear)
        extra = [{"bracket": "linear", "alpha_lin": float(v)} for v in lin["alpha_lin"]] if lin else [{}] * realizations
        res = [realisation_task({**args, "m": m, **extra[m]}) for m in range(realizations)]
        ds = xr.concat(res, dim="realisation")
        ac = ds["alpha_c"].values
        fin = ac[np.isfinite(ac)]
        pool = alpha50_pooled(ds["f_o"], dim="realisation") if realizations > 1 else None
        out = {
            "D": D, "nc": nc, "L": L, "steps": steps, "tol": tol,
            "alpha_c": ac.tolist(),
            "mean": float(fin.mean()) if fin.size else None,
            "sd": float(fin.std(ddof=1)) if fin.size > 1 else None,
            "alpha_50": ds["alpha_50"].values.tolist(),
            "alpha_50_pooled": float(pool["alpha_50"]) if pool is not None else float(ds["alpha_50"].values[0]),
            "alpha_c_2cell": alpha_c_two_cell(D, nc, n_p=np_2cell),
            "np_2cell": np_2cell,
            "smax_diameter": ds["smax_diameter"].values.tolist(),
            "site_steps": int(ds["site_steps"].sum()),
            "site_steps_without_early_stop": int(ds["site_steps_full"].sum()),
        }
        if lin:
            out["linear"] = lin
        if as_json:
            emit_json(out)
        else:
            typer.echo(f"alpha_c = {out['mean']} +- {out['sd']} over {realizations} realisations; "
                       f"alpha_50^pool = {out['alpha_50_pooled']}; alpha_c^(2cell) = {out['alpha_c_2cell']}")
