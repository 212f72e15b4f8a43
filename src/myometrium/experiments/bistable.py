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
from ..analysis.phase_boundary import (
    DEFAULT_P_TH,
    SettleOrOscillate,
    classify,
    critical_gain_bisection,
)
from ..model.lattice_fixed_point import lattice_fixed_point
from ..params import Constant, IntegrationParams, SimulationConfig, TissueParams
from ..tissue import Tissue, member_rng, realise_tissue
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = ["FIGURES", "Scale", "linear_sweep", "linear_task", "scale", "window_sweep",
           "window_task"]


@dataclass(frozen=True)
class Scale:
    """Sizes of one profile (all of it enters the task keys)."""

    L: int
    D_values: tuple[float, ...]
    nc_values: tuple[float, ...]
    M: int
    steps: int
    ramp_steps: int
    tol: float
    ramp_step: float
    below: float
    above: float
    dt: float = 0.1
    k: int = 3
    alpha_max: float = 2.0
    p_th: float = DEFAULT_P_TH
    fig_D: float = 1.0
    fig_nc: float = 0.7
    #: the realisations of the Fig. 2a sweep: same seed, same tissues
    seed: int = 20260101


def scale(profile: Profile) -> Scale:
    """The :class:`Scale` of ``profile`` (module docstring)."""
    return profile.pick(
        Scale(L=8, D_values=(1.0,), nc_values=(0.7,), M=2, steps=3000, ramp_steps=2000, tol=0.02,
              ramp_step=0.02, below=0.04, above=0.1),
        Scale(L=20, D_values=(1.0,), nc_values=(0.5, 0.7, 0.9), M=3, steps=6000, ramp_steps=4000, tol=0.01,
              ramp_step=0.01, below=0.04, above=0.12),
        Scale(L=64, D_values=(0.5, 0.7, 1.0), nc_values=tuple(np.round(np.arange(0.1, 0.95, 0.1), 2)), M=10,
              steps=327_680, ramp_steps=20_000, tol=5e-3, ramp_step=5e-3, below=0.03, above=0.15),
    )


def _config(a: dict) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
        integration=IntegrationParams(dt=float(a["dt"]), steps=int(a["steps"])),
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
    r = linear_critical_gain(tis, float(a["D"]), alpha_max=float(a["alpha_max"]), tol=float(a["tol_lin"]))
    return _linear_vars(r)


def _linear_vars(r) -> xr.Dataset:
    return xr.Dataset({
        "alpha_lin": ((), r.alpha_lin, {"long_name": "gain where the spectral abscissa crosses zero"}),
        "alpha_lin_status": ((), r.status),
        "crossing": ((), r.crossing or "none", {"long_name": "hopf (complex pair) or fold (real)"}),
        "omega_lin": ((), r.omega, {"long_name": "Hopf frequency at alpha_lin"}),
        "participation": ((), r.participation, {"long_name": "participation ratio of the critical mode (sites)"}),
        "smax_overlap": ((), r.smax_overlap, {"long_name": "weight of the critical mode on S_max"}),
        "u_overlap": ((), r.u_overlap, {"long_name": "weight of the critical mode on U (uncontrolled n_p = 1)"}),
        "peak_in_smax": ((), int(r.peak_in_smax)),
        "smax_size_lin": ((), r.smax_size),
        "lin_wall_s": ((), r.wall_s, {"long_name": "computation time of alpha_lin"}),
        "lin_solves": ((), r.solves),
        "slope_lin": ((), r.slope, {"long_name": "d Re lambda / d alpha at alpha_lin"}),
    })


def _ramp(tis: Tissue, cfg: SimulationConfig, gains, state0: np.ndarray, p_th: float):
    """f_o along ``gains``, each run started from the previous run's final state."""
    from ..engine import simulate

    state = np.asarray(state0, dtype=float)
    fo = np.empty(len(gains))
    for i, g in enumerate(gains):
        t = Tissue(tis.n_p, tis.ctrl, state)
        ds = simulate(cfg, tissues=t, schedules=Constant(float(g)), member_ids=[0],
                      until=SettleOrOscillate(p_th=p_th, mode="all"), p_th=p_th)
        fo[i] = float(classify(ds, p_th)["f_o"].values[0])
        state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
    return fo, state


