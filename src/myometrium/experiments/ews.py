"""Fig. 5 and Fig. A8: the early-warning sentinel evaluated as a binary classifier.

For each n_c (D = 1) two ensembles of trajectories are simulated (SI, "Adiabatic time-series
generation"): the *transition* class ramps alpha from alpha_c + 0.2 down to alpha_c, the *null*
class from alpha_c + 0.6 down to alpha_c + 0.4, both after a burn-in at alpha_start and at the same
rate. Each trajectory is one task (resumable through :func:`myometrium.runtime.run_tasks`); the
task streams the rolling-window metrics with :class:`myometrium.analysis.ews.RollingEWS` and
returns only the metric curves (a few kB), never the trajectory. The sentinel score is Kendall's
tau_K of each metric curve over the last W windows; AUC and FNR @ FPR < 0.1 follow per
(n_c, metric, subset).

Profiles
--------
``paper``
    Exactly the SI: L = 64, dt = 0.1, N_burn = 2,000 steps, ramp r = 5e-5 over N_ramp = 40,000 steps
    (42,000 in all), N_win = 4,096, stride 512, sigma_V = 0.1, N = 100 members per class and per n_c,
    n_c in {0.1, 0.2, ..., 0.9} (the phase boundary's grid, so alpha_c needs no interpolation).
``quick``
    L = 16; the time axis scaled by 1/4 throughout (N_burn = 500, N_ramp = 10,000, i.e. r = 2e-4,
    N_win = 1,024, stride 128), so that the number of windows (75) and hence the sentinel's W are
    those of the paper; 16 members per class; n_c in {0.5, 0.7, 0.9} (grid points of the quick
    phase boundary).
``tiny``
    L = 8, N_burn = 500, N_ramp = 1,500, N_win = 256, stride 64, 4 members per class, n_c in
    {0.2, 0.7} (the tiny phase boundary's grid): seconds, for the end-to-end test.

Choices the paper leaves open (parameters of :class:`EwsSetup`)
--------------------------------------------------------------
* Process noise sigma = 0.05, the paper's stochastic-lattice value (Fig. 2c-d); the SI names only
  sigma_V = 0.1.
* W (the sentinel's look-back): all windows that lie entirely inside the ramp (71 of the 75 windows
  at paper scale). Windows overlapping the burn-in see constant alpha in both classes and carry no
  trend; every window of the ramp adds pairs to tau_K, whose null spread shrinks as W^(-1/2). A
  shorter W (a sentinel with a shorter memory) is a parameter (``W``) of :func:`evaluate`.
* alpha_c(n_c; D = 1) is the phase boundary of
  :func:`myometrium.experiments.phase_boundary.boundary` (``alpha_c_mean``), interpolated in n_c;
  ``ctx.extra["ews_alpha_c"]`` (a number or ``{n_c: alpha_c}``) overrides it. Where the boundary
  has no alpha_c (no gain up to alpha_max suppresses any realisation: n_c = 0.1 at L = 64) the
  ramp is undefined; the figure runs the other n_c and lists those left out
  (``nc_without_alpha_c``, :func:`defined_setup`).

Cost (on a 2-core machine, load average ~9)
-------------------------------------------
One paper-scale trajectory (L = 64, 42,000 steps, 75 windows of 4,096 cells x 4,096 samples): 49 s
in all -- 20 s window metrics (0.27 s per window, rfft ~45 % of it), 13 s RK4 (the same run without
observers), ~16 s the engine's observation noise and recording plus the ring-buffer transposes.
The paper ensemble (9 n_c x 2 classes x 100) is 1,800 such tasks: ~12 h on these two loaded cores;
on two idle cores an estimated ~4-5 h (load-free micro-benchmarks: ~0.1-0.15 s per window).
With a faster engine the window metrics dominate. The quick profile: 2.9 min for the 96 EWS tasks
plus 2.8 min for its phase boundary, under the same load.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Fig. 5; SI "Early-warning signals", Fig. A8.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ..analysis.ews import (
    METRICS,
    SUBSETS,
    Preprocessing,
    RollingEWS,
    evaluate_classifier,
    n_windows,
    sentinel_tau,
)
from ..errors import MyometriumError, ParameterError
from ..params import (
    BurnInRamp,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = [
    "FIGURES",
    "EwsSetup",
    "TrajectoryArgs",
    "compute",
    "ensemble",
    "evaluate",
    "defined_setup",
    "linear_alpha_c",
    "resolve_alpha_c",
    "run_trajectory",
    "setup_for",
    "trajectory_tasks",
]

CLASSES = ("transition", "null")
#: alpha offsets above alpha_c of (start, stop) per class (SI)
OFFSETS = {"transition": (0.2, 0.0), "null": (0.6, 0.4)}
#: base of the per-(n_c, class) master seeds (member k of a class is member k of that seed)
SEED = 5_000


@dataclass(frozen=True)
class EwsSetup:
    """Everything that defines the ensembles of one profile (SI, "Adiabatic time-series generation").

    Attributes
    ----------
    L : lattice side. D : coupling (paper: 1).
    ncs : the n_c values.
    members : trajectories per class and per n_c (paper: 100).
    dt : time step. n_burn, n_ramp : burn-in and ramp steps (paper 2,000 and 40,000; the ramp span
        is 0.2, so r = 0.2 / (n_ramp dt)).
    window, stride : N_win and Delta of the rolling windows (paper 4,096 and 512).
    sigma : process noise on V. sigma_obs : observation noise sigma_V on the recorded V (paper 0.1).
    prep : per-window preprocessing (all SI steps on).
    """

    L: int = 64
    D: float = 1.0
    ncs: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    members: int = 100
    dt: float = 0.1
    n_burn: int = 2_000
    n_ramp: int = 40_000
    window: int = 4_096
    stride: int = 512
    sigma: float = 0.05
    sigma_obs: float = 0.1
    prep: Preprocessing = field(default_factory=Preprocessing)

    @property
    def steps(self) -> int:
        return self.n_burn + self.n_ramp

    @property
    def rate(self) -> float:
        """Ramp speed r = 0.2 / T_ramp (paper: 5e-5)."""
        return 0.2 / (self.n_ramp * self.dt)

    @property
    def n_windows(self) -> int:
        return n_windows(self.steps, self.window, self.stride)

    @property
    def ramp_windows(self) -> int:
        """Windows lying entirely inside the ramp (first step >= n_burn): the default W."""
        w0 = -(-(self.n_burn - 1) // self.stride)  # ceil((n_burn - 1) / stride)
        return max(self.n_windows - w0, 0)


def setup_for(profile: Profile) -> EwsSetup:
    """The :class:`EwsSetup` of a profile (module docstring)."""
    return profile.pick(
        tiny=EwsSetup(L=8, ncs=(0.2, 0.7), members=4, n_burn=500, n_ramp=1_500, window=256, stride=64),
        quick=EwsSetup(L=16, ncs=(0.5, 0.7, 0.9), members=16, n_burn=500, n_ramp=10_000,
                       window=1_024, stride=128),
        paper=EwsSetup(),
    )


@dataclass(frozen=True)
class TrajectoryArgs:
    """One trajectory of one class: the task's arguments (their hash is the store key)."""

    L: int
    D: float
    nc: float
    alpha_start: float
    alpha_stop: float
    dt: float
    n_burn: int
    n_ramp: int
    window: int
    stride: int
    sigma: float
    sigma_obs: float
    prep: Preprocessing
    seed: int
    member: int
    cls: str = "transition"


