"""Figs. PW1 and PW2: other pathways to preterm loss of quiescence, each a trajectory through the
phase diagram, with its linear crossing, its onset, its hysteresis and its early warnings.

The paper's route to labour lowers alpha past the boundary; its outlook names others (Sec. 4):
coupling that grows, control that is lost regionally (progesterone resistance lowers n_c), noise
that changes, and a controller that identifies its boundary but fails to re-engage after an
excursion. Each is a :class:`Pathway` here, run at the boundary's edge: the gain is held at
alpha_lin + ``margin``, alpha_lin the member's own linear boundary at the path's start
(:func:`~myometrium.analysis.linear_stability.linear_critical_gain`; a controller that identifies
its boundary correctly, and no member starts unstable, as a mean boundary would let the members
below the mean do), while the pathway's ingredient changes over the ramp of the SI's EWS time axis
(burn-in, then ``n_ramp`` steps):

``D`` (``direction`` up or down)
    D(t) moves linearly from D0 = 1 to ``D_end``. alpha_lin(D) falls with D at every n_c of Fig. 2a,
    so rising coupling moves the tissue away from the boundary; falling coupling (uncoupling)
    crosses it. Both are run: the first answers the paper's suggestion, the second gives the D
    pathway a crossing.
``nc``
    Control released site by site (``release="uniform"``: release times i.i.d. uniform so that a
    fraction ``release_fraction`` of C is released by the end of the ramp; ``"front"``: a front from
    the fundal edge reaching the same fraction of the rows). A released site's mu relaxes to zero
    (:mod:`myometrium.model.equations`), so n_c(t) falls from n_c to n_c (1 - release_fraction).
``noise``
    sigma(t) rises linearly from sigma to ``sigma_end``; ``tau_n``, ``ell_n`` give it time and space
    correlation (:mod:`myometrium.model.noise`). The deterministic boundary does not move.
``reengage``
    The SI's transition ramp of alpha (from alpha_lin + 0.2) stopped at alpha_lin + ``margin``, above
    the boundary, under a refractory controller (d mu/dt = 0 for ``refractory_t`` after V crosses
    ``refractory_V``): a noise-driven excursion switches control off where it happens.

Per pathway and member (members of the SI's transition class, ``members`` of them):

* the sentinel of Fig. 5 (:class:`~myometrium.analysis.ews.RollingEWS`, tau_K trends, AUC and FNR
  @ FPR < 0.1 per metric and subset) against the pathway's **null**: the same pathway run
  ``null_offset`` (the SI's 0.4) higher in alpha, so that both classes see the same change of D,
  n_c or sigma, and only one of them approaches the boundary. A sentinel sees only the windows of
  the ramp that end before the member's own onset (a member oscillating already gets no warning:
  its score is -1, a miss), because an alarm raised by the oscillation itself is not a warning;
  null member k sees the same windows as transition member k (or fewer, if it oscillates first),
  so that both classes' trends are taken over the same stretch of the pathway;
* the tissue's onset time with noise (:func:`~myometrium.analysis.pathways.tissue_onset` of the
  per-site onsets of :class:`~myometrium.analysis.onset.OnsetObserver`: a fraction ``f_on`` of the
  sites at once in a sustained oscillation of block amplitude above ``onset_amplitude``);
* for ``members_det`` of them, the linear crossing along the path (position, time, Hopf or fold,
  :func:`~myometrium.analysis.pathways.crossing_along`), and the pathway run forward and then back
  to its start (noise off, except for the noise pathways, whose change is the noise): the onset on
  the way out and the offset on the way back, in the pathway's own coordinate (D, n_c, sigma or
  alpha). Their difference is the hysteresis. Release is permanent in the model, so the way back
  of the ``nc`` pathway restores control in ``back_segments`` quasi-static steps (each started
  from the previous one's final state, the sites released at the matching forward time kept
  released, see :func:`pathway_task`).

Choices the paper leaves open (parameters of :class:`PathwaySetup` / :class:`Pathway`)
-----------------------------------------------------------------------------------
margin 0.02 (as close as the sentinel's ramp end), null_offset 0.4, release_fraction 0.5, D_end 2 (the RK4 bound at dt = 0.1 is D <= 2.39)
(up) and 0.2 (down; alpha_lin(0.2) is above alpha_lin(1) + margin and below the null's gain),
sigma_end 0.2 (four times the lattice value, and below the per-site noise amplitude that the onset
threshold would mistake for an oscillation), tau_n = 10 and ell_n = 2 for the correlated noise,
refractory_t = 100 and refractory_V = 0.5 (the FHN spike crosses it, the noise floor does not),
onset_amplitude = 0.25 per site and f_on = 0.1. The threshold is absolute, not a multiple of a
baseline floor, because the noise pathways raise the floor themselves: a site's block amplitude is
~0.035 at sigma = 0.05 and ~0.13 at sigma = 0.2 (measured, L = 16), a developed oscillation's
0.4-0.6. The lattice mean (a synchronised tissue) would not do: at L = 64 the oscillation that
follows a crossing runs in patches out of phase (site power 0.026 while the mean's block amplitude
stays below 0.03, measured on the n_c pathway). Every run starts at the member's quiescent fixed
point (:func:`_quiescent`).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 and Fig. 5 (the sentinel), Sec. 4 (other pathways); SI
"Adiabatic time-series generation".
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import dataclass, field, replace

import numpy as np
import xarray as xr

from ..analysis.ews import (
    METRICS,
    SUBSETS,
    Preprocessing,
    RollingEWS,
    evaluate_classifier,
    kendall_tau,
    n_windows,
)
from ..analysis.onset import OnsetCriterion, OnsetObserver
from ..analysis.pathways import crossing_along, released_fraction, tissue_onset
from ..errors import ParameterError
from ..params import (
    ControlMapParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from ..validate import finite_real
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = ["FIGURES", "KINDS", "Pathway", "PathwayArgs", "PathwaySetup", "compute", "linear_path_task",
           "pathway_task", "pathways_for", "setup_for"]

KINDS = ("D", "nc", "noise", "reengage")
CLASSES = ("transition", "null")
#: base of the per-(pathway, class) master seeds
SEED = 9_000
#: the sites' onset criterion (:class:`~myometrium.analysis.onset.OnsetCriterion`): blocks of 30 time
#: units (about one period), sustained over 3 blocks; the amplitude is ``PathwaySetup.onset_amplitude``
CRITERION = {"window": 30.0, "threshold": 0.05, "k": 3}
#: the coordinate each kind is drawn in
COORDINATE = {"D": "D", "nc": "n_c", "noise": "sigma", "reengage": "alpha"}


@dataclass(frozen=True)
class Pathway:
    """One pathway (module docstring): its kind and the parameters of its change."""

    name: str
    kind: str
    margin: float = 0.02
    D_end: float = 2.0
    release: str = "uniform"
    release_fraction: float = 0.5
    sigma_end: float = 0.2
    tau_n: float = 0.0
    ell_n: float = 0.0
    refractory_t: float = 100.0
    refractory_V: float = 0.5

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("kind", "one of " + ", ".join(KINDS), self.kind)
        if self.release not in ("uniform", "front"):
            raise ParameterError("release", "'uniform' or 'front'", self.release)
        finite_real("margin", self.margin, lo=0.0, hi=1.0, allowed="in [0, 1]")
        finite_real("D_end", self.D_end, lo=0.0, allowed=">= 0 (a coupling)")
        finite_real("release_fraction", self.release_fraction, lo=0.0, hi=1.0, strict=True, allowed="in (0, 1]")
        finite_real("sigma_end", self.sigma_end, lo=0.0, hi=100.0, allowed="in [0, 100]")
        for name in ("tau_n", "ell_n", "refractory_t"):
            finite_real(name, getattr(self, name), lo=0.0, allowed=">= 0")
        finite_real("refractory_V", self.refractory_V, allowed="finite")


def pathways_for() -> tuple[Pathway, ...]:
    """The pathways of the figures (module docstring)."""
    return (
        Pathway("D up", "D", D_end=2.0),
        Pathway("D down", "D", D_end=0.2),
        Pathway("n_c released", "nc"),
        Pathway("noise grows", "noise"),
        Pathway("correlated noise grows", "noise", tau_n=10.0, ell_n=2.0),
        Pathway("no re-engagement", "reengage"),
    )


@dataclass(frozen=True)
class PathwaySetup:
    """The ensembles of one profile: the EWS time axis (:class:`~myometrium.experiments.ews.EwsSetup`)
    and the pathway-specific counts.

    Attributes
    ----------
    L, D, nc : the lattice, its coupling D0 and controlled fraction at the path's start.
    members : sentinel members per class (transition, null) and pathway.
    members_det : members run forward and back (noise on and off) and linearised along the path.
    dt, n_burn, n_ramp, window, stride, sigma, sigma_obs, prep : the EWS time axis and noise.
    null_offset : the null class's gain above the transition's (SI: 0.4).
    back_segments : quasi-static steps of the n_c pathway's way back.
    onset_amplitude : a site's block amplitude that counts as oscillating.
    f_on : the fraction of sites oscillating at once that makes the tissue's onset.
    tol_lin : tolerance of the crossing search in the path's coordinate (D; n_c is exact).
    pathways : the :class:`Pathway` rows.
    boundary_ncs, boundary_Ds, boundary_M : the grids and realisations of the drawn boundaries
        alpha_lin(n_c; D) and alpha_lin(D; n_c) (Fig. 2a's seed).
    """

    L: int = 64
    D: float = 1.0
    nc: float = 0.7
    members: int = 20
    members_det: int = 4
    dt: float = 0.1
    n_burn: int = 2_000
    n_ramp: int = 40_000
    window: int = 4_096
    stride: int = 512
    sigma: float = 0.05
    sigma_obs: float = 0.1
    null_offset: float = 0.4
    back_segments: int = 8
    onset_amplitude: float = 0.25
    f_on: float = 0.1
    tol_lin: float = 1e-3
    prep: Preprocessing = field(default_factory=Preprocessing)
    pathways: tuple[Pathway, ...] = field(default_factory=pathways_for)
    boundary_ncs: tuple[float, ...] = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    boundary_Ds: tuple[float, ...] = (0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0)
    boundary_M: int = 3

    @property
    def steps(self) -> int:
        return self.n_burn + self.n_ramp


def setup_for(profile: Profile) -> PathwaySetup:
    """The :class:`PathwaySetup` of a profile: the EWS time axis of that profile
    (:func:`myometrium.experiments.ews.setup_for`), 20 / 10 / 3 members per class."""
    return profile.pick(
        tiny=PathwaySetup(L=8, members=3, members_det=1, n_burn=500, n_ramp=1_500, window=256, stride=64,
                          back_segments=3, boundary_ncs=(0.5, 0.7, 0.9), boundary_Ds=(0.2, 1.0, 2.0),
                          boundary_M=1),
        quick=PathwaySetup(L=16, members=10, members_det=3, n_burn=500, n_ramp=10_000, window=1_024,
                           stride=128),
        paper=PathwaySetup(),
    )


@dataclass(frozen=True)
class PathwayArgs:
    """One member of one pathway and class (the task's arguments; their hash is the store key).
    ``reverse``: the deterministic forward-and-back run (module docstring) instead of the sentinel
    run."""

    pathway: Pathway
    L: int
    D: float
    nc: float
    dt: float
    n_burn: int
    n_ramp: int
    window: int
    stride: int
    sigma: float
    sigma_obs: float
    prep: Preprocessing
    null_offset: float
    onset_amplitude: float
    f_on: float
    seed: int
    member: int
    cls: str = "transition"
    reverse: bool = False
    noisy: bool = True
    back_segments: int = 8
    alpha_max: float = 2.0
    tol_lin: float = 1e-3


def _path(t_b: float, t_r: float, v0: float, v1: float, reverse: bool) -> Tabulated:
    """v0 held over the burn-in, then linear to v1 over the ramp (and back to v0 over as long)."""
    times = (0.0, t_b, t_b + t_r) + ((t_b + 2 * t_r,) if reverse else ())
    values = (v0, v0, v1) + ((v0,) if reverse else ())
    return Tabulated(times, values)


def _gain(a: PathwayArgs, a_lin: float) -> tuple[float, float]:
    """(alpha at the ramp's start, alpha at its end) of the member's class, given the member's own
    alpha_lin at the path's start."""
    top = a_lin + a.pathway.margin + (a.null_offset if a.cls == "null" else 0.0)
    start = top + (0.2 - a.pathway.margin if a.pathway.kind == "reengage" else 0.0)
    return round(start, 12), round(top, 12)


def _config(a: PathwayArgs, steps: int, a_lin: float = 0.0) -> SimulationConfig:
    """The member's configuration: schedules of alpha, D and sigma, the release times or the
    refractory controller, the noise structure (module docstring)."""
    p, t_b, t_r = a.pathway, a.n_burn * a.dt, a.n_ramp * a.dt
    a0, a1 = _gain(a, a_lin)
    alpha = _path(t_b, t_r, a0, a1, a.reverse)
    sigma = a.sigma if a.noisy else 0.0
    cmap = ControlMapParams()
    if p.kind == "nc":
        if p.release == "uniform":
            cmap = ControlMapParams(release="uniform", release_t0=t_b, release_t1=t_b + t_r / p.release_fraction)
        else:  # rows (y + 1/2) / speed after t0: the front crosses release_fraction L rows by the ramp's end
            cmap = ControlMapParams(release="front", release_t0=t_b, release_speed=p.release_fraction * a.L / t_r)
    elif p.kind == "reengage":
        cmap = ControlMapParams(refractory_t=p.refractory_t, refractory_V=p.refractory_V)
    return SimulationConfig(
        tissue=TissueParams(L=a.L, D=a.D, nc=a.nc),
        noise=NoiseParams(sigma=sigma, sigma_obs=a.sigma_obs if not a.reverse else 0.0,
                          tau_n=p.tau_n if p.kind == "noise" else 0.0, ell_n=p.ell_n if p.kind == "noise" else 0.0),
        integration=IntegrationParams(dt=a.dt, steps=int(steps)),
        schedule=alpha,
        seed=a.seed,
        members=1,
        control_map=cmap,
        D_schedule=_path(t_b, t_r, a.D, p.D_end, a.reverse) if p.kind == "D" else None,
        sigma_schedule=_path(t_b, t_r, sigma, p.sigma_end, a.reverse) if p.kind == "noise" and a.noisy else None,
    )


def _coordinate(a: PathwayArgs, cfg: SimulationConfig, tissue, t: float) -> float:
    """The pathway's coordinate at time t: D, n_c (controlled and not released), sigma or alpha."""
    if not math.isfinite(t):
        return math.nan
    k = a.pathway.kind
    if k == "D":
        return float(cfg.coupling_schedule.alpha(t))
    if k == "nc":
        return float(released_fraction(tissue.controlled, tissue.release, np.array([t]))[0])
    if k == "noise":
        return float(cfg.noise_schedule.alpha(t))
    return float(cfg.alpha_schedule.alpha(t))


def _alpha_lin(a: PathwayArgs, tis, D: float, tol: float = 1e-4):
    """alpha_lin (:class:`~myometrium.analysis.linear_stability.LinearBoundary`) of the tissue's
    controlled set at coupling D, its release times and sensitivities left aside (a released site
    is an uncontrolled one: the caller removes it from ``ctrl``)."""
    from ..analysis.linear_stability import linear_critical_gain
    from ..tissue import Tissue

    return linear_critical_gain(Tissue(tis.n_p, tis.ctrl, tis.init), D, alpha_max=a.alpha_max, tol=tol)


def _own_alpha_lin(a: PathwayArgs, tis) -> float:
    """The member's alpha_lin at the path's start (D0, all of C controlled): the gain a controller
    that identifies its boundary correctly sits ``margin`` above."""
    return float(_alpha_lin(a, tis, a.D).alpha_lin)


def _criterion(a: PathwayArgs) -> OnsetCriterion:
    return OnsetCriterion(window=CRITERION["window"], threshold=a.onset_amplitude, k=CRITERION["k"])


def _quiescent(a: PathwayArgs, tis, a0: float):
    """The member's tissue started at its quiescent state: the fixed point at the path's start
    (gain a0, coupling D0, all of C controlled). The pregnancy being modelled is quiescent when
    the pathway begins; a start from small random values (Fig. 2a's) would open every run with a
    transient of the uncontrolled sites that no onset criterion should see."""
    from ..model.lattice_fixed_point import lattice_fixed_point
    from ..tissue import Tissue

    fp = lattice_fixed_point(Tissue(tis.n_p, tis.ctrl, tis.init), a.D, a0)
    return Tissue(tis.n_p, tis.ctrl, fp.state, tis.gain, tis.release)


def pathway_task(a: PathwayArgs) -> xr.Dataset:
    """One member: the sentinel run (``reverse=False``: rolling EWS metrics and the tissue's onset
    with noise) or the forward-and-back run (``reverse=True``: onset on the way out, offset on the
    way back, in the pathway's coordinate), started at the member's quiescent state.

    Returns
    -------
    xarray.Dataset
        ``t_on``, ``p_on`` (time and coordinate of the tissue's onset, ``tissue_onset``),
        ``t_off``, ``p_off`` (of its offset; reverse runs), ``alpha_lin`` (the member's own);
        sentinel runs add ``ews`` (window, metric, subset) and ``window_end_step``. NaN: never.
    """
    from ..engine import simulate, tissues_for

    steps = a.n_burn + a.n_ramp * (2 if a.reverse and a.pathway.kind != "nc" else 1)
    tis = tissues_for(_config(a, steps), [a.member])[0]
    a_lin = _own_alpha_lin(a, tis)
    if not math.isfinite(a_lin):
        raise ParameterError("nc", f"a controlled fraction whose tissues are stabilised below alpha = {a.alpha_max}",
                             a.nc)
    cfg = _config(a, steps, a_lin)
    tis = _quiescent(a, tis, float(cfg.alpha_schedule.alpha(0.0)))
    onset = OnsetObserver(_criterion(a), stride=1)
    obs = [onset]
    ews = None
    if not a.reverse:
        ews = RollingEWS(window=a.window, stride=a.stride, prep=a.prep, schedules=cfg.alpha_schedule)
        obs.append(ews)
    t0 = time.perf_counter()
    # the release times travel on the tissue; the configuration keeps the refractory switch only
    run_cfg = replace(cfg, control_map=ControlMapParams(refractory_V=cfg.control_map.refractory_V,
                                                        refractory_t=cfg.control_map.refractory_t))
    ds = simulate(run_cfg, tissues=tis, member_ids=[a.member], observers=obs)
    site_steps = int(ds.attrs["site_steps"])
    t_on, t_off = tissue_onset(ds["onset_time"].values[0], ds["offset_time"].values[0], a.f_on)
    p_off = _coordinate(a, cfg, tis, t_off)
    if a.reverse and a.pathway.kind == "nc":
        t_off, p_off, extra = _restore(a, cfg, tis, ds) if math.isfinite(t_on) else (math.nan, math.nan, 0)
        site_steps += extra
    out: dict = {
        "t_on": ((), t_on, {"long_name": "tissue onset time", "units": "time"}),
        "p_on": ((), _coordinate(a, cfg, tis, t_on), {"long_name": f"{COORDINATE[a.pathway.kind]} at onset"}),
        "t_off": ((), t_off, {"long_name": "tissue offset time (way back)", "units": "time"}),
        "p_off": ((), p_off, {"long_name": f"{COORDINATE[a.pathway.kind]} at offset"}),
        "alpha_lin": ((), a_lin, {"long_name": "the member's alpha_lin at the path's start"}),
    }
    coords = {}
    if ews is not None:
        out["ews"] = (("window", "metric", "subset"),
                      ds["ews"].isel(member=0).transpose("window", "metric", "subset").values)
        coords = {"window_end_step": ("window", ds["window_end_step"].values),
                  "metric": list(METRICS), "subset": list(SUBSETS)}
    return xr.Dataset(out, coords=coords, attrs={"site_steps": site_steps, "wall_s": time.perf_counter() - t0})


def _restore(a: PathwayArgs, cfg: SimulationConfig, tis, ds) -> tuple[float, float, int]:
    """The ``nc`` pathway's way back: ``back_segments`` quasi-static steps from the forward run's
    final state, step j keeping released the sites the forward run had released by
    t_end - j t_ramp / K, each run for t_ramp / K (noise key of step j: the member's + j); the
    offset is the first step in which fewer than ``f_on`` of the sites oscillate, a site oscillating
    when sqrt(2 power) over the step's second half (a sinusoid's amplitude from its variance)
    exceeds ``onset_amplitude``. Returns (offset time: the end of that step, n_c there,
    site-steps)."""
    from ..engine import simulate
    from ..tissue import Tissue, noise_key

    K = int(a.back_segments)
    seg = max(a.n_ramp // K, 2)
    t_b, t_r = a.n_burn * a.dt, a.n_ramp * a.dt
    t_end = t_b + t_r
    state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
    scfg = replace(cfg, integration=IntegrationParams(dt=a.dt, steps=seg), schedule=None,
                   control=replace(cfg.control, alpha=float(cfg.alpha_schedule.alpha(t_end))),
                   control_map=ControlMapParams())
    site_steps = 0
    key = int(noise_key(a.seed, a.member))
    for j in range(1, K + 1):
        t_j = t_end - j * t_r / K
        rel = np.where(tis.release <= t_j, 0.0, np.inf)
        step_tis = Tissue(tis.n_p, tis.ctrl, state, tis.gain, rel)
        r = simulate(scfg, tissues=step_tis, member_ids=[a.member], noise_keys=[(key + j) % 2**64])
        site_steps += int(r.attrs["site_steps"])
        state = np.stack([r[v].values[0] for v in ("V", "g", "Vp", "mu")])
        amp = np.sqrt(2.0 * r["power"].values[0])  # a sinusoid's amplitude from its variance
        if float((amp > a.onset_amplitude).mean()) < a.f_on:
            return t_end + j * t_r / K, float(released_fraction(tis.controlled, tis.release, np.array([t_j]))[0]), site_steps
    return math.nan, math.nan, site_steps


def linear_path_task(a: PathwayArgs) -> xr.Dataset:
    """The member's linear crossing along its path (noise off): position in the pathway's
    coordinate, time, kind (hopf / fold / none / start), Hopf frequency, alpha_lin there and at
    the start (:func:`~myometrium.analysis.pathways.crossing_along`)."""
    from ..engine import tissues_for
    from ..tissue import Tissue

    tis = tissues_for(_config(a, a.n_burn + a.n_ramp), [a.member])[0]
    a_lin0 = _own_alpha_lin(a, tis)
    cfg = _config(replace(a, reverse=False), a.n_burn + a.n_ramp, a_lin0)
    p, t_b, t_r = a.pathway, a.n_burn * a.dt, a.n_ramp * a.dt
    a0, a1 = _gain(a, a_lin0)
    t0 = time.perf_counter()

    def alin(tissue, D):
        return _alpha_lin(a, tissue, D, tol=a.tol_lin / 10)

    if p.kind == "D":
        cr = crossing_along(lambda D: alin(tis, D), lambda D: a1, a.D, p.D_end, tol=a.tol_lin)
        t_x = t_b + (cr.position - a.D) / (p.D_end - a.D) * t_r if math.isfinite(cr.position) else math.nan
    elif p.kind == "nc":
        c = tis.controlled.ravel()
        order = np.argsort(np.where(c, tis.release.ravel(), np.inf), kind="stable")
        n_end = int((c & (tis.release.ravel() <= t_b + t_r)).sum())

        def released(j):
            ctrl = tis.ctrl.ravel().copy()
            ctrl[order[: int(j)]] = 0.0
            return Tissue(tis.n_p, ctrl.reshape(tis.ctrl.shape), tis.init)

        cr = crossing_along(lambda j: alin(released(j), a.D), lambda j: a1, 0, n_end, tol=1, integer=True)
        if math.isfinite(cr.position):
            j = int(cr.position)
            t_x = float(tis.release.ravel()[order[j - 1]]) if j > 0 else 0.0
            cr = replace(cr, position=(c.sum() - j) / c.size)
        else:
            t_x = math.nan
    else:  # the spectrum does not move: alpha(t) against alpha_lin of the tissue
        b = alin(tis, a.D)
        sched = _path(t_b, t_r, a0, a1, False)
        cr = crossing_along(lambda s: b, lambda s: float(sched.alpha(s)), 0.0, t_b + t_r, tol=a.dt)
        t_x = cr.position
        if math.isfinite(t_x):
            cr = replace(cr, position=float(sched.alpha(t_x)) if p.kind == "reengage" else float(cfg.noise_schedule.alpha(t_x)))
    return xr.Dataset(
        {
            "cross_position": ((), float(cr.position), {"long_name": f"{COORDINATE[p.kind]} at the linear crossing"}),
            "cross_time": ((), float(t_x), {"long_name": "time of the linear crossing"}),
            "cross_kind": ((), cr.kind),
            "cross_omega": ((), float(cr.omega), {"long_name": "Hopf frequency at the crossing"}),
            "alpha_lin_cross": ((), float(cr.alpha_lin)),
            "alpha_path": ((), float(a1)),
            "alpha_lin_start": ((), float(a_lin0), {"long_name": "the member's alpha_lin at the path's start"}),
        },
        attrs={"evaluations": cr.evaluations, "wall_s": time.perf_counter() - t0},
    )


def _seed(p: Pathway, cls: str) -> int:
    """The master seed of a (pathway, class): from the pathway's name, so that a pathway keeps its
    members whatever other pathways a setup holds."""
    return SEED + 10 * (zlib.crc32(p.name.encode()) % 100_000) + CLASSES.index(cls)


def _args(setup: PathwaySetup, i: int, p: Pathway, cls: str, m: int, reverse: bool = False,
          noisy: bool = True) -> PathwayArgs:
    return PathwayArgs(
        pathway=p, L=setup.L, D=setup.D, nc=setup.nc, dt=setup.dt,
        n_burn=setup.n_burn, n_ramp=setup.n_ramp, window=setup.window, stride=setup.stride,
        sigma=setup.sigma, sigma_obs=setup.sigma_obs, prep=setup.prep, null_offset=setup.null_offset,
        onset_amplitude=setup.onset_amplitude, f_on=setup.f_on, seed=_seed(p, "transition" if reverse else cls), member=m, cls=cls, reverse=reverse, noisy=noisy,
        back_segments=setup.back_segments, tol_lin=setup.tol_lin,
    )


def _boundaries(setup: PathwaySetup, ctx: RunContext) -> tuple[np.ndarray, np.ndarray]:
    """alpha_lin(n_c; D) on ``boundary_ncs`` and alpha_lin(D; n_c) on ``boundary_Ds`` (means of
    ``boundary_M`` realisations of the Fig. 2a seed, through the result store)."""
    from .ews import linear_alpha_c

    bn = linear_alpha_c(ctx, list(setup.boundary_ncs), setup.L, setup.D, setup.boundary_M)
    bd = [linear_alpha_c(ctx, [setup.nc], setup.L, D, setup.boundary_M)[setup.nc] for D in setup.boundary_Ds]
    return np.array([bn[n] for n in setup.boundary_ncs]), np.array(bd)


def _score(ews: np.ndarray, ends: np.ndarray, window: int, n_burn: int, dt: float, t_on: float,
           min_windows: int = 8) -> np.ndarray:
    """tau_K (metric, subset) of one member over the ramp's windows that end before its onset;
    -1 (a miss) if fewer than ``min_windows`` remain."""
    starts = ends - window + 1
    ok = starts >= n_burn
    if math.isfinite(t_on):
        ok &= ends * dt < t_on
    if ok.sum() < min_windows:
        return np.full(ews.shape[1:], -1.0)
    return kendall_tau(np.moveaxis(ews[ok], 0, -1), axis=-1)


def compute(profile: Profile, ctx: RunContext, setup: PathwaySetup | None = None) -> xr.Dataset:
    """Figs. PW1 / PW2 data: every pathway's sentinel runs, deterministic forward-and-back runs
    and linear crossings, and the boundaries they are drawn over."""
    from ..runtime import Task, run_tasks

    s = setup if setup is not None else setup_for(profile)
    P, M, Md = len(s.pathways), s.members, s.members_det
    tasks = []
    for i, p in enumerate(s.pathways):
        tasks += [Task(pathway_task, _args(s, i, p, c, m), name=f"pathway {p.name} {c} #{m}")
                  for c in CLASSES for m in range(M)]
        tasks += [Task(pathway_task, _args(s, i, p, "transition", m, True, noisy),
                       name=f"pathway {p.name} back{'' if noisy else ' noise off'} #{m}")
                  for noisy in (True, False) for m in range(Md)]
        tasks += [Task(linear_path_task, _args(s, i, p, "transition", m, True), name=f"pathway {p.name} linear #{m}")
                  for m in range(Md)]
    res = run_tasks(tasks, ctx, label=f"pathways ({profile.name})")
    b_nc, b_D = _boundaries(s, ctx)
    nW = n_windows(s.steps, s.window, s.stride)
    ews = np.full((P, 2, M, nW, len(METRICS), len(SUBSETS)), np.nan)
    tau = np.full((P, 2, M, len(METRICS), len(SUBSETS)), np.nan)
    t_on = np.full((P, 2, M), np.nan)
    a_lin = np.full((P, 2, M), np.nan)
    det = {k: np.full((P, 2, Md), np.nan) for k in ("t_on", "p_on", "t_off", "p_off")}
    lin = {k: np.full((P, Md), np.nan) for k in ("cross_position", "cross_time", "cross_omega", "alpha_lin_cross",
                                                  "alpha_lin_start", "alpha_path")}
    kind = np.full((P, Md), "", dtype=object)
    ends, i, site_steps = None, 0, 0
    for a in range(P):
        for c in range(2):
            for m in range(M):
                r = res[i]
                i += 1
                ends = r["window_end_step"].values
                ews[a, c, m] = r["ews"].values
                t_on[a, c, m] = float(r["t_on"])
                a_lin[a, c, m] = float(r["alpha_lin"])
                site_steps += int(r.attrs["site_steps"])
        for m in range(M):  # null member m sees the windows its transition partner m sees, or fewer
            cut = (t_on[a, 0, m], np.fmin(t_on[a, 0, m], t_on[a, 1, m]))
            for c in range(2):
                tau[a, c, m] = _score(ews[a, c, m], ends, s.window, s.n_burn, s.dt, float(cut[c]))
        for n in range(2):
            for m in range(Md):
                for k, arr in det.items():
                    arr[a, n, m] = float(res[i][k])
                site_steps += int(res[i].attrs["site_steps"])
                i += 1
        for m in range(Md):
            for k, arr in lin.items():
                arr[a, m] = float(res[i][k])
            kind[a, m] = str(res[i]["cross_kind"].values)
            i += 1
    names = [p.name for p in s.pathways]
    tau_da = xr.DataArray(tau, dims=("pathway", "cls", "member", "metric", "subset"),
                          coords={"pathway": names, "cls": list(CLASSES), "metric": list(METRICS), "subset": list(SUBSETS)})
    ev = evaluate_classifier(tau_da, class_dim="cls")
    ld = ("pathway", "member_det")
    out = xr.Dataset(
        {
            "ews": (("pathway", "cls", "member", "window", "metric", "subset"), ews),
            "tau": tau_da.variable,
            "auc": ev["auc"].variable, "fnr_at_fpr": ev["fnr_at_fpr"].variable,
            "t_on": (("pathway", "cls", "member"), t_on, {"long_name": "tissue onset time, noise on"}),
            "alpha_lin": (("pathway", "cls", "member"), a_lin, {"long_name": "member's alpha_lin at the start"}),
            **{f"det_{k}": (("pathway", "noise", "member_det"), v) for k, v in det.items()},
            **{k: (ld, v) for k, v in lin.items()},
            "cross_kind": (ld, kind.astype(str)),
            "boundary_nc": (("b_nc",), b_nc, {"long_name": "alpha_lin(n_c; D)"}),
            "boundary_D": (("b_D",), b_D, {"long_name": "alpha_lin(D; n_c)"}),
            "kind": (("pathway",), [p.kind for p in s.pathways]),
            "margin": (("pathway",), [p.margin for p in s.pathways], {"long_name": "alpha - alpha_lin at the path's end"}),
            "coordinate": (("pathway",), [COORDINATE[p.kind] for p in s.pathways]),
            "start": (("pathway",), [_start(s, p, 0.0) for p in s.pathways]),
            "end": (("pathway",), [_end(s, p, 0.0) for p in s.pathways]),
        },
        coords={"pathway": names, "cls": list(CLASSES), "noise": ["on", "off"], "member": np.arange(M), "member_det": np.arange(Md),
                "metric": list(METRICS), "subset": list(SUBSETS), "b_nc": list(s.boundary_ncs),
                "b_D": list(s.boundary_Ds), "window_end_step": ("window", ends)},
        attrs={"profile": profile.name, "L": s.L, "D": s.D, "nc": s.nc, "members": M,
               "members_det": Md, "dt": s.dt, "n_burn": s.n_burn, "n_ramp": s.n_ramp, "sigma": s.sigma,
               "sigma_obs": s.sigma_obs, "null_offset": s.null_offset, "onset_amplitude": s.onset_amplitude, "f_on": s.f_on,
               "window_steps": s.window, "stride_steps": s.stride, "site_steps_total": site_steps,
               "t_ramp_end": (s.n_burn + s.n_ramp) * s.dt, "t_burn": s.n_burn * s.dt,
               "onset_window": CRITERION["window"], "onset_k": CRITERION["k"], "back_segments": s.back_segments},
    )
    out.attrs["alpha_c"] = float(np.nanmean(a_lin[:, 0]))
    return out.assign(roc_tpr=ev["roc_tpr"])


def _start(s: PathwaySetup, p: Pathway, ac: float) -> float:
    """The pathway's coordinate at the ramp's start (transition class)."""
    return {"D": s.D, "nc": s.nc, "noise": s.sigma, "reengage": ac + 0.2}[p.kind]


def _end(s: PathwaySetup, p: Pathway, ac: float) -> float:
    """... and at its end (n_c: the expected controlled fraction)."""
    return {"D": p.D_end, "nc": s.nc * (1 - p.release_fraction), "noise": p.sigma_end, "reengage": ac + p.margin}[p.kind]


def _compute(profile: Profile, ctx: RunContext) -> xr.Dataset:
    return compute(profile, ctx)


def _plot1(ds: xr.Dataset):
    from ..plotting.pathways import plot_paths

    return plot_paths(ds)


def _plot2(ds: xr.Dataset):
    from ..plotting.pathways import plot_sentinel

    return plot_sentinel(ds)


FIGURES = {
    "PW1": FigureSpec(
        id="PW1",
        title="Pathways through the phase diagram: linear crossings, onset times, hysteresis (Sec. 4)",
        compute=_compute,
        plot=_plot1,
        claims=lazy("claims.pathways", "claims_PW1"),
    ),
    "PW2": FigureSpec(
        id="PW2",
        title="Early warnings per pathway: sentinel AUC and FNR@FPR<0.1 against each pathway's null (Sec. 4)",
        compute=_compute,
        plot=_plot2,
        claims=lazy("claims.pathways", "claims_PW2"),
    ),
}