def window_task(a: dict) -> xr.Dataset:
    """alpha_lin, alpha_c (paper's initial state, bracket [alpha_lin, alpha_max]), alpha_off and
    f_o along the down and up ramps of one realisation (module docstring).

    ``a``: L, D, nc, m, seed, steps, ramp_steps, dt, tol, k, alpha_max, p_th, ramp_step, below, above.
    """
    from ..engine import simulate

    cfg = _config(a)
    tis = _tissue(a, cfg)
    D, p_th, tol = float(a["D"]), float(a["p_th"]), float(a["tol"])
    r = linear_critical_gain(tis, D, alpha_max=float(a["alpha_max"]))
    lin = _linear_vars(r)
    step = float(a["ramp_step"])
    n_below = round(float(a["below"]) / step)
    n_above = round(float(a["above"]) / step)
    dalpha = step * np.arange(-n_below, n_above + 1)
    nan = np.full(dalpha.size, np.nan)
    if not math.isfinite(r.alpha_lin):  # not stabilised below alpha_max
        return lin.assign(alpha_c=math.nan, alpha_c_status="skipped", alpha_off=math.nan, alpha_on=math.nan,
                          alpha_off_censored=0, fo_down=("dalpha", nan), fo_up=("dalpha", nan)
                          ).assign_coords(dalpha=dalpha)
    a_lin = r.alpha_lin
    bis = critical_gain_bisection(tis, cfg, a_lin, float(a["alpha_max"]), tol, k=int(a["k"]), p_th=p_th)
    gains = np.maximum(a_lin + dalpha, 0.0)
    ramp_cfg = cfg.replace(integration=IntegrationParams(dt=float(a["dt"]), steps=int(a["ramp_steps"])))
    # down from quiescence: the fixed point at the top gain, nudged 1e-6 so an instability can grow
    top = lattice_fixed_point(tis, D, float(gains[-1]))
    rng = np.random.default_rng(int(a["seed"]) + 7919 * int(a["m"]))
    s0 = top.state.copy()
    s0[0] += 1e-6 * rng.uniform(-1.0, 1.0, size=s0[0].shape)
    fo_down_rev, bottom = _ramp(tis, ramp_cfg, gains[::-1], s0, p_th)
    fo_down = fo_down_rev[::-1]
    # establish the oscillation at the bottom gain (unstable quiescent state), then ramp up
    est = simulate(cfg, tissues=Tissue(tis.n_p, tis.ctrl, bottom), schedules=Constant(float(gains[0])),
                   member_ids=[0], p_th=p_th)
    osc = np.stack([est[v].values[0] for v in ("V", "g", "Vp", "mu")])
    fo_up, _ = _ramp(tis, ramp_cfg, gains, osc, p_th)
    dead = np.flatnonzero(fo_up == 0)
    alpha_off = float(gains[dead[0]]) if dead.size else math.nan
    on = np.flatnonzero(fo_down_rev > 0)
    alpha_on = float(gains[::-1][on[0]]) if on.size else math.nan
    return lin.assign(
        alpha_c=((), bis.alpha_c, {"long_name": "simulated critical gain from the paper's initial state",
                                   "tol": tol}),
        alpha_c_status=((), bis.status),
        alpha_off=((), alpha_off, {"long_name": "gain where an established oscillation dies (ramp up)"}),
        alpha_on=((), alpha_on, {"long_name": "first oscillating gain of the ramp down from quiescence"}),
        alpha_off_censored=((), int(not dead.size)),
        fo_up=(("dalpha",), fo_up, {"long_name": "f_o, ramp up from an oscillation"}),
        fo_down=(("dalpha",), fo_down, {"long_name": "f_o, ramp down from quiescence"}),
        fo_est=((), float(est["f_o"].values[0]), {"long_name": "f_o of the established oscillation"}),
        gains=(("dalpha",), gains),
    ).assign_coords(dalpha=dalpha)


def _task_args(sc: Scale, D: float, nc: float, m: int) -> dict:
    return {"L": sc.L, "D": float(D), "nc": float(nc), "m": int(m), "seed": sc.seed, "steps": sc.steps,
            "ramp_steps": sc.ramp_steps, "dt": sc.dt, "tol": sc.tol, "k": sc.k, "alpha_max": sc.alpha_max,
            "p_th": sc.p_th, "ramp_step": sc.ramp_step, "below": sc.below, "above": sc.above}


def _grid(results, Ds, ncs, M) -> xr.Dataset:
    it = iter(results)
    rows = [[xr.concat([next(it) for _ in range(M)], dim="realisation") for _ in ncs] for _ in Ds]
    ds = xr.concat([xr.concat(r, dim="nc") for r in rows], dim="D")
    return ds.assign_coords(D=list(Ds), nc=list(ncs), realisation=np.arange(M))


def window_sweep(profile: Profile, ctx: RunContext, D_values=None, nc_values=None) -> xr.Dataset:
    """:func:`window_task` over the profile's (D, n_c, realisation) grid, with window statistics.

    Returns
    -------
    xarray.Dataset
        dims (D, nc, realisation[, dalpha]); plus ``window`` = alpha_off - alpha_lin,
        ``window_c`` = alpha_c - alpha_lin, ``window_resolution`` (the smallest window the ramp's
        run length resolves, see the code), ``has_window`` (window > max(tol, resolution), or the
        oscillation survived the whole ramp) and their counts over realisations (``n_window``,
        ``window_mean``, ``window_max``).
    """
    from ..runtime import Task, run_tasks

    sc = scale(profile)
    Ds = tuple(sc.D_values if D_values is None else D_values)
    ncs = tuple(sc.nc_values if nc_values is None else nc_values)
    tasks = [Task(window_task, _task_args(sc, D, nc, m), name=f"bistable D={D} nc={nc} m={m}")
             for D in Ds for nc in ncs for m in range(sc.M)]
    ds = _grid(run_tasks(tasks, ctx, label="bistable window"), Ds, ncs, sc.M)
    ds.attrs = {"profile": profile.name, **{k: (str(v) if isinstance(v, tuple) else v) for k, v in asdict(sc).items()}}
    w = ds["alpha_off"] - ds["alpha_lin"]
    wc = ds["alpha_c"] - ds["alpha_lin"]
    # the width a ramp of ramp_steps per gain can resolve: at alpha_lin + w the slowest mode decays
    # at |slope| w, and an oscillation of amplitude ~0.1 must lose ln(0.1 / sqrt(p_th)) = 3.4
    # e-folds within the first half of the run (f_o is measured on the second half) to read f_o = 0
    t_half = 0.5 * sc.ramp_steps * sc.dt
    w_res = np.log(0.1 / np.sqrt(sc.p_th)) / (np.abs(ds["slope_lin"]) * t_half)
    has = (w > np.maximum(sc.tol, w_res)) | (ds["alpha_off_censored"] == 1)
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