def run_trajectory(args: TrajectoryArgs) -> xr.Dataset:
    """Simulate one ramped trajectory and stream its rolling EWS metrics (the task function).

    The observer is :class:`~myometrium.analysis.spatial.RollingSpatialEWS` (L >= 3): the 12
    metrics of Fig. 5, the same bits as :class:`~myometrium.analysis.ews.RollingEWS` gives, plus
    Moran's I and the spatial variance of each window's power map, which Fig. CL3 reads from the
    same stored results (one ensemble for both figures; the two spatial reductions are O(cells)).

    Returns
    -------
    xarray.Dataset
        ``ews`` (member, window, metric, subset), ``spatial_ews`` (member, window, spatial; L >= 3),
        ``alpha_end`` (member, window), window end steps/times, and timing attributes
        (``sim_wall_s`` total, ``ews_metric_wall_s`` of which spent on the window metrics).
    """
    sched = BurnInRamp(alpha_start=args.alpha_start, alpha_stop=args.alpha_stop,
                       t_burn=args.n_burn * args.dt, t_ramp=args.n_ramp * args.dt)
    cfg = SimulationConfig(
        tissue=TissueParams(L=args.L, D=args.D, nc=args.nc),
        noise=NoiseParams(sigma=args.sigma, sigma_obs=args.sigma_obs),
        integration=IntegrationParams(dt=args.dt, steps=args.n_burn + args.n_ramp),
        schedule=sched,
        seed=args.seed,
        members=1,
    )
    from ..analysis.spatial import RollingSpatialEWS
    from ..engine import simulate

    kind = RollingSpatialEWS if args.L >= 3 else RollingEWS
    obs = kind(window=args.window, stride=args.stride, prep=args.prep, schedules=sched)
    t0 = time.perf_counter()
    ds = simulate(cfg, member_ids=[args.member], observers=[obs])
    wall = time.perf_counter() - t0
    out = ds[[v for v in ("ews", "spatial_ews", "alpha_end") if v in ds]]
    out.attrs = {
        "sim_wall_s": wall,
        "ews_metric_wall_s": obs.metric_wall_s,
        "site_steps": int(ds.attrs["site_steps"]),
        "cls": args.cls,
        "nc": args.nc,
    }
    return out


