"""``myometrium closed-loop``: the sentinel acting on what it detects, at one n_c (Fig. CL1's ensembles)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from ..errors import ParameterError
from .common import emit_json, run_context, write_dataset

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("closed-loop")
    def closed_loop_cmd(
        nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")],
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        sigma: Annotated[float, Opt("--sigma", help="process noise on V")] = 0.05,
        theta: Annotated[float, Opt("--theta", help="pulse threshold on tau_K, in [-1, 1]")] = 0.5,
        kappa: Annotated[float | None, Opt("--kappa", help="pulse height kappa (per time unit; default 0.05 / w)")] = None,
        width: Annotated[float | None, Opt("--width", help="pulse width w (time units; default stride * dt)")] = None,
        members: Annotated[int, Opt("--members", help="members per ensemble (transition, null, term)")] = 16,
        subset: Annotated[str, Opt("--subset", help="cells the statistic is averaged on: controlled, uncontrolled, all")] = "controlled",
        metric: Annotated[str, Opt("--metric", help="avgpower, maxpower, avgpeak or maxpeak")] = "avgpower",
        W: Annotated[int, Opt("--W", help="look-back of tau_K in windows")] = 24,
        law: Annotated[str, Opt("--law", help="pulse law of the protection runs: rate (d alpha/dt = -r + kappa u) or exp")] = "rate",
        term_law: Annotated[str, Opt("--term-law", help="pulse law of the term runs' closed loop (the other law runs beside it)")] = "exp",
        term_tail: Annotated[int, Opt("--term-tail", help="windows the term runs go on at alpha = 0 after the drop")] = 12,
        kappa_factors: Annotated[str, Opt("--kappa-factors", help="joint sweep: kappa factors 'a,b' (x every --width-factors; empty: none)")] = "",
        width_factors: Annotated[str, Opt("--width-factors", help="joint sweep: w factors 'a,b' (x every --kappa-factors)")] = "",
        decision_stride: Annotated[int | None, Opt("--decision-stride", help="steps between decisions (a divisor of --stride; default --stride)")] = None,
        sigma_obs: Annotated[float, Opt("--sigma-obs", help="observation noise sigma_V")] = 0.1,
        L: Annotated[int, Opt("--L", help="lattice side")] = 64,
        alpha_c: Annotated[float | None, Opt("--alpha-c", help="alpha_c(n_c; D); default: the phase boundary of --boundary-profile")] = None,
        boundary_profile: Annotated[str, Opt("--boundary-profile", help="profile of the phase boundary used when --alpha-c is not given")] = "quick",
        n_win: Annotated[int, Opt("--n-win", help="rolling window length N_win in steps")] = 4096,
        stride: Annotated[int, Opt("--stride", help="steps between window ends Delta")] = 512,
        n_burn: Annotated[int, Opt("--n-burn", help="burn-in steps")] = 2000,
        n_ramp: Annotated[int, Opt("--n-ramp", help="steps of the SI's 0.2 ramp (sets its rate)")] = 40000,
        dt: Annotated[float, Opt("--dt", help="time step")] = 0.1,
        workers: Annotated[int, Opt("--workers", help="worker processes")] = 1,
        out: Annotated[Path | None, Opt("--out", help="directory: result store (resumable) and closed_loop.nc")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Transition, null and term ensembles at one n_c with the loop open and closed: the fraction
        reaching global oscillation, the pulses, the control effort and the onset times (Sec. 4)."""
        from ..experiments.base import Profile
        from ..experiments.closed_loop import LoopSetup, check, ensembles
        from ..experiments.ews import resolve_alpha_c
        from .noise import parse_grid

        if not 0.0 <= nc <= 1.0:
            raise ParameterError("--nc", "in [0, 1]", nc)
        if members < 1:
            raise ParameterError("--members", "an integer >= 1", members)
        if kappa is not None and kappa < 0:
            raise ParameterError("--kappa", ">= 0", kappa)
        if width is not None and width <= 0:
            raise ParameterError("--width", "> 0", width)
        kf = parse_grid(kappa_factors, "kappa-factors") if kappa_factors.strip() else []
        wf = parse_grid(width_factors, "width-factors") if width_factors.strip() else []
        for name, fs in (("--kappa-factors", kf), ("--width-factors", wf)):
            if any(not f > 0 for f in fs):
                raise ParameterError(name, "factors > 0", fs)
        setup = LoopSetup(L=L, D=D, nc=float(nc), members=members, dt=dt, n_burn=n_burn, n_ramp=n_ramp,
                          window=n_win, stride=stride, sigma=sigma, sigma_obs=sigma_obs, W=W, theta=theta,
                          thetas=(), kappa_factors=tuple(kf), width_factors=tuple(wf), kappa0=kappa,
                          width0=width, decision_stride=decision_stride, metric=metric, subset=subset,
                          law=law, term_law=term_law, term_tail=term_tail, term_laws=tuple(dict.fromkeys((term_law, "exp", "rate"))))
        check(setup)  # bad sentinel parameters or an empty subset: refused before anything is written
        with run_context(out, prefix="myometrium-closed-loop-", workers=workers, progress=not as_json) as ctx:
            root = Path(ctx.out)
            if alpha_c is not None:
                ctx.extra["ews_alpha_c"] = float(alpha_c)
            t0 = time.perf_counter()
            ac = resolve_alpha_c(Profile(boundary_profile), ctx, (float(nc),), D=D)[float(nc)]
            ds = ensembles(setup, ac, ctx)
            wall = time.perf_counter() - t0
            res = _summary(ds)
            res.update({"nc": float(nc), "D": D, "sigma": sigma, "alpha_c": float(ac),
                        "alpha_c_source": "--alpha-c" if alpha_c is not None else f"phase boundary ({boundary_profile})",
                        "sentinel": {k: (v if not isinstance(v, float) else float(v))
                                     for k, v in setup.variants()[1][1].to_dict().items()},
                        "members": members, "L": L, "wall_s": wall,
                        "task_sim_wall_s_total": float(ds.attrs["task_sim_wall_s_total"])})
            if out is not None:
                write_dataset(ds, root / "closed_loop.nc")
                res["out"] = str(root / "closed_loop.nc")
        if as_json:
            emit_json(res)
        else:
            for loop in ("open", "closed"):
                r = res[loop]
                typer.echo(f"{loop:<6} reached {r['frac_reached']:.2f}  pulses/member {r['pulses_transition']:.2f}  "
                           f"false-pulse fraction {r['false_pulse_frac']:.2f}  effort {r['effort_transition']:.4g}  "
                           f"term reached {r['term_frac_reached']:.2f}"
                           + (f" ({r['term_law']} pulses)" if loop == "closed" else ""))
            for r in res["term_other_laws"].values():
                typer.echo(f"term with {r['term_law']} pulses: reached {r['term_frac_reached']:.2f}")
            for v in res["variants"][2:]:
                typer.echo(f"variant {v['name']}: reached {v['frac_reached']:.2f}  time gained "
                           f"{v['time_gained']:.4g}  false-pulse fraction {v['false_pulse_frac']:.2f}  "
                           f"effort {v['effort_transition']:.4g}")
            typer.echo(f"median time gained {res['closed']['time_gained']:.4g}; alpha_c={res['alpha_c']:.4f}; "
                       f"wall {wall:.1f} s")


