"""``myometrium pathway``: one pathway to loss of quiescence (coupling, control release, noise,
failed re-engagement) run as in Figs. PW1-PW2: linear crossing, onset times, hysteresis, sentinel."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from ..errors import ParameterError
from .common import emit_json, run_context, write_dataset

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("pathway")
    def pathway_cmd(
        kind: Annotated[str, Opt("--kind", help="D (coupling), nc (control released), noise (sigma grows), "
                                                "reengage (refractory controller)")],
        profile: Annotated[str, Opt("--profile", help="scale of the ensembles: tiny, quick or paper (as in reproduce)")] = "quick",
        direction: Annotated[str, Opt("--direction", help="D pathway: up or down")] = "up",
        D_end: Annotated[float | None, Opt("--D-end", help="D at the ramp's end (default 2 up, 0.2 down)")] = None,
        release: Annotated[str, Opt("--release", help="nc pathway: uniform or front")] = "uniform",
        release_fraction: Annotated[float, Opt("--release-fraction", help="nc pathway: fraction of C released by the ramp's end")] = 0.5,
        sigma_end: Annotated[float, Opt("--sigma-end", help="noise pathway: sigma at the ramp's end")] = 0.2,
        tau_n: Annotated[float, Opt("--tau-n", help="noise pathway: OU correlation time (0: white)")] = 0.0,
        ell_n: Annotated[float, Opt("--ell-n", help="noise pathway: spatial correlation length (0: independent sites)")] = 0.0,
        refractory_t: Annotated[float, Opt("--refractory-t", help="reengage pathway: disabled time after a crossing")] = 100.0,
        refractory_V: Annotated[float, Opt("--refractory-V", help="reengage pathway: the crossing level")] = 0.5,
        margin: Annotated[float, Opt("--margin", help="alpha - alpha_lin at the path's end (each member's own alpha_lin)")] = 0.02,
        members: Annotated[int | None, Opt("--members", help="members per class (default: the profile's)")] = None,
        members_det: Annotated[int | None, Opt("--members-det", help="members run forward and back, and linearised")] = None,
        workers: Annotated[int, Opt("--workers", help="worker processes (1: in this process)")] = 1,
        out: Annotated[Path | None, Opt("--out", help="result store directory; also writes pathway.nc and the figures")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Run one pathway at the boundary's edge (Sec. 4): where it crosses the linear boundary and
        how (Hopf / fold), when the tissue starts to oscillate with noise and without, whether it
        stops on the way back, and the sentinel's AUC and FNR @ FPR < 0.1 against its null."""
        import numpy as np

        from ..experiments.base import Profile
        from ..experiments.pathways import KINDS, Pathway, compute, setup_for

        if kind not in KINDS:
            raise ParameterError("--kind", "one of " + ", ".join(KINDS), kind)
        if direction not in ("up", "down"):
            raise ParameterError("--direction", "up or down", direction)
        prof = Profile(profile)
        s = setup_for(prof)
        for name, v in (("--members", members), ("--members-det", members_det)):
            if v is not None and not (1 <= v <= 10_000):
                raise ParameterError(name, "an integer in [1, 10000]", v)
        if kind == "D":
            d_end = D_end if D_end is not None else (2.0 if direction == "up" else 0.2)
            if (d_end > s.D) != (direction == "up") or d_end == s.D:
                raise ParameterError("--D-end", f"{'above' if direction == 'up' else 'below'} D0 = {s.D:g} "
                                     f"(--direction {direction})", d_end)
            name = f"D {direction}"
        else:
            d_end = 2.0
            # the figures' names where the defaults match them: the name seeds the members
            name = {"nc": "n_c released" + (" (front)" if release == "front" else ""),
                    "noise": "noise grows" if tau_n == ell_n == 0 else "correlated noise grows",
                    "reengage": "no re-engagement"}[kind]
        p = Pathway(name, kind, margin=margin, D_end=d_end, release=release, release_fraction=release_fraction,
                    sigma_end=sigma_end, tau_n=tau_n, ell_n=ell_n, refractory_t=refractory_t,
                    refractory_V=refractory_V)
        s = dataclasses.replace(s, pathways=(p,), members=members or s.members,
                                members_det=members_det or s.members_det)
        with run_context(out, workers=workers, executor="serial" if workers == 1 else "local",
                         progress=not as_json) as ctx:
            ds = compute(prof, ctx, setup=s)
            if out is not None:
                from ..plotting.common import save_figure
                from ..plotting.pathways import plot_paths, plot_sentinel

                write_dataset(ds.drop_vars("ews"), Path(out) / "pathway.nc")
                save_figure(plot_paths(ds), out, "PW1")
                save_figure(plot_sentinel(ds), out, "PW2")
        r = ds.isel(pathway=0)
        res = {
            "pathway": name, "kind": kind, "profile": profile, "L": s.L, "nc": s.nc, "D": s.D,
            "members": s.members, "members_det": s.members_det, "coordinate": str(r["coordinate"].values),
            "alpha_lin_start": r["alpha_lin_start"].values, "alpha_path": r["alpha_path"].values,
            "crossing": {"kind": [str(k) for k in r["cross_kind"].values], "position": r["cross_position"].values,
                         "time": r["cross_time"].values, "omega": r["cross_omega"].values},
            "onset_time_noise_on": r["t_on"].sel(cls="transition").values,
            "onset_time_null": r["t_on"].sel(cls="null").values,
            "forward_back": {n: {"onset_time": r["det_t_on"].sel(noise=n).values,
                                 "onset_position": r["det_p_on"].sel(noise=n).values,
                                 "offset_time": r["det_t_off"].sel(noise=n).values,
                                 "offset_position": r["det_p_off"].sel(noise=n).values} for n in ("on", "off")},
            "auc": {str(m): {str(x): float(r["auc"].sel(metric=m, subset=x)) for x in r["subset"].values}
                    for m in r["metric"].values},
            "fnr_at_fpr": {str(m): {str(x): float(r["fnr_at_fpr"].sel(metric=m, subset=x)) for x in r["subset"].values}
                           for m in r["metric"].values},
        }
        if as_json:
            emit_json(res)
            return
        on = res["onset_time_noise_on"]
        typer.echo(f"{name} ({profile}, L={s.L}, n_c={s.nc:g}): linear crossings {', '.join(res['crossing']['kind'])}")
        typer.echo(f"  onset with noise in {int(np.isfinite(on).sum())}/{on.size} members"
                   + (f", median t = {np.nanmedian(on):.0f}" if np.isfinite(on).any() else ""))
        for n in ("on", "off"):
            fb = res["forward_back"][n]
            typer.echo(f"  forward/back, noise {n}: onset at {res['coordinate']} = "
                       f"{', '.join(f'{v:.3g}' for v in fb['onset_position'])}; offset at "
                       f"{', '.join(f'{v:.3g}' for v in fb['offset_position'])}")
        typer.echo("  AUC (all sites): " + ", ".join(f"{m} {res['auc'][m]['all']:.2f}" for m in res["auc"]))


__all__ = ["register"]
