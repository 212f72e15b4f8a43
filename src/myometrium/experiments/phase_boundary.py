"""Fig. 2a, 2b and SI Figs. A3-A7: the static phase boundary alpha_c(D, n_c), its variability,
the largest-cluster analysis and alpha_50 against the two-cell mean field.

One task per (D, n_c, realisation) (:func:`realisation_task`): bisection for alpha_c on the
realisation's own tissue, f_o(alpha) on the common alpha grid below alpha_c with the logistic fit
(alpha_50), and the S_max descriptors of the tissue. A killed sweep resumes from the result store.
:func:`boundary` is the public entry other experiments use for alpha_c(n_c; D).

Scales (``Profile``):

* ``tiny``: L = 8, 2 realisations, 3,000 steps (300 time units) -- seconds, for CI.
* ``quick``: L = 20, M = 4, n_c in {0.1, 0.2, 0.3, 0.5, 0.7, 0.9}, T = 6,000 steps (600 time
  units, T_eq = 300), bisection tol 0.01, f_o grid step 0.02 (0.05, 0.1 above 0.3, 1): the whole
  set of these figures in a few minutes on 2 cores. At n_c = 0.2 S_max has ~10-30 sites, well
  inside a 20 x 20 torus; T = 600 covers ~15 oscillation periods (period ~40) and the settling of
  all but the slowest near-critical runs.
* ``paper``: L = 64, M = 10, n_c = 0.1 .. 0.9, T = 2^15 time units = 327,680 steps at dt = 0.1.

Cost (on a shared 2-core machine, load average ~8-10 from other jobs):
the engine ran 1.7-1.9e7 site-steps/s on one thread at L = 64 (3.0e7 on two). A task makes
~17 bisection runs (tol 0.005 from [0, 2], k = 3) plus f_o runs on the grid below alpha_c. With
early stopping a settled run ends after ~4-6 blocks (absolute time, independent of T), an
oscillating one one block after T_eq (= T/2), and only runs with 0 < f_o < 1 or slow near-critical
relaxation go to T. Measured cost fraction (site-steps with / without early stopping): 0.79 for the
quick sweep (T = 6,000), 0.73 at L = 24, T = 8,000 and 0.55 at T = 32,000 (one realisation,
D = 1, n_c = 0.5); the quick sweep's mix (per task 6.4 settled, 12.5 oscillating, 6.7 full-length
runs) extrapolates to ~0.5 at T = 327,680. Paper-scale Fig. 2a (270 tasks x ~32 runs x 1.34e9
site-steps x 0.5, plus the p_th runs) is ~6.5e12 site-steps: ~60 h at 3e7 site-steps/s, ~12 h
at 1.5e8; without early stopping about twice that.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2a-b; SI A2 and Figs. A3-A7.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..analysis.cluster_graph import cluster_stats, regression_stats
from ..analysis.linear_stability import linear_critical_gain
from ..analysis.phase_boundary import (
    DEFAULT_P_TH,
    Evaluator,
    Request,
    alpha50_pooled,
    bisection_plan,
    critical_gain_bisection,
    drive,
    fit_logistic,
    from_linear_plan,
    run_gains_batched,
)
from ..errors import ParameterError
from ..observers import MemoryRecorder
from ..params import Constant, IntegrationParams, SimulationConfig, TissueParams
from .base import FigureSpec, Profile, RunContext, lazy, realisation, run

__all__ = [
    "FIGURES",
    "Scale",
    "boundary",
    "pth_task",
    "realisation_task",
    "scale",
    "sweep",
    "trajectory_task",
]


@dataclass(frozen=True)
class Scale:
    """The sizes of one profile (all of it enters the task keys)."""

    L: int
    D_values: tuple[float, ...]
    nc_values: tuple[float, ...]
    M: int
    steps: int
    dt: float = 0.1
    tol: float = 5e-3
    k: int = 3
    alpha_max: float = 2.0
    grid_step: float = 0.01
    p_th: float = DEFAULT_P_TH
    pth_values: tuple[float, ...] = (1e-9, 1e-7, 1e-5, 1e-3)
    pth_nc: tuple[float, ...] = (0.2, 0.7)
    #: run lengths (multiples of ``steps``) of the p_th robustness check: near alpha_c the lattice
    #: relaxes slowly, so alpha_c(p_th) spreads by ~ log(p_th ratio) / (decay-rate slope x T_eq);
    #: two lengths show that the spread shrinks as 1/T
    pth_T_factors: tuple[int, ...] = (1,)
    seed: int = 20260101
    #: the bisection's bracket: "linear" starts it at alpha_lin (linear stability, tolerance
    #: ``tol_lin``), see :func:`~myometrium.analysis.phase_boundary.critical_gain_from_linear`;
    #: "full" k-sections [0, alpha_max]. Both give the smallest gain with f_o = 0 of a final
    #: bracket of width <= tol that oscillates at its lower end.
    bracket: str = "linear"
    tol_lin: float = 1e-4
    #: f_o(alpha) grid points are run from alpha_c downward, ``fo_batch`` gains per call; after
    #: ``fo_saturate`` consecutive gains with f_o = 1 (every site proven oscillating) the lower grid
    #: points are set to 1 without being run (``fo_run`` = 2). Lowering the gain weakens control at
    #: every site, and f_o(alpha) was non-increasing on every fully simulated scan (the tests check
    #: the saturated points against simulation on small lattices). 0: run the whole grid.
    fo_saturate: int = 2
    fo_batch: int = 2


def scale(profile: Profile) -> Scale:
    """The :class:`Scale` of ``profile`` (see the module docstring)."""
    return profile.pick(
        Scale(L=8, D_values=(0.5, 1.0), nc_values=(0.2, 0.7), M=2, steps=3000, tol=0.05, k=3,
              grid_step=0.05, pth_values=(1e-7, 1e-3), pth_nc=(0.7,)),
        Scale(L=20, D_values=(0.5, 0.7, 1.0), nc_values=(0.1, 0.2, 0.3, 0.5, 0.7, 0.9), M=4,
              steps=6000, tol=0.01, k=3, grid_step=0.02, pth_nc=(0.5,), pth_T_factors=(1, 4)),
        Scale(L=64, D_values=(0.5, 0.7, 1.0), nc_values=tuple(np.round(np.arange(0.1, 0.95, 0.1), 2)),
              M=10, steps=327_680, tol=5e-3, k=3, grid_step=0.02),
    )


def _config(a: dict) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
        integration=IntegrationParams(dt=float(a["dt"]), steps=int(a["steps"])),
        seed=int(a["seed"]),
    )


def _tissue(a: dict, cfg: SimulationConfig):
    # realisation m of the sweep; the same m gives the same tissue at every D (common random numbers)
    return realisation(cfg.tissue, a["seed"], a["m"])


def _task_args(sc: Scale, D: float, nc: float, m: int) -> dict:
    return {"L": sc.L, "D": float(D), "nc": float(nc), "m": int(m), "steps": sc.steps, "dt": sc.dt,
            "tol": sc.tol, "k": sc.k, "alpha_max": sc.alpha_max, "grid_step": sc.grid_step,
            "p_th": sc.p_th, "seed": sc.seed, "bracket": sc.bracket, "tol_lin": sc.tol_lin,
            "fo_saturate": sc.fo_saturate, "fo_batch": sc.fo_batch}


def alpha_grid(alpha_max: float, step: float) -> np.ndarray:
    """The common alpha grid of the f_o(alpha) curves: spacing ``step`` on [0, 0.3), 2.5 step on
    [0.3, 1) and 5 step on [1, alpha_max] -- roughly constant relative resolution, since alpha_c
    ranges from ~0.1 (high n_c) to ~1 (low n_c) and the f_o transition width scales with it."""
    parts = [np.arange(0.0, min(0.3, alpha_max), step)]
    if alpha_max > 0.3:
        parts.append(np.arange(0.3, min(1.0, alpha_max), 2.5 * step))
    if alpha_max > 1.0:
        parts.append(np.arange(1.0, alpha_max + 1e-9, 5 * step))
    return np.unique(np.round(np.concatenate(parts), 10))


def _linear(a: dict, tis):
    """alpha_lin of the realisation: (LinearBoundary or None, alpha_lin); given in ``a["alpha_lin"]``
    or computed (``a["bracket"] == "linear"``); (None, NaN) for the full bracket."""
    bracket = a.get("bracket", "full")
    if bracket not in ("full", "linear"):
        raise ParameterError("bracket", "'full' or 'linear'", bracket)
    if bracket == "full":
        return None, math.nan
    if "alpha_lin" in a:  # computed by the caller (NaN: not stabilised below alpha_max)
        return None, float(a["alpha_lin"])
    lin = linear_critical_gain(tis, float(a["D"]), alpha_max=float(a["alpha_max"]), tol=float(a["tol_lin"]))
    return lin, lin.alpha_lin


def _fo_plan(a: dict, alphas: np.ndarray):
    """f_o and mu_bar on ``alphas`` (ascending, all below alpha_c) as a plan: run from the top down
    in batches of ``a["fo_batch"]``, with the saturation rule of :class:`Scale` (``fo_saturate``)."""
    n = alphas.size
    fo, mu, run = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=np.int8)
    sat, batch = int(a.get("fo_saturate", 0)), int(a.get("fo_batch", 16))
    order = np.arange(n)[::-1]
    ones = 0
    for i in range(0, n, batch):
        idx = order[i:i + batch]
        c = yield Request(alphas[idx], "all")
        fo[idx], mu[idx], run[idx] = c["f_o"].values, c["mu_bar"].values, 1
        for v in c["f_o"].values:  # in descending alpha
            ones = ones + 1 if v == 1.0 else 0
        if sat and ones >= sat and i + batch < n:
            rest = order[i + batch:]
            fo[rest], run[rest] = 1.0, 2
            break
    return fo, mu, run


def _counted(plan, count: list):
    """``plan``, counting the gains it requests in ``count[0]``."""
    try:
        req = next(plan)
        while True:
            count[0] += req.alphas.size
            req = plan.send((yield req))
    except StopIteration as stop:
        return stop.value


def _realisation_plan(a: dict, a_lin: float):
    """The whole of one realisation's simulations as a plan: the alpha_c search (from alpha_lin
    when it is finite, else the k-section on [alpha_lo, alpha_max]), then the f_o grid below
    alpha_c. Returns (PlanResult, number of bisection gains, grid, fo, mu, fo_run)."""
    hi, tol, k = float(a["alpha_max"]), float(a["tol"]), int(a["k"])
    n_bis = [0]
    if math.isfinite(a_lin) and a_lin < hi:
        res = yield from _counted(from_linear_plan(a_lin, hi, tol, k), n_bis)
    else:  # full bracket, or linearly unstable up to alpha_max: the k-section confirms no gain suppresses it
        lo = float(a.get("alpha_lo", 0.0)) if a.get("bracket", "full") == "full" else 0.0
        res = yield from _counted(bisection_plan(lo, hi, tol, k), n_bis)
    grid = alpha_grid(hi, float(a["grid_step"]))
    ac = res.alpha_c
    # the grid spans [0, alpha_c) (SI A2); a realisation no gain suppresses has no alpha_50 here
    below = grid < ac if math.isfinite(ac) else np.zeros(grid.size, dtype=bool)
    fo = np.where(below, np.nan, 0.0) if math.isfinite(ac) else np.full(grid.size, np.nan)
    mu = np.full(grid.size, np.nan)
    fo_run = np.zeros(grid.size, dtype=np.int8)
    if below.any():
        fo[below], mu[below], fo_run[below] = yield from _fo_plan(a, grid[below])
    return res, n_bis[0], grid, fo, mu, fo_run


def _realisation_dataset(a: dict, tis, cfg, out, evals: list, site_steps: int, wall: float, lin) -> xr.Dataset:
    res, n_runs_bis, grid, fo, mu, fo_run = out
    ac = res.alpha_c
    run_mask = fo_run == 1
    verdicts = np.asarray([e[2] for e in evals])
    done = np.asarray([e[3] for e in evals])
    steps = cfg.integration.steps
    # cost model inputs for extrapolating the early-stopping savings to other T (see benchmarks)
    n_set = int((verdicts == 1).sum())
    n_osc = int((verdicts == 2).sum())
    n_full = int((verdicts == 0).sum())
    settle_steps = float(done[verdicts == 1].mean()) if n_set else math.nan
    osc_after_teq = float((done[verdicts == 2] - cfg.integration.t_eq).mean()) if n_osc else math.nan
    a50, s, _, _ = fit_logistic(grid, fo)
    cl = cluster_stats(tis.controlled, tis.n_p)
    full = (n_runs_bis + int(run_mask.sum())) * steps * cfg.tissue.L ** 2
    ds = xr.Dataset(
        {
            "alpha_c": ((), ac, {"long_name": "critical gain: smallest alpha with f_o = 0",
                                 "tol": float(a["tol"])}),
            "alpha_c_lo": ((), res.bracket[0], {"long_name": "largest oscillating gain of the final bracket"}),
            "suppressible": ((), int(res.status != "none")),
            "f_o": (("alpha",), fo, {"long_name": "fraction of oscillating sites"}),
            "fo_run": (("alpha",), fo_run, {"long_name": "1: simulated, 0: set to 0 above alpha_c, "
                                                          "2: set to 1 below fo_saturate gains with f_o = 1"}),
            "mu_bar": (("alpha",), mu),
            "alpha_50": ((), a50, {"long_name": "logistic inflection of f_o(alpha)"}),
            "s": ((), s, {"long_name": "logistic slope"}),
            "smax_size": ((), cl["size"]),
            "smax_diameter": ((), cl["diameter"]),
            "smax_lambda2": ((), cl["lambda2"]),
            "u_fraction": ((), cl["u_fraction"]),
            "site_steps": ((), site_steps, {"long_name": "site-steps integrated (early stopping on)"}),
            "site_steps_full": ((), full, {"long_name": "site-steps the same runs take without early stopping"}),
            "wall_s": ((), wall),
            "n_eval_settled": ((), n_set, {"long_name": "runs stopped early as settled"}),
            "n_eval_oscillating": ((), n_osc, {"long_name": "runs stopped early as oscillating"}),
            "n_eval_full": ((), n_full, {"long_name": "runs that went to T"}),
            "settle_step_mean": ((), settle_steps, {"long_name": "mean step of the settled decisions"}),
            "osc_after_teq_mean": ((), osc_after_teq, {"long_name": "mean steps after T_eq of the oscillating decisions"}),
            "bisection_rounds": ((), res.rounds),
        },
        coords={"alpha": grid},
        attrs={"args": str(a)},
    )
    if lin is not None:
        ds = ds.merge(lin.to_dataset())
    return ds


def realisation_task(a: dict) -> xr.Dataset:
    """alpha_c, f_o(alpha) (grid below alpha_c), alpha_50 and S_max descriptors of one realisation.

    ``a``: L, D, nc, m (realisation index), steps, dt, tol, k, alpha_max, grid_step, p_th, seed;
    optional bracket ("full" default, or "linear" with tol_lin, or with alpha_lin given),
    fo_saturate, fo_batch (see :class:`Scale`).
    Grid points at or above alpha_c are set to f_o = 0 without being run (``fo_run`` 0): the
    bisection found f_o(alpha_c) = 0 and f_o(alpha) is non-increasing on every scan we made
    (tests/test_phase_boundary.py checks the bisection against a brute-force scan).
    """
    cfg = _config(a)
    tis = _tissue(a, cfg)
    t0 = time.perf_counter()
    lin, a_lin = _linear(a, tis)
    ev = Evaluator(tis, cfg, float(a["p_th"]))
    out = drive(_realisation_plan(a, a_lin), ev)
    return _realisation_dataset(a, tis, cfg, out, ev.evals, ev.site_steps, time.perf_counter() - t0 - (
        lin.wall_s if lin is not None else 0.0), lin)


def realisations_task(a: dict) -> xr.Dataset:
    """:func:`realisation_task` for the realisations ``a["ms"]`` of one (L, D, n_c), their
    simulations batched: every round, the gains all their searches ask for run as one simulate call
    per early-stop mode (at most ``a["max_members"]`` members each, on ``a["backend"]``), so that
    tens of realisations fill a GPU. The requests are those of the per-realisation task, and a
    member's run does not depend on its batch, so on the CPU the results are the same bits as
    :func:`realisation_task`'s (test); on the GPU they agree to its tolerance.
    ``a["alpha_lin"]`` (optional) is a list, one per realisation. Returns the realisations'
    Datasets along ``realisation`` (coordinate ``a["ms"]``)."""
    ms = [int(m) for m in a["ms"]]
    lins = a.get("alpha_lin")
    per = [{**{k: v for k, v in a.items() if k not in ("ms", "alpha_lin", "max_members", "backend")}, "m": m,
            **({"alpha_lin": float(lins[i])} if lins is not None else {})} for i, m in enumerate(ms)]
    cfg = _config(per[0])
    tissues = [_tissue(p, cfg) for p in per]
    t0 = time.perf_counter()
    lin = [_linear(p, t) for p, t in zip(per, tissues)]
    evs = [Evaluator(t, cfg, float(a["p_th"])) for t in tissues]
    plans = [_realisation_plan(p, al) for p, (_, al) in zip(per, lin)]
    pending, done = {}, {}
    for i, pl in enumerate(plans):
        pending[i] = next(pl)
    while pending:
        for mode in ("any", "all"):
            ask = [i for i, r in pending.items() if r.mode == mode]
            if not ask:
                continue
            items = [(tissues[i], float(g)) for i in ask for g in pending[i].alphas]
            res = run_gains_batched(items, cfg, p_th=float(a["p_th"]), early_stop=mode,
                                    max_members=int(a.get("max_members", 64)), backend=str(a.get("backend", "auto")))
            pos = 0
            for i in ask:
                req = pending.pop(i)
                n = req.alphas.size
                r = res.isel(alpha=slice(pos, pos + n))
                pos += n
                evs[i].record(req, r)
                try:
                    pending[i] = plans[i].send(r)
                except StopIteration as stop:
                    done[i] = stop.value
    wall = (time.perf_counter() - t0) / len(ms)
    return xr.concat([_realisation_dataset(per[i], tissues[i], cfg, done[i], evs[i].evals, evs[i].site_steps, wall,
                                           lin[i][0]) for i in range(len(ms))],
                     dim="realisation").assign_coords(realisation=ms)


def pth_task(a: dict) -> xr.Dataset:
    """alpha_c of one realisation for each p_th in ``a["pth_values"]`` (robustness footnote)."""
    cfg = _config(a)
    tis = _tissue(a, cfg)
    vals = [float(p) for p in a["pth_values"]]
    ac = [critical_gain_bisection(tis, cfg, 0.0, float(a["alpha_max"]), float(a["tol"]), k=int(a["k"]),
                                  p_th=p).alpha_c for p in vals]
    return xr.Dataset({"alpha_c_pth": (("p_th",), np.asarray(ac))}, coords={"p_th": vals})


def trajectory_task(a: dict) -> xr.Dataset:
    """Fig. 2b: V(t) of sample cells at alpha = 0, just below alpha_c and above alpha_c.

    Sites: the highest-power site of the almost-controlled lattice, one more uncontrolled and two
    controlled sites at random.

    The "almost controlled" gain is the largest oscillating gain of the bisection's final bracket,
    found with the finer tolerance ``a["tol_2b"]`` (alpha_c - tol_2b < alpha < alpha_c), so that
    f_o is just above 0 when the transition is continuous; "fully controlled" is
    ``a["above"]`` x alpha_c.
    """
    cfg = _config(a)
    tis = _tissue(a, cfg)
    res = critical_gain_bisection(tis, cfg, 0.0, float(a["alpha_max"]), float(a["tol_2b"]), k=int(a["k"]))
    if not math.isfinite(res.alpha_c):
        raise ParameterError("nc", "a coverage at which some alpha <= alpha_max suppresses oscillation", a["nc"])
    gains = [0.0, res.bracket[0], float(a["above"]) * res.alpha_c]
    ctrl = np.flatnonzero(tis.controlled.ravel())
    free = np.flatnonzero(~tis.controlled.ravel())
    from ..engine import simulate

    # sample sites: the strongest oscillator of the almost-controlled lattice (a first, unrecorded
    # run finds it), one more uncontrolled and two controlled sites at random
    pre = simulate(cfg, tissues=tis, schedules=Constant(gains[1]), member_ids=[0], p_th=float(a["p_th"]))
    hot = int(np.argmax(pre["power"].values[0].ravel()))
    rng = np.random.default_rng(int(a["seed"]))
    free = free[free != hot]
    ctrl = ctrl[ctrl != hot]
    sites = np.sort(np.concatenate([[hot], rng.choice(ctrl, 2, replace=False), rng.choice(free, 1, replace=False)]))
    rec = MemoryRecorder(("V",), stride=int(a["stride"]), sites=sites.tolist())

    ds = simulate(cfg, tissues=tis, schedules=[Constant(g) for g in gains], member_ids=[0, 1, 2],
                  observers=[rec], p_th=float(a["p_th"]))
    case = ["uncontrolled", "almost controlled", "fully controlled"]
    return xr.Dataset(
        {
            "V": (("case", "time", "site"), ds["rec_V"].values, {"long_name": "membrane potential"}),
            "site_controlled": (("site",), tis.controlled.ravel()[sites].astype(np.int8)),
            "f_o": (("case",), ds["f_o"].values),
            "alpha": (("case",), np.asarray(gains)),
            "alpha_c": ((), res.alpha_c),
        },
        coords={"case": case, "time": ds["time"].values, "site": sites},
        attrs={"D": float(a["D"]), "nc": float(a["nc"]), "L": int(a["L"])},
    )


# --------------------------------------------------------------------------- sweeps


def sweep(profile: Profile, ctx: RunContext, D_values=None, nc_values=None) -> xr.Dataset:
    """The (D, n_c, realisation) sweep of :func:`realisation_task`, one task each.

    Returns
    -------
    xarray.Dataset
        dims (D, nc, realisation[, alpha]): ``alpha_c``, ``f_o``, ``alpha_50``, ``s``, S_max
        descriptors, cost counters; plus ``alpha_c_mean``/``alpha_c_sd``/``alpha_c_cv``,
        ``alpha_50_mean``/``alpha_50_sd``/``alpha_50_cv`` and ``n_suppressed`` over (D, nc).
    """
    from ..runtime import Task

    sc = scale(profile)
    Ds = tuple(sc.D_values if D_values is None else D_values)
    ncs = tuple(sc.nc_values if nc_values is None else nc_values)
    device = ctx.extra.get("device")
    if device is None and sc.bracket == "linear":  # automatic: the GPU where one is present and fills
        from ..backends import CUDA_MIN_SITES, gpu_present

        if 2 * sc.M * len(ncs) * sc.L ** 2 >= CUDA_MIN_SITES and gpu_present():
            device = "cuda"
    if device == "cuda" or ctx.extra.get("pb_batch"):
        res = _batched(sc, ctx, Ds, ncs, "cuda" if device == "cuda" else "auto")
    else:
        tasks = [Task(realisation_task, _task_args(sc, D, nc, m), name=f"pb D={D} nc={nc} m={m}")
                 for D in Ds for nc in ncs for m in range(sc.M)]
        res = run(tasks, ctx, "phase boundary")
    it = iter(res)
    rows = [[xr.concat([next(it) for _ in range(sc.M)], dim="realisation") for _ in ncs] for _ in Ds]
    ds = xr.concat([xr.concat(r, dim="nc") for r in rows], dim="D")
    ds = ds.assign_coords(D=list(Ds), nc=list(ncs), realisation=np.arange(sc.M))
    ds.attrs = {"profile": profile.name, **{k: (str(v) if isinstance(v, tuple) else v) for k, v in asdict(sc).items()}}
    return _summaries(ds)


def _batched(sc: Scale, ctx: RunContext, Ds, ncs, backend: str) -> list[xr.Dataset]:
    """The sweep's realisations with their simulations batched (:func:`realisations_task`, one
    task per (D, n_c)), for a GPU: alpha_lin first, one task per realisation through the executor
    (it runs on the CPU), then the batched searches; the results are the per-realisation ones."""
    import dataclasses

    from ..runtime import Task
    from .bistable import linear_task

    if sc.bracket != "linear":
        raise ParameterError("bracket", "'linear' for the batched sweep", sc.bracket)
    keys = [(D, nc, m) for D in Ds for nc in ncs for m in range(sc.M)]
    lin = run([Task(linear_task, {"L": sc.L, "D": float(D), "nc": float(nc), "m": m, "seed": sc.seed,
                                  "alpha_max": sc.alpha_max, "tol_lin": sc.tol_lin},
                    name=f"alpha_lin D={D} nc={nc} m={m}") for D, nc, m in keys], ctx, "alpha_lin")
    lin = dict(zip(keys, lin))
    tasks = []
    for D in Ds:
        for nc in ncs:
            a = _task_args(sc, D, nc, 0)
            a.pop("m")
            a.update(ms=list(range(sc.M)), alpha_lin=[float(lin[D, nc, m]["alpha_lin"]) for m in range(sc.M)],
                     backend=backend, max_members=256 if backend == "cuda" else 32)
            tasks.append(Task(realisations_task, a, name=f"pb D={D} nc={nc} x{sc.M}"))
    one = dataclasses.replace(ctx, workers=1) if backend == "cuda" else ctx
    out = []
    for t, ds in zip(tasks, run(tasks, one, "phase boundary (batched)")):
        D, nc = t.args["D"], t.args["nc"]
        out += [ds.isel(realisation=m).drop_vars("realisation").merge(lin[D, nc, m]) for m in range(sc.M)]
    return out


def _summaries(ds: xr.Dataset) -> xr.Dataset:
    ac = ds["alpha_c"]
    n_ok = np.isfinite(ac).sum("realisation")
    mean = ac.mean("realisation", skipna=True)
    sd = ac.std("realisation", ddof=1, skipna=True)
    a50 = ds["alpha_50"]
    m50 = a50.mean("realisation", skipna=True)
    s50 = a50.std("realisation", ddof=1, skipna=True)
    return ds.assign(
        n_suppressed=n_ok,
        alpha_c_mean=mean.where(n_ok > 0),
        alpha_c_sd=sd.where(n_ok > 1),
        alpha_c_cv=(sd / mean).where(n_ok > 1),
        alpha_50_mean=m50,
        alpha_50_sd=s50,
        alpha_50_cv=s50 / m50,
    )


def boundary(profile: Profile, ctx: RunContext, D: float = 1.0) -> xr.Dataset:
    """alpha_c(n_c; D): per-realisation critical gains over the profile's n_c grid at one D.

    Shares its tasks (and so its stored results) with Fig. 2a.

    Returns
    -------
    xarray.Dataset
        ``alpha_c`` (realisation, nc), ``alpha_c_mean`` (nc), ``alpha_c_sd`` (nc),
        ``n_suppressed`` (nc), ``alpha_c_lo`` (realisation, nc); attrs D, L, steps, tol.
    """
    ds = sweep(profile, ctx, D_values=(float(D),)).isel(D=0)
    out = ds[["alpha_c", "alpha_c_lo", "alpha_c_mean", "alpha_c_sd", "n_suppressed"]]
    out = out.transpose("realisation", "nc")
    out.attrs = {"D": float(D), "L": ds.attrs["L"], "steps": ds.attrs["steps"], "tol": ds.attrs["tol"],
                 "profile": profile.name}
    return out


def _pth_sweep(profile: Profile, ctx: RunContext) -> xr.Dataset:
    from ..runtime import Task

    sc = scale(profile)
    tasks = []
    for fac in sc.pth_T_factors:
        for nc in sc.pth_nc:
            for m in range(sc.M):
                a = _task_args(sc, 1.0, nc, m)
                a["pth_values"] = list(sc.pth_values)
                a["steps"] = int(sc.steps * fac)
                tasks.append(Task(pth_task, a, name=f"p_th T={a['steps']} nc={nc} m={m}"))
    res = run(tasks, ctx, "p_th robustness")
    it = iter(res)
    per_T = [xr.concat([xr.concat([next(it) for _ in range(sc.M)], dim="realisation") for _ in sc.pth_nc],
                       dim="pth_nc") for _ in sc.pth_T_factors]
    return xr.concat(per_T, dim="pth_T").assign_coords(
        pth_nc=list(sc.pth_nc), pth_T=[int(sc.steps * f) for f in sc.pth_T_factors])


def _meanfield(ds: xr.Dataset) -> xr.Dataset:
    from ..analysis.meanfield import alpha_c_two_cell

    D, nc = ds["D"].values, ds["nc"].values
    out = {}
    for n_p in (0.7, 1.0):
        out[f"alpha_c_2cell_np{n_p:g}"] = (("D", "nc"), np.array(
            [[alpha_c_two_cell(float(d), float(n), n_p=n_p) for n in nc] for d in D]))
    return xr.Dataset(out, coords={"D": D, "nc": nc})


# --------------------------------------------------------------------------- figure computes


def compute_2a(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 2a (and A3-A6, which read the same sweep), plus the p_th robustness runs."""
    ds = sweep(profile, ctx)
    pth = _pth_sweep(profile, ctx)
    return ds.assign(alpha_c_pth=pth["alpha_c_pth"])


