"""``myometrium stability``: the quiescent state of one realisation and its rightmost eigenvalues.

References
----------
Ferro, Somazzi & Sornette, Eq. (1), Sec. 3.1; SI A1 (spectral abscissa).
"""

from __future__ import annotations

from typing import Annotated

import typer

from .common import emit_json

Opt = typer.Option

__all__ = ["check_tau", "linear_boundary", "register"]


def check_tau(tau: float) -> None:
    """Refuse a nonzero delay: the fixed point, Jacobian and alpha_lin here are those of the
    undelayed control (tau = 0), as is the static phase boundary."""
    from ..errors import ParameterError

    if tau != 0:
        raise ParameterError("--tau", "0 (the linear stability analysis and the static phase boundary are "
                             "for the undelayed control)", tau,
                             "for tau > 0 see 'myometrium cell delay-margin'")


def linear_boundary(L: int, D: float, nc: float, seed: int, realizations: int, alpha_max: float) -> dict:
    """alpha_lin of realisations 0 .. realizations-1 (streams (seed, m), as the simulated phase
    boundary draws them), with the crossing type, frequency and critical-mode diagnostics."""
    import numpy as np

    from ..experiments.bistable import linear_task

    rows = [linear_task({"L": L, "D": D, "nc": nc, "m": m, "seed": seed, "alpha_max": alpha_max, "tol_lin": 1e-4})
            for m in range(realizations)]
    get = {k: [r[k].item() for r in rows] for k in ("alpha_lin", "alpha_lin_status", "crossing", "omega_lin",
                                                    "participation", "smax_overlap", "u_overlap", "peak_in_smax",
                                                    "lin_wall_s")}
    a = np.array(get["alpha_lin"], dtype=float)
    fin = a[np.isfinite(a)]
    out = {"D": D, "nc": nc, "L": L, "tol": 1e-4, **get,
           "mean": float(fin.mean()) if fin.size else None,
           "sd": float(fin.std(ddof=1)) if fin.size > 1 else None}
    out["summary"] = (f"alpha_lin = {out['mean']} +- {out['sd']} over {realizations} realisations; crossings "
                      + ", ".join(sorted(set(get["crossing"]))))
    return out


def register(app: typer.Typer) -> None:
    @app.command("stability")
    def stability_cmd(
        L: Annotated[int, Opt("--L", help="lattice side")] = 64,
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")] = 0.7,
        alpha: Annotated[float, Opt("--alpha", help="control gain at which to linearise")] = 0.2,
        seed: Annotated[int, Opt("--seed", help="master seed (realisation m uses stream (seed, m))")] = 0,
        realization: Annotated[int, Opt("--realization", help="realisation index m")] = 0,
        tau: Annotated[float, Opt("--tau", help="feedback delay (only 0 is analysed)")] = 0.0,
        alpha_lin: Annotated[bool, Opt("--alpha-lin/--no-alpha-lin",
                                       help="also find alpha_lin and the critical mode")] = False,
        alpha_max: Annotated[float, Opt("--alpha-max", help="largest gain searched for alpha_lin")] = 2.0,
        k: Annotated[int, Opt("--k", help="eigenvalues per shift")] = 6,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Fixed point of Eq. (1) at --alpha (tau = 0), its spectral abscissa and leading eigenvalues
        (shift-invert Arnoldi); with --alpha-lin also the gain where the abscissa crosses zero."""
        from ..analysis.linear_stability import linear_critical_gain, stability_at
        from ..errors import ParameterError
        from ..params import ControlParams, TissueParams
        from ..tissue import member_rng, realise_tissue

        check_tau(tau)
        tp = TissueParams(L=L, D=D, nc=nc)  # validates L, D, n_c
        ControlParams(alpha=alpha)  # alpha >= 0, finite
        if realization < 0:
            raise ParameterError("--realization", "an integer >= 0", realization)
        if seed < 0:
            raise ParameterError("--seed", "an integer >= 0", seed)
        if not (alpha_max > 0):
            raise ParameterError("--alpha-max", "> 0", alpha_max)
        if k < 1:
            raise ParameterError("--k", "an integer >= 1", k)
        tissue = realise_tissue(tp, member_rng(seed, realization))
        fp, spec, branch = stability_at(tissue, D, alpha, k=k, alpha_start=max(alpha, alpha_max))
        out = {
            "L": L, "D": D, "nc": nc, "alpha": alpha, "seed": seed, "realization": realization,
            "branch": branch,
            "fixed_point": fp.summary(),
            "spectral_abscissa": spec.abscissa,
            "stable": bool(spec.abscissa < 0 and spec.fold_eig < 0),
            "fold_eig": spec.fold_eig,
            "leading_eigenvalues": [[z.real, z.imag] for z in spec.eigenvalues[:10]],
            "shifts": [[z.real, z.imag] for z in spec.shifts],
        }
        if alpha_lin:
            r = linear_critical_gain(tissue, D, alpha_max=alpha_max, k=k)
            out["alpha_lin"] = r.to_dict()
        if as_json:
            emit_json(out)
            return
        typer.echo(f"fixed point at alpha={alpha:g}: V* in [{fp.V.min():.6g}, {fp.V.max():.6g}], "
                   f"residual {fp.residual:.2e}")
        lead = spec.eigenvalues[0] if spec.eigenvalues.size else complex("nan")
        typer.echo(f"spectral abscissa {spec.abscissa:.6g} (leading {lead.real:.6g}{lead.imag:+.6g}i); "
                   f"{'stable' if out['stable'] else 'unstable'}")
        if alpha_lin:
            a = out["alpha_lin"]
            typer.echo(f"alpha_lin = {a['alpha_lin']:.6g} ({a['status']}, {a['crossing']}, omega = {a['omega']:.4g}); "
                       f"participation {a['participation']:.1f} sites, weight on S_max {a['smax_overlap']:.3f}")