@dataclass(frozen=True)
class BatchArgs:
    """The trajectories ``members`` of one (n_c, class) as one batch (the task's arguments): they
    share L, length, ramp and seed, so they run as one ``simulate`` call, on ``backend``. A
    member's results are the same bits as its own :class:`TrajectoryArgs` task (seeds and noise are
    functions of the member index)."""

    trajectory: TrajectoryArgs
    members: tuple[int, ...]
    backend: str = "cuda"


def run_batch(args: BatchArgs) -> xr.Dataset:
    """:func:`run_trajectory` for every member of the batch in one run (the batch task function).
    ``ews`` and ``alpha_end`` carry the ``member`` dimension; timing attributes are the batch's."""
    a = args.trajectory
    sched = BurnInRamp(alpha_start=a.alpha_start, alpha_stop=a.alpha_stop, t_burn=a.n_burn * a.dt,
                       t_ramp=a.n_ramp * a.dt)
    cfg = SimulationConfig(
        tissue=TissueParams(L=a.L, D=a.D, nc=a.nc),
        noise=NoiseParams(sigma=a.sigma, sigma_obs=a.sigma_obs),
        integration=IntegrationParams(dt=a.dt, steps=a.n_burn + a.n_ramp),
        schedule=sched, seed=a.seed, members=len(args.members),
    )
    from ..engine import simulate

    obs = RollingEWS(window=a.window, stride=a.stride, prep=a.prep, schedules=sched)
    t0 = time.perf_counter()
    ds = simulate(cfg, member_ids=list(args.members), observers=[obs], backend=args.backend)
    out = ds[["ews", "alpha_end"]]
    out.attrs = {"sim_wall_s": time.perf_counter() - t0, "ews_metric_wall_s": obs.metric_wall_s,
                 "site_steps": int(ds.attrs["site_steps"]), "cls": a.cls, "nc": a.nc}
    return out


def batch_tasks(setup: EwsSetup, alpha_c: dict[float, float], backend: str = "cuda"):
    """One :class:`myometrium.runtime.Task` per (n_c, class): its members as one batch
    (:class:`BatchArgs`), in the order of :func:`trajectory_tasks`."""
    from ..runtime import Task

    tasks = []
    for t in trajectory_tasks(setup, alpha_c)[::setup.members]:
        a = t.args
        tasks.append(Task(run_batch, BatchArgs(a, tuple(range(setup.members)), backend),
                          name=f"ews nc={a.nc:g} {a.cls} x{setup.members}"))
    return tasks


def _seed(nc: float, cls: str) -> int:
    return SEED + 10 * round(nc * 1000) + CLASSES.index(cls)


