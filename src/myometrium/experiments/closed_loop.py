"""Fig. CL1: the sentinel with the loop closed -- protection, false pulses, effort, and term.

The paper evaluates the sentinel's detection only and outlines the actuation channel for future
work (Sec. 4): d alpha / dt = -r + kappa u(t), a pulse u fired when tau_K > theta. Here the loop is
closed (:class:`myometrium.analysis.sentinel.SentinelController`) and measured on three ensembles of
one n_c (D = 1, process noise sigma, observed V with sigma_V):

**Protection** -- the transition ensemble of Fig. 5 (alpha ramped from alpha_c + 0.2 at the SI's
rate), continued past alpha_c by ``overshoot`` so that the open loop does reach global oscillation;
the **null** ensemble the same ramp 0.4 higher (the Fig. 5 null class, as far). Each member runs
with the loop open and with the loop closed at each sentinel variant: theta varied around the
default, and kappa and w swept *jointly* (every pair of ``kappa_factors`` x ``width_factors`` at the
default theta), so that protection, false alarms and effort can be drawn as trade-off curves over
the pulse's height and length. Open and closed runs of a member share its tissue and noise (common
random numbers), so the time gained is a per-member difference.

**Term** -- control withdrawn on purpose: alpha held at alpha_c + 0.2, then dropped to 0 at
``term_factor`` times the SI's rate (the fast release of the brake that the paper's
robustness-flexibility argument makes the trigger of labour), loop open and closed (default
sentinel), the closed loop with each pulse law of ``term_laws``. The claim: labour still happens with
the loop closed.

**Which pulse law.** Sec. 4 gives the rate form d alpha/dt = -r + kappa u(t) and calls the transient
offset alpha + Delta alpha exp(-(t - t*)/tau_p) equivalent. They agree for one pulse over times short
against tau_p (the rate form is the tau_p -> infinity limit of the offset with Delta alpha = kappa w),
which is the protection experiment's question: does a pulse arrest the drift for the rest of the
ramp. They differ in what lasts: under the rate form every pulse shifts the member's whole remaining
schedule up by kappa w for good, so the pulses are a ratchet -- n false or late pulses undo n kappa w
of any later withdrawal, and a term withdrawal of alpha_c + 0.2 is blocked by (alpha_c + 0.2) /
(kappa w) pulses, a handful at the defaults. A hormonal pulse is cleared: the offset relaxes to the
schedule, so the controller's own withdrawal wins once the alarms stop. The term experiment therefore
uses the transient offset (``term_law = "exp"``, tau_p = lift / r: the SI's drift time for the lift)
and also runs the rate form (``term_laws``) so that the two results stand side by side; the
protection experiment keeps the paper's rate form (``law``). The withdrawal itself raises the
statistic (the oscillation it lets in is the trend the sentinel reads), so the term runs do fire
pulses: under the rate form each one is kept, under the offset each one relaxes, and the run goes on
``term_tail`` windows after the drop so that an onset the last pulses delay is still seen.

**Combined trigger** (``combined``) -- one more protection variant whose pulse fires when the
combined sentinel's score crosses ``combined_threshold``
(:class:`myometrium.analysis.combined_sentinel.CombinedSentinelController`). Its classifier is
trained before the loop runs, on the open-loop ensembles of Fig. 5 at this n_c (the same windows, its
own seeds, ``train_members`` per class; :func:`combined_model`): the features of each trajectory
are the 14 tau_K over the sentinel's look-back W at the ramp's end (alpha = alpha_c for the
transition class), and the fitted coefficients are frozen into the controller.

Measured per member: whether and when the tissue reaches **global oscillation** (the rolling
avgpower over all cells above ``p_osc``; the observed floor is sigma_V^2 = 0.01 plus the process
noise's share, developed waves give 0.05 .. 0.5 depending on L and N_win), the pulses (count and
decision steps), and the control effort int_0^T mu_bar dt (Eq. 6's mu_bar over the whole run,
times T). The open loop runs the same sentinel with kappa = 0: it computes the same statistic and
records where it *would* have fired, at the same cost.

Profiles follow Fig. 5 (:func:`myometrium.experiments.ews.setup_for`): the sentinel's time constants
scale with the profile's window and stride (w = Delta dt, refractory = N_win dt, kappa = lift / w
with lift 0.05), and its look-back W = 24 windows at every profile.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel), Sec. 4 (actuation channel, "Limitations and future
directions"), Fig. 5.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..analysis.combined import CombinedModel
from ..analysis.combined_sentinel import CombinedParams, CombinedSentinelController
from ..analysis.sentinel import SentinelController, SentinelParams
from ..errors import ParameterError
from ..params import BurnInRamp, IntegrationParams, NoiseParams, SimulationConfig, TissueParams
from .base import FigureSpec, Profile, RunContext, lazy, run

__all__ = ["FIGURES", "LoopSetup", "MemberArgs", "check", "compute", "ensembles", "run_member", "setup_for",
           "summarise", "term_variants"]

CLASSES = ("transition", "null")
#: master seeds: transition, null, term (member k of a class is member k of that seed, open or closed)
SEEDS = {"transition": 23_000, "null": 23_001, "term": 23_002}


@dataclass(frozen=True)
class LoopSetup:
    """One profile of the closed-loop experiment (module docstring).

    Attributes
    ----------
    L, D, nc : lattice, coupling, controlled fraction. members : per class and loop setting.
    dt, n_burn, n_ramp : as Fig. 5 (the SI's ramp spans 0.2 in n_ramp steps: r = 0.2 / (n_ramp dt)).
    overshoot : how far past alpha_c the transition ramp goes (0.1: half the SI span again).
    window, stride : N_win and Delta of the sentinel's rolling windows.
    sigma, sigma_obs : process and observation noise.
    W, theta, lift : the sentinel's look-back (windows), default threshold and pulse lift kappa w.
    thetas, kappa_factors, width_factors : the variants, one parameter at a time around the defaults.
    p_osc : the global-oscillation threshold on the rolling avgpower over all cells (windows that
        start in the burn-in, where the initial state relaxes, are not searched).
    term_factor : the term withdrawal's rate in units of the SI's rate; alpha is held at
        alpha_c + 0.2 for :attr:`term_hold` steps before it.
    law : the pulse law of the protection experiment ("rate": the paper's d alpha/dt = -r + kappa u).
    term_law : the pulse law of the term experiment's closed loop ("exp": the transient offset,
        module docstring), reported as loop "closed".
    term_laws : the laws the term experiment runs (the others as loops "closed-<law>").
    tau_factor : tau_p of the exponential law in units of lift / r (1: the drift time for the lift).
    term_tail : windows the term run goes on at alpha = 0 after the drop. 12: the pulses that labour's
        own rising trend fires relax over tau_p = lift / r, 2.4 windows at every profile's scaling
        (1,000 time units against N_win dt = 409.6 in the SI), so that 12 windows are five tau_p: an
        onset delayed by the last pulses still falls inside the run, while a rate-law pulse's lift
        never relaxes.
    combined : add the combined-sentinel trigger as a protection variant ("combined").
    combined_threshold : its score threshold (0: log-odds 0). train_members : members per class of
        the open-loop training ensembles.
    kappa0, width0 : the default pulse height and width (None: lift / (Delta dt) and Delta dt).
    decision_stride : steps between the sentinel's decisions (None: Delta).
    metric, subset : the sentinel's statistic.
    """

    L: int = 64
    D: float = 1.0
    nc: float = 0.5
    members: int = 100
    dt: float = 0.1
    n_burn: int = 2_000
    n_ramp: int = 40_000
    overshoot: float = 0.1
    window: int = 4_096
    stride: int = 512
    sigma: float = 0.05
    sigma_obs: float = 0.1
    W: int = 24
    theta: float = 0.5
    lift: float = 0.05
    thetas: tuple[float, ...] = (0.3, 0.5, 0.7)
    kappa_factors: tuple[float, ...] = (0.5, 1.0, 2.0)
    width_factors: tuple[float, ...] = (0.5, 1.0, 2.0)
    p_osc: float = 0.03
    term_factor: float = 20.0
    kappa0: float | None = None
    width0: float | None = None
    decision_stride: int | None = None
    metric: str = "avgpower"
    subset: str = "controlled"
    law: str = "rate"
    term_law: str = "exp"
    term_laws: tuple[str, ...] = ("exp", "rate")
    tau_factor: float = 1.0
    term_tail: int = 12
    combined: bool = False
    combined_threshold: float = 0.0
    train_members: int = 100

    def __post_init__(self) -> None:
        from ..analysis.sentinel import LAWS

        for name, v in (("law", self.law), ("term_law", self.term_law)):
            if v not in LAWS:
                raise ParameterError(name, f"one of {LAWS}", v)
        if not all(v in LAWS for v in self.term_laws) or self.term_law not in self.term_laws:
            raise ParameterError("term_laws", f"laws from {LAWS} that include term_law ({self.term_law!r})",
                                 self.term_laws)
        if len(set(self.term_laws)) != len(self.term_laws):
            raise ParameterError("term_laws", "distinct laws", self.term_laws)
        for name, fs in (("kappa_factors", self.kappa_factors), ("width_factors", self.width_factors)):
            if any(isinstance(f, bool) or not np.isfinite(f) or f <= 0 for f in fs):
                raise ParameterError(name, "finite factors > 0", fs)
        if not np.isfinite(self.tau_factor) or self.tau_factor <= 0:
            raise ParameterError("tau_factor", "> 0", self.tau_factor)
        if isinstance(self.term_tail, bool) or not isinstance(self.term_tail, (int, np.integer)) \
                or self.term_tail < 1:
            raise ParameterError("term_tail", "an integer >= 1 (windows)", self.term_tail)

    @property
    def term_hold(self) -> int:
        """Steps at alpha_c + 0.2 before the term withdrawal: four windows (the sentinel's statistic
        settles on the quiescent state first)."""
        return 4 * self.window

    @property
    def rate(self) -> float:
        return 0.2 / (self.n_ramp * self.dt)

    @property
    def ramp_steps(self) -> int:
        """Steps of the transition ramp from alpha_c + 0.2 to alpha_c - overshoot at the SI's rate."""
        return int(round(self.n_ramp * (0.2 + self.overshoot) / 0.2))

    @property
    def steps(self) -> int:
        s = self.n_burn + self.ramp_steps
        return -(-s // self.stride) * self.stride

    def sentinel(self, theta: float | None = None, kappa_factor: float = 1.0, width_factor: float = 1.0,
                 law: str | None = None) -> SentinelParams:
        """The sentinel of one variant; the exponential law's lift is the rate law's kappa w and its
        tau_p = tau_factor * lift / r."""
        w0 = self.stride * self.dt if self.width0 is None else self.width0
        k0 = self.lift / (self.stride * self.dt) if self.kappa0 is None else self.kappa0
        kappa, width = kappa_factor * k0, width_factor * w0
        lift = kappa * width if kappa * width > 0 else self.lift
        return SentinelParams(theta=self.theta if theta is None else float(theta),
                              kappa=kappa, width=width, law=self.law if law is None else law,
                              delta_alpha=lift, tau_p=self.tau_factor * lift / self.rate,
                              refractory=self.window * self.dt, W=self.W, window=self.window,
                              ews_stride=self.stride,
                              stride=self.stride if self.decision_stride is None else self.decision_stride,
                              metric=self.metric, subset=self.subset)

    def variants(self) -> list[tuple[str, SentinelParams]]:
        """("open", kappa = 0 and no lift) then the closed-loop variants, default first, no duplicates:
        the thetas at the default pulse, then every (kappa, w) of the joint grid
        ``kappa_factors`` x ``width_factors`` (each list with the default factor 1 added) at the
        default theta."""
        out = [("open", dataclasses.replace(self.sentinel(law="rate"), kappa=0.0))]
        seen = set()
        kf = sorted(set(self.kappa_factors) | {1.0}) if self.kappa_factors else [1.0]
        wf = sorted(set(self.width_factors) | {1.0}) if self.width_factors else [1.0]
        cands = [(None, 1.0, 1.0)] + [(t, 1.0, 1.0) for t in self.thetas] + \
            [(None, k, w) for w in wf for k in kf]
        for t, k, w in cands:
            p = self.sentinel(t, k, w)
            if p in seen:
                continue
            seen.add(p)
            out.append((f"theta={p.theta:g} kappa={p.kappa:.3g} w={p.width:g}", p))
        return out


def setup_for(profile: Profile) -> LoopSetup:
    """The :class:`LoopSetup` of a profile: Fig. 5's scales, one n_c."""
    return profile.pick(
        tiny=LoopSetup(L=8, nc=0.7, members=4, n_burn=500, n_ramp=1_500, window=256, stride=64, W=8,
                       thetas=(0.3,), kappa_factors=(), width_factors=()),
        quick=LoopSetup(L=16, nc=0.7, members=8, n_burn=500, n_ramp=10_000, window=1_024, stride=128,
                        thetas=(0.3, 0.7), kappa_factors=(0.5, 2.0), width_factors=(0.5, 2.0),
                        combined=True, train_members=16),
        paper=LoopSetup(kappa_factors=(0.5, 2.0), width_factors=(0.5, 2.0), combined=True),
    )


@dataclass(frozen=True)
class MemberArgs:
    """One member of one ensemble with one sentinel setting (the task's arguments, its store key)."""

    L: int
    D: float
    nc: float
    schedule: BurnInRamp
    steps: int
    dt: float
    sigma: float
    sigma_obs: float
    sentinel: SentinelParams | CombinedParams
    p_osc: float
    settle: int
    seed: int
    member: int


def run_member(args: MemberArgs) -> xr.Dataset:
    """Simulate one member with the sentinel in the loop (kappa = 0: open) and summarise it.

    Returns
    -------
    xarray.Dataset (member = 1)
        ``reached`` (global oscillation), ``onset_time`` (first window end with avgpower_all >
        p_osc; NaN if never), ``n_pulses``, ``effort`` (int mu_bar dt), ``pulse_on`` and ``alpha``
        (member, decision), ``tau`` and ``power_all`` (member, ctrl_window); timing in attrs.
    """
    from ..engine import simulate

    cfg = SimulationConfig(
        tissue=TissueParams(L=args.L, D=args.D, nc=args.nc),
        noise=NoiseParams(sigma=args.sigma, sigma_obs=args.sigma_obs),
        integration=IntegrationParams(dt=args.dt, steps=args.steps, equilibration=0),
        schedule=args.schedule, seed=args.seed, members=1,
    )
    t0 = time.perf_counter()
    ctrl = CombinedSentinelController(args.sentinel) if isinstance(args.sentinel, CombinedParams) \
        else SentinelController(args.sentinel)
    ds = simulate(cfg, member_ids=[args.member], controller=ctrl)
    wall = time.perf_counter() - t0
    return _summary(ds, args.p_osc, args.settle, args.dt, wall)


def _summary(ds: xr.Dataset, p_osc: float, settle: int, dt: float, wall: float) -> xr.Dataset:
    pa = ds["ctrl_ews"].sel(metric="avgpower", subset="all").values  # (B, windows)
    ends = ds["ctrl_window_end_step"].values
    window = int(ds["ctrl_window_end_step"].values[0]) if ends.size else 0  # the first window ends at N_win
    # windows that start before `settle` steps see the initial state's relaxation, not oscillation
    above = (pa > p_osc) & (ends - window + 1 >= settle)[None, :]
    reached = above.any(axis=1)
    first = np.where(reached, above.argmax(axis=1), 0)
    onset = np.where(reached, ends[first] * dt, np.nan)
    dsteps = ds["decision_step"].values
    B = ds.sizes["member"]
    pulse_on = np.zeros((B, dsteps.size), dtype=bool)
    pos = {m: i for i, m in enumerate(ds["member"].values)}
    for m, k in zip(ds["pulse_member"].values, ds["pulse_step"].values):
        pulse_on[pos[int(m)], int(np.searchsorted(dsteps, k))] = True
    T = ds["window_steps"].values * dt
    out = xr.Dataset(
        {
            "reached": (("member",), reached),
            "onset_time": (("member",), onset),
            "n_pulses": (("member",), ds["n_pulses"].values),
            "effort": (("member",), ds["mu_bar"].values * T),
            "pulse_on": (("member", "decision"), pulse_on),
            "alpha": (("member", "decision"), ds["ctrl_alpha"].values),
            "tau": (("member", "ctrl_window"), ds["ctrl_tau"].values),
            "power_all": (("member", "ctrl_window"), pa),
        },
        coords={"member": ds["member"].values, "decision_step": ("decision", dsteps),
                "ctrl_window_end_step": ("ctrl_window", ends)},
        attrs={"sim_wall_s": wall, "site_steps": int(ds.attrs["site_steps"])},
    )
    return out


def check(setup: LoopSetup) -> None:
    """Refuse, before anything runs, a setup whose sentinel parameters are invalid or whose chosen
    subset is empty in a member's realisation (ParameterError)."""
    from ..tissue import member_rng, realise_tissue

    if not setup.variants()[1:]:
        raise ParameterError("variants", "at least one closed-loop setting", 0)
    tp = TissueParams(L=setup.L, D=setup.D, nc=setup.nc)
    if setup.subset == "all":
        return
    for seed in SEEDS.values():
        for k in range(setup.members):
            c = realise_tissue(tp, member_rng(seed, k, 0)).controlled
            n = int(c.sum()) if setup.subset == "controlled" else int((~c).sum())
            if n == 0:
                raise ParameterError("subset", f"a set of cells that is not empty in every member (member {k} "
                                     f"of seed {seed} has no {setup.subset} cells at n_c = {setup.nc:g})",
                                     setup.subset)


def _pulse(p: SentinelParams | CombinedParams) -> SentinelParams:
    return p.sentinel if isinstance(p, CombinedParams) else p


def combined_model(setup: LoopSetup, ac: float, ctx: RunContext) -> CombinedModel:
    """The combined trigger's classifier, fitted on the open-loop Fig. 5 ensembles at n_c = ``setup.nc``.

    The ensembles (:func:`myometrium.experiments.combined.spatial_ensemble`: Fig. 5's trajectories,
    seeds and windows with this setup's scales, ``train_members`` per class) give each trajectory the
    14 features over the last W windows, which end where the transition ramp reaches alpha_c; the
    standardised logistic regression fitted on all of them is frozen
    (:func:`myometrium.analysis.combined.fit_combined`)."""
    from ..analysis.combined import FEATURES, fit_combined, sentinel_features
    from .combined import spatial_ensemble
    from .ews import EwsSetup

    es = EwsSetup(L=setup.L, D=setup.D, ncs=(float(setup.nc),), members=setup.train_members, dt=setup.dt,
                  n_burn=setup.n_burn, n_ramp=setup.n_ramp, window=setup.window, stride=setup.stride,
                  sigma=setup.sigma, sigma_obs=setup.sigma_obs)
    if es.n_windows < setup.W:
        raise ParameterError("W", f"at most the training trajectories' {es.n_windows} windows", setup.W)
    ens = spatial_ensemble(es, {float(setup.nc): ac}, ctx, label="combined trigger training")
    e = ens["ews"].isel(nc=0).values[:, :, -setup.W:]  # (cls, member, W, metric, subset)
    sp = ens["spatial_ews"].isel(nc=0).values[:, :, -setup.W:]
    f = sentinel_features(e, sp)  # (cls, member, 14)
    X = np.concatenate([f[0], f[1]])
    y = np.r_[np.ones(f.shape[1], int), np.zeros(f.shape[1], int)]
    return fit_combined(X, y, FEATURES)


def _tasks(setup: LoopSetup, ac: float, model: CombinedModel | None = None):
    from ..runtime import Task

    dt = setup.dt
    ramp = {cls: BurnInRamp(alpha_start=round(ac + 0.2 + off, 12),
                            alpha_stop=round(ac - setup.overshoot + off, 12),
                            t_burn=setup.n_burn * dt, t_ramp=setup.ramp_steps * dt)
            for cls, off in (("transition", 0.0), ("null", 0.4))}
    a0 = round(ac + 0.2, 12)
    term = BurnInRamp(alpha_start=a0, alpha_stop=0.0, t_burn=setup.term_hold * dt,
                      t_ramp=a0 / (setup.term_factor * setup.rate))
    # after the drop, alpha = 0 is held for term_tail windows: time for the oscillation to show
    term_steps = -(-(setup.term_hold + int(np.ceil(term.t_ramp / dt)) + setup.term_tail * setup.window)
                   // setup.stride) * setup.stride
    common = dict(L=setup.L, D=setup.D, nc=float(setup.nc), dt=dt, sigma=setup.sigma,
                  sigma_obs=setup.sigma_obs, p_osc=setup.p_osc, settle=setup.n_burn)
    variants = setup.variants()
    if model is not None:
        variants.append(("combined", CombinedParams(model=model, threshold=float(setup.combined_threshold),
                                                    sentinel=setup.sentinel())))
    prot = []
    for name, sp in variants:
        for cls in CLASSES:
            for k in range(setup.members):
                a = MemberArgs(schedule=ramp[cls], steps=setup.steps, sentinel=sp, seed=SEEDS[cls], member=k,
                               **common)
                prot.append(Task(run_member, a, name=f"closed-loop {name} {cls} #{k}"))
    term_tasks = []
    for name, sp in term_variants(setup):
        for k in range(setup.members):
            a = MemberArgs(schedule=term, steps=term_steps, sentinel=sp, seed=SEEDS["term"], member=k, **common)
            term_tasks.append(Task(run_member, a, name=f"term {name} #{k}"))
    return variants, prot, term_tasks, term


def term_variants(setup: LoopSetup) -> list[tuple[str, SentinelParams]]:
    """The term experiment's loops: ("open", ...), ("closed", default sentinel with ``term_law``),
    then ("closed-<law>", ...) for the other laws of ``term_laws``."""
    out = [setup.variants()[0], ("closed", setup.sentinel(law=setup.term_law))]
    out += [(f"closed-{law}", setup.sentinel(law=law)) for law in setup.term_laws if law != setup.term_law]
    return out


def summarise(prot: xr.Dataset, t_end: float) -> dict[str, np.ndarray]:
    """Per-variant summaries of the protection data (variant, cls, member, ...).

    ``time_gained``: median over the members that oscillate with the loop open of the onset with the
    loop closed minus the onset with it open; a member that never oscillates with the loop closed
    counts with the run's end ``t_end`` (so the median is a lower bound where that happens)."""
    tr = prot.sel(cls="transition")
    nu = prot.sel(cls="null")
    open_onset = tr["onset_time"].isel(variant=0)
    gained = tr["onset_time"].fillna(t_end) - open_onset
    return {
        "frac_reached": tr["reached"].mean("member"),
        "time_gained": gained.where(np.isfinite(open_onset)).median("member"),
        "pulses_transition": tr["n_pulses"].mean("member"),
        "false_pulse_frac": (nu["n_pulses"] > 0).mean("member"),
        "false_pulses": nu["n_pulses"].mean("member"),
        "effort_transition": tr["effort"].mean("member"),
        "effort_null": nu["effort"].mean("member"),
    }


def compute(profile: Profile, ctx: RunContext, setup: LoopSetup | None = None) -> xr.Dataset:
    """Fig. CL1 data: protection (transition and null, loop open and closed per variant) and term."""
    from .ews import resolve_alpha_c

    setup = setup if setup is not None else setup_for(profile)
    ac = resolve_alpha_c(profile, ctx, (setup.nc,), D=setup.D)[setup.nc]
    return ensembles(setup, ac, ctx, label=f"closed loop ({profile.name})", profile=profile.name)


def ensembles(setup: LoopSetup, ac: float, ctx: RunContext, label: str = "closed loop",
              profile: str = "") -> xr.Dataset:
    """Run (or read back) the protection and term ensembles of ``setup`` at alpha_c = ``ac`` (and,
    with ``setup.combined``, first the combined trigger's training ensembles)."""
    check(setup)
    model = combined_model(setup, ac, ctx) if setup.combined else None
    variants, prot_tasks, term_tasks, term = _tasks(setup, ac, model)
    res = run(prot_tasks + term_tasks, ctx, label)
    M = setup.members
    n = len(prot_tasks)
    blocks = []
    i = 0
    for _ in variants:
        per_cls = []
        for _cls in CLASSES:
            per_cls.append(xr.concat(res[i: i + M], dim="member"))
            i += M
        blocks.append(xr.concat(per_cls, dim="cls"))
    prot = xr.concat(blocks, dim="variant").assign_coords(
        variant=[v for v, _ in variants], cls=list(CLASSES),
        theta=("variant", [_pulse(p).theta for _, p in variants]),
        kappa=("variant", [_pulse(p).kappa for _, p in variants]),
        width=("variant", [_pulse(p).width for _, p in variants]),
        lift=("variant", [_pulse(p).lift for _, p in variants]),
        trigger=("variant", ["combined" if isinstance(p, CombinedParams) else "tau" for _, p in variants]))
    tv = term_variants(setup)
    termd = xr.concat([xr.concat(res[n + j * M: n + (j + 1) * M], dim="member") for j in range(len(tv))],
                      dim="loop")
    termd = termd.assign_coords(loop=[v for v, _ in tv],
                                term_law=("loop", ["none"] + [p.law for _, p in tv[1:]])).rename(
        {"decision": "term_decision", "ctrl_window": "term_window", "decision_step": "term_decision_step",
         "ctrl_window_end_step": "term_window_end_step"})
    termd = termd.rename({v: f"term_{v}" for v in termd.data_vars})
    out = xr.merge([prot, termd], compat="override", combine_attrs="drop")
    for k, v in summarise(prot, setup.steps * setup.dt).items():
        out[k] = v
    wall = sum(float(r.attrs.get("sim_wall_s", 0.0)) for r in res)
    out.attrs = {
        "profile": profile, "alpha_c": float(ac), "L": setup.L, "D": setup.D, "nc": setup.nc,
        "members": M, "dt": setup.dt, "rate": setup.rate, "overshoot": setup.overshoot,
        "window_steps": setup.window, "stride_steps": setup.stride, "W": setup.W, "p_osc": setup.p_osc,
        "sigma": setup.sigma, "sigma_obs": setup.sigma_obs, "term_rate": setup.term_factor * setup.rate,
        "term_t_withdraw": term.t_burn, "refractory": setup.window * setup.dt,
        "law": setup.law, "term_law_closed": setup.term_law,
        "kappa_factors": list(setup.kappa_factors), "width_factors": list(setup.width_factors),
        "combined_threshold": float(setup.combined_threshold),
        "combined_model": "" if model is None else json.dumps(model.to_dict()),
        "task_sim_wall_s_total": wall,
    }
    return out


def _compute(profile: Profile, ctx: RunContext) -> xr.Dataset:
    return compute(profile, ctx)


FIGURES = {
    "CL1": FigureSpec(
        id="CL1",
        title="Closed-loop sentinel: protection, false pulses and effort vs theta, kappa, w; term labour "
              "with the loop closed (Sec. 4)",
        compute=_compute,
        plot=lazy("plotting.closed_loop", "plot_closed_loop"),
        claims=lazy("claims.closed_loop", "claims_CL1"),
        depends=("2a",),
    ),
}
