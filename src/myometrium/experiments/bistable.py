"""The bistable window: alpha_lin (linear stability), alpha_c (simulated) and alpha_off (hysteresis).

Below alpha_lin the quiescent state of a realisation is linearly unstable, so the simulated
critical gain alpha_c (f_o = 0 from the paper's random initial state) cannot lie below it. Where the
onset is subcritical, an oscillation and the stable quiescent state coexist above alpha_lin, and an
established oscillation survives a quasi-static increase of alpha up to alpha_off > alpha_lin.

One task per (D, n_c, realisation) (:func:`window_task`):

* alpha_lin and the critical mode (:func:`myometrium.analysis.linear_stability.linear_critical_gain`);
* alpha_c by the simulated bisection from the paper's initial state, with alpha_lin as the lower
  end of its bracket;
* two quasi-static ramps on the grid alpha_lin + dalpha, dalpha in [-below, above] step ``ramp_step``,
  each gain started from the previous gain's final state: *down* from the quiescent state (the
  fixed point at the top gain, 1e-6 away), and *up* from the oscillation the down ramp reached at
  its bottom gain (run on for ``steps`` steps there first). alpha_off is the first gain of the up
  ramp with f_o = 0 (NaN, censored, if the oscillation survives the whole ramp).

Each ramp gain runs ``ramp_steps`` steps with the phase boundary's early stopping
(``SettleOrOscillate``, ``mode="all"``): f_o is measured on the second half of that run. A window
counts when alpha_off - alpha_lin exceeds both the bisection tolerance and the width the ramp's run
length can resolve: at alpha_lin + w the slowest mode decays at |d Re lambda / d alpha| w, so a
narrower "window" is the critical slowing down of a continuous onset, not coexistence.

Scales (``Profile``): ``tiny`` L = 8, one (D, n_c) = (1, 0.7), M = 2 (seconds); ``quick`` L = 20,
D = 1, n_c in {0.5, 0.7, 0.9}, M = 3; ``paper`` L = 64, D in {0.5, 0.7, 1.0}, n_c = 0.1 .. 0.9,
M = 10, the bisection runs the paper's T = 327,680 steps. The figure shows D = 1, n_c = 0.7.

:func:`linear_task` / :func:`linear_sweep` give alpha_lin alone over the Fig. 2a grid.

Measured (2026-12-18, the 2-core AMD machine): at L = 64, D = 1, n_c = 0.7, realisations 0-3 of
the Fig. 2a seed, with the bisection at T = 20,000 steps and ramps of 10,000 steps per gain (not
the paper profile's T), alpha_c - alpha_lin = 0.007-0.011 and alpha_off - alpha_lin = 0.010 (two
ramp steps), below the resolvable width 0.015-0.019; on both ramps f_o falls continuously to 0
(no jump). The quick profile (L = 20): widths 0.02-0.03 against resolvable widths 0.03-0.08. No
window beyond the resolvable width was seen; where a window is below it, slow relaxation of a
continuous onset and a narrow coexistence window are not told apart.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 ("the transition is continuous", Fig. 2a-b); Eq. (1).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..analysis.linear_stability import linear_critical_gain
from ..analysis.phase_boundary import SettleOrOscillate, classify
from ..errors import ParameterError
from ..model.lattice_fixed_point import lattice_fixed_point
from ..params import Constant, IntegrationParams, SimulationConfig, TissueParams
from ..tissue import Tissue, member_rng, realise_tissue
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = ["FIGURES", "Scale", "linear_sweep", "linear_task", "scale", "window_sweep",
           "window_task"]


@dataclass(frozen=True)
class Scale:
    """Sizes of one profile (all of it enters the task keys). The lattice, the realisations, the
    bisection (run length, tolerance, p_th) and alpha_lin are those of the Fig. 2a sweep
    (:mod:`myometrium.experiments.phase_boundary`, same profile), whose stored results this
    experiment reads; ``D_values``, ``nc_values`` and ``M`` pick a subset of its grid."""

    D_values: tuple[float, ...]
    nc_values: tuple[float, ...]
    M: int
    ramp_steps: int
    ramp_step: float
    below: float
    above: float
    #: steps run at the bottom gain alpha_lin - below to establish the oscillation the up ramp starts from
    establish_steps: int
    fig_D: float = 1.0
    fig_nc: float = 0.7
    #: outside the figure's (fig_D, fig_nc) the ramps stop once decided: the up ramp at its first
    #: gain with f_o = 0 (the later gains start from a settled state above alpha_lin, where the
    #: quiescent state is linearly stable: f_o = 0, not run), the down ramp starts 2 steps above
    #: alpha_lin (the quiescent branch above is linearly stable) and stops at its first
    #: oscillating gain (the gains below are not run: NaN). False: every ramp runs in full.
    truncate: bool = True


def scale(profile: Profile) -> Scale:
    """The :class:`Scale` of ``profile`` (module docstring)."""
    return profile.pick(
        Scale(D_values=(1.0,), nc_values=(0.7,), M=2, ramp_steps=2000, ramp_step=0.02, below=0.04, above=0.1,
              establish_steps=3000),
        Scale(D_values=(1.0,), nc_values=(0.5, 0.7, 0.9), M=3, ramp_steps=4000, ramp_step=0.01, below=0.04,
              above=0.12, establish_steps=6000),
        Scale(D_values=(0.5, 0.7, 1.0), nc_values=tuple(np.round(np.arange(0.1, 0.95, 0.1), 2)), M=10,
              ramp_steps=20_000, ramp_step=5e-3, below=0.03, above=0.15, establish_steps=40_000),
    )


def _config(a: dict, steps: int) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
        integration=IntegrationParams(dt=float(a["dt"]), steps=int(steps)),
        seed=int(a["seed"]),
    )


def _tissue(a: dict, cfg: SimulationConfig) -> Tissue:
    # realisation m of the Fig. 2a sweep (experiments.phase_boundary._tissue draws the same)
    return realise_tissue(cfg.tissue, member_rng(int(a["seed"]), int(a["m"])))


def linear_task(a: dict) -> xr.Dataset:
    """alpha_lin of realisation ``a["m"]`` at (``a["L"]``, ``a["D"]``, ``a["nc"]``) and its critical
    mode. ``a``: L, D, nc, m, seed, alpha_max, tol_lin."""
    cfg = SimulationConfig(tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
                           seed=int(a["seed"]))
    tis = _tissue(a, cfg)
    return linear_critical_gain(tis, float(a["D"]), alpha_max=float(a["alpha_max"]),
                                tol=float(a["tol_lin"])).to_dataset()


def _ramp(tis: Tissue, cfg: SimulationConfig, gains, state0: np.ndarray, p_th: float, stop=None):
    """f_o along ``gains``, each run started from the previous run's final state; with ``stop`` (a
    predicate on f_o) the ramp ends after the first gain where it holds (the rest NaN)."""
    from ..engine import simulate

    state = np.asarray(state0, dtype=float)
    fo = np.full(len(gains), np.nan)
    for i, g in enumerate(gains):
        t = Tissue(tis.n_p, tis.ctrl, state)
        ds = simulate(cfg, tissues=t, schedules=Constant(float(g)), member_ids=[0],
                      until=SettleOrOscillate(p_th=p_th, mode="all"), p_th=p_th)
        fo[i] = float(classify(ds, p_th)["f_o"].values[0])
        state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
        if stop is not None and stop(fo[i]):
            break
    return fo, state


def window_task(a: dict) -> xr.Dataset:
    """f_o along the down and up ramps of one realisation, alpha_on and alpha_off (module
    docstring), given its alpha_lin (``a["alpha_lin"]``) from the Fig. 2a sweep.

    ``a``: L, D, nc, m, seed, dt, p_th, alpha_lin, ramp_steps, ramp_step, below, above,
    establish_steps, truncate.
    """
    from ..engine import simulate

    p_th, a_lin = float(a["p_th"]), float(a["alpha_lin"])
    ramp_cfg = _config(a, int(a["ramp_steps"]))
    tis = _tissue(a, ramp_cfg)
    D = float(a["D"])
    step = float(a["ramp_step"])
    n_below = round(float(a["below"]) / step)
    n_above = round(float(a["above"]) / step)
    dalpha = step * np.arange(-n_below, n_above + 1)
    gains = np.maximum(a_lin + dalpha, 0.0)
    trunc = bool(a["truncate"])
    # down from quiescence: the fixed point at the top gain, nudged 1e-6 so an instability can grow
    top = n_below + 2 if trunc else dalpha.size - 1
    fp = lattice_fixed_point(tis, D, float(gains[top]))
    rng = np.random.default_rng(int(a["seed"]) + 7919 * int(a["m"]))
    s0 = fp.state.copy()
    s0[0] += 1e-6 * rng.uniform(-1.0, 1.0, size=s0[0].shape)
    fo_down = np.full(dalpha.size, np.nan)
    if trunc:
        fo_down[top + 1:] = 0.0  # linearly stable quiescent branch, not run
    part, bottom = _ramp(tis, ramp_cfg, gains[top::-1], s0, p_th, stop=(lambda f: f > 0) if trunc else None)
    fo_down[:top + 1] = part[::-1]
    # establish the oscillation at the bottom gain (unstable quiescent state), then ramp up
    if trunc and not np.isfinite(fo_down[0]):
        bottom = s0  # the down ramp stopped early: start from the nudged fixed point instead
    est = simulate(_config(a, int(a["establish_steps"])), tissues=Tissue(tis.n_p, tis.ctrl, bottom),
                   schedules=Constant(float(gains[0])), member_ids=[0], p_th=p_th)
    osc = np.stack([est[v].values[0] for v in ("V", "g", "Vp", "mu")])
    fo_up, _ = _ramp(tis, ramp_cfg, gains, osc, p_th, stop=(lambda f: f == 0) if trunc else None)
    dead = np.flatnonzero(fo_up == 0)
    if trunc and dead.size:
        fo_up[dead[0] + 1:] = 0.0  # started from a settled state above alpha_lin, not run
    alpha_off = float(gains[dead[0]]) if dead.size else math.nan
    on = np.flatnonzero(fo_down[::-1] > 0)
    alpha_on = float(gains[::-1][on[0]]) if on.size else math.nan
    return xr.Dataset(
        {
            "alpha_off": ((), alpha_off, {"long_name": "gain where an established oscillation dies (ramp up)"}),
            "alpha_on": ((), alpha_on, {"long_name": "first oscillating gain of the ramp down from quiescence"}),
            "alpha_off_censored": ((), int(not dead.size)),
            "fo_up": (("dalpha",), fo_up, {"long_name": "f_o, ramp up from an oscillation"}),
            "fo_down": (("dalpha",), fo_down, {"long_name": "f_o, ramp down from quiescence (NaN: not run)"}),
            "fo_est": ((), float(est["f_o"].values[0]), {"long_name": "f_o of the established oscillation"}),
            "gains": (("dalpha",), gains),
        },
        coords={"dalpha": dalpha},
    )


def _task_args(sc: Scale, pb, D: float, nc: float, m: int, alpha_lin: float) -> dict:
    return {"L": pb.L, "D": float(D), "nc": float(nc), "m": int(m), "seed": pb.seed, "dt": pb.dt,
            "p_th": pb.p_th, "alpha_lin": float(alpha_lin), "ramp_steps": sc.ramp_steps,
            "ramp_step": sc.ramp_step, "below": sc.below, "above": sc.above,
            "establish_steps": sc.establish_steps,
            "truncate": bool(sc.truncate and not (D == sc.fig_D and nc == sc.fig_nc))}


def _grid(results, Ds, ncs, M) -> xr.Dataset:
    it = iter(results)
    rows = [[xr.concat([next(it) for _ in range(M)], dim="realisation") for _ in ncs] for _ in Ds]
    ds = xr.concat([xr.concat(r, dim="nc") for r in rows], dim="D")
    return ds.assign_coords(D=list(Ds), nc=list(ncs), realisation=np.arange(M))


def window_sweep(profile: Profile, ctx: RunContext, D_values=None, nc_values=None) -> xr.Dataset:
    """The ramps of :func:`window_task` over the profile's (D, n_c, realisation) grid, joined to the
    Fig. 2a sweep's alpha_lin and alpha_c, with window statistics.

    Returns
    -------
    xarray.Dataset
        dims (D, nc, realisation[, dalpha]); alpha_lin and its critical mode, alpha_c, the ramps,
        ``window`` = alpha_off - alpha_lin, ``window_c`` = alpha_c - alpha_lin,
        ``window_resolution`` (the smallest window the ramp's run length resolves, see the code),
        ``has_window`` (window > max(tol, resolution), or the oscillation survived the whole ramp)
        and their counts over realisations (``n_window``, ``window_mean``, ``window_max``).
    """
    from ..runtime import Task, run_tasks
    from . import phase_boundary as pbx

    sc = scale(profile)
    pb = pbx.scale(profile)
    if pb.bracket != "linear":
        raise ParameterError("bracket", "'linear' in the Fig. 2a scale (alpha_lin is read from it)", pb.bracket)
    Ds = tuple(sc.D_values if D_values is None else D_values)
    ncs = tuple(sc.nc_values if nc_values is None else nc_values)
    sw = pbx.sweep(profile, ctx, D_values=Ds, nc_values=ncs).isel(realisation=slice(0, sc.M))
    keep = [v for v in ("alpha_lin", "alpha_lin_status", "crossing", "omega_lin", "participation", "smax_overlap",
                        "u_overlap", "peak_in_smax", "smax_size_lin", "lin_wall_s", "lin_solves", "slope_lin",
                        "alpha_c", "alpha_c_lo", "suppressible") if v in sw]
    lin = sw[keep].drop_vars("alpha", errors="ignore")
    todo = [(D, nc, m) for D in Ds for nc in ncs for m in range(sc.M)
            if np.isfinite(float(lin["alpha_lin"].sel(D=D, nc=nc).isel(realisation=m)))]
    tasks = [Task(window_task, _task_args(sc, pb, D, nc, m, float(lin["alpha_lin"].sel(D=D, nc=nc).isel(realisation=m))),
                  name=f"bistable D={D} nc={nc} m={m}") for D, nc, m in todo]
    res = dict(zip(todo, run_tasks(tasks, ctx, label="bistable window")))
    step = sc.ramp_step
    dalpha = step * np.arange(-round(sc.below / step), round(sc.above / step) + 1)
    blank = xr.Dataset({"alpha_off": ((), math.nan), "alpha_on": ((), math.nan), "alpha_off_censored": ((), 0),
                        "fo_up": (("dalpha",), np.full(dalpha.size, np.nan)),
                        "fo_down": (("dalpha",), np.full(dalpha.size, np.nan)), "fo_est": ((), math.nan),
                        "gains": (("dalpha",), np.full(dalpha.size, np.nan))}, coords={"dalpha": dalpha})
    ds = _grid([res.get((D, nc, m), blank) for D in Ds for nc in ncs for m in range(sc.M)], Ds, ncs, sc.M)
    ds = xr.merge([lin.assign_coords(realisation=np.arange(sc.M)), ds])
    ds.attrs = {"profile": profile.name, "L": pb.L, "tol": pb.tol, "steps": pb.steps,
                **{k: (str(v) if isinstance(v, tuple) else v) for k, v in asdict(sc).items()}}
    w = ds["alpha_off"] - ds["alpha_lin"]
    wc = ds["alpha_c"] - ds["alpha_lin"]
    # the width a ramp of ramp_steps per gain can resolve: at alpha_lin + w the slowest mode decays
    # at |slope| w, and an oscillation of amplitude ~0.1 must lose ln(0.1 / sqrt(p_th)) = 3.4
    # e-folds within the first half of the run (f_o is measured on the second half) to read f_o = 0
    t_half = 0.5 * sc.ramp_steps * pb.dt
    w_res = np.log(0.1 / np.sqrt(pb.p_th)) / (np.abs(ds["slope_lin"]) * t_half)
    has = (w > np.maximum(pb.tol, w_res)) | (ds["alpha_off_censored"] == 1)
    return ds.assign(
        window=w, window_c=wc, has_window=has.astype(np.int8), window_resolution=w_res,
        n_window=has.sum("realisation"), window_mean=w.where(has).mean("realisation"),
        window_max=w.where(has).max("realisation"), window_c_max=wc.max("realisation"),
    )


def linear_sweep(profile: Profile, ctx: RunContext, tol_lin: float = 1e-4, M: int | None = None) -> xr.Dataset:
    """alpha_lin over the Fig. 2a grid of ``myometrium.experiments.phase_boundary`` (its L, D, n_c,
    realisations and seed; the first ``M`` realisations if given), one :func:`linear_task` each."""
    from ..runtime import Task, run_tasks
    from .phase_boundary import scale as pb_scale

    sc = pb_scale(profile)
    M = sc.M if M is None else int(M)
    tasks = [Task(linear_task, {"L": sc.L, "D": float(D), "nc": float(nc), "m": m, "seed": sc.seed,
                                "alpha_max": sc.alpha_max, "tol_lin": tol_lin}, name=f"alpha_lin D={D} nc={nc} m={m}")
             for D in sc.D_values for nc in sc.nc_values for m in range(M)]
    ds = _grid(run_tasks(tasks, ctx, label="alpha_lin"), sc.D_values, sc.nc_values, M)
    ds.attrs = {"profile": profile.name, "L": sc.L, "tol_lin": tol_lin}
    return ds


def compute_bistable(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """The window sweep (its figure reads the D = fig_D, n_c = fig_nc slice)."""
    return window_sweep(profile, ctx)


FIGURES = {
    "BISTABLE": FigureSpec("BISTABLE", "f_o(alpha) down from quiescence and up from oscillation; alpha_lin, "
                           "alpha_c and alpha_off per realisation (D = 1, n_c = 0.7)",
                           compute_bistable, lazy("plotting.bistable", "plot_bistable"),
                           lazy("claims.bistable", "claims_BISTABLE")),
}