def compute_2b(profile: Profile, ctx: RunContext) -> xr.Dataset:
    from ..runtime import Task

    sc = scale(profile)
    a = _task_args(sc, 1.0, 0.5, 0)
    # longer runs than the sweep, so that the "almost controlled" lattice shows its persistent
    # residual oscillation rather than a slowly decaying near-critical transient
    steps = profile.pick(3000, 30_000, 327_680)
    a.update(above=1.5, steps=steps, stride=max(5, steps // 4000), tol_2b=sc.tol / 8, sites="hottest+3")
    return run([Task(trajectory_task, a, name="fig 2b trajectories")], ctx, "fig 2b")[0]


def compute_a4(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """alpha_c against diam(S_max) (and lambda_2) at D = 1 for n_c = 0.2 and 0.7 (Fig. A4)."""
    ds = sweep(profile, ctx, D_values=(1.0,), nc_values=(0.2, 0.7)).isel(D=0)
    stats = {}
    for pred in ("smax_diameter", "smax_lambda2", "smax_size"):
        for key in ("slope", "intercept", "r2", "spearman_rho", "spearman_p"):
            stats[f"{pred}_{key}"] = ("nc", [regression_stats(ds[pred].sel(nc=n).values,
                                                              ds["alpha_c"].sel(nc=n).values)[key]
                                             for n in ds["nc"].values])
    return ds.assign(**stats)


def compute_a6(profile: Profile, ctx: RunContext) -> xr.Dataset:
    ds = sweep(profile, ctx)
    return ds.merge(_meanfield(ds))


def compute_a7(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Pooled f_o(alpha) at D = 1, n_c = 0.7 with alpha_50^pool and alpha_c^(2cell) (Fig. A7)."""
    ds = sweep(profile, ctx, D_values=(1.0,), nc_values=(0.7,)).isel(D=0, nc=0)
    pool = alpha50_pooled(ds["f_o"], dim="realisation")
    from ..analysis.meanfield import alpha_c_two_cell

    out = xr.Dataset(
        {"f_o": ds["f_o"], "alpha_50": ds["alpha_50"], "alpha_c": ds["alpha_c"],
         "f_mean": pool["f_mean"], "f_sd": pool["f_sd"],
         "alpha_50_pooled": pool["alpha_50"], "s_pooled": pool["s"],
         "alpha_c_2cell_np0.7": alpha_c_two_cell(1.0, 0.7, n_p=0.7),
         "alpha_c_2cell_np1": alpha_c_two_cell(1.0, 0.7, n_p=1.0)},
        attrs=dict(ds.attrs, D=1.0, nc_value=0.7),
    )
    return out


def fully_suppressed(ds: xr.Dataset) -> xr.DataArray:
    """(D, nc) mask of a Fig. 2a Dataset: every realisation suppressible (the curve is drawn there)."""
    return ds["n_suppressed"] == ds.sizes["realisation"]


def _plot(name):
    return lazy("plotting.phase_boundary", name)


def _claims(name):
    return lazy("claims.phase_boundary", name)


FIGURES = {
    "2a": FigureSpec("2a", "Phase boundary alpha_c(n_c) for D in {0.5, 0.7, 1.0} (mean +- SD)",
                     compute_2a, _plot("plot_2a"), _claims("claims_2a")),
    "2b": FigureSpec("2b", "V(t) of sample cells: uncontrolled, almost controlled, fully controlled",
                     compute_2b, _plot("plot_2b"), _claims("claims_2b")),
    "A3": FigureSpec("A3", "CV(alpha_c) against n_c", sweep, _plot("plot_a3"), _claims("claims_A3"),
                     depends=("2a",)),
    "A4": FigureSpec("A4", "alpha_c against diam(S_max) at n_c = 0.2 and 0.7 (D = 1)", compute_a4,
                     _plot("plot_a4"), _claims("claims_A4"), depends=("2a",)),
    "A5": FigureSpec("A5", "CV(alpha_50) against n_c", sweep, _plot("plot_a5"), _claims("claims_A5"),
                     depends=("2a",)),
    "A6": FigureSpec("A6", "alpha_50 against the two-cell mean-field threshold", compute_a6,
                     _plot("plot_a6"), _claims("claims_A6"), depends=("2a",)),
    "A7": FigureSpec("A7", "Pooled f_o(alpha) at D = 1, n_c = 0.7 with alpha_50^pool and alpha_c^(2cell)",
                     compute_a7, _plot("plot_a7"), _claims("claims_A7"), depends=("2a",)),
}
