"""Fig. 3a-3d: dynamic bifurcations -- slow passage through the Hopf point, hysteresis, and how noise
removes the delay (Sec. 3.2, Eqs. 6-8).

Single cells run through :func:`myometrium.engine.simulate` as ``Tissue.homogeneous(L=1, n_p=1,
controlled=True)`` members started exactly at the fixed point of alpha0 (nothing else: the
deterministic delay is clean), each with its own ``RampDownUp(alpha0, rate, alpha_min)`` schedule;
many members (alpha0 values, noise realisations) run as one batch. Noise realisations of one sigma
are members of one call (sigma is global to a call) and get independent streams from their member
ids. Onsets/offsets come from :mod:`myometrium.analysis.onset`; theory (alpha_c, q(alpha), Eq. 7)
from :mod:`myometrium.analysis.hopf`.

What each figure dataset holds
------------------------------
* **3a** one cell, alpha0 = 0.30, r = 1e-5, down to 0.10 and back: V(t), alpha(t), alpha_c, the
  observed onset and offset, the Eq. (7) prediction, and the onset for a table of detector
  settings (threshold x k) re-detected on the recorded V.
* **3b** sliding-window power of V against alpha for several alpha0 (down and back up); the
  **r-scan**: onsets for r in {1e-3, 1e-4, 1e-5} x several alpha0 against Eq. (7) and the
  Baer--Erneux--Rinzel (BER) limit alpha_c - alpha_onset = alpha0 - alpha_c; and the same cell
  integrated by an independent reference integrator in the plain coordinates and in coordinates
  shifted to the moving equilibrium (:func:`reference_onset`), and in D-digit decimal arithmetic
  (:func:`reference_onset_decimal`), which shows what caps the delay.
* **3c** Delta alpha = <alpha_onset> - alpha_c over realisations per sigma on a log grid;
  (Delta alpha)^2 against ln sigma, linear fit, R^2, and the Berglund--Gentz slope -2 r / |q'(alpha_c)|
  (derivation in :func:`berglund_gentz_slope`); plus a "round-off" grid of tiny sigma (1e-17 ..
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

Why the BER limit fails at small r in double precision (measured in 3b/3c)
---------------------------------------------------------------------------
The Hopf mode decays by exp(int q dt) = exp(-(1/r) int_{alpha_c}^{alpha0} |q| dalpha) before alpha_c
(~220 e-folds for alpha0 = 0.30 at r = 1e-5). It cannot get below the per-step round-off of the
state (~1e-17 for V ~ 0.2): round-off re-seeds the mode like a noise of intensity sigma_eff, and
the onset then follows the stochastic law of 3c instead of Eq. (7). The tiny-sigma grid of 3c and
the shifted-coordinate integration quantify sigma_eff (:func:`effective_noise`); the decimal RK4
removes the cap: at r = 1e-4, alpha0 = 0.40 the onset moves 0.118 (17 digits) -> 0.078 (30) ->
0.044 (45) -> 0.033 (60 digits), Eq. (7) 0.034.

Scales (``Profile``)
--------------------
* ``tiny``: r = 1e-3 everywhere, few members, L = 8 lattice: seconds.
* ``quick``: 3a/3b at the paper's r = 1e-5 (single cells are cheap), 3c at r = 1e-5 with 30
  realisations per sigma, the lattice at L = 16 and r = 5e-5 (not the paper's L = 64, r = 1e-5:
  those take ~3e9 site-steps per realisation), 6 realisations per noise level. About 150 CPU-s.
* ``paper``: r = 1e-5, 100 realisations per sigma, L = 64 with 20 realisations per noise level,
  decimal references at r = 1e-5 with up to 100 digits. Estimated cost: 3a-3c ~10 CPU-min (single
  cells run at ~1e6 member-steps/s), 3d ~1.3e11 site-steps of ramps plus ~1e11 of static
  bisections, i.e. ~3 CPU-hours at 2e7 site-steps/s.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (6)-(8), Fig. 3; Baer, Erneux & Rinzel (1989);
Berglund & Gentz (2006), Sec. 5 (dynamic Hopf bifurcation with noise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..analysis.hopf import critical_gain, predicted_onset, q_of_alpha
from ..analysis.onset import (
    BlockAmplitude,
    OnsetCriterion,
    OnsetObserver,
    SustainedRun,
    alpha_at,
    detect_onset,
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
from ..tissue import Tissue, member_rng, realise_tissue
from .base import FigureSpec, Profile, RunContext

__all__ = [
    "FIGURES",
    "Scale",
    "berglund_gentz_slope",
    "cell_task",
    "effective_noise",
    "lattice_static_task",
    "lattice_task",
    "precision_task",
    "reference_onset",
    "reference_onset_decimal",
    "reference_task",
    "run_slow_passage",
    "scale",
    "single_cell_theory",
]

#: Version of the task outputs, part of every task's arguments (and so of its store key): bump it
#: when a task function's output changes, so stale stored results are not reused.
TASK_SCHEMA = 2

#: The isolated cell of Sec. 3.2: n_p = 1, C_r = 1 (paper's CellParams), gamma = 1, tau = 0, V_T = 0.
N_P = 1
GAMMA = 1.0
VT = 0.0
DT = 0.1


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
            prec_rate=1e-5,
            prec_alpha0=0.30,
            prec_digits=(17, 40, 70, 100),
            **common,
        ),
    )


# --------------------------------------------------------------------------- theory


def single_cell_theory(cell: CellParams | None = None) -> dict[str, float]:
    """alpha_c, omega_c and q'(alpha_c) of the isolated cell (from :mod:`myometrium.analysis.hopf`).

    q'(alpha_c) is a central difference of q(alpha) = Re lambda_max with step 1e-5 (q is smooth
    there; the step balances truncation O(h^2 q''') against round-off O(1e-16 / h)).
    """
    cell = cell or CellParams()
    hr = critical_gain(cell, N_P, GAMMA, VT)
    if hr.status != "critical":
        raise ParameterError("cell", "a cell with a Hopf point (status 'critical')", hr.status)
    h = 1e-5
    dq = (
        q_of_alpha(hr.alpha_c + h, cell, N_P, GAMMA, VT)
        - q_of_alpha(hr.alpha_c - h, cell, N_P, GAMMA, VT)
    ) / (2 * h)
    return {"alpha_c": float(hr.alpha_c), "omega_c": float(hr.omega_c), "dq_dalpha": float(dq)}


def berglund_gentz_slope(rate: float, dq_dalpha: float) -> float:
    """Predicted slope of (Delta alpha)^2 against ln sigma for a linear ramp: -2 r / |q'(alpha_c)|.

    Derivation (linear complex Hopf mode z, Berglund & Gentz 2006, Sec. 5.3): near alpha_c,
    q(alpha(t)) = |q'| r s with s the time since alpha crossed alpha_c, so with additive noise

        dz = (q + i omega) z dt + sigma c dW,   z(s) = e^{Phi(s)} [z_0 e^{Phi_0} + sigma c int e^{-Phi(u)} dW(u)],

    Phi(s) = |q'| r s^2 / 2. Once the deterministic part has decayed below the noise (sigma >>
    e^{-Phi_0}), the stochastic integral dominates; its standard deviation is
    sigma c (pi / (|q'| r))^{1/4} (the integrand is concentrated within 1/sqrt(|q'| r) of the
    crossing). The amplitude reaches the detection threshold a_th when
    |q'| r s^2 / 2 = ln(a_th / sigma) - ln(c (pi/(|q'| r))^{1/4}); with Delta alpha = -r s this is

        (Delta alpha)^2 = (2 r / |q'|) ln(1 / sigma) + const(a_th, c, r),

    so d(Delta alpha)^2 / d ln sigma = -2 r / |q'(alpha_c)|, independent of the threshold and of the
    projection c of the V-noise on the mode (they only move the constant).
    """
    return -2.0 * float(rate) / abs(float(dq_dalpha))


def effective_noise(delta2_det: float, intercept: float, slope: float) -> float:
    """sigma_eff at which the fitted stochastic law (Delta alpha)^2 = intercept + slope ln sigma
    equals the deterministic (sigma = 0) squared shift: the noise level that round-off acts like."""
    if (
        not (np.isfinite(delta2_det) and np.isfinite(intercept) and np.isfinite(slope))
        or slope == 0
    ):
        return float("nan")
    return float(np.exp((delta2_det - intercept) / slope))


# --------------------------------------------------------------------------- single-cell tasks


def _criterion(a: dict) -> OnsetCriterion:
    return OnsetCriterion(**a.get("criterion", {}))


def cell_task(a: dict) -> xr.Dataset:
    """A batch of isolated cells on ``RampDownUp`` ramps through the engine.

    ``a`` keys: ``alpha0`` (list, one per member), ``rate``, ``alpha_min``, ``sigma``, ``member0``
    (first global member id; members get ids member0, member0 + 1, ...), ``seed``, ``stop``
    ("onset": run the decreasing branch only and stop each member at its confirmed onset; null: the
    whole down-up ramp, then ``t_after`` time units at the final alpha, default 0), ``record_stride``
    (0: none; else V recorded at this stride), ``rolling``
    ([window, step] in steps, or null), ``criterion`` (OnsetCriterion fields), ``dt``.

    Each member starts at the fixed point (V*, g*, Vp*, mu*) of its alpha0.
    """
    cell = CellParams()
    a0 = [float(x) for x in a["alpha0"]]
    B = len(a0)
    rate, amin, dt = float(a["rate"]), float(a["alpha_min"]), float(a.get("dt", DT))
    scheds = [RampDownUp(alpha0=x, rate=rate, alpha_min=amin) for x in a0]
    stop = a.get("stop")
    # after the ramp alpha is held at its end value for t_after (lets a slow offset complete)
    t_total = max(
        s.t_turn if stop == "onset" else s.t_end + float(a.get("t_after", 0.0)) for s in scheds
    )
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
        noise=NoiseParams(sigma=float(a["sigma"])),
        integration=IntegrationParams(dt=dt, steps=steps),
        seed=int(a["seed"]),
        members=B,
    )
    crit = _criterion(a)
    obs_on = OnsetObserver(crit, stride=1, stop=stop, schedules=scheds)
    obs = []
    if a.get("record_stride"):
        obs.append(MemoryRecorder(("V",), stride=int(a["record_stride"])))
    if a.get("rolling"):
        w, st = (int(x) for x in a["rolling"])
        obs.append(RollingPower(window=w, step=st))
    ids = list(range(int(a["member0"]), int(a["member0"]) + B))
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
            "sigma": float(a["sigma"]),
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
        w = float(a["rolling"][0]) * dt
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


def _cell_tasks(
    label: str, base: dict, alpha0s, n_members: int | None = None, batch: int = 50
) -> list:
    """``cell_task`` tasks over members (one member per alpha0, or ``n_members`` realisations of one
    alpha0), at most ``batch`` members per task."""
    from ..runtime import Task

    a0 = [float(x) for x in alpha0s] if n_members is None else [float(alpha0s)] * int(n_members)
    return [
        Task(
            cell_task,
            dict(base, alpha0=a0[i0 : i0 + batch], member0=i0, schema=TASK_SCHEMA),
            name=f"{label} members {i0}..",
        )
        for i0 in range(0, len(a0), batch)
    ]


def _run_groups(ctx: RunContext, label: str, groups: list[list], extra: list | None = None):
    """Run several groups of tasks in ONE ``run_tasks`` call (so the executor parallelises across
    groups); each group of ``cell_task`` results is concatenated over ``member``. Returns
    (list of group Datasets, list of the ``extra`` tasks' Datasets)."""
    from ..runtime import run_tasks

    extra = list(extra or [])
    flat = [t for g in groups for t in g] + extra
    res = run_tasks(flat, ctx, label=label)
    out, i = [], 0
    for g in groups:
        out.append(xr.concat(res[i : i + len(g)], dim="member"))
        i += len(g)
    return out, res[i:]


# --------------------------------------------------------------------------- reference integrator


def reference_onset(
    alpha0: float,
    rate: float,
    alpha_stop: float,
    *,
    shifted: bool,
    crit: OnsetCriterion | None = None,
    dt: float = DT,
    cell: CellParams | None = None,
) -> dict:
    """Onset of one noiseless cell on alpha(t) = alpha0 - r t by an independent scalar RK4.

    A second implementation of the engine's scheme (classical RK4, alpha at the stage times), in
    one of two formulations:

    * ``shifted=False``: the plain state x = (V, g, Vp, mu), as the engine integrates it. The state
      is O(0.2), so each step adds round-off ~1e-17 to it.
    * ``shifted=True``: the deviation y = x - x*(alpha(t)) from the moving fixed point, with the
      cubic expanded exactly about V* so that F(x*) = 0 drops out symbolically::

          du/dt = A[f1 u + f2 u^2 - u^3] - w + n_p C_r (p - u) - m + r dV*/dalpha
          dw/dt = eps (u - w)                                   + r dV*/dalpha
          dp/dt = -K p - C_r (p - u)                            + r C_r/(K + C_r) dV*/dalpha
          dm/dt = gamma (alpha u - m)                           + r (V* - V_T + alpha dV*/dalpha)

      f1 = -3V*^2 + 2(1 + omega)V* - omega, f2 = 1 + omega - 3V*, dV*/dalpha = (V* - V_T)/(G'(V*) - alpha)
      (implicit differentiation of Eq. 6). Round-off now scales with |y| ~ r (the adiabatic lag),
      i.e. it is ~1e-5 times smaller at r = 1e-5: the same float64 arithmetic with a far smaller
      effective noise. The physics is identical (the expansion is exact).

    The onset is detected on V (plain) or on u (shifted: the amplitude about the moving
    equilibrium itself) with the same criterion, streamed block by block; the run stops at the
    confirmed onset or at ``alpha_stop``.

    Returns
    -------
    dict with ``onset_time``, ``onset_alpha`` (NaN if none before alpha_stop), ``steps``.
    """
    cell = cell or CellParams()
    crit = crit or OnsetCriterion()
    A, om, eps, K, VpR, Cr = cell.A, cell.omega, cell.eps, cell.K, cell.VpR, cell.Cr
    npc = N_P * Cr
    ct = K * Cr / (K + Cr)
    gam, r, h = GAMMA, float(rate), float(dt)
    nblk = crit.block_steps(h)
    acc = BlockAmplitude(nblk, 1)
    sm = SustainedRun(crit, 1)
    x0 = controlled_fixed_point(alpha0, cell, N_P, VT)
    n_max = math.ceil((alpha0 - alpha_stop) / r / h)

    def vstar(al, V):  # Newton on G(V) - al (V - VT) = 0 from a nearby V
        for _ in range(3):
            f = A * V * (V - om) * (1 - V) - V + N_P * ct * (VpR - V) - al * (V - VT)
            d = A * (-3 * V * V + 2 * (1 + om) * V - om) - 1 - N_P * ct - al
            V = V - f / d
        return V

    if shifted:
        s = [0.0, 0.0, 0.0, 0.0]
        Vs = float(x0[0])

        def F(y, al, Vs):
            u, w, p, m = y
            f1 = -3 * Vs * Vs + 2 * (1 + om) * Vs - om
            f2 = 1 + om - 3 * Vs
            dVs = (Vs - VT) / (A * f1 - 1 - N_P * ct - al)
            return (
                A * (f1 * u + f2 * u * u - u * u * u) - w + npc * (p - u) - m + r * dVs,
                eps * (u - w) + r * dVs,
                -K * p - Cr * (p - u) + r * Cr / (K + Cr) * dVs,
                gam * (al * u - m) + r * (Vs - VT + al * dVs),
            )
    else:
        s = [float(v) for v in x0]
        Vs = 0.0

        def F(y, al, Vs):
            V, g, Vp, mu = y
            return (
                A * V * (V - om) * (1 - V) - g + npc * (Vp - V) - mu,
                eps * (V - g),
                K * (VpR - Vp) - Cr * (Vp - V),
                gam * (al * (V - VT) - mu),
            )

    buf = np.empty((nblk, 1))
    j = 0
    k = 0
    Vs0 = Vs
    while k < n_max:
        t = k * h
        a0_, a1_, a2_ = alpha0 - r * t, alpha0 - r * (t + 0.5 * h), alpha0 - r * (t + h)
        if shifted:
            V0, V1 = Vs0, vstar(a1_, Vs0)
            V2 = vstar(a2_, V1)
        else:
            V0 = V1 = V2 = 0.0
        k1 = F(s, a0_, V0)
        y2 = [s[i] + 0.5 * h * k1[i] for i in range(4)]
        k2 = F(y2, a1_, V1)
        y3 = [s[i] + 0.5 * h * k2[i] for i in range(4)]
        k3 = F(y3, a1_, V1)
        y4 = [s[i] + h * k3[i] for i in range(4)]
        k4 = F(y4, a2_, V2)
        s = [s[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
        Vs0 = V2
        k += 1
        buf[j, 0] = s[0]
        j += 1
        if j == nblk:
            j = 0
            for jb, amp in acc.push(buf):
                tc = h * (1 + jb * nblk + 0.5 * (nblk - 1))
                sm.step(amp, tc)
            if sm.phase[0] >= 1:
                break
    t_on = float(sm.onset[0])
    return {
        "onset_time": t_on,
        "onset_alpha": alpha0 - r * t_on if np.isfinite(t_on) else float("nan"),
        "steps": k,
    }


def reference_onset_decimal(
    alpha0: float,
    rate: float,
    alpha_stop: float,
    digits: int = 60,
    *,
    crit: OnsetCriterion | None = None,
    dt: float = DT,
    cell: CellParams | None = None,
) -> dict:
    """Onset of one noiseless cell by the same scalar RK4 in ``digits``-digit decimal arithmetic.

    The plain formulation of :func:`reference_onset` with every operation in
    :mod:`decimal` (libmpdec, correctly rounded) at ``digits`` significant digits, so the round-off
    that re-seeds the Hopf mode is ~10^-digits instead of ~1e-17. The fixed point of alpha0 is
    Newton-polished in the same precision. Where the float64 onset is capped by round-off, this one
    moves towards the integral balance Eq. (7) as ``digits`` grows (by ~ln(10) e-folds of decay per
    digit); where it is not capped the two agree. The detector reads float(V).

    Returns
    -------
    dict with ``onset_time``, ``onset_alpha`` (NaN if none before alpha_stop), ``steps``.
    """
    import decimal

    cell = cell or CellParams()
    crit = crit or OnsetCriterion()
    with decimal.localcontext() as ctx:
        ctx.prec = int(digits)
        D = decimal.Decimal
        A, om, eps, K, VpR, Cr = (
            D(repr(float(x))) for x in (cell.A, cell.omega, cell.eps, cell.K, cell.VpR, cell.Cr)
        )
        one, two, half, six = D(1), D(2), D("0.5"), D(6)
        npc = D(N_P) * Cr
        ct = K * Cr / (K + Cr)
        gam, vt = D(repr(GAMMA)), D(repr(VT))
        a0, r, h = D(repr(float(alpha0))), D(repr(float(rate))), D(repr(float(dt)))
        V = D(repr(float(controlled_fixed_point(alpha0, cell, N_P, VT)[0])))
        for _ in range(8):  # Newton on G(V) - alpha0 (V - V_T) = 0 at this precision
            f = A * V * (V - om) * (one - V) - V + D(N_P) * ct * (VpR - V) - a0 * (V - vt)
            d = A * (-3 * V * V + 2 * (one + om) * V - om) - one - D(N_P) * ct - a0
            V = V - f / d
        y = [V, V, (K * VpR + Cr * V) / (K + Cr), a0 * (V - vt)]

        def F(y, al):
            V, g, Vp, mu = y
            return (
                A * V * (V - om) * (one - V) - g + npc * (Vp - V) - mu,
                eps * (V - g),
                K * (VpR - Vp) - Cr * (Vp - V),
                gam * (al * (V - vt) - mu),
            )

        nblk = crit.block_steps(float(dt))
        acc = BlockAmplitude(nblk, 1)
        sm = SustainedRun(crit, 1)
        buf = np.empty((nblk, 1))
        n_max = math.ceil((alpha0 - alpha_stop) / rate / dt)
        j = k = 0
        while k < n_max:
            t = k * h
            al0, al1, al2 = a0 - r * t, a0 - r * (t + half * h), a0 - r * (t + h)
            k1 = F(y, al0)
            k2 = F([y[i] + half * h * k1[i] for i in range(4)], al1)
            k3 = F([y[i] + half * h * k2[i] for i in range(4)], al1)
            k4 = F([y[i] + h * k3[i] for i in range(4)], al2)
            y = [y[i] + h / six * (k1[i] + two * k2[i] + two * k3[i] + k4[i]) for i in range(4)]
            k += 1
            buf[j, 0] = float(y[0])
            j += 1
            if j == nblk:
                j = 0
                for jb, amp in acc.push(buf):
                    sm.step(amp, float(dt) * (1 + jb * nblk + 0.5 * (nblk - 1)))
                if sm.phase[0] >= 1:
                    break
    t_on = float(sm.onset[0])
    return {
        "onset_time": t_on,
        "onset_alpha": alpha0 - rate * t_on if np.isfinite(t_on) else float("nan"),
        "steps": k,
    }


def precision_task(a: dict) -> xr.Dataset:
    """:func:`reference_onset_decimal` at ``a["digits"]`` digits (``a``: alpha0, rate, alpha_stop,
    digits, criterion)."""
    out = reference_onset_decimal(
        float(a["alpha0"]),
        float(a["rate"]),
        float(a["alpha_stop"]),
        int(a["digits"]),
        crit=_criterion(a),
    )
    return xr.Dataset(
        {"prec_onset_alpha": ((), out["onset_alpha"]), "prec_steps": ((), out["steps"])},
        attrs={"digits": int(a["digits"])},
    )


def reference_task(a: dict) -> xr.Dataset:
    """:func:`reference_onset` for one (alpha0, rate) in both formulations (``a``: alpha0, rate,
    alpha_stop, criterion)."""
    crit = _criterion(a)
    rows = [
        reference_onset(
            float(a["alpha0"]), float(a["rate"]), float(a["alpha_stop"]), shifted=sh, crit=crit
        )
        for sh in (False, True)
    ]
    return xr.Dataset(
        {
            "ref_onset_alpha": (("formulation",), [r["onset_alpha"] for r in rows]),
            "ref_onset_time": (("formulation",), [r["onset_time"] for r in rows]),
            "ref_steps": (("formulation",), [r["steps"] for r in rows]),
        },
        coords={"formulation": ["plain", "shifted"]},
        attrs={"alpha0": float(a["alpha0"]), "rate": float(a["rate"])},
    )


# --------------------------------------------------------------------------- lattice tasks


def _lattice_config(a: dict, steps: int, sigma: float) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
        noise=NoiseParams(sigma=float(sigma)),
        integration=IntegrationParams(dt=float(a["dt"]), steps=int(steps)),
        seed=int(a["seed"]),
    )


def _lattice_tissue(a: dict, cfg: SimulationConfig) -> Tissue:
    # realisation m; the same m gives the same tissue with and without noise (common random numbers)
    return realise_tissue(cfg.tissue, member_rng(int(a["seed"]), int(a["m"]), 0))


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


def lattice_task(a: dict) -> xr.Dataset:
    """One lattice realisation m on the down-up ramp: site-mean rolling power (controlled,
    uncontrolled, all) per window and per-site onset/offset times and alphas.

    ``a``: L, D, nc, m, seed, sigma, rate, alpha0, alpha_min, t_burn, dt, rolling [window, step]
    (steps), stride (onset observer), criterion.
    """
    sched = lattice_schedule(
        float(a["alpha0"]),
        float(a["rate"]),
        float(a["alpha_min"]),
        float(a["t_burn"]),
        float(a.get("t_hold", 0.0)),
    )
    dt = float(a["dt"])
    steps = math.ceil(sched.times[-1] / dt)
    cfg = _lattice_config(a, steps, float(a["sigma"]))
    tis = _lattice_tissue(a, cfg)
    w, st = (int(x) for x in a["rolling"])
    rp = RollingPower(window=w, step=st, reduce="subsets")
    on = OnsetObserver(_criterion(a), stride=int(a["stride"]), schedules=sched)
    ds = simulate(cfg, tissues=tis, schedules=sched, member_ids=[int(a["m"])], observers=[rp, on])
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
                (te - w * dt >= float(a["t_burn"])).astype(np.int8),
                {"long_name": "1: window lies after the burn-in hold"},
            ),
            "site_onset_time": (("y", "x"), ds["onset_time"].values[0]),
            "site_onset_alpha": (("y", "x"), ds["onset_alpha"].values[0]),
            "site_offset_alpha": (("y", "x"), ds["offset_alpha"].values[0]),
            "controlled": (("y", "x"), tis.controlled.astype(np.int8)),
        },
        coords={"window_time": ("window", tm), "subset": ["controlled", "uncontrolled", "all"]},
        attrs={
            "m": int(a["m"]),
            "sigma": float(a["sigma"]),
            "t_turn": float(t_turn),
            "wall_s": float(ds.attrs["wall_s"]),
            "site_steps": int(ds.attrs["site_steps"]),
        },
    )


def lattice_static_task(a: dict) -> xr.Dataset:
    """Static alpha_c of realisation m (no noise, constant alpha) by the phase-boundary bisection on
    the same tissue as :func:`lattice_task` (``a``: L, D, nc, m, seed, dt, static_steps, hi, tol)."""
    from ..analysis.phase_boundary import critical_gain_bisection

    cfg = _lattice_config(a, int(a["static_steps"]), 0.0)
    tis = _lattice_tissue(a, cfg)
    res = critical_gain_bisection(tis, cfg, 0.0, float(a["hi"]), float(a["tol"]))
    return xr.Dataset(
        {
            "alpha_c_static": ((), float(res.alpha_c)),
            "alpha_c_static_lo": ((), float(res.bracket[0])),
        },
        attrs={"m": int(a["m"]), "status": res.status},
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
    return dict(
        {
            "rate": float(rate),
            "alpha_min": 0.0,
            "sigma": float(sigma),
            "seed": sc.seed,
            "stop": "onset",
            "record_stride": 0,
            "rolling": None,
            "criterion": {},
            "dt": DT,
        },
        **kw,
    )


def _predicted(alpha0: float, rate: float, floor: float = 0.0) -> float:
    return predicted_onset(
        float(alpha0), float(rate), CellParams(), N_P, GAMMA, VT, alpha_floor=floor
    )


def _ref_stop(ac: float, alpha0: float, rate: float) -> float:
    """Where the reference integration gives up: past the BER onset 2 alpha_c - alpha0 by 0.05 plus
    the k + 1 blocks the criterion needs to confirm an onset."""
    c = OnsetCriterion()
    return max(0.0, 2 * ac - alpha0 - 0.05 - (c.k + 1) * c.window * rate)


def compute_3a(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3a: V(t) of one noiseless cell, alpha0 = 0.30 down to 0.10 and back at rate r."""
    sc = scale(profile)
    th = single_cell_theory()
    base = _base(sc, sc.r_main, stop=None, alpha_min=sc.alpha_min, record_stride=2)
    run = _run_groups(ctx, "fig 3a", [_cell_tasks("fig 3a", base, [sc.alpha0_main])])[0][0].isel(
        member=0
    )
    v = run["V"].values
    t = run["time"].values
    on = np.full((len(SENS_THRESHOLDS), len(SENS_K)), np.nan)
    off = np.full_like(on, np.nan)
    sched = RampDownUp(alpha0=sc.alpha0_main, rate=sc.r_main, alpha_min=sc.alpha_min)
    for i, thr in enumerate(SENS_THRESHOLDS):
        for j, k in enumerate(SENS_K):
            res = detect_onset(v, DT, OnsetCriterion(threshold=thr, k=k), stride=2, t0=float(t[0]))
            on[i, j] = (
                sched.alpha(np.nan_to_num(res.onset_time))
                if np.isfinite(res.onset_time)
                else np.nan
            )
            off[i, j] = (
                sched.alpha(np.nan_to_num(res.offset_time))
                if np.isfinite(res.offset_time)
                else np.nan
            )
    return xr.Dataset(
        {
            "V": (("time",), v, {"long_name": "membrane potential V"}),
            "alpha": (("time",), run["alpha"].values, {"long_name": "control gain alpha(t)"}),
            "onset_time": ((), float(run["onset_time"])),
            "onset_alpha": ((), float(run["onset_alpha"])),
            "offset_time": ((), float(run["offset_time"])),
            "offset_alpha": ((), float(run["offset_alpha"])),
            "alpha_onset_predicted": ((), _predicted(sc.alpha0_main, sc.r_main)),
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
    base = _base(sc, sc.r_main, stop=None, alpha_min=sc.alpha_min, rolling=list(ROLLING_3B))
    groups = [_cell_tasks("fig 3b ramps", base, list(sc.alpha0_3b))]
    groups += [_cell_tasks(f"fig 3b r={r:g}", _base(sc, r), list(sc.alpha0_scan)) for r in sc.rates]
    ref_tasks = [
        Task(
            reference_task,
            {
                "alpha0": sc.alpha0_main,
                "rate": float(r),
                "alpha_stop": _ref_stop(ac, sc.alpha0_main, r),
                "criterion": {},
                "schema": TASK_SCHEMA,
            },
            name=f"reference r={r:g}",
        )
        for r in sc.rates
    ]
    prec_tasks = [
        Task(
            precision_task,
            {
                "alpha0": sc.prec_alpha0,
                "rate": sc.prec_rate,
                "alpha_stop": _ref_stop(ac, sc.prec_alpha0, sc.prec_rate),
                "digits": int(dg),
                "criterion": {},
                "schema": TASK_SCHEMA,
            },
            name=f"decimal reference {dg} digits",
        )
        for dg in sc.prec_digits
    ]
    (ramps, *scans), extra = _run_groups(ctx, "fig 3b", groups, ref_tasks + prec_tasks)
    refs, precs = extra[: len(ref_tasks)], extra[len(ref_tasks) :]
    # members share one run length (the longest ramp); windows after a member's own ramp ended (alpha
    # held at alpha0) are masked so the curves stop where the ramp does
    t_end = np.array(
        [RampDownUp(alpha0=x, rate=sc.r_main, alpha_min=sc.alpha_min).t_end for x in sc.alpha0_3b]
    )
    w_end = ramps["window_time"].values + 0.5 * ROLLING_3B[0] * DT
    ramp_power = np.where(w_end[None, :] <= t_end[:, None], ramps["power"].values, np.nan)
    pred = np.array([_predicted(a0, sc.r_main) for a0 in sc.alpha0_scan])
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
            "prec_predicted": _predicted(sc.prec_alpha0, sc.prec_rate),
            **th,
        },
    )
    # accumulated decay before alpha_c in e-folds: (1/r) int_{alpha_c}^{alpha0} |q| dalpha
    ga = np.linspace(ac, max(sc.alpha0_scan), 400)
    qa = np.abs(q_of_alpha(ga, CellParams(), N_P, GAMMA, VT))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (qa[1:] + qa[:-1]) * np.diff(ga))])
    debt = np.interp(np.asarray(sc.alpha0_scan), ga, cum)
    ds["decay_efolds"] = (
        ("rate", "alpha0"),
        debt[None, :] / np.asarray(sc.rates)[:, None],
        {"long_name": "(1/r) int_{alpha_c}^{alpha0} |q| dalpha (e-folds of decay before alpha_c)"},
    )
    return ds


def compute_3c(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3c: (Delta alpha)^2 against ln sigma, fit, R^2, Berglund--Gentz slope, round-off grid."""
    from ..runtime import Task

    sc = scale(profile)
    th = single_cell_theory()
    ac = th["alpha_c"]
    sig_all = list(sc.sigmas) + [s for s in sc.sigmas_roundoff if s not in sc.sigmas]
    groups = []
    for s in sig_all:
        n = sc.n_real if s in sc.sigmas else sc.n_real_roundoff
        n = (
            2 if s == 0.0 else n
        )  # sigma = 0: every member is the same deterministic run (2 checks it)
        groups.append(
            _cell_tasks(
                f"fig 3c sigma={s:g}",
                _base(sc, sc.r_3c, sigma=s),
                sc.alpha0_3c,
                n_members=n,
                batch=sc.batch,
            )
        )
    ref_task = Task(
        reference_task,
        {
            "alpha0": sc.alpha0_3c,
            "rate": float(sc.r_3c),
            "alpha_stop": _ref_stop(ac, sc.alpha0_3c, sc.r_3c),
            "criterion": {},
            "schema": TASK_SCHEMA,
        },
        name=f"reference r={sc.r_3c:g}",
    )
    runs, (ref,) = _run_groups(ctx, "fig 3c", groups, [ref_task])
    rows = [run["onset_alpha"].values for run in runs]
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
    ds = _shift_stats(ds, ac)
    fit = ds.sel(sigma=[s for s in sig_all if s in sc.sigmas])
    x = np.log(fit["sigma"].values)
    y = fit["delta2"].values
    ok = np.isfinite(y)
    slope, icpt = np.polyfit(x[ok], y[ok], 1) if ok.sum() >= 2 else (np.nan, np.nan)
    yhat = icpt + slope * x[ok]
    r2 = (
        1.0 - np.sum((y[ok] - yhat) ** 2) / np.sum((y[ok] - y[ok].mean()) ** 2)
        if ok.sum() >= 3
        else np.nan
    )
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
        "fit_slope": float(slope),
        "fit_intercept": float(icpt),
        "fit_r2": float(r2),
        "bg_slope": float(bg),
        "delta2_deterministic": d2_det,
        "sigma_eff": effective_noise(d2_det, float(icpt), float(slope)),
        "sigma_eff_shifted": effective_noise(float(d2_ref[1]), float(icpt), float(slope)),
        "alpha_onset_predicted": _predicted(sc.alpha0_3c, sc.r_3c),
    }
    return ds


def _shift_stats(ds: xr.Dataset, ac: float) -> xr.Dataset:
    on = ds["onset_alpha"]
    n = np.isfinite(on).sum("realisation")
    mean = on.mean("realisation", skipna=True)
    sd = on.std("realisation", ddof=1, skipna=True).where(n > 1, 0.0)
    d = mean - ac
    return ds.assign(
        n_onset=n,
        delta_alpha=(d.dims, d.values, {"long_name": "Delta alpha = <alpha_onset> - alpha_c"}),
        onset_sd=(sd.dims, sd.values, {"long_name": "SD of alpha_onset over realisations"}),
        delta2=(d.dims, (d**2).values, {"long_name": "(Delta alpha)^2"}),
        delta2_err=(
            d.dims,
            (2 * np.abs(d) * sd).values,
            {"long_name": "error bar of (Delta alpha)^2: 2 |Delta alpha| SD (propagated SD)"},
        ),
    )


def _power_crossings(p: np.ndarray, t: np.ndarray, p_th: float, k: int = 3) -> tuple[float, float]:
    """Times where the site-mean power first exceeds ``p_th`` for k consecutive windows (lattice
    onset) and, after that, first stays below it for k windows (lattice offset); log-interpolated
    between window centres as in :class:`~myometrium.analysis.onset.SustainedRun` (sqrt(2 p) is the
    amplitude of a sinusoid of power p)."""
    sm = SustainedRun(OnsetCriterion(threshold=math.sqrt(2 * p_th), k=k), 1)
    amp = np.sqrt(2 * np.maximum(p, 0.0))
    for j in range(len(t)):
        sm.step(amp[j : j + 1], float(t[j]))
    return float(sm.onset[0]), float(sm.offset[0])


def compute_3d(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 3d: the lattice (n_c = 0.7, D = 1) ramped down past the transition and back, with and
    without noise; per-realisation static alpha_c on the same tissues."""
    from ..runtime import Task, run_tasks

    sc = scale(profile)
    common = {"L": sc.L, "D": 1.0, "nc": 0.7, "seed": sc.seed, "dt": DT, "schema": TASK_SCHEMA}
    static_tasks = [
        Task(
            lattice_static_task,
            dict(common, m=m, static_steps=sc.static_steps, hi=sc.alpha0_3d, tol=sc.static_tol),
            name=f"static m={m}",
        )
        for m in range(sc.n_real_3d)
    ]
    sigmas = (0.0, sc.sigma_3d)
    crit = dict(LATTICE_CRITERION, t_start=sc.t_burn_3d)
    tasks = [
        Task(
            lattice_task,
            dict(
                common,
                m=m,
                sigma=s,
                rate=sc.r_3d,
                alpha0=sc.alpha0_3d,
                alpha_min=sc.alpha_min_3d,
                t_burn=sc.t_burn_3d,
                t_hold=sc.t_hold_3d,
                rolling=list(ROLLING_3D),
                stride=5,
                criterion=crit,
            ),
            name=f"lattice sigma={s:g} m={m}",
        )
        for s in sigmas
        for m in range(sc.n_real_3d)
    ]
    M = sc.n_real_3d
    # one call: the executor runs the static bisections and the ramps side by side
    out = run_tasks(static_tasks + tasks, ctx, label="fig 3d")
    static, res = out[:M], out[M:]
    sched = lattice_schedule(sc.alpha0_3d, sc.r_3d, sc.alpha_min_3d, sc.t_burn_3d, sc.t_hold_3d)
    power = np.stack(
        [np.stack([res[i * M + m]["power"].values for m in range(M)]) for i in range(2)]
    )
    t = res[0]["window_time"].values
    down = res[0]["window_down"].values.astype(bool)
    site_on = np.stack(
        [np.stack([res[i * M + m]["site_onset_time"].values for m in range(M)]) for i in range(2)]
    )
    site_on_a = np.stack(
        [np.stack([res[i * M + m]["site_onset_alpha"].values for m in range(M)]) for i in range(2)]
    )
    site_off_a = np.stack(
        [np.stack([res[i * M + m]["site_offset_alpha"].values for m in range(M)]) for i in range(2)]
    )
    lat_on = np.full((2, M), np.nan)
    lat_off = np.full((2, M), np.nan)
    for i in range(2):
        for m in range(M):
            lat_on[i, m], lat_off[i, m] = _power_crossings(power[i, m, :, 2], t, P_LATTICE)
    ds = xr.Dataset(
        {
            "power": (("sigma", "realisation", "window", "subset"), power),
            "window_alpha": (("window",), res[0]["window_alpha"].values),
            "window_down": (("window",), down.astype(np.int8)),
            "window_ramp": (("window",), res[0]["window_ramp"].values),
            "site_onset_time": (("sigma", "realisation", "y", "x"), site_on),
            "site_onset_alpha": (("sigma", "realisation", "y", "x"), site_on_a),
            "site_offset_alpha": (("sigma", "realisation", "y", "x"), site_off_a),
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


# --------------------------------------------------------------------------- claims


def _row(claim: str, measured: str, ok: bool | None) -> dict[str, str]:
    verdict = "not measurable at this scale" if ok is None else ("holds" if ok else "does not hold")
    return {"claim": claim, "measured": measured, "verdict": verdict}


def claims_3a(ds: xr.Dataset) -> list[dict[str, str]]:
    ac = float(ds.attrs["alpha_c"])
    on, off = float(ds["onset_alpha"]), float(ds["offset_alpha"])
    delay = ac - on
    sens = ds["sens_onset_alpha"]
    spread = float(np.nanmax(np.abs(sens.where(sens["threshold"] < 0.05).values - on)))
    spread01 = float(np.nanmax(np.abs(sens.sel(threshold=0.1).values - on)))
    r = ds.attrs["rate"]
    rows = [
        _row(
            "the onset is delayed past alpha_c (slow passage)",
            f"r={r:g}, alpha0={ds.attrs['alpha0']:g}: alpha_c={ac:.4f}, alpha_onset={on:.4f}, delay alpha_c-alpha_onset="
            f"{delay:.4f}; detector thresholds 1e-4..1e-2 and k = 1..10 move alpha_onset by <= {spread:.4f} "
            f"(threshold 0.1, near the cycle's own amplitude: by {spread01:.4f}); "
            f"Eq. (7) predicts {float(ds['alpha_onset_predicted']):.4f}",
            bool(np.isfinite(delay) and delay > 3 * spread and delay > 0)
            if np.isfinite(on)
            else None,
        )
    ]
    lag = off - ac
    rows.append(
        _row(
            "delay is one-directional (offset ≈ alpha_c)",
            f"alpha_offset - alpha_c = {lag:+.4f} vs alpha_c - alpha_onset = {delay:.4f} (ratio {abs(lag) / delay:.2f}); "
            f"the offset lag shrinks like sqrt(r) (the limit cycle decays at rate |q| ~ |q'|(alpha - alpha_c))",
            bool(abs(lag) < 0.35 * delay) if np.isfinite(off) and np.isfinite(delay) else None,
        )
    )
    return rows


def claims_3b(ds: xr.Dataset) -> list[dict[str, str]]:
    ac = float(ds.attrs["alpha_c"])
    a0 = ds["alpha0"].values
    excess = a0 - ac
    parts = []
    dev_by_rate = {}
    for r in ds["rate"].values:
        on = ds["scan_onset_alpha"].sel(rate=r).values
        rel = (ac - on) / excess - 1.0
        dev_by_rate[float(r)] = float(np.nanmax(np.abs(rel))) if np.isfinite(rel).any() else np.nan
        parts.append(
            f"r={r:g}: (alpha_c-alpha_onset)/(alpha0-alpha_c) = "
            + ", ".join(f"{x:.2f}" for x in (ac - on) / excess)
        )
    ref = ds["ref_onset_alpha"]
    rmin = float(ds["rate"].min())
    ef = ds["decay_efolds"].sel(rate=rmin).values
    txt = (
        f"alpha0 = {', '.join(f'{x:g}' for x in a0)}; "
        + "; ".join(parts)
        + f". At r={rmin:g} the mode must decay by {ef.min():.0f}-{ef.max():.0f} e-folds before alpha_c, "
        f"below float64 round-off (~37 e-folds from O(1)): the delay is capped, not r-independent. "
        f"Reference integrator at alpha0={ds.attrs['alpha0_reference']:g}, r={rmin:g}: plain coordinates "
        f"alpha_onset={float(ref.sel(rate=rmin, formulation='plain')):.4f}, shifted to the moving equilibrium "
        f"(round-off ~1e-5 smaller) {float(ref.sel(rate=rmin, formulation='shifted')):.4f}, BER "
        f"{2 * ac - ds.attrs['alpha0_reference']:.4f}"
    )
    ok = dev_by_rate[rmin] < 0.15
    rows = [_row("alpha_c − alpha_onset ≈ alpha0 − alpha_c as r → 0", txt, ok)]
    if "prec_onset_alpha" in ds:
        po = ds["prec_onset_alpha"]
        pred = float(ds.attrs["prec_predicted"])
        dg = po["digits"].values
        rows.append(
            _row(
                "the float64 cap on the delay is round-off: with more digits the onset moves to Eq. (7)",
                f"alpha0={ds.attrs['prec_alpha0']:g}, r={ds.attrs['prec_rate']:g}, RK4 in decimal arithmetic: "
                + ", ".join(f"{d} digits: {v:.4f}" for d, v in zip(dg, po.values))
                + f"; Eq. (7): {pred:.4f}, BER: {2 * ac - ds.attrs['prec_alpha0']:.4f}",
                bool(abs(float(po.values[-1]) - pred) < 0.005)
                if np.isfinite(po.values[-1])
                else None,
            )
        )
    return rows


def claims_3c(ds: xr.Dataset) -> list[dict[str, str]]:
    a = ds.attrs
    sig = ds["sigma"].values[ds["in_fit"].values]
    rows = [
        _row(
            "(Delta alpha)^2 is linear in log sigma",
            f"sigma = {sig.min():.0e}..{sig.max():.0e} ({np.log10(sig.max() / sig.min()):.0f} decades), "
            f"{int(ds['n_onset'].max())} realisations per sigma, r={a['rate']:g}: fitted slope d(Delta alpha)^2/d ln sigma = "
            f"{a['fit_slope']:.3e}, R^2 = {a['fit_r2']:.3f}; Berglund-Gentz -2r/|q'(alpha_c)| = {a['bg_slope']:.3e} "
            f"(ratio {a['fit_slope'] / a['bg_slope']:.2f})",
            bool(a["fit_r2"] >= 0.9) if np.isfinite(a["fit_r2"]) else None,
        )
    ]
    rows.append(
        _row(
            "slope of (Delta alpha)^2 against ln sigma equals the stochastic-Hopf prediction -2r/|q'(alpha_c)|",
            f"fit {a['fit_slope']:.3e} vs predicted {a['bg_slope']:.3e}",
            bool(abs(a["fit_slope"] / a["bg_slope"] - 1) < 0.3)
            if np.isfinite(a["fit_slope"])
            else None,
        )
    )
    if np.isfinite(a.get("delta2_deterministic", np.nan)):
        rows.append(
            _row(
                "without noise the delay is set by Eq. (7) (deterministic slow passage)",
                f"sigma=0: (Delta alpha)^2 = {a['delta2_deterministic']:.3e}, i.e. alpha_onset = "
                f"{a['alpha_c'] - math.sqrt(a['delta2_deterministic']):.4f} vs Eq. (7) {a['alpha_onset_predicted']:.4f}; "
                f"the fitted noise law meets it at sigma_eff = {a['sigma_eff']:.1e} (float64 round-off acting as noise); "
                f"in shifted coordinates the delay grows to (Delta alpha)^2 = {float(ds['ref_delta2'][1]):.3e} "
                f"(sigma_eff = {a['sigma_eff_shifted']:.1e})",
                bool(
                    abs(
                        a["alpha_c"]
                        - math.sqrt(a["delta2_deterministic"])
                        - a["alpha_onset_predicted"]
                    )
                    < 0.01
                ),
            )
        )
    return rows


def _site_medians(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """Per (sigma, realisation): median over sites of the onset alpha on the decreasing branch and
    of the offset alpha (NaN where fewer than half the sites have one)."""
    on = ds["site_onset_alpha"].values
    t_on = ds["site_onset_time"].values
    on = np.where(t_on <= float(ds.attrs["t_turn"]), on, np.nan)
    off = ds["site_offset_alpha"].values
    S = on.shape[-1] * on.shape[-2]
    on2, off2 = on.reshape(*on.shape[:2], S), off.reshape(*off.shape[:2], S)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med_on = np.where(np.isfinite(on2).mean(-1) >= 0.5, np.nanmedian(on2, axis=-1), np.nan)
            med_off = np.where(
                np.isfinite(off2).mean(-1) >= 0.5, np.nanmedian(off2, axis=-1), np.nan
            )
    return med_on, med_off


def claims_3d(ds: xr.Dataset) -> list[dict[str, str]]:
    import warnings

    ac = ds["alpha_c_static"].values
    med_on, med_off = _site_medians(ds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        delay = np.nanmean(ac[None, :] - med_on, axis=1)
        width = np.nanmean(med_off - med_on, axis=1)
        n_ok = np.isfinite(med_on).sum(axis=1)
    s = ds["sigma"].values
    txt = (
        f"L={ds.attrs['L']}, r={ds.attrs['rate']:g}, alpha0={ds.attrs['alpha0']:g}, "
        f"{ds.sizes['realisation']} realisations; static alpha_c (bisection, same tissues) = "
        f"{np.nanmean(ac):.3f} +- {np.nanstd(ac):.3f}; median-site onset delay alpha_c - alpha_onset: "
        f"sigma=0: {delay[0]:.3f} ({n_ok[0]} realisations with an onset), sigma={s[1]:g}: {delay[1]:.3f} "
        f"({n_ok[1]}); hysteresis width alpha_offset - alpha_onset: {width[0]:.3f} vs {width[1]:.3f}. "
        f"Without noise the onsets sit at the bottom of the ramp (alpha_min = {ds.attrs['alpha_min']:g}, "
        f"held {ds.attrs.get('t_hold', 0):g}) or never come, so the noiseless delay is a lower bound; the "
        f"residual delay with noise is the finite-rate stochastic delay ~ sqrt(2 r ln(1/sigma)/|q'|) of "
        f"Fig. 3c, which vanishes only as r -> 0"
    )
    ok = (
        bool(delay[1] < 0.3 * delay[0] and width[1] < 0.5 * width[0])
        if np.all(np.isfinite(delay)) and np.all(np.isfinite(width))
        else None
    )
    return [_row("noise removes the hysteresis on the lattice", txt, ok)]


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
    if not (np.isfinite(rate) and rate > 0):
        raise ParameterError("rate", "> 0", rate)
    if (
        isinstance(realizations, bool)
        or not isinstance(realizations, (int, np.integer))
        or realizations < 1
    ):
        raise ParameterError("realizations", "an integer >= 1", realizations)
    th = single_cell_theory()
    ac = th["alpha_c"]
    if not alpha0 > ac:
        raise ParameterError(
            "alpha0", f"> alpha_c = {ac:.6g} (the ramp starts on the stable side)", alpha0
        )
    pred = _predicted(alpha0, rate)
    if alpha_min is None:
        lo = min(pred if np.isfinite(pred) else 0.0, ac - 0.05)
        alpha_min = max(0.0, lo - 0.05)
    crit = criterion or OnsetCriterion()
    on, off = [], []
    for i0 in range(0, realizations, batch):
        n = min(batch, realizations - i0)
        ds = cell_task(
            {
                "alpha0": [float(alpha0)] * n,
                "rate": float(rate),
                "alpha_min": float(alpha_min),
                "sigma": float(sigma),
                "member0": i0,
                "seed": int(seed),
                "stop": None,
                "record_stride": 0,
                "rolling": None,
                "criterion": crit.to_dict(),
                "dt": DT,
                "t_after": T_AFTER_CLI,
            }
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


def _lazy(name):
    def plot(ds):
        from ..plotting import slow_passage as P

        return getattr(P, name)(ds)

    plot.__name__ = name
    return plot


FIGURES = {
    "3a": FigureSpec(
        "3a",
        "Slow passage through the Hopf point: V(t) of one cell, alpha ramped down and up",
        compute_3a,
        _lazy("plot_3a"),
        claims_3a,
    ),
    "3b": FigureSpec(
        "3b",
        "Hysteresis: sliding-window power of V against alpha for several alpha0; delay vs theory",
        compute_3b,
        _lazy("plot_3b"),
        claims_3b,
    ),
    "3c": FigureSpec(
        "3c",
        "Noise shortens the delay: (Delta alpha)^2 against log sigma",
        compute_3c,
        _lazy("plot_3c"),
        claims_3c,
    ),
    "3d": FigureSpec(
        "3d",
        "Hysteresis on the lattice (n_c = 0.7, D = 1) with and without noise",
        compute_3d,
        _lazy("plot_3d"),
        claims_3d,
    ),
}