def _summary(ds) -> dict:
    import numpy as np

    out = {}
    for v, loop in ((0, "open"), (1, "closed")):
        tr = ds.sel(cls="transition").isel(variant=v)
        nu = ds.sel(cls="null").isel(variant=v)
        te = ds.sel(loop=loop)
        out[loop] = {
            "frac_reached": float(ds["frac_reached"][v]),
            "time_gained": float(ds["time_gained"][v]),
            "pulses_transition": float(ds["pulses_transition"][v]),
            "false_pulse_frac": float(ds["false_pulse_frac"][v]),
            "false_pulses": float(ds["false_pulses"][v]),
            "effort_transition": float(ds["effort_transition"][v]),
            "effort_null": float(ds["effort_null"][v]),
            "onset_time_transition": tr["onset_time"].values,
            "n_pulses_transition": tr["n_pulses"].values,
            "n_pulses_null": nu["n_pulses"].values,
            "pulse_times_transition": [(ds["decision_step"].values[np.flatnonzero(p)] * ds.attrs["dt"]).tolist()
                                       for p in tr["pulse_on"].values],
            "term_frac_reached": float(te["term_reached"].mean()),
            "term_law": str(te["term_law"].values),
            "term_onset_time": te["term_onset_time"].values,
            "term_n_pulses": te["term_n_pulses"].values,
            "term_effort": te["term_effort"].values,
        }
    out["term_other_laws"] = {}
    for lp in ds["loop"].values[2:]:
        te = ds.sel(loop=lp)
        out["term_other_laws"][str(lp)] = {
            "term_law": str(te["term_law"].values),
            "term_frac_reached": float(te["term_reached"].mean()),
            "term_onset_time": te["term_onset_time"].values,
            "term_n_pulses": te["term_n_pulses"].values,
        }
    out["variants"] = [{"name": str(ds["variant"].values[v]), "theta": float(ds["theta"][v]),
                        "kappa": float(ds["kappa"][v]), "width": float(ds["width"][v]),
                        "lift": float(ds["lift"][v]),
                        **{k: float(ds[k][v]) for k in ("frac_reached", "time_gained", "false_pulse_frac",
                                                         "pulses_transition", "effort_transition", "effort_null")}}
                       for v in range(ds.sizes["variant"])]
    return out


__all__ = ["register"]
