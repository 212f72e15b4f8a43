"""Fig. 3a-3d: dynamic bifurcations -- slow passage through the Hopf point, hysteresis, and how noise
removes the delay (Sec. 3.2, Eqs. 6-8).

Single cells run through :func:`myometrium.engine.simulate` as ``Tissue.homogeneous(L=1, n_p=1,
controlled=True)`` members started exactly at the fixed point of alpha0 (nothing else: the
deterministic delay is clean), each with its own ``RampDownUp(alpha0, rate, alpha_min)`` schedule;
many members (alpha0 values, noise realisations) run as one batch. Noise realisations of one sigma
are members of one call (sigma is global to a call) and get independent streams from their member
ids. Onsets/offsets come from :mod:`myometrium.analysis.onset`; theory (alpha_c, q(alpha), Eq. 7,
the stochastic law, the reference integrators' onsets) from :mod:`myometrium.analysis.slow_passage`.
Every task's arguments are a frozen dataclass (:class:`CellTask`, :class:`ReferenceTask`,
:class:`PrecisionTask`, :class:`LatticeTask`, :class:`LatticeStaticTask`); its canonical form is
the task's store key. The claims of Fig. 3 are in :mod:`myometrium.claims.slow_passage`.

What each figure dataset holds
------------------------------
* **3a** one cell, alpha0 = 0.30, r = 1e-5, down to 0.10 and back: V(t), alpha(t), alpha_c, the
  observed onset and offset, the Eq. (7) prediction, and the onset for a table of detector
  settings (threshold x k) re-detected on the recorded V.
* **3b** sliding-window power of V against alpha for several alpha0 (down and back up); the
  **r-scan**: onsets for r in {1e-3, 1e-4, 1e-5} x several alpha0 against Eq. (7) and the
  Baer--Erneux--Rinzel (BER) limit alpha_c - alpha_onset = alpha0 - alpha_c; and the same cell
  integrated by an independent reference integrator in the plain coordinates and in coordinates
  shifted to the moving equilibrium
  (:func:`~myometrium.analysis.slow_passage.reference_onset`), and in D-digit decimal arithmetic
  (:func:`~myometrium.analysis.slow_passage.reference_onset_decimal`), which shows what caps the
  delay (the argument is in :mod:`myometrium.analysis.slow_passage`).
* **3c** Delta alpha = <alpha_onset> - alpha_c over realisations per sigma on a log grid;
  (Delta alpha)^2 against ln sigma, linear fit, R^2, and the Berglund--Gentz slope -2 r / |q'(alpha_c)|
  (derivation in :func:`~myometrium.analysis.slow_passage.berglund_gentz_slope`); plus a "round-off" grid of tiny sigma (1e-17 ..
  1e-13, and 0) whose onsets show the effective noise level of the float64 integration.
* **3d** the lattice (n_c = 0.7, D = 1): site-mean rolling power against alpha down and back up,
  with and without noise (sigma = 0.05, the paper's noise level of Sec. 3.1), per-site onset
  times on the decreasing branch, per-realisation static alpha_c by bisection on the same tissue
  (``analysis.phase_boundary.critical_gain_bisection``: the static reference of exactly the tissue
  that is ramped, rather than the ensemble boundary). The ramp starts at alpha0 = 0.30 (quick) /
  0.40 (paper), right of the boundary: the L = 16 tissues have alpha_c = 0.04..0.12 (bisection,
  which would return NaN for a tissue not suppressed below alpha0); the single-cell threshold is
  0.216 and the two-cell mean-field one (``analysis.meanfield.alpha_c_two_cell``) 0.094 for
  n_p = f = 0.7 and 0.36 for n_p = 1, all below the paper profile's 0.40. The ramp starts after
  1000 time units at alpha0 that let the random
  initial state decay; it goes down to alpha = 0 (alpha >= 0 is physical), holds there 200 time
  units (a deterministic onset delayed past alpha = 0 happens during the hold) and goes back up.

Scales (``Profile``)
--------------------
* ``tiny``: r = 1e-3 everywhere, few members, L = 8 lattice: seconds.
* ``quick``: 3a/3b at the paper's r = 1e-5 (single cells are cheap), 3c at r = 1e-5 with 30
  realisations per sigma, the lattice at L = 16 and r = 5e-5 (not the paper's L = 64, r = 1e-5:
  those take ~3e9 site-steps per realisation), 6 realisations per noise level. About 150 CPU-s.
* ``paper``: r = 1e-5, 100 realisations per sigma, L = 64 with 20 realisations per noise level,
  the decimal references of the quick profile (r = 1e-4, up to 60 digits). Estimated cost: 3a-3c ~10 CPU-min (single
  cells run at ~1e6 member-steps/s), 3d ~1.3e11 site-steps of ramps plus ~1e11 of static
  bisections, i.e. ~3 CPU-hours at 2e7 site-steps/s.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (6)-(8), Fig. 3; Baer, Erneux & Rinzel (1989);
Berglund & Gentz (2006), Sec. 5 (dynamic Hopf bifurcation with noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ..analysis.onset import OnsetCriterion, OnsetObserver, alpha_at, detect_onset
from ..analysis.slow_passage import (
    DT,
    N_P,
    VT,
    berglund_gentz_slope,
    decay_efolds,
    effective_noise,
    fit_noise_law,
    power_crossings,
    predicted_cell_onset,
    reference_onset,
    reference_onset_decimal,
    reference_stop,
    shift_stats,
    single_cell_theory,
)
from ..engine import simulate
from ..errors import ParameterError
from ..model.cell import controlled_fixed_point
from ..observers import MemoryRecorder, RollingPower
from ..params import (
    CellParams,
    IntegrationParams,
    NoiseParams,
    RampDownUp,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from ..tissue import Tissue
from ..validate import finite_real, int_at_least
from .base import FigureSpec, Profile, RunContext, lazy, realisation, run, run_groups

__all__ = [
    "FIGURES",
    "CellTask",
    "LatticeStaticTask",
    "LatticeTask",
    "PrecisionTask",
    "ReferenceTask",
    "Scale",
    "cell_task",
    "lattice_schedule",
    "lattice_static_task",
    "lattice_task",
    "precision_task",
    "reference_task",
    "run_slow_passage",
    "scale",
]

#: Version of the task outputs, a field of every task's arguments (and so of its store key): bump it
#: when a task function's output changes, so stale stored results are not reused.
TASK_SCHEMA = 2


@dataclass(frozen=True)
class Scale:
    """Sizes of one profile (all of it enters the task keys)."""

    r_main: float  # 3a/3b ramp rate
    alpha0_main: float  # 3a start
    alpha_min: float  # bottom of the 3a/3b ramps
    alpha0_3b: tuple[float, ...]
    rates: tuple[float, ...]  # r-scan
    alpha0_scan: tuple[float, ...]
    r_3c: float
    alpha0_3c: float
    sigmas: tuple[float, ...]  # 3c main grid (fit)
    sigmas_roundoff: tuple[float, ...]  # 3c tiny-sigma grid (0 = deterministic)
    n_real: int
    n_real_roundoff: int
    L: int  # 3d lattice
    r_3d: float
    alpha0_3d: float
    alpha_min_3d: float
    sigma_3d: float
    n_real_3d: int
    t_burn_3d: float
    t_hold_3d: float  # hold at alpha_min_3d before going back up
    static_steps: int  # bisection run length for the per-realisation static alpha_c
    static_tol: float
    prec_rate: float  # decimal-precision reference: ramp rate, start and digits
    prec_alpha0: float
    prec_digits: tuple[int, ...]
    batch: int = 50  # members per single-cell task
    seed: int = 20260303


def scale(profile: Profile) -> Scale:
    """The :class:`Scale` of ``profile`` (see the module docstring)."""
    common = {
        "alpha0_main": 0.30,
        "alpha_min": 0.10,
        "alpha0_3c": 0.30,
        "alpha_min_3d": 0.0,
        "t_hold_3d": 200.0,
        "sigma_3d": 0.05,
        "t_burn_3d": 1000.0,
    }
    return profile.pick(
        Scale(
            r_main=1e-3,
            alpha0_3b=(0.26, 0.30),
            rates=(1e-3, 5e-4),
            alpha0_scan=(0.26, 0.30),
            r_3c=1e-3,
            sigmas=(1e-9, 1e-7, 1e-5),
            sigmas_roundoff=(0.0,),
            n_real=4,
            n_real_roundoff=2,
            L=8,
            r_3d=5e-4,
            alpha0_3d=0.30,
            n_real_3d=1,
            static_steps=2000,
            static_tol=0.05,
            prec_rate=1e-3,
            prec_alpha0=0.27,
            prec_digits=(17, 30),
            **common,
        ),
        Scale(
            r_main=1e-5,
            alpha0_3b=(0.25, 0.30, 0.35, 0.40),
            rates=(1e-3, 1e-4, 1e-5),
            alpha0_scan=(0.24, 0.27, 0.30, 0.35, 0.40),
            r_3c=1e-5,
            sigmas=tuple(float(x) for x in 10.0 ** np.arange(-12, -4)),
            sigmas_roundoff=(0.0, 1e-17, 1e-16, 1e-15, 1e-14, 1e-13),
            n_real=30,
            n_real_roundoff=10,
            L=16,
            r_3d=5e-5,
            alpha0_3d=0.30,
            n_real_3d=6,
            static_steps=8000,
            static_tol=0.01,
            prec_rate=1e-4,
            prec_alpha0=0.40,
            prec_digits=(17, 30, 45, 60),
            **common,
        ),
        Scale(
            r_main=1e-5,
            alpha0_3b=(0.25, 0.30, 0.35, 0.40),
            rates=(1e-3, 1e-4, 1e-5),
            alpha0_scan=(0.24, 0.27, 0.30, 0.35, 0.40),
            r_3c=1e-5,
            sigmas=tuple(float(x) for x in 10.0 ** np.arange(-12, -4)),
            sigmas_roundoff=(0.0, 1e-17, 1e-16, 1e-15, 1e-14, 1e-13),
            n_real=100,
            n_real_roundoff=100,
            L=64,
            r_3d=1e-5,
            alpha0_3d=0.40,
            n_real_3d=20,
            static_steps=40_000,
            static_tol=5e-3,
            # the decimal-precision check is a numerical check of the integrator, not a figure of
            # the paper: the paper profile runs the quick profile's (r = 1e-4, up to 60 digits, a
            # few CPU-seconds); at r = 1e-5 with 100 digits it would take hours of decimal arithmetic
            prec_rate=1e-4,
            prec_alpha0=0.40,
            prec_digits=(17, 30, 45, 60),
            **common,
        ),
    )


# --------------------------------------------------------------------------- single-cell tasks


@dataclass(frozen=True)
class CellTask:
    """Arguments of :func:`cell_task`: a batch of isolated cells on ``RampDownUp`` ramps.

    Attributes
    ----------
    alpha0 : start gain of each member (one member per entry).
    rate, alpha_min : ramp rate r and bottom of the ramp.
    sigma : process noise (global to the batch).
    member0 : first global member id; members get ids member0, member0 + 1, ... (their noise
        streams).
    seed : master seed.
    stop : ``"onset"``: run the decreasing branch only and stop each member at its confirmed onset;
        ``None``: the whole down-up ramp, then ``t_after`` time units at the final alpha (lets a
        slow offset complete).
    record_stride : 0: no trajectory; else V recorded at this stride.
    rolling : (window, step) in steps of the sliding-window power, or None.
    criterion : the onset criterion.
    dt : time step.
    """

    alpha0: tuple[float, ...]
    rate: float
    alpha_min: float
    sigma: float
    member0: int
    seed: int
    stop: str | None = "onset"
    record_stride: int = 0
    rolling: tuple[int, int] | None = None
    criterion: OnsetCriterion = field(default_factory=OnsetCriterion)
    dt: float = DT
    t_after: float = 0.0
    schema: int = TASK_SCHEMA

    def __post_init__(self) -> None:
        if self.stop not in (None, "onset"):
            raise ParameterError("stop", "'onset' or None", self.stop)
        if not self.alpha0:
            raise ParameterError("alpha0", "at least one start gain", self.alpha0)


def cell_task(a: CellTask) -> xr.Dataset:
    """A batch of isolated cells on ``RampDownUp`` ramps through the engine (see :class:`CellTask`).

    Each member starts at the fixed point (V*, g*, Vp*, mu*) of its alpha0.
    """
    cell = CellParams()
    a0 = [float(x) for x in a.alpha0]
    B = len(a0)
    rate, amin, dt = float(a.rate), float(a.alpha_min), float(a.dt)
    scheds = [RampDownUp(alpha0=x, rate=rate, alpha_min=amin) for x in a0]
    stop = a.stop
    t_total = max(s.t_turn if stop == "onset" else s.t_end + float(a.t_after) for s in scheds)
    steps = math.ceil(t_total / dt) + 1
    tissues = [
        Tissue.homogeneous(
            L=1,
            n_p=N_P,
            controlled=True,
            init=tuple(float(v) for v in controlled_fixed_point(x, cell, N_P, VT)),
        )
        for x in a0
    ]
    cfg = SimulationConfig(
        cell=cell,
        tissue=TissueParams(L=1, D=0.0, nc=1.0),
        noise=NoiseParams(sigma=float(a.sigma)),
        integration=IntegrationParams(dt=dt, steps=steps),
        seed=int(a.seed),
        members=B,
    )
    crit = a.criterion
    obs_on = OnsetObserver(crit, stride=1, stop=stop, schedules=scheds)
    obs = []
    if a.record_stride:
        obs.append(MemoryRecorder(("V",), stride=int(a.record_stride)))
    if a.rolling:
        w, st = (int(x) for x in a.rolling)
        obs.append(RollingPower(window=w, step=st))
    ids = list(range(int(a.member0), int(a.member0) + B))
    # with stop="onset" the detector is the stop criterion (run as an observer too); else a plain observer
    ds = simulate(
        cfg,
        tissues=tissues,
        schedules=scheds,
        member_ids=ids,
        observers=obs if stop else [*obs, obs_on],
        until=obs_on if stop else None,
        chunk=4096,
    )
    out = xr.Dataset(
        {
            "alpha0": (("member",), np.asarray(a0)),
            "onset_time": (("member",), ds["onset_time"].values[:, 0, 0]),
            "onset_alpha": (("member",), ds["onset_alpha"].values[:, 0, 0]),
            "offset_time": (("member",), ds["offset_time"].values[:, 0, 0]),
            "offset_alpha": (("member",), ds["offset_alpha"].values[:, 0, 0]),
            "steps_done": (("member",), ds["steps_done"].values),
        },
        coords={"member": np.asarray(ids)},
        attrs={
            "rate": rate,
            "alpha_min": amin,
            "sigma": float(a.sigma),
            "criterion": str(crit.to_dict()),
            "wall_s": float(ds.attrs["wall_s"]),
        },
    )
    if "rec_V" in ds:
        out["V"] = (("member", "time"), ds["rec_V"].values[:, :, 0, 0])
        out = out.assign_coords(time=ds["time"].values)
        out["alpha"] = (("member", "time"), np.stack([s.alpha(ds["time"].values) for s in scheds]))
    if "rolling_power" in ds:
        te = ds["window_end_time"].values
        w = float(a.rolling[0]) * dt
        out["power"] = (
            ("member", "window"),
            ds["rolling_power"].values[:, :, 0, 0],
            {"long_name": "power of mean-removed V on sliding windows", "window_time": w},
        )
        out = out.assign_coords(window_time=("window", te - 0.5 * w))
        out["window_alpha"] = (
            ("member", "window"),
            np.stack([s.alpha(te - 0.5 * w) for s in scheds]),
        )
    return out


def _cell_tasks(label: str, base: dict, alpha0s, n_members: int | None = None, batch: int = 50) -> list:
    """``cell_task`` tasks over members (one member per alpha0, or ``n_members`` realisations of one
    alpha0), at most ``batch`` members per task; ``base`` holds the other :class:`CellTask` fields."""
    from ..runtime import Task

    a0 = [float(x) for x in alpha0s] if n_members is None else [float(alpha0s)] * int(n_members)
    return [
        Task(
            cell_task,
            CellTask(alpha0=tuple(a0[i0 : i0 + batch]), member0=i0, **base),
            name=f"{label} members {i0}..",
        )
        for i0 in range(0, len(a0), batch)
    ]


# --------------------------------------------------------------------------- reference tasks


@dataclass(frozen=True)
class ReferenceTask:
    """Arguments of :func:`reference_task`: one (alpha0, rate) down to ``alpha_stop``."""

    alpha0: float
    rate: float
    alpha_stop: float
    criterion: OnsetCriterion = field(default_factory=OnsetCriterion)
    schema: int = TASK_SCHEMA


@dataclass(frozen=True)
class PrecisionTask:
    """Arguments of :func:`precision_task`: :class:`ReferenceTask` plus the number of digits."""

    alpha0: float
    rate: float
    alpha_stop: float
    digits: int
    criterion: OnsetCriterion = field(default_factory=OnsetCriterion)
    schema: int = TASK_SCHEMA


def precision_task(a: PrecisionTask) -> xr.Dataset:
    """:func:`~myometrium.analysis.slow_passage.reference_onset_decimal` at ``a.digits`` digits."""
    out = reference_onset_decimal(
        float(a.alpha0), float(a.rate), float(a.alpha_stop), int(a.digits), crit=a.criterion
    )
    return xr.Dataset(
        {"prec_onset_alpha": ((), out["onset_alpha"]), "prec_steps": ((), out["steps"])},
        attrs={"digits": int(a.digits)},
    )


def reference_task(a: ReferenceTask) -> xr.Dataset:
    """:func:`~myometrium.analysis.slow_passage.reference_onset` for one (alpha0, rate) in both
    formulations (plain, shifted)."""
    rows = [
        reference_onset(float(a.alpha0), float(a.rate), float(a.alpha_stop), shifted=sh, crit=a.criterion)
        for sh in (False, True)
    ]
    return xr.Dataset(
        {
            "ref_onset_alpha": (("formulation",), [r["onset_alpha"] for r in rows]),
            "ref_onset_time": (("formulation",), [r["onset_time"] for r in rows]),
            "ref_steps": (("formulation",), [r["steps"] for r in rows]),
        },
        coords={"formulation": ["plain", "shifted"]},
        attrs={"alpha0": float(a.alpha0), "rate": float(a.rate)},
    )


# --------------------------------------------------------------------------- lattice tasks


@dataclass(frozen=True)
class LatticeStaticTask:
    """Arguments of :func:`lattice_static_task`: realisation ``m`` of the (L, D, n_c) lattice,
    bisected for its static alpha_c in [0, hi] to ``tol`` with runs of ``static_steps``."""

    L: int
    D: float
    nc: float
    m: int
    seed: int
    dt: float
    static_steps: int
    hi: float
    tol: float
    schema: int = TASK_SCHEMA


@dataclass(frozen=True)
class LatticeTask:
    """Arguments of :func:`lattice_task`: realisation ``m`` of the (L, D, n_c) lattice on the
    down-up ramp of :func:`lattice_schedule` with noise ``sigma``; ``rolling`` = (window, step) in
    steps of the rolling power, ``stride`` that of the per-site onset observer."""

    L: int
    D: float
    nc: float
    m: int
    seed: int
    dt: float
    sigma: float
    rate: float
    alpha0: float
    alpha_min: float
    t_burn: float
    t_hold: float
    rolling: tuple[int, int]
    stride: int
    criterion: OnsetCriterion
    schema: int = TASK_SCHEMA


def _lattice_config(a: LatticeTask | LatticeStaticTask, steps: int, sigma: float) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a.L), D=float(a.D), nc=float(a.nc)),
        noise=NoiseParams(sigma=float(sigma)),
        integration=IntegrationParams(dt=float(a.dt), steps=int(steps)),
        seed=int(a.seed),
    )


def _lattice_tissue(a: LatticeTask | LatticeStaticTask, cfg: SimulationConfig) -> Tissue:
    # realisation m; the same m gives the same tissue with and without noise (common random numbers)
    return realisation(cfg.tissue, a.seed, a.m)


def lattice_schedule(
    alpha0: float, rate: float, alpha_min: float, t_burn: float, t_hold: float = 0.0
) -> Tabulated:
    """Hold alpha0 for ``t_burn`` (the small random initial state decays onto the fixed point), then
    alpha0 - r t down to alpha_min, hold it for ``t_hold`` (a delayed onset may need alpha < 0 to
    happen on the ramp; alpha >= 0 is physical, so it happens during the hold instead) and go back
    up at the same rate (Eq. 6, down and up)."""
    t1 = t_burn + (alpha0 - alpha_min) / rate
    t2 = t1 + t_hold
    times = (
        (0.0, t_burn, t1, t2, t2 + (alpha0 - alpha_min) / rate)
        if t_hold > 0
        else (0.0, t_burn, t1, t1 + (alpha0 - alpha_min) / rate)
    )
    values = (
        (alpha0, alpha0, alpha_min, alpha_min, alpha0)
        if t_hold > 0
        else (alpha0, alpha0, alpha_min, alpha0)
    )
    return Tabulated(times=times, values=values)


def lattice_task(a: LatticeTask) -> xr.Dataset:
    """One lattice realisation on the down-up ramp: site-mean rolling power (controlled,
    uncontrolled, all) per window and per-site onset/offset times and alphas."""
    sched = lattice_schedule(
        float(a.alpha0), float(a.rate), float(a.alpha_min), float(a.t_burn), float(a.t_hold)
    )
    dt = float(a.dt)
    steps = math.ceil(sched.times[-1] / dt)
    cfg = _lattice_config(a, steps, float(a.sigma))
    tis = _lattice_tissue(a, cfg)
    w, st = (int(x) for x in a.rolling)
    rp = RollingPower(window=w, step=st, reduce="subsets")
    on = OnsetObserver(a.criterion, stride=int(a.stride), schedules=sched)
    ds = simulate(cfg, tissues=tis, schedules=sched, member_ids=[int(a.m)], observers=[rp, on])
    te = ds["window_end_time"].values
    tm = te - 0.5 * w * dt
    t_turn = sched.times[-2]  # end of the decreasing branch (including the hold at alpha_min)
    return xr.Dataset(
        {
            "power": (
                ("window", "subset"),
                ds["rolling_power"].values[0],
                {"long_name": "site-mean power of mean-removed V on sliding windows"},
            ),
            "window_alpha": (("window",), sched.alpha(tm)),
            "window_down": (("window",), (tm <= t_turn).astype(np.int8)),
            "window_ramp": (
                ("window",),
                (te - w * dt >= float(a.t_burn)).astype(np.int8),
                {"long_name": "1: window lies after the burn-in hold"},
            ),
            "site_onset_time": (("y", "x"), ds["onset_time"].values[0]),
            "site_onset_alpha": (("y", "x"), ds["onset_alpha"].values[0]),
            "site_offset_alpha": (("y", "x"), ds["offset_alpha"].values[0]),
            "controlled": (("y", "x"), tis.controlled.astype(np.int8)),
        },
        coords={"window_time": ("window", tm), "subset": ["controlled", "uncontrolled", "all"]},
        attrs={
            "m": int(a.m),
            "sigma": float(a.sigma),
            "t_turn": float(t_turn),
            "wall_s": float(ds.attrs["wall_s"]),
            "site_steps": int(ds.attrs["site_steps"]),
        },
    )


def lattice_static_task(a: LatticeStaticTask) -> xr.Dataset:
    """Static alpha_c of realisation m (no noise, constant alpha) by the phase-boundary bisection on
    the same tissue as :func:`lattice_task`."""
    from ..analysis.phase_boundary import critical_gain_bisection

    cfg = _lattice_config(a, int(a.static_steps), 0.0)
    tis = _lattice_tissue(a, cfg)
    res = critical_gain_bisection(tis, cfg, 0.0, float(a.hi), float(a.tol))
    return xr.Dataset(
        {
            "alpha_c_static": ((), float(res.alpha_c)),
            "alpha_c_static_lo": ((), float(res.bracket[0])),
        },
        attrs={"m": int(a.m), "status": res.status},
    )


# --------------------------------------------------------------------------- figure computes

#: Detector settings re-applied to the recorded V of Fig. 3a ("report how the results move with it").
#: Thresholds well below the smallest block amplitude of the developed cycle (~0.13) are the
#: meaningful ones; 0.1 is included to show where the criterion breaks down (the cycle itself dips
#: below it, so long runs k of blocks above it start late).
SENS_THRESHOLDS = (1e-4, 1e-3, 1e-2, 1e-1)
SENS_K = (1, 3, 10)
#: Sliding window of the power curves of Fig. 3b: 100 time units (~3.5 periods), every 25.
ROLLING_3B = (1000, 250)
#: Sliding window of the lattice power of Fig. 3d: 100 time units, every 25.
ROLLING_3D = (1000, 250)
#: Lattice onset criterion: the per-site floor matters with sigma = 0.05 (floor amplitude ~0.03),
#: so each site's threshold is max(1e-2, 3 x its median block amplitude over the first 10 blocks of
#: the ramp, i.e. 300 time units at alpha ~ alpha0). The developed oscillation has amplitude ~0.4.
LATTICE_CRITERION = {
    "window": 30.0,
    "threshold": 1e-2,
    "k": 3,
    "baseline_blocks": 10,
    "baseline_factor": 3.0,
}
#: Site-mean power level that separates quiescent (noise floor ~6e-4 at sigma = 0.05, ~1e-7 without)
#: from oscillating (~8e-2) lattices; used for the lattice onset/offset on the power curve.
P_LATTICE = 1e-2


def _base(sc: Scale, rate: float, sigma: float = 0.0, **kw) -> dict:
    """The :class:`CellTask` fields other than alpha0 and member0 (defaults: onset-stopped runs
    from the profile's seed, nothing recorded)."""
    return dict({"rate": float(rate), "alpha_min": 0.0, "sigma": float(sigma), "seed": sc.seed}, **kw)


def _reference_tasks(ac: float, alpha0: float, rates) -> list:
    from ..runtime import Task

    return [
        Task(
            reference_task,
            ReferenceTask(alpha0=alpha0, rate=float(r), alpha_stop=reference_stop(ac, alpha0, r)),
            name=f"reference r={r:g}",
        )
        for r in rates
    ]


def compute_3a(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3a: V(t) of one noiseless cell, alpha0 = 0.30 down to 0.10 and back at rate r."""
    sc = scale(profile)
    th = single_cell_theory()
    base = _base(sc, sc.r_main, stop=None, alpha_min=sc.alpha_min, record_stride=2)
    cell = run_groups(ctx, "fig 3a", [_cell_tasks("fig 3a", base, [sc.alpha0_main])])[0][0].isel(member=0)
    v = cell["V"].values
    t = cell["time"].values
    on = np.full((len(SENS_THRESHOLDS), len(SENS_K)), np.nan)
    off = np.full_like(on, np.nan)
    sched = RampDownUp(alpha0=sc.alpha0_main, rate=sc.r_main, alpha_min=sc.alpha_min)
    for i, thr in enumerate(SENS_THRESHOLDS):
        for j, k in enumerate(SENS_K):
            res = detect_onset(v, DT, OnsetCriterion(threshold=thr, k=k), stride=2, t0=float(t[0]))
            on[i, j] = (
                sched.alpha(np.nan_to_num(res.onset_time)) if np.isfinite(res.onset_time) else np.nan
            )
            off[i, j] = (
                sched.alpha(np.nan_to_num(res.offset_time)) if np.isfinite(res.offset_time) else np.nan
            )
    return xr.Dataset(
        {
            "V": (("time",), v, {"long_name": "membrane potential V"}),
            "alpha": (("time",), cell["alpha"].values, {"long_name": "control gain alpha(t)"}),
            "onset_time": ((), float(cell["onset_time"])),
            "onset_alpha": ((), float(cell["onset_alpha"])),
            "offset_time": ((), float(cell["offset_time"])),
            "offset_alpha": ((), float(cell["offset_alpha"])),
            "alpha_onset_predicted": ((), predicted_cell_onset(sc.alpha0_main, sc.r_main)),
            "sens_onset_alpha": (("threshold", "k"), on),
            "sens_offset_alpha": (("threshold", "k"), off),
        },
        coords={"time": t, "threshold": list(SENS_THRESHOLDS), "k": list(SENS_K)},
        attrs={
            "profile": profile.name,
            "alpha0": sc.alpha0_main,
            "rate": sc.r_main,
            "alpha_min": sc.alpha_min,
            **th,
        },
    )


def compute_3b(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3b (power against alpha for several alpha0) and the delay-vs-theory r-scan."""
    from ..runtime import Task

    sc = scale(profile)
    th = single_cell_theory()
    ac = th["alpha_c"]
    base = _base(sc, sc.r_main, stop=None, alpha_min=sc.alpha_min, rolling=ROLLING_3B)
    groups = [_cell_tasks("fig 3b ramps", base, list(sc.alpha0_3b))]
    groups += [_cell_tasks(f"fig 3b r={r:g}", _base(sc, r), list(sc.alpha0_scan)) for r in sc.rates]
    ref_tasks = _reference_tasks(ac, sc.alpha0_main, sc.rates)
    prec_tasks = [
        Task(
            precision_task,
            PrecisionTask(
                alpha0=sc.prec_alpha0,
                rate=sc.prec_rate,
                alpha_stop=reference_stop(ac, sc.prec_alpha0, sc.prec_rate),
                digits=int(dg),
            ),
            name=f"decimal reference {dg} digits",
        )
        for dg in sc.prec_digits
    ]
    (ramps, *scans), extra = run_groups(ctx, "fig 3b", groups, ref_tasks + prec_tasks)
    refs, precs = extra[: len(ref_tasks)], extra[len(ref_tasks) :]
    # members share one run length (the longest ramp); windows after a member's own ramp ended (alpha
    # held at alpha0) are masked so the curves stop where the ramp does
    t_end = np.array(
        [RampDownUp(alpha0=x, rate=sc.r_main, alpha_min=sc.alpha_min).t_end for x in sc.alpha0_3b]
    )
    w_end = ramps["window_time"].values + 0.5 * ROLLING_3B[0] * DT
    ramp_power = np.where(w_end[None, :] <= t_end[:, None], ramps["power"].values, np.nan)
    pred = np.array([predicted_cell_onset(a0, sc.r_main) for a0 in sc.alpha0_scan])
    scan_on = np.stack([s["onset_alpha"].values for s in scans])
    ds = xr.Dataset(
        {
            "power": (("ramp", "window"), ramp_power),
            "window_alpha": (("ramp", "window"), ramps["window_alpha"].values),
            "ramp_onset_alpha": (("ramp",), ramps["onset_alpha"].values),
            "ramp_offset_alpha": (("ramp",), ramps["offset_alpha"].values),
            "scan_onset_alpha": (
                ("rate", "alpha0"),
                scan_on,
                {"long_name": "measured alpha_onset (engine)"},
            ),
            "predicted_onset_alpha": (("alpha0",), pred, {"long_name": "Eq. (7) integral balance"}),
            "ber_onset_alpha": (
                ("alpha0",),
                2 * ac - np.asarray(sc.alpha0_scan),
                {"long_name": "Baer-Erneux-Rinzel limit 2 alpha_c - alpha0"},
            ),
            "ref_onset_alpha": (
                ("rate", "formulation"),
                np.stack([r["ref_onset_alpha"].values for r in refs]),
                {"long_name": f"reference integrator, alpha0 = {sc.alpha0_main}"},
            ),
            "prec_onset_alpha": (
                ("digits",),
                np.array([float(p["prec_onset_alpha"]) for p in precs]),
                {"long_name": f"decimal RK4, alpha0 = {sc.prec_alpha0}, r = {sc.prec_rate:g}"},
            ),
        },
        coords={
            "digits": list(sc.prec_digits),
            "ramp_alpha0": ("ramp", list(sc.alpha0_3b)),
            "window_time": ramps["window_time"].values,
            "rate": list(sc.rates),
            "alpha0": list(sc.alpha0_scan),
            "formulation": ["plain", "shifted"],
        },
        attrs={
            "profile": profile.name,
            "rate_ramps": sc.r_main,
            "alpha_min": sc.alpha_min,
            "alpha0_reference": sc.alpha0_main,
            "rolling_window_steps": ROLLING_3B[0],
            "prec_rate": sc.prec_rate,
            "prec_alpha0": sc.prec_alpha0,
            "prec_predicted": predicted_cell_onset(sc.prec_alpha0, sc.prec_rate),
            **th,
        },
    )
    ds["decay_efolds"] = (
        ("rate", "alpha0"),
        decay_efolds(sc.alpha0_scan, sc.rates, ac),
        {"long_name": "(1/r) int_{alpha_c}^{alpha0} |q| dalpha (e-folds of decay before alpha_c)"},
    )
    return ds


def compute_3c(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3c: (Delta alpha)^2 against ln sigma, fit, R^2, Berglund--Gentz slope, round-off grid."""
    sc = scale(profile)
    th = single_cell_theory()
    ac = th["alpha_c"]
    sig_all = list(sc.sigmas) + [s for s in sc.sigmas_roundoff if s not in sc.sigmas]
    groups = []
    for s in sig_all:
        n = sc.n_real if s in sc.sigmas else sc.n_real_roundoff
        # sigma = 0: every member is the same deterministic run (2 check it)
        n = 2 if s == 0.0 else n
        groups.append(
            _cell_tasks(
                f"fig 3c sigma={s:g}",
                _base(sc, sc.r_3c, sigma=s),
                sc.alpha0_3c,
                n_members=n,
                batch=sc.batch,
            )
        )
    runs, (ref,) = run_groups(ctx, "fig 3c", groups, _reference_tasks(ac, sc.alpha0_3c, [sc.r_3c]))
    rows = [r["onset_alpha"].values for r in runs]
    nmax = max(len(r) for r in rows)
    onset = np.full((len(sig_all), nmax), np.nan)
    for i, r in enumerate(rows):
        onset[i, : len(r)] = r
    ds = xr.Dataset(
        {
            "onset_alpha": (
                ("sigma", "realisation"),
                onset,
                {"long_name": "alpha_onset per realisation"},
            )
        },
        coords={
            "sigma": sig_all,
            "realisation": np.arange(nmax),
            "in_fit": ("sigma", [s in sc.sigmas for s in sig_all]),
        },
    )
    ds = shift_stats(ds, ac)
    fit = ds.sel(sigma=[s for s in sig_all if s in sc.sigmas])
    slope, icpt, r2 = fit_noise_law(fit["sigma"].values, fit["delta2"].values)
    bg = berglund_gentz_slope(sc.r_3c, th["dq_dalpha"])
    d2_det = float(ds["delta2"].sel(sigma=0.0)) if 0.0 in sig_all else np.nan
    d2_ref = (ref["ref_onset_alpha"].values - ac) ** 2
    ds["ref_delta2"] = (
        ("formulation",),
        d2_ref,
        {"long_name": "(alpha_onset - alpha_c)^2, reference integrator"},
    )
    ds = ds.assign_coords(formulation=["plain", "shifted"])
    ds.attrs = {
        "profile": profile.name,
        "alpha0": sc.alpha0_3c,
        "rate": sc.r_3c,
        **th,
        "fit_slope": slope,
        "fit_intercept": icpt,
        "fit_r2": r2,
        "bg_slope": float(bg),
        "delta2_deterministic": d2_det,
        "sigma_eff": effective_noise(d2_det, icpt, slope),
        "sigma_eff_shifted": effective_noise(float(d2_ref[1]), icpt, slope),
        "alpha_onset_predicted": predicted_cell_onset(sc.alpha0_3c, sc.r_3c),
    }
    return ds


def compute_3d(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3d: the lattice (n_c = 0.7, D = 1) ramped down past the transition and back, with and
    without noise; per-realisation static alpha_c on the same tissues."""
    from ..runtime import Task

    sc = scale(profile)
    common = {"L": sc.L, "D": 1.0, "nc": 0.7, "seed": sc.seed, "dt": DT}
    static_tasks = [
        Task(
            lattice_static_task,
            LatticeStaticTask(m=m, static_steps=sc.static_steps, hi=sc.alpha0_3d, tol=sc.static_tol, **common),
            name=f"static m={m}",
        )
        for m in range(sc.n_real_3d)
    ]
    sigmas = (0.0, sc.sigma_3d)
    crit = dict(LATTICE_CRITERION, t_start=sc.t_burn_3d)
    tasks = [
        Task(
            lattice_task,
            LatticeTask(
                m=m,
                sigma=s,
                rate=sc.r_3d,
                alpha0=sc.alpha0_3d,
                alpha_min=sc.alpha_min_3d,
                t_burn=sc.t_burn_3d,
                t_hold=sc.t_hold_3d,
                rolling=ROLLING_3D,
                stride=5,
                criterion=OnsetCriterion(**crit),
                **common,
            ),
            name=f"lattice sigma={s:g} m={m}",
        )
        for s in sigmas
        for m in range(sc.n_real_3d)
    ]
    M = sc.n_real_3d
    # one call: the executor runs the static bisections and the ramps side by side
    out = run(static_tasks + tasks, ctx, "fig 3d")
    static, res = out[:M], out[M:]
    sched = lattice_schedule(sc.alpha0_3d, sc.r_3d, sc.alpha_min_3d, sc.t_burn_3d, sc.t_hold_3d)

    def stacked(var):
        return np.stack([np.stack([res[i * M + m][var].values for m in range(M)]) for i in range(2)])

    power = stacked("power")
    t = res[0]["window_time"].values
    down = res[0]["window_down"].values.astype(bool)
    lat_on = np.full((2, M), np.nan)
    lat_off = np.full((2, M), np.nan)
    for i in range(2):
        for m in range(M):
            lat_on[i, m], lat_off[i, m] = power_crossings(power[i, m, :, 2], t, P_LATTICE)
    ds = xr.Dataset(
        {
            "power": (("sigma", "realisation", "window", "subset"), power),
            "window_alpha": (("window",), res[0]["window_alpha"].values),
            "window_down": (("window",), down.astype(np.int8)),
            "window_ramp": (("window",), res[0]["window_ramp"].values),
            "site_onset_time": (("sigma", "realisation", "y", "x"), stacked("site_onset_time")),
            "site_onset_alpha": (("sigma", "realisation", "y", "x"), stacked("site_onset_alpha")),
            "site_offset_alpha": (("sigma", "realisation", "y", "x"), stacked("site_offset_alpha")),
            "lattice_onset_time": (
                ("sigma", "realisation"),
                lat_on,
                {"long_name": f"site-mean power > {P_LATTICE:g} for 3 windows (decreasing branch)"},
            ),
            "lattice_onset_alpha": (("sigma", "realisation"), alpha_at(sched, lat_on)),
            "lattice_offset_alpha": (("sigma", "realisation"), alpha_at(sched, lat_off)),
            "alpha_c_static": (
                ("realisation",),
                np.array([float(s["alpha_c_static"]) for s in static]),
                {"long_name": "static alpha_c of the same tissue (bisection, no noise)"},
            ),
        },
        coords={
            "sigma": list(sigmas),
            "realisation": np.arange(M),
            "window_time": t,
            "subset": ["controlled", "uncontrolled", "all"],
        },
        attrs={
            "profile": profile.name,
            "L": sc.L,
            "D": 1.0,
            "nc": 0.7,
            "rate": sc.r_3d,
            "alpha0": sc.alpha0_3d,
            "alpha_min": sc.alpha_min_3d,
            "t_burn": sc.t_burn_3d,
            "t_hold": sc.t_hold_3d,
            "t_turn": float(sched.times[-2]),
            "p_lattice": P_LATTICE,
            "criterion": str(crit),
            "wall_s": float(sum(r.attrs.get("wall_s", 0.0) for r in res)),
        },
    )
    return ds


# --------------------------------------------------------------------------- CLI entry


#: Hold at alpha0 after the ramp back up (CLI): at fast rates the oscillation outlives the ramp
#: (the offset lags alpha_c by ~sqrt(2 r ln(a/a_th) / |q'|), 0.09 at r = 1e-3).
T_AFTER_CLI = 500.0


def run_slow_passage(
    alpha0: float,
    rate: float,
    sigma: float = 0.0,
    realizations: int = 1,
    *,
    alpha_min: float | None = None,
    seed: int = 0,
    criterion: OnsetCriterion | None = None,
    batch: int = 50,
) -> dict:
    """One isolated cell (or ``realizations`` noisy ones) down from alpha0 at ``rate`` and back up.

    ``alpha_min`` defaults to max(0, min(Eq. 7 onset, alpha_c - 0.05) - 0.05), below both the
    predicted and any capped onset. Returns alpha_c, the per-realisation onsets and offsets, the
    Eq. (7) prediction and the mean offset.
    """
    finite_real("rate", rate, lo=0.0, strict=True, allowed="> 0")
    int_at_least("realizations", realizations, 1)
    th = single_cell_theory()
    ac = th["alpha_c"]
    if not alpha0 > ac:
        raise ParameterError(
            "alpha0", f"> alpha_c = {ac:.6g} (the ramp starts on the stable side)", alpha0
        )
    pred = predicted_cell_onset(alpha0, rate)
    if alpha_min is None:
        lo = min(pred if np.isfinite(pred) else 0.0, ac - 0.05)
        alpha_min = max(0.0, lo - 0.05)
    crit = criterion or OnsetCriterion()
    on, off = [], []
    for i0 in range(0, realizations, batch):
        n = min(batch, realizations - i0)
        ds = cell_task(
            CellTask(
                alpha0=(float(alpha0),) * n,
                rate=float(rate),
                alpha_min=float(alpha_min),
                sigma=float(sigma),
                member0=i0,
                seed=int(seed),
                stop=None,
                criterion=crit,
                t_after=T_AFTER_CLI,
            )
        )
        on += ds["onset_alpha"].values.tolist()
        off += ds["offset_alpha"].values.tolist()
    return {
        "alpha_c": ac,
        "alpha_onset": on,
        "alpha_onset_predicted": pred,
        "alpha_offset": float(np.nanmean(off)) if np.isfinite(off).any() else float("nan"),
        "alpha_offset_all": off,
        "alpha_min": float(alpha_min),
        "rate": float(rate),
        "sigma": float(sigma),
    }


# --------------------------------------------------------------------------- registry

FIGURES = {
    "3a": FigureSpec(
        "3a",
        "Slow passage through the Hopf point: V(t) of one cell, alpha ramped down and up",
        compute_3a,
        lazy("plotting.slow_passage", "plot_3a"),
        lazy("claims.slow_passage", "claims_3a"),
    ),
    "3b": FigureSpec(
        "3b",
        "Hysteresis: sliding-window power of V against alpha for several alpha0; delay vs theory",
        compute_3b,
        lazy("plotting.slow_passage", "plot_3b"),
        lazy("claims.slow_passage", "claims_3b"),
    ),
    "3c": FigureSpec(
        "3c",
        "Noise shortens the delay: (Delta alpha)^2 against log sigma",
        compute_3c,
        lazy("plotting.slow_passage", "plot_3c"),
        lazy("claims.slow_passage", "claims_3c"),
    ),
    "3d": FigureSpec(
        "3d",
        "Hysteresis on the lattice (n_c = 0.7, D = 1) with and without noise",
        compute_3d,
        lazy("plotting.slow_passage", "plot_3d"),
        lazy("claims.slow_passage", "claims_3d"),
    ),
}
