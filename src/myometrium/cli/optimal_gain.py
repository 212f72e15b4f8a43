"""``myometrium optimal-gain``: the cost-optimal gain alpha*(n_c; lambda) of J = lambda * P + mu_bar."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import ParameterError
from .common import emit_json, run_context, write_dataset

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("optimal-gain")
    def optimal_gain_cmd(
        nc: Annotated[str, Opt("--nc", help="n_c values: 'a,b,c' or 'start:stop:step'")],
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        sigma: Annotated[float, Opt("--sigma", help="process noise amplitude")] = 0.05,
        lam: Annotated[str, Opt("--lambda", help="price(s) of oscillatory power in units of effort: 'a,b,c'")] = "10",
        alpha_grid: Annotated[str, Opt("--alpha-grid", help="alpha values: 'a,b,c' or 'start:stop:step'")] = "0:0.8:0.05",
        L: Annotated[int, Opt("--L", help="lattice side")] = 24,
        steps: Annotated[int, Opt("--steps", help="RK4 steps per run (T_eq = steps/2)")] = 4000,
        realizations: Annotated[int, Opt("--realizations", help="realisations per grid point")] = 1,
        seed: Annotated[int, Opt("--seed", help="master seed")] = 0,
        alpha_c: Annotated[str | None, Opt("--alpha-c", help="alpha_c per n_c ('a,b,c', same order as --nc); "
                                                             "with it the distance alpha* - alpha_c is reported")] = None,
        workers: Annotated[int, Opt("--workers", help="worker processes (1: in this process)")] = 1,
        out: Annotated[Path | None, Opt("--out", help="result store directory; also writes optimal_gain.nc")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Measure mu_bar and the oscillatory power on noisy runs over (n_c, alpha) and report, per n_c
        and lambda, the minimiser alpha* of J = lambda * P + mu_bar (Sec. 4's cost functional)."""
        import numpy as np

        from ..experiments.optimal_gain import cost_map, optimum
        from ..params import ControlParams, IntegrationParams, NoiseParams, TissueParams
        from .noise import parse_grid

        ncs = parse_grid(nc, "nc")
        als = parse_grid(alpha_grid, "alpha-grid")
        lams = parse_grid(lam, "lambda")
        for x in ncs:
            TissueParams(L=L, D=D, nc=x)
        for a in als:
            ControlParams(alpha=a)
        for x in lams:
            if not np.isfinite(x) or x < 0:
                raise ParameterError("--lambda", "finite numbers >= 0", x)
        if len(als) < 3:
            raise ParameterError("--alpha-grid", "at least three values", len(als))
        NoiseParams(sigma=sigma)
        IntegrationParams(steps=steps)
        if realizations < 1:
            raise ParameterError("--realizations", "an integer >= 1", realizations)
        acs = None
        if alpha_c is not None:
            v = parse_grid(alpha_c, "alpha-c")
            if len(v) != len(ncs):
                raise ParameterError("--alpha-c", f"{len(ncs)} values (one per n_c)", len(v))
            acs = dict(zip(ncs, v))
        with run_context(out, workers=workers, executor="serial" if workers == 1 else "local",
                         progress=False) as ctx:
            ds = cost_map(ctx, ncs=ncs, alphas=als, L=L, D=D, sigma=sigma, steps=steps, M=realizations,
                          seed=seed)
            res_ds = optimum(ds, lams, acs)
            if out is not None:
                write_dataset(res_ds, Path(out) / "optimal_gain.nc")
        res = {"L": L, "D": D, "sigma": sigma, "steps": steps, "realizations": realizations, "nc": ncs,
               "alpha": als, "lambda": lams,
               "alpha_star": res_ds["alpha_star"].values, "J_star": res_ds["J_star"].values,
               "power": res_ds["power_mean"].values, "mu_bar": res_ds["mu_bar_mean"].values}
        if acs is not None:
            res["alpha_c"] = [acs[x] for x in ncs]
            res["distance"] = res_ds["distance"].values
        if as_json:
            emit_json(res)
        else:
            for i, lm in enumerate(lams):
                for k, x in enumerate(ncs):
                    d = f"  alpha*-alpha_c={res['distance'][i][k]:+.4f}" if acs is not None else ""
                    typer.echo(f"lambda={lm:g} n_c={x:g}: alpha*={res['alpha_star'][i][k]:.4f} "
                               f"J*={res['J_star'][i][k]:.4g}{d}")


__all__ = ["register"]
