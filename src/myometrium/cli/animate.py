"""``myometrium animate``: a movie (MP4 or GIF) of a Zarr recording or of a fresh run."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import ParameterError
from ..params import BurnInRamp, RampDownUp
from .common import emit_json
from .simulate import _floats, build_config

Opt = typer.Option


def _limits(text: str | None, name: str) -> tuple[float, float] | None:
    if text is None:
        return None
    lo, hi = _floats(name, text, 2)
    if not lo < hi:
        raise ParameterError(name, "'LOW:HIGH' with LOW < HIGH", text)
    return (lo, hi)


def register(app: typer.Typer) -> None:
    @app.command("animate")
    def animate_cmd(
        out: Annotated[Path, Opt("--out", help="the movie: a path ending in .mp4 (H.264) or .gif")],
        source: Annotated[Path | None, Opt("--from", help="a Zarr recording (simulate --record V[,mu] --record-out PATH.zarr); without it a fresh run of the options below")] = None,
        fields: Annotated[str, Opt("--fields", help="'V' or 'V,mu'")] = "V",
        stride: Annotated[int, Opt("--stride", help="fresh run: steps between frames")] = 10,
        every: Annotated[int, Opt("--every", help="recording: use every N-th recorded frame")] = 1,
        member: Annotated[int, Opt("--member", help="which member of the run or recording")] = 0,
        outline: Annotated[bool, Opt("--outline/--no-outline", help="outline the controlled sites")] = False,
        fps: Annotated[int, Opt("--fps", help="frames per second of the movie")] = 15,
        window: Annotated[float, Opt("--window", help="time constant of the exponential window of f_o(t) in the inset (time units)")] = 100.0,
        vlim: Annotated[str | None, Opt("--vlim", help="colour scale of V, 'LOW:HIGH' (default: the range V visits, model.stability.V_RANGE)")] = None,
        mulim: Annotated[str | None, Opt("--mulim", help="colour scale of mu, 'LOW:HIGH' (default: alpha_max (V_RANGE - V_T))")] = None,
        title: Annotated[str, Opt("--title", help="a line of text above the panels")] = "",
        config: Annotated[Path | None, Opt("--config", help="fresh run: TOML file as for simulate")] = None,
        L: Annotated[int | None, Opt("--L", help="lattice side")] = None,
        D: Annotated[float | None, Opt("--D", help="diffusive coupling")] = None,
        f: Annotated[float | None, Opt("--f", help="mean number of passive cells (Poisson)")] = None,
        nc: Annotated[float | None, Opt("--nc", help="fraction of controlled cells n_c")] = None,
        alpha: Annotated[float | None, Opt("--alpha", help="constant control gain")] = None,
        gamma: Annotated[float | None, Opt("--gamma", help="control rate gamma")] = None,
        tau: Annotated[float | None, Opt("--tau", help="feedback delay tau (0 or >= dt)")] = None,
        VT: Annotated[float | None, Opt("--VT", help="target voltage V_T")] = None,
        Cr: Annotated[float | None, Opt("--Cr", help="active-passive coupling C_r")] = None,
        sigma: Annotated[float | None, Opt("--sigma", help="process noise on V")] = None,
        dt: Annotated[float | None, Opt("--dt", help="RK4 time step")] = None,
        steps: Annotated[int | None, Opt("--steps", help="number of steps")] = None,
        seed: Annotated[int | None, Opt("--seed", help="master seed")] = None,
        ramp: Annotated[str | None, Opt("--ramp", help="'ALPHA_START:ALPHA_STOP:T_BURN:T_RAMP' burn-in then linear ramp (control withdrawn: ALPHA_STOP 0)")] = None,
        downup: Annotated[str | None, Opt("--downup", help="'ALPHA0:RATE:ALPHA_MIN' ramp down then back up")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Make a movie of V (and optionally mu): fixed colour scale with a colour bar, the time,
        alpha(t) and f_o(t) in an inset, the controlled sites optionally outlined.

        Frames are streamed (from the recording a block at a time, or from the run as it goes):
        memory does not grow with the run. The file appears only when it is complete."""
        from ..plotting.animate import movie_from_run, movie_from_zarr

        flist = tuple(x.strip() for x in fields.split(","))
        if flist not in (("V",), ("V", "mu")):
            raise ParameterError("--fields", "'V' or 'V,mu'", fields)
        limits = {k: v for k, v in (("V", _limits(vlim, "--vlim")), ("mu", _limits(mulim, "--mulim")))
                  if v is not None}
        common = dict(fields=flist, member=member, outline=outline, t_window=window, fps=fps,
                      limits=limits, title=title)
        run_opts = {"--config": config, "--L": L, "--D": D, "--f": f, "--nc": nc, "--alpha": alpha,
                    "--gamma": gamma, "--tau": tau, "--VT": VT, "--Cr": Cr, "--sigma": sigma,
                    "--dt": dt, "--steps": steps, "--seed": seed, "--ramp": ramp, "--downup": downup}
        if source is not None:
            given = [k for k, v in run_opts.items() if v is not None]
            if given:
                raise ParameterError(given[0], "left out with --from (the recording fixes the run)", "given")
            res = movie_from_zarr(source, out, every=every, **common)
        else:
            overrides = {
                "tissue": {"L": L, "D": D, "f": f, "nc": nc},
                "control": {"alpha": alpha, "gamma": gamma, "tau": tau, "VT": VT},
                "cell": {"Cr": Cr},
                "noise": {"sigma": sigma},
                "integration": {"dt": dt, "steps": steps},
            }
            cfg = build_config(config, overrides, seed, max(1, member + 1) if member >= 0 else None)
            if ramp and downup:
                raise ParameterError("--ramp/--downup", "given at most one of the two", "both")
            if ramp:
                cfg = cfg.replace(schedule=BurnInRamp(*_floats("--ramp", ramp, 4)))
            if downup:
                a0, r, amin = _floats("--downup", downup, 3)
                cfg = cfg.replace(schedule=RampDownUp(alpha0=a0, rate=r, alpha_min=amin))
            if member < 0:
                raise ParameterError("--member", "an integer >= 0", member)
            res = movie_from_run(cfg, out, stride=stride, **common)
        if as_json:
            emit_json(res)
        else:
            for k, v in res.items():
                typer.echo(f"{k}: {v}")
