"""``myometrium effort-map`` (Fig. 2c data) and ``myometrium clusters`` (wave clusters, Fig. 2d)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

Opt = typer.Option


def parse_grid(text: str, name: str) -> list[float]:
    """``"a,b,c"`` or ``"start:stop:step"`` (stop included) -> list of floats."""
    import numpy as np

    from ..errors import ParameterError

    t = text.strip()
    try:
        if ":" in t:
            parts = [float(x) for x in t.split(":")]
            if len(parts) != 3 or parts[2] <= 0 or parts[1] < parts[0]:
                raise ValueError
            vals = np.round(np.arange(parts[0], parts[1] + 0.5 * parts[2], parts[2]), 10).tolist()
        else:
            vals = [float(x) for x in t.split(",") if x.strip()]
    except ValueError:
        raise ParameterError(name, "'a,b,c' or 'start:stop:step' with step > 0", text) from None
    if not vals:
        raise ParameterError(name, "at least one value", text)
    return vals


def register(app: typer.Typer) -> None:
    @app.command("effort-map")
    def effort_map_cmd(
        L: Annotated[int, Opt("--L", help="lattice side")] = 24,
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        nc_grid: Annotated[str, Opt("--nc-grid", help="n_c values: 'a,b,c' or 'start:stop:step'")] = "0.1:1.0:0.1",
        alpha_grid: Annotated[str, Opt("--alpha-grid", help="alpha values: 'a,b,c' or 'start:stop:step'")] = "0:0.8:0.05",
        sigma: Annotated[float, Opt("--sigma", help="process noise amplitude")] = 0.05,
        steps: Annotated[int, Opt("--steps", help="RK4 steps per run (T_eq = steps/2)")] = 4000,
        realizations: Annotated[int, Opt("--realizations", help="realisations per grid point")] = 1,
        seed: Annotated[int, Opt("--seed", help="master seed (realisation k: tissue and noise from (seed, k))")] = 0,
        dt: Annotated[float, Opt("--dt", help="RK4 time step")] = 0.1,
        workers: Annotated[int, Opt("--workers", help="worker processes (1: in this process)")] = 1,
        out: Annotated[Path | None, Opt("--out", help="result store directory (a rerun resumes); "
                                                         "also writes effort_map.nc there")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Control effort mu_bar (Eq. 6) of noisy runs over an (n_c, alpha) grid (Fig. 2c)."""

        import numpy as np
        import xarray as xr

        from ..errors import ParameterError
        from ..experiments.noise import effort_task
        from ..params import ControlParams, IntegrationParams, NoiseParams, TissueParams
        from ..runtime import Task, run_tasks
        from .common import emit_json, run_context, write_dataset

        ncs = parse_grid(nc_grid, "nc-grid")
        als = parse_grid(alpha_grid, "alpha-grid")
        for nc in ncs:
            TissueParams(L=L, D=D, nc=nc)
        for a in als:
            ControlParams(alpha=a)
        NoiseParams(sigma=sigma)
        IntegrationParams(dt=dt, steps=steps)
        if realizations < 1:
            raise ParameterError("realizations", "an integer >= 1", realizations)
        if workers < 1:
            raise ParameterError("workers", "an integer >= 1", workers)
        base = {"L": L, "D": D, "sigma": sigma, "dt": dt, "seed": seed, "steps": steps, "eq": steps // 2,
                "M": realizations}
        tasks = [Task(effort_task, dict(base, nc=nc, alpha=a), name=f"effort nc={nc} a={a}") for nc in ncs for a in als]
        with run_context(out, workers=workers, executor="serial" if workers == 1 else "local",
                         progress=False) as ctx:
            res = run_tasks(tasks, ctx, label="effort map")
            it = iter(res)
            ds = xr.concat([xr.concat([next(it) for _ in als], dim="alpha") for _ in ncs], dim="nc")
            ds = ds.assign_coords(nc=ncs, alpha=als)
            mu = ds["mu_bar"].mean("realisation").values
            fo = ds["f_o"].mean("realisation").values
            if out is not None:
                write_dataset(ds.assign(mu_bar_mean=(("nc", "alpha"), mu)), Path(out) / "effort_map.nc")
        res_json = {"L": L, "D": D, "sigma": sigma, "steps": steps, "equilibration": steps // 2,
                    "realizations": realizations, "seed": seed, "nc": ncs, "alpha": als,
                    "mu_bar": np.asarray(mu).tolist(), "f_o": np.asarray(fo).tolist()}
        if as_json:
            emit_json(res_json)
        else:
            for i, nc in enumerate(ncs):
                typer.echo(f"n_c={nc:g}: " + " ".join(f"{a:g}:{m:.3e}" for a, m in zip(als, mu[i])))

    @app.command("clusters")
    def clusters_cmd(
        nc: Annotated[float, Opt("--nc", help="fraction of controlled cells n_c")] = 0.7,
        alpha: Annotated[float, Opt("--alpha", help="constant control gain")] = 0.2,
        sigma: Annotated[float, Opt("--sigma", help="process noise amplitude")] = 0.05,
        steps: Annotated[int, Opt("--steps", help="RK4 steps")] = 20_000,
        L: Annotated[int, Opt("--L", help="lattice side")] = 24,
        D: Annotated[float, Opt("--D", help="diffusive coupling")] = 1.0,
        threshold: Annotated[float | None, Opt("--threshold", help="activity threshold on |V - running mean| "
                                                                       "(default 0.05)")] = None,
        tau_mean: Annotated[float, Opt("--tau-mean", help="running-mean time constant T_m (time units)")] = 200.0,
        equilibration: Annotated[int | None, Opt("--equilibration", help="steps before clusters are counted "
                                                                             "(default steps/5)")] = None,
        seed: Annotated[int, Opt("--seed", help="master seed")] = 0,
        member: Annotated[int, Opt("--member", help="realisation index (tissue and noise from (seed, member))")] = 0,
        dt: Annotated[float, Opt("--dt", help="RK4 time step")] = 0.1,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Wave clusters of one noisy run: counts, size summary and a power-law tail fit (Sec. 3.1)."""
        import numpy as np

        from ..analysis.tails import fit_power_law_tail
        from ..analysis.wave_clusters import (
            DEFAULT_THRESHOLD,
            WaveClusterObserver,
            cluster_sizes_from,
        )
        from ..engine import simulate
        from ..errors import ParameterError
        from ..params import (
            ControlParams,
            IntegrationParams,
            NoiseParams,
            SimulationConfig,
            TissueParams,
        )
        from .common import emit_json

        th = DEFAULT_THRESHOLD if threshold is None else threshold
        if member < 0:
            raise ParameterError("member", "an integer >= 0", member)
        eq = steps // 5 if equilibration is None else equilibration
        cfg = SimulationConfig(
            tissue=TissueParams(L=L, D=D, nc=nc), control=ControlParams(alpha=alpha),
            noise=NoiseParams(sigma=sigma), integration=IntegrationParams(dt=dt, steps=steps, equilibration=eq),
            seed=seed,
        )
        obs = WaveClusterObserver(th, tau_mean=tau_mean)
        ds = simulate(cfg, member_ids=[member], observers=[obs])
        s = cluster_sizes_from(ds)
        giant = ds["wave_cluster_giant"].values[0, 0, : s.size]  # one member, one threshold: same order as s
        fit = fit_power_law_tail(s, giant=giant)  # the avalanches' tail (analysis.tails, "Two populations")
        summary = {"total_active": int(s.sum()), "mean": float(s.mean()) if s.size else None,
                   "median": float(np.median(s)) if s.size else None, "max": int(s.max()) if s.size else None,
                   "q90": float(np.quantile(s, 0.9)) if s.size else None,
                   "q99": float(np.quantile(s, 0.99)) if s.size else None,
                   "frames": int(ds["wave_window_frames"].values[0]), "active_fraction":
                   float(s.sum() / max(1, int(ds["wave_window_frames"].values[0]) * L * L))}
        tail = {**fit.to_dict(), "power_law_preferred": fit.power_law_preferred}
        out = {"nc": nc, "alpha": alpha, "sigma": sigma, "D": D, "L": L, "steps": steps, "equilibration": eq,
               "threshold": th, "tau_mean": tau_mean, "seed": seed, "member": member,
               "mu_bar": float(ds["mu_bar"].values[0]), "n_clusters": int(s.size),
               "sizes_summary": summary, "tail": tail}
        if as_json:
            emit_json(out)
        else:
            typer.echo(f"{s.size} wave clusters (threshold {th:g}); tail: {fit.describe()}")
