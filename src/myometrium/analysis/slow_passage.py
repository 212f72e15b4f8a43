"""Theory of the slow passage through the Hopf point (Sec. 3.2, Eqs. 6-8; Fig. 3).

* :func:`single_cell_theory`: alpha_c, omega_c and q'(alpha_c) of the isolated cell of Sec. 3.2;
  :func:`predicted_cell_onset`: the integral balance Eq. (7) for it.
* :func:`berglund_gentz_slope`: the stochastic law of the delay, d(Delta alpha)^2 / d ln sigma;
  :func:`fit_noise_law` fits it; :func:`effective_noise` reads the noise level that float64
  round-off acts like off the fit.
* :func:`decay_efolds`: the decay (1/r) int |q| dalpha the Hopf mode must go through before alpha_c.
* :func:`reference_onset`, :func:`reference_onset_decimal`: the onset of one noiseless cell by the
  reference integrators of :mod:`myometrium.reference_mp`, streamed through the onset detector.
* :func:`shift_stats`, :func:`power_crossings`, :func:`site_medians`: reductions of the Fig. 3c and
  3d Datasets.

Why the Baer--Erneux--Rinzel limit fails at small r in double precision: the Hopf mode decays by
exp(int q dt) = exp(-(1/r) int_{alpha_c}^{alpha0} |q| dalpha) before alpha_c (~220 e-folds for
alpha0 = 0.30 at r = 1e-5). It cannot get below the per-step round-off of the state (~1e-17 for
V ~ 0.2): round-off re-seeds the mode like a noise of intensity sigma_eff, and the onset then
follows the stochastic law of Fig. 3c instead of Eq. (7). The tiny-sigma grid of Fig. 3c and the
shifted-coordinate integration quantify sigma_eff (:func:`effective_noise`); the decimal RK4 removes
the cap: at r = 1e-4, alpha0 = 0.40 the onset moves 0.118 (17 digits) -> 0.078 (30) -> 0.044 (45)
-> 0.033 (60 digits), Eq. (7) 0.034.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (6)-(8), Fig. 3; Baer, Erneux & Rinzel (1989);
Berglund & Gentz (2006), Sec. 5 (dynamic Hopf bifurcation with noise).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import xarray as xr

from ..errors import ParameterError
from ..params import CellParams
from ..reference_mp import ramp_rk4, ramp_rk4_decimal, steps_to
from .hopf import critical_gain, predicted_onset, q_of_alpha
from .onset import BlockAmplitude, OnsetCriterion, SustainedRun

__all__ = [
    "DT",
    "GAMMA",
    "N_P",
    "VT",
    "berglund_gentz_slope",
    "decay_efolds",
    "effective_noise",
    "fit_noise_law",
    "power_crossings",
    "predicted_cell_onset",
    "reference_onset",
    "reference_onset_decimal",
    "reference_stop",
    "shift_stats",
    "single_cell_theory",
    "site_medians",
]

#: The isolated cell of Sec. 3.2: n_p = 1, C_r = 1 (paper's CellParams), gamma = 1, tau = 0, V_T = 0.
N_P = 1
GAMMA = 1.0
VT = 0.0
#: Time step of every slow-passage integration (engine and reference integrators).
DT = 0.1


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


def predicted_cell_onset(alpha0: float, rate: float, floor: float = 0.0) -> float:
    """Eq. (7) (integral balance) for the isolated cell of Sec. 3.2 on alpha0 - r t."""
    return predicted_onset(float(alpha0), float(rate), CellParams(), N_P, GAMMA, VT, alpha_floor=floor)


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


def fit_noise_law(sigma, delta2) -> tuple[float, float, float]:
    """Least-squares line (Delta alpha)^2 = intercept + slope ln sigma over the finite points.

    Returns (slope, intercept, R^2); NaN where fewer than 2 points (3 for R^2) are finite.
    """
    x = np.log(np.asarray(sigma, dtype=float))
    y = np.asarray(delta2, dtype=float)
    ok = np.isfinite(y)
    slope, icpt = np.polyfit(x[ok], y[ok], 1) if ok.sum() >= 2 else (np.nan, np.nan)
    yhat = icpt + slope * x[ok]
    r2 = (
        1.0 - np.sum((y[ok] - yhat) ** 2) / np.sum((y[ok] - y[ok].mean()) ** 2)
        if ok.sum() >= 3
        else np.nan
    )
    return float(slope), float(icpt), float(r2)


def effective_noise(delta2_det: float, intercept: float, slope: float) -> float:
    """sigma_eff at which the fitted stochastic law (Delta alpha)^2 = intercept + slope ln sigma
    equals the deterministic (sigma = 0) squared shift: the noise level that round-off acts like."""
    if (
        not (np.isfinite(delta2_det) and np.isfinite(intercept) and np.isfinite(slope))
        or slope == 0
    ):
        return float("nan")
    return float(np.exp((delta2_det - intercept) / slope))


def decay_efolds(alpha0s, rates, alpha_c: float, cell: CellParams | None = None) -> np.ndarray:
    """(1/r) int_{alpha_c}^{alpha0} |q| dalpha, shape (len(rates), len(alpha0s)): the e-folds of
    decay of the Hopf mode before alpha_c (trapezoid rule on 400 points up to max alpha0)."""
    cell = cell or CellParams()
    a0 = np.asarray(alpha0s, dtype=float)
    ga = np.linspace(alpha_c, max(alpha0s), 400)
    qa = np.abs(q_of_alpha(ga, cell, N_P, GAMMA, VT))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (qa[1:] + qa[:-1]) * np.diff(ga))])
    debt = np.interp(a0, ga, cum)
    return debt[None, :] / np.asarray(rates)[:, None]


def reference_stop(alpha_c: float, alpha0: float, rate: float) -> float:
    """Where the reference integration gives up: past the BER onset 2 alpha_c - alpha0 by 0.05 plus
    the k + 1 blocks the default criterion needs to confirm an onset."""
    c = OnsetCriterion()
    return max(0.0, 2 * alpha_c - alpha0 - 0.05 - (c.k + 1) * c.window * rate)


def _detector(crit: OnsetCriterion, h: float):
    """The onset detector as a block callback of :mod:`myometrium.reference_mp` (stops at the
    confirmed onset); block centre times as in :class:`~myometrium.analysis.onset.OnsetObserver`."""
    nblk = crit.block_steps(h)
    acc = BlockAmplitude(nblk, 1)
    sm = SustainedRun(crit, 1)

    def on_block(buf: np.ndarray) -> bool:
        for jb, amp in acc.push(buf):
            sm.step(amp, h * (1 + jb * nblk + 0.5 * (nblk - 1)))
        return bool(sm.phase[0] >= 1)

    return nblk, on_block, sm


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
    """Onset of one noiseless cell on alpha(t) = alpha0 - r t by the float64 reference RK4.

    :func:`myometrium.reference_mp.ramp_rk4` in the plain (``shifted=False``) or the
    shifted-to-equilibrium formulation; the onset is detected on V (plain) or on u (shifted: the
    amplitude about the moving equilibrium itself) with the same criterion, streamed block by
    block; the run stops at the confirmed onset or at ``alpha_stop``.

    Returns
    -------
    dict with ``onset_time``, ``onset_alpha`` (NaN if none before alpha_stop), ``steps``.
    """
    cell = cell or CellParams()
    crit = crit or OnsetCriterion()
    r, h = float(rate), float(dt)
    nblk, on_block, sm = _detector(crit, h)
    k = ramp_rk4(
        alpha0, r, steps_to(alpha0, alpha_stop, r, h), nblk, on_block,
        shifted=shifted, dt=h, cell=cell, n_p=N_P, gamma=GAMMA, VT=VT,
    )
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
    """Onset of one noiseless cell by the same RK4 in ``digits``-digit decimal arithmetic.

    :func:`myometrium.reference_mp.ramp_rk4_decimal`, the detector reading float(V). Where the
    float64 onset is capped by round-off, this one moves towards the integral balance Eq. (7) as
    ``digits`` grows (by ~ln(10) e-folds of decay per digit); where it is not capped the two agree.

    Returns
    -------
    dict with ``onset_time``, ``onset_alpha`` (NaN if none before alpha_stop), ``steps``.
    """
    cell = cell or CellParams()
    crit = crit or OnsetCriterion()
    nblk, on_block, sm = _detector(crit, float(dt))
    k = ramp_rk4_decimal(
        alpha0, rate, steps_to(alpha0, alpha_stop, rate, dt), nblk, on_block,
        digits=int(digits), dt=dt, cell=cell, n_p=N_P, gamma=GAMMA, VT=VT,
    )
    t_on = float(sm.onset[0])
    return {
        "onset_time": t_on,
        "onset_alpha": alpha0 - rate * t_on if np.isfinite(t_on) else float("nan"),
        "steps": k,
    }


def shift_stats(ds: xr.Dataset, alpha_c: float) -> xr.Dataset:
    """Add Delta alpha = <alpha_onset> - alpha_c, its SD, (Delta alpha)^2 and its error bar over the
    ``realisation`` axis of ``ds["onset_alpha"]`` (Fig. 3c); returns a new Dataset."""
    on = ds["onset_alpha"]
    n = np.isfinite(on).sum("realisation")
    mean = on.mean("realisation", skipna=True)
    sd = on.std("realisation", ddof=1, skipna=True).where(n > 1, 0.0)
    d = mean - alpha_c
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


def power_crossings(p: np.ndarray, t: np.ndarray, p_th: float, k: int = 3) -> tuple[float, float]:
    """Times where the site-mean power first exceeds ``p_th`` for k consecutive windows (lattice
    onset) and, after that, first stays below it for k windows (lattice offset); log-interpolated
    between window centres as in :class:`~myometrium.analysis.onset.SustainedRun` (sqrt(2 p) is the
    amplitude of a sinusoid of power p)."""
    sm = SustainedRun(OnsetCriterion(threshold=math.sqrt(2 * p_th), k=k), 1)
    amp = np.sqrt(2 * np.maximum(p, 0.0))
    for j in range(len(t)):
        sm.step(amp[j : j + 1], float(t[j]))
    return float(sm.onset[0]), float(sm.offset[0])


def site_medians(ds: xr.Dataset) -> tuple[np.ndarray, np.ndarray]:
    """Per (sigma, realisation) of the Fig. 3d Dataset: median over sites of the onset alpha on the
    decreasing branch and of the offset alpha (NaN where fewer than half the sites have one)."""
    on = ds["site_onset_alpha"].values
    t_on = ds["site_onset_time"].values
    on = np.where(t_on <= float(ds.attrs["t_turn"]), on, np.nan)
    off = ds["site_offset_alpha"].values
    S = on.shape[-1] * on.shape[-2]
    on2, off2 = on.reshape(*on.shape[:2], S), off.reshape(*off.shape[:2], S)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med_on = np.where(np.isfinite(on2).mean(-1) >= 0.5, np.nanmedian(on2, axis=-1), np.nan)
        med_off = np.where(np.isfinite(off2).mean(-1) >= 0.5, np.nanmedian(off2, axis=-1), np.nan)
    return med_on, med_off
