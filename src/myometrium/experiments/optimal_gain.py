"""The cost-optimal operating point: J(alpha) = lambda * P + mu_bar over the (n_c, alpha) plane.

Measured on the grid and the noisy runs of the Fig. 2c effort map (:mod:`.noise`: same L, sigma,
steps, window, seed and realisations, so the tissues are the phase boundary's): each task runs M
realisations at one (n_c, alpha) and returns the control effort mu_bar (Eq. 6) and the oscillatory
power P, the mean over cells of the per-cell power p_i (Eq. 5) over the window (T_eq, T]. The
minimiser alpha*(n_c; lambda) of the realisation-mean J (:func:`myometrium.analysis.cost.grid_minimiser`)
is set beside the boundary alpha_c(n_c) of the phase-boundary experiment: ``distance`` =
alpha* - alpha_c, the paper's "hovering" made a number.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 (Eq. 6, Fig. 2c), Sec. 4.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..analysis.cost import cost, grid_minimiser
from ..errors import ParameterError
from .base import FigureSpec, lazy, run

__all__ = ["FIGURES", "LAMBDAS", "compute", "cost_map", "cost_task", "optimum"]


def cost_task(a: dict) -> xr.Dataset:
    """mu_bar and the oscillatory power P of M noisy realisations at one (n_c, alpha).

    ``a``: L, D, nc, alpha, sigma, dt, steps, eq, seed, M (as :func:`.noise.effort_task`).
    """
    from ..engine import simulate
    from .noise import _config

    cfg = _config(a)
    ds = simulate(cfg)
    return xr.Dataset(
        {
            "mu_bar": (("realisation",), ds["mu_bar"].values, {"long_name": "control effort (Eq. 6)"}),
            "power": (("realisation",), ds["power"].mean(("y", "x")).values,
                      {"long_name": "oscillatory power: mean over cells of p_i (Eq. 5)"}),
        },
        coords={"realisation": np.arange(cfg.members)},
        attrs={"wall_s": float(ds.attrs["wall_s"]), "site_steps": int(ds.attrs["site_steps"])},
    )


def cost_map(ctx, *, ncs, alphas, L: int, D: float, sigma: float, steps: int, M: int = 1, dt: float = 0.1,
             seed: int = 0, label: str = "cost map") -> xr.Dataset:
    """``mu_bar`` and ``power`` (nc, alpha, realisation) over the grid, one task per point."""
    from ..runtime import Task

    ncs = tuple(float(x) for x in ncs)
    als = tuple(float(x) for x in alphas)
    if not ncs or len(als) < 3:
        raise ParameterError("grid", "at least one n_c and three alpha values", (len(ncs), len(als)))
    base = {"L": int(L), "D": float(D), "sigma": float(sigma), "dt": float(dt), "seed": int(seed),
            "steps": int(steps), "eq": int(steps) // 2, "M": int(M)}
    tasks = [Task(cost_task, dict(base, nc=nc, alpha=al), name=f"cost nc={nc} a={al}") for nc in ncs for al in als]
    res = run(tasks, ctx, label)
    it = iter(res)
    ds = xr.concat([xr.concat([next(it) for _ in als], dim="alpha") for _ in ncs], dim="nc")
    ds = ds.assign_coords(nc=list(ncs), alpha=list(als))
    ds.attrs = {k: v for k, v in base.items()}
    return ds


def optimum(ds: xr.Dataset, lambdas, alpha_c: dict[float, float] | None = None) -> xr.Dataset:
    """J (lambda, nc, alpha) of the realisation means, alpha* and J* (lambda, nc) and, given
    alpha_c, ``distance`` = alpha* - alpha_c (lambda, nc)."""
    lams = [float(x) for x in np.atleast_1d(lambdas)]
    P = ds["power"].mean("realisation")
    mu = ds["mu_bar"].mean("realisation")
    als = ds["alpha"].values
    J = np.stack([cost(P.values, mu.values, lam) for lam in lams])  # (lambda, nc, alpha)
    star = np.full(J.shape[:2], np.nan)
    jstar = np.full(J.shape[:2], np.nan)
    for i in range(J.shape[0]):
        for k in range(J.shape[1]):
            star[i, k], jstar[i, k], _ = grid_minimiser(als, J[i, k])
    out = ds.assign(
        power_mean=P, mu_bar_mean=mu,
        J=(("lambda", "nc", "alpha"), J, {"long_name": "lambda * power + mu_bar"}),
        alpha_star=(("lambda", "nc"), star, {"long_name": "cost-optimal gain alpha*(n_c; lambda)"}),
        J_star=(("lambda", "nc"), jstar),
    ).assign_coords({"lambda": lams})
    if alpha_c is not None:
        ac = np.array([alpha_c.get(float(nc), np.nan) for nc in ds["nc"].values])
        out["alpha_c"] = (("nc",), ac)
        out["distance"] = (("lambda", "nc"), star - ac[None, :], {"long_name": "alpha* - alpha_c"})
    return out


#: prices of oscillatory power of the figure (effort units per unit of mean per-cell power)
LAMBDAS = (0.3, 1.0, 3.0, 10.0)


def compute(profile, ctx) -> xr.Dataset:
    """Fig. CL2 data: J over the Fig. 2c grid of ``profile``, alpha*(n_c; lambda) for
    :data:`LAMBDAS`, and the distance to the phase boundary alpha_c(n_c) (linear in n_c between the
    boundary's grid points; NaN outside it)."""
    from .noise import boundary_alpha, scale

    sc = scale(profile)
    cm = cost_map(ctx, ncs=sc.nc_grid, alphas=sc.alpha_grid, L=sc.L, D=sc.D, sigma=sc.sigma,
                  steps=sc.steps_effort, M=sc.M_effort, dt=sc.dt, seed=sc.seed, label="cost map")
    bd = boundary_alpha(profile, ctx)
    ncb = bd["nc_boundary"].values.astype(float)
    acb = bd["alpha_c_mean"].values.astype(float)
    ok = np.isfinite(acb)
    ac = {}
    for nc in sc.nc_grid:
        inside = ok.any() and ncb[ok].min() - 1e-9 <= nc <= ncb[ok].max() + 1e-9
        ac[float(nc)] = float(np.interp(nc, ncb[ok], acb[ok])) if inside else float("nan")
    out = optimum(cm, LAMBDAS, ac)
    out.attrs.update(profile=profile.name)
    return out


def _compute(profile, ctx) -> xr.Dataset:
    return compute(profile, ctx)


FIGURES = {
    "CL2": FigureSpec(
        id="CL2",
        title="Cost-optimal gain alpha*(n_c; lambda) of J = lambda * power + mu_bar beside the phase boundary "
              "(Sec. 4)",
        compute=_compute,
        plot=lazy("plotting.closed_loop", "plot_optimal_gain"),
        claims=lazy("claims.closed_loop", "claims_CL2"),
        depends=("2a",),
    ),
}
