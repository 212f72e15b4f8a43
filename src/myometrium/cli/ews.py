"""``myometrium ews``: the early-warning sentinel evaluated as a classifier at one n_c."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from ..errors import ParameterError
from .common import emit_json, run_context, write_dataset

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("ews")
    def ews_cmd(
        nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")],
        members: Annotated[int, Opt("--members", help="trajectories per class (paper: 100)")] = 100,
        sigma: Annotated[float, Opt("--sigma", help="process noise on V")] = 0.05,
        sigma_obs: Annotated[float, Opt("--sigma-obs", help="observation noise sigma_V on the recorded V")] = 0.1,
        window: Annotated[int | None, Opt("--window", help="sentinel look-back W in windows (default: all windows inside the ramp)")] = None,
        L: Annotated[int, Opt("--L", help="lattice side")] = 64,
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        alpha_c: Annotated[float | None, Opt("--alpha-c", help="alpha_c(n_c; D); default: the phase boundary of --boundary-profile")] = None,
        boundary_profile: Annotated[str, Opt("--boundary-profile", help="where alpha_c comes from when --alpha-c is not given: linear (mean alpha_lin of 10 realisations at this L and D) or the simulated boundary of a reproduce profile (tiny, quick, paper)")] = "linear",
        n_win: Annotated[int, Opt("--n-win", help="rolling window length N_win in steps")] = 4096,
        stride: Annotated[int, Opt("--stride", help="steps between window ends")] = 512,
        n_burn: Annotated[int, Opt("--n-burn", help="burn-in steps at alpha_start")] = 2000,
        n_ramp: Annotated[int, Opt("--n-ramp", help="ramp steps (the span is 0.2, so r = 0.2 / (n_ramp dt))")] = 40000,
        dt: Annotated[float, Opt("--dt", help="time step")] = 0.1,
        no_detrend: Annotated[bool, Opt("--no-detrend", help="skip the linear detrend")] = False,
        no_taper: Annotated[bool, Opt("--no-taper", help="skip the Hann taper")] = False,
        no_standardize: Annotated[bool, Opt("--no-standardize", help="skip the unit-variance rescaling of the spectral metrics")] = False,
        workers: Annotated[int, Opt("--workers", help="worker processes")] = 1,
        out: Annotated[Path | None, Opt("--out", help="directory: result store (resumable) and ews.nc")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Simulate transition and null ensembles at one n_c, stream the rolling EWS metrics and
        report the sentinel's AUC and FNR @ FPR < 0.1 for every metric and subset (Sec. 3.3)."""
        from ..analysis.ews import METRICS, SUBSETS, Preprocessing
        from ..experiments.base import Profile
        from ..experiments.ews import EwsSetup, ensemble, evaluate, linear_alpha_c, resolve_alpha_c

        if not 0.0 <= nc <= 1.0:
            raise ParameterError("--nc", "in [0, 1]", nc)
        if members < 2:
            raise ParameterError("--members", "an integer >= 2", members)
        setup = EwsSetup(L=L, D=D, ncs=(float(nc),), members=members, dt=dt, n_burn=n_burn, n_ramp=n_ramp,
                         window=n_win, stride=stride, sigma=sigma, sigma_obs=sigma_obs,
                         prep=Preprocessing(detrend=not no_detrend, taper=not no_taper,
                                            standardize=not no_standardize))
        if boundary_profile != "linear":
            Profile(boundary_profile)  # validates the name before anything runs
        if setup.n_windows < 2:
            raise ParameterError("--n-win", f"short enough for >= 2 windows in {setup.steps} steps", n_win)
        with run_context(out, prefix="myometrium-ews-", workers=workers, progress=not as_json) as ctx:
            root = Path(ctx.out)
            t0 = time.perf_counter()
            if alpha_c is not None:
                ac = {float(nc): float(alpha_c) for nc in setup.ncs}
            elif boundary_profile == "linear":
                ac = linear_alpha_c(ctx, setup.ncs, L=L, D=D)
            else:
                ac = resolve_alpha_c(Profile(boundary_profile), ctx, setup.ncs, D=D)
            ens = ensemble(setup, ac, ctx)
            ds = evaluate(ens, W=window)
            wall = time.perf_counter() - t0
            sel = ds.isel(nc=0)
            res = {
                "auc": {m: {s: float(sel["auc"].sel(metric=m, subset=s)) for s in SUBSETS} for m in METRICS},
                "fnr_at_fpr_0.1": {m: {s: float(sel["fnr_at_fpr"].sel(metric=m, subset=s)) for s in SUBSETS}
                                   for m in METRICS},
                "nc": float(nc), "alpha_c": float(ac[float(nc)]),
                "alpha_c_source": "--alpha-c" if alpha_c is not None else (
                    f"mean alpha_lin, 10 realisations, L = {L}" if boundary_profile == "linear"
                    else f"phase boundary ({boundary_profile})"),
                "members": members, "L": L, "W": int(ds.attrs["W"]), "windows": int(ds.sizes["window"]),
                "wall_s": wall,
                "task_sim_wall_s_total": float(ds.attrs["task_sim_wall_s_total"]),
                "task_metric_wall_s_total": float(ds.attrs["task_metric_wall_s_total"]),
            }
            if out is not None:
                write_dataset(ds, root / "ews.nc")
                res["out"] = str(root / "ews.nc")
        if as_json:
            emit_json(res)
        else:
            for m in METRICS:
                typer.echo(f"{m:<9} AUC " + "  ".join(f"{s}={res['auc'][m][s]:.3f}" for s in SUBSETS)
                           + "   FNR@FPR<0.1 " + "  ".join(f"{s}={res['fnr_at_fpr_0.1'][m][s]:.3f}" for s in SUBSETS))
            typer.echo(f"alpha_c={res['alpha_c']:.4f} ({res['alpha_c_source']}), W={res['W']}, wall {wall:.1f} s")


__all__ = ["register"]