def trajectory_tasks(setup: EwsSetup, alpha_c: dict[float, float]):
    """One :class:`myometrium.runtime.Task` per (n_c, class, member), in that nested order."""
    from ..runtime import Task

    tasks = []
    for nc in setup.ncs:
        ac = float(alpha_c[nc])
        for cls in CLASSES:
            a0, a1 = OFFSETS[cls]
            for k in range(setup.members):
                a = TrajectoryArgs(
                    L=setup.L, D=setup.D, nc=float(nc), alpha_start=round(ac + a0, 12),
                    alpha_stop=round(ac + a1, 12), dt=setup.dt, n_burn=setup.n_burn,
                    n_ramp=setup.n_ramp, window=setup.window, stride=setup.stride, sigma=setup.sigma,
                    sigma_obs=setup.sigma_obs, prep=setup.prep, seed=_seed(nc, cls), member=k, cls=cls,
                )
                tasks.append(Task(run_trajectory, a, name=f"ews nc={nc:g} {cls} #{k}"))
    return tasks


def resolve_alpha_c(profile: Profile, ctx: RunContext, ncs, D: float = 1.0) -> dict[float, float]:
    """alpha_c(n_c; D) at each of ``ncs``: ``ctx.extra["ews_alpha_c"]`` if given, else the phase
    boundary of :mod:`myometrium.experiments.phase_boundary` (``alpha_c_mean``, linear in n_c)."""
    given = ctx.extra.get("ews_alpha_c")
    if given is not None:
        if isinstance(given, dict):
            missing = [nc for nc in ncs if nc not in given]
            if missing:
                raise ParameterError("ews_alpha_c", f"a value for every n_c in {list(ncs)}", sorted(given))
            return {nc: float(given[nc]) for nc in ncs}
        return {nc: float(given) for nc in ncs}
    out, outside, covered = _boundary_alpha_c(profile, ctx, ncs, D)
    if outside:
        raise MyometriumError(f"alpha_c is not available at n_c = {outside[0]} (boundary covers {covered})")
    return out


def _boundary_alpha_c(profile: Profile, ctx: RunContext, ncs, D: float):
    """alpha_c_mean of the phase boundary interpolated (linearly in n_c) at those of ``ncs`` inside
    the n_c range where it is finite; the n_c outside; that range as text."""
    try:
        from .phase_boundary import boundary
    except ImportError as exc:  # pragma: no cover - depends on the phase-boundary module
        raise MyometriumError(
            "alpha_c(n_c) needs myometrium.experiments.phase_boundary.boundary; pass it explicitly "
            "(ctx.extra['ews_alpha_c'], or --alpha-c on the CLI)"
        ) from exc
    b = boundary(profile, ctx, D=D)
    ac = b["alpha_c_mean"]
    grid = np.asarray(ac["nc"].values, dtype=float)
    vals = np.asarray(ac.values, dtype=float)
    ok = np.isfinite(vals)
    if not ok.any():
        return {}, [float(nc) for nc in ncs], "no n_c"
    lo, hi = grid[ok].min(), grid[ok].max()
    out: dict[float, float] = {}
    outside: list[float] = []
    for nc in ncs:
        if lo - 1e-9 <= nc <= hi + 1e-9:
            out[nc] = float(np.interp(nc, grid[ok], vals[ok]))
        else:
            outside.append(float(nc))
    return out, outside, f"{lo:g}..{hi:g}"


def defined_setup(profile: Profile, ctx: RunContext, setup: EwsSetup) -> tuple[EwsSetup, dict[float, float], list[float]]:
    """The ensembles' setup restricted to the n_c where alpha_c(n_c; D) exists, their alpha_c, and
    the n_c left out.

    At paper scale (L = 64) no gain up to the bisection's alpha_max suppresses the oscillation of
    any realisation at the smallest n_c (their alpha_c is NaN, Fig. 2a's curves end there), so a
    ramp "down to alpha_c" is not defined; the SI's ensembles are run at every other n_c of the
    grid, and the n_c left out are reported (``nc_without_alpha_c``) rather than failing the figure.
    """
    if ctx.extra.get("ews_alpha_c") is not None:  # given by the caller: every n_c must have one
        return setup, resolve_alpha_c(profile, ctx, setup.ncs, D=setup.D), []
    ac, missing, _ = _boundary_alpha_c(profile, ctx, setup.ncs, setup.D)
    if not ac:
        raise MyometriumError(f"alpha_c(n_c; D = {setup.D:g}) exists at none of n_c = {list(setup.ncs)}")
    return dataclasses.replace(setup, ncs=tuple(nc for nc in setup.ncs if nc in ac)), ac, missing


def linear_alpha_c(ctx: RunContext, ncs, L: int, D: float = 1.0, M: int = 10, tol_lin: float = 1e-4
                   ) -> dict[float, float]:
    """alpha_c(n_c; D) from linear stability: the mean alpha_lin over realisations 0..M-1 of the
    Fig. 2a sweep's seed at lattice side ``L`` (:func:`myometrium.experiments.bistable.linear_task`,
    one task each, through the result store). At L = 64 this is ~10 s of computation per
    realisation, against hours for the simulated boundary, and it is the boundary of the lattice
    the ensembles run on (the simulated alpha_c lies within a bisection tolerance above it where
    the onset is continuous, see the BISTABLE figure)."""
    from ..runtime import Task, run_tasks
    from .bistable import linear_task
    from .phase_boundary import Scale as PbScale

    pb = PbScale(L=int(L), D_values=(float(D),), nc_values=tuple(ncs), M=int(M), steps=1)
    tasks = [Task(linear_task, {"L": int(L), "D": float(D), "nc": float(nc), "m": m, "seed": pb.seed,
                                "alpha_max": pb.alpha_max, "tol_lin": float(tol_lin)},
                  name=f"alpha_lin L={L} nc={nc:g} m={m}") for nc in ncs for m in range(int(M))]
    res = run_tasks(tasks, ctx, label="alpha_lin")
    out = {}
    for i, nc in enumerate(ncs):
        v = np.array([float(r["alpha_lin"]) for r in res[i * int(M):(i + 1) * int(M)]])
        if not np.isfinite(v).any():
            raise MyometriumError(f"no realisation at n_c = {nc} is stabilised below alpha_max = {pb.alpha_max}")
        out[nc] = float(np.nanmean(v))
    return out


def ensemble(setup: EwsSetup, alpha_c: dict[float, float], ctx: RunContext, label: str = "EWS ensembles"
             ) -> xr.Dataset:
    """Run (or read back) every trajectory and stack their metric curves.

    Returns
    -------
    xarray.Dataset
        ``ews`` (nc, cls, member, window, metric, subset), ``alpha_end`` (nc, cls, member, window),
        ``alpha_c`` (nc), timing totals in attrs.
    """
    from ..runtime import run_tasks

    M = setup.members
    device = ctx.extra.get("device")
    if device is None:  # automatic: the GPU where one is present and a batch fills it
        from ..backends import CUDA_MIN_SITES, gpu_present

        if M * setup.L ** 2 >= CUDA_MIN_SITES and gpu_present():
            device = "cuda"
    batched = device == "cuda" or bool(ctx.extra.get("ews_batch"))
    if batched:
        # one task per (n_c, class), its members in one run; with the GPU one process drives it
        res = run_tasks(batch_tasks(setup, alpha_c, "cuda" if device == "cuda" else "cpu"),
                        dataclasses.replace(ctx, workers=1) if device == "cuda" else ctx, label=label)
        per_member = [(r, k) for r in res for k in range(M)]
    else:
        res = run_tasks(trajectory_tasks(setup, alpha_c), ctx, label=label)
        per_member = [(r, 0) for r in res]
    ews = np.full((len(setup.ncs), 2, M, setup.n_windows, len(METRICS), len(SUBSETS)), np.nan)
    alpha = np.full((len(setup.ncs), 2, M, setup.n_windows), np.nan)
    i = 0
    for a in range(len(setup.ncs)):
        for c in range(2):
            for k in range(M):
                r, j = per_member[i]
                i += 1
                ews[a, c, k] = r["ews"].isel(member=j).transpose("window", "metric", "subset").values
                alpha[a, c, k] = r["alpha_end"].isel(member=j).values
    sim = float(sum(float(r.attrs.get("sim_wall_s", np.nan)) for r in res))
    fft = float(sum(float(r.attrs.get("ews_metric_wall_s", np.nan)) for r in res))
    site_steps = sum(int(r.attrs.get("site_steps", 0)) for r in res)
    ends = res[0]["window_end_step"].values
    dims = ("nc", "cls", "member", "window")
    return xr.Dataset(
        {
            "ews": (dims + ("metric", "subset"), ews, {"long_name": "rolling EWS metric"}),
            "alpha_end": (dims, alpha, {"long_name": "alpha at the window end"}),
            "alpha_c": (("nc",), np.array([alpha_c[nc] for nc in setup.ncs]),
                        {"long_name": "alpha_c(n_c; D) used for the ramps"}),
        },
        coords={
            "nc": list(setup.ncs), "cls": list(CLASSES), "member": np.arange(M),
            "metric": list(METRICS), "subset": list(SUBSETS),
            "window_end_step": ("window", ends), "window_end_time": ("window", ends * setup.dt),
        },
        attrs={
            "L": setup.L, "D": setup.D, "dt": setup.dt, "n_burn": setup.n_burn, "n_ramp": setup.n_ramp,
            "rate": setup.rate, "window_steps": setup.window, "stride_steps": setup.stride,
            "sigma": setup.sigma, "sigma_obs": setup.sigma_obs, "members": M,
            "task_sim_wall_s_total": sim, "task_metric_wall_s_total": fft,
            "site_steps_total": site_steps,
            **{f"prep_{k}": int(v) for k, v in setup.prep.to_dict().items()},
        },
    )


def evaluate(ens: xr.Dataset, W: int | None = None, max_fpr: float = 0.1) -> xr.Dataset:
    """Sentinel scores and classifier performance of an :func:`ensemble` result.

    Parameters
    ----------
    W : int, optional
        Look-back of the sentinel in windows. Default: all windows entirely inside the ramp
        (module docstring); always the most recent ones.

    Returns
    -------
    xarray.Dataset
        ``ens`` plus ``tau`` (nc, cls, member, metric, subset), ``auc`` and ``fnr_at_fpr``
        (nc, metric, subset), the ROC curve ``roc_tpr`` (nc, metric, subset, fpr); ``attrs["W"]``.
    """
    setup_W = _ramp_windows(ens)
    if W is None:
        W = setup_W
    tau = sentinel_tau(ens["ews"], W=W, dim="window")
    ev = evaluate_classifier(tau, class_dim="cls", max_fpr=max_fpr)
    out = ens.assign(tau=tau, auc=ev["auc"], fnr_at_fpr=ev["fnr_at_fpr"], roc_tpr=ev["roc_tpr"])
    out.attrs = {**ens.attrs, "W": int(W), "max_fpr": max_fpr}
    return out


def _ramp_windows(ens: xr.Dataset) -> int:
    ends = np.asarray(ens["window_end_step"].values)
    starts = ends - int(ens.attrs["window_steps"]) + 1
    return int((starts >= int(ens.attrs["n_burn"])).sum())


def compute(profile: Profile, ctx: RunContext, setup: EwsSetup | None = None, W: int | None = None
            ) -> xr.Dataset:
    """Fig. 5 / Fig. A8 data: the ensembles of ``profile`` and their evaluation."""
    setup = setup if setup is not None else setup_for(profile)
    setup, ac, missing = defined_setup(profile, ctx, setup)
    ens = ensemble(setup, ac, ctx, label=f"EWS ({profile.name})")
    out = evaluate(ens, W=W)
    out.attrs["profile"] = profile.name
    out.attrs["nc_without_alpha_c"] = missing
    return out


def _compute(profile: Profile, ctx: RunContext) -> xr.Dataset:
    return compute(profile, ctx)


def _plot5(ds: xr.Dataset):
    from ..plotting.ews import plot_sentinel

    return plot_sentinel(ds, "avgpower")


def _plotA8(ds: xr.Dataset):
    from ..plotting.ews import plot_sentinel

    return plot_sentinel(ds, "maxpeak")


FIGURES = {
    "5": FigureSpec(
        id="5",
        title="EWS sentinel with avgpower: AUC and FNR@FPR<0.1 vs n_c, tau_K box plots (Sec. 3.3)",
        compute=_compute,
        plot=_plot5,
        claims=lazy("claims.ews", "claims_5"),
        depends=("2a",),
    ),
    "A8": FigureSpec(
        id="A8",
        title="EWS sentinel with maxpeak: AUC and FNR@FPR<0.1 vs n_c, tau_K box plots (SI)",
        compute=_compute,
        plot=_plotA8,
        claims=lazy("claims.ews", "claims_A8"),
        depends=("2a",),
    ),
}
