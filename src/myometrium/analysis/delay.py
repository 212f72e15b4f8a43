"""Delay margin tau_max(alpha) of the single controlled cell (SI "Control in the presence of observation delay").

Theory (:func:`delay_margin`)
-----------------------------
The linearised DDE x' = A0 x + A1 x(t - tau) has the characteristic function
Delta(lambda; tau) = P0(lambda) + alpha e^{-lambda tau} R(lambda) (SI Eq. A6; P0, R real polynomials,
:func:`myometrium.model.cell.char_poly_split`). A root crosses the imaginary axis at lambda = i theta,
theta > 0, exactly when the two Hopf conditions (SI Eq. A7) Re Delta = Im Delta = 0 hold. We solve
them in two decoupled steps:

1. Modulus: |P0(i theta)| = alpha |R(i theta)|. H(s) = P0(s) P0(-s) - alpha^2 R(s) R(-s) is even in s,
   so with s^2 = -w it is a real polynomial h(w) of degree 4; its positive real roots w give every
   crossing frequency theta = sqrt(w) (no starting guesses, none missed).
2. Phase: e^{-i theta tau} = -P0(i theta) / (alpha R(i theta)) fixes theta tau modulo 2 pi, so the
   crossing delays of that frequency are tau_k = (phi + 2 pi k)/theta, phi in (0, 2 pi].

The fixed point does not depend on tau, and at tau = 0 it is stable for alpha > alpha_c. Roots move
continuously with tau, so stability is first lost at the smallest crossing delay over all
frequencies and branches: tau_max = min over theta of phi(theta)/theta. If h has no positive root the
cell is stable for every delay (tau_max = inf). If the cell is already unstable at tau = 0
(alpha <= alpha_c) no delay is tolerable and tau_max = 0.

Simulation (:func:`delay_margin_simulated`)
-------------------------------------------
The nonlinear delayed cell is run with the project's engine (one isolated cell, ``L = 1``),
starting at the fixed point with V raised by a small perturbation, for each tau of a scan. The
oscillation criterion: with windows W1 = [T/2, 3T/4) and W2 = [3T/4, T] of the recorded V, the cell
oscillates if var_W2(V) >= rho var_W1(V) (the perturbation does not decay; in the linear regime
var_W2/var_W1 = exp(Re lambda T/2), so rho = 1 would test the sign of Re lambda exactly) or if
var_W2(V) > p_abs (a saturated limit cycle of macroscopic size), provided var_W2(V) exceeds the
floor (1e-6 perturbation)^2: a perturbation that has decayed a millionfold has reached rounding
level, where the ratio of two round-off variances says nothing. We take rho = 0.95 so that
windows cutting a saturated limit cycle at different phases do not flip the verdict; this
biases tau_max low by at most ln(1/rho) / (T/2) / (d Re lambda / d tau), below the scan resolution
for the default T. The first oscillating tau of the scan is then bracketed and refined by bisection.

References
----------
Ferro, Somazzi & Sornette, SI Eqs. (A4)-(A7) and Fig. A2.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as P

from ..errors import ParameterError
from ..model.cell import char_poly_split, controlled_fixed_point
from ..params import CellParams
from ..validate import finite_real
from .hopf import spectral_abscissa

__all__ = [
    "P_ABS",
    "RHO",
    "crossing_frequencies",
    "delay_margin",
    "delay_margin_curve",
    "delay_margin_simulated",
    "delay_oscillates",
]

_DEFAULT_CELL = CellParams()

#: Ratio of late to early window variance at or above which the delayed cell counts as oscillating.
RHO = 0.95
#: Absolute variance of V in the last window above which the cell counts as oscillating whatever
#: the ratio (limit cycles of the cell have var(V) ~ 1e-2 .. 1e-1; the perturbation starts at 1e-6).
P_ABS = 1.0e-4


def _reflect(p: np.ndarray) -> np.ndarray:
    """Coefficients of p(-s)."""
    return p * (-1.0) ** np.arange(p.size)


def crossing_frequencies(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> np.ndarray:
    """All theta > 0 with |P0(i theta)| = alpha |R(i theta)| (step 1 of the method), sorted."""
    V = controlled_fixed_point(alpha, cell, n_p, VT)[0]
    p0, r = char_poly_split(V, cell, n_p, gamma)
    H = P.polysub(P.polymul(p0, _reflect(p0)), alpha**2 * P.polymul(r, _reflect(r)))
    # H is even in s: H(s) = sum_k H_2k s^2k = sum_k H_2k (-w)^k with w = theta^2
    h = np.array([H[2 * k] * (-1.0) ** k for k in range((H.size + 1) // 2)])
    h = P.polytrim(h, 0.0)
    if h.size < 2:
        return np.zeros(0)
    w = P.polyroots(h)
    scale = max(1.0, float(np.abs(w).max()))
    w = w[(np.abs(w.imag) <= 1e-9 * scale) & (w.real > 0)].real
    return np.sort(np.sqrt(w))


def delay_margin(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> tuple[float, float]:
    """Largest delay tau_max for which the controlled fixed point stays stable, and the Hopf frequency.

    Returns
    -------
    (tau_max, theta) : tuple of float
        ``(0.0, nan)`` if the cell is unstable already at tau = 0 (alpha <= alpha_c); ``(inf, nan)``
        if no delay destabilises it. Otherwise lambda = i theta solves the characteristic equation
        at tau = tau_max.

    References
    ----------
    SI Eqs. (A6)-(A7); method in the module docstring.
    """
    alpha = finite_real("alpha", float(alpha), lo=0.0)
    if spectral_abscissa(alpha, cell, n_p, gamma, VT) >= 0:
        return 0.0, float("nan")
    if alpha == 0.0:
        return float("inf"), float("nan")
    V = controlled_fixed_point(alpha, cell, n_p, VT)[0]
    p0, r = char_poly_split(V, cell, n_p, gamma)
    best = (float("inf"), float("nan"))
    for th in crossing_frequencies(alpha, cell, n_p, gamma, VT):
        s = 1j * th
        z = -P.polyval(s, p0) / (alpha * P.polyval(s, r))  # = e^{-i theta tau}
        phi = (-np.angle(z)) % (2.0 * np.pi)
        if phi <= 1e-14:
            phi = 2.0 * np.pi
        tau = phi / th
        if tau < best[0]:
            best = (float(tau), float(th))
    return best


def delay_margin_curve(
    alphas, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`delay_margin` over an array of gains: (tau_max, theta) arrays."""
    res = [delay_margin(float(a), cell, n_p, gamma, VT) for a in np.atleast_1d(alphas)]
    return np.array([r[0] for r in res]), np.array([r[1] for r in res])


def _simulate_cell(alpha, tau, cell, n_p, gamma, VT, dt, T, perturbation, stride):
    from ..engine import simulate
    from ..observers import MemoryRecorder
    from ..params import ControlParams, IntegrationParams, SimulationConfig, TissueParams
    from ..tissue import Tissue

    x0 = controlled_fixed_point(alpha, cell, float(n_p), VT).copy()
    x0[0] += perturbation
    steps = round(T / dt)
    cfg = SimulationConfig(
        cell=cell,
        tissue=TissueParams(L=1, D=0.0, f=float(n_p), nc=1.0),
        control=ControlParams(alpha=alpha, gamma=gamma, tau=tau, VT=VT),
        integration=IntegrationParams(dt=dt, steps=steps, equilibration=steps // 2),
    )
    rec = MemoryRecorder(("V",), stride=stride)
    ds = simulate(cfg, tissues=Tissue.homogeneous(L=1, n_p=int(n_p), init=tuple(x0)), observers=[rec])
    return ds["rec_V"].values[0, :, 0, 0]


def delay_oscillates(
    alpha: float,
    tau: float,
    cell: CellParams = _DEFAULT_CELL,
    n_p: int = 1,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    dt: float = 0.05,
    T: float = 3000.0,
    perturbation: float = 1e-3,
    rho: float = RHO,
    p_abs: float = P_ABS,
    decay_floor: float = 1e-6,
) -> tuple[bool, float]:
    """Does the nonlinear delayed cell sustain oscillations at (alpha, tau)?

    Runs :func:`myometrium.engine.simulate` on one isolated cell (``Tissue.homogeneous(L=1)``)
    from the fixed point with V + ``perturbation`` and applies the window-variance criterion of the
    module docstring (``decay_floor``: amplitude reduction below which the perturbation counts as
    gone). Returns ``(oscillates, var_W2 / var_W1)``.
    """
    if isinstance(n_p, bool) or int(n_p) != n_p or n_p < 0:
        raise ParameterError("n_p", "a non-negative integer (the engine's lattice carries integer n_p)", n_p)
    if tau != 0 and tau < dt:
        raise ParameterError("tau", f"0 or >= dt = {dt:g}", tau)
    stride = max(1, round(0.5 / dt))  # record every 0.5 time units: >= 20 samples per period
    V = _simulate_cell(float(alpha), float(tau), cell, int(n_p), gamma, VT, dt, T, perturbation, stride)
    n = V.size
    w1 = V[n // 2 : (3 * n) // 4]
    w2 = V[(3 * n) // 4 :]
    v1, v2 = float(np.var(w1)), float(np.var(w2))
    ratio = v2 / v1 if v1 > 0 else (math.inf if v2 > 0 else 0.0)
    alive = v2 > (decay_floor * perturbation) ** 2
    return bool(alive and (ratio >= rho or v2 > p_abs)), ratio


def delay_margin_simulated(
    alpha: float,
    taus,
    cell: CellParams = _DEFAULT_CELL,
    n_p: int = 1,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    refine: int = 4,
    dt: float = 0.05,
    T: float = 3000.0,
    perturbation: float = 1e-3,
    rho: float = RHO,
    p_abs: float = P_ABS,
) -> float:
    """tau_max from direct simulation of the nonlinear delayed cell (SI, "Numerical verification").

    The delays ``taus`` (increasing) are scanned until the first one at which the cell oscillates
    (:func:`delay_oscillates`); the bracket [last stable, first oscillating] is then halved
    ``refine`` times. Returns the midpoint of the final bracket, so the error is at most half the
    final bracket width (the scan step / 2^(refine+1)). NaN if no tau of the scan oscillates; 0 if
    the first one does (the cell is unstable without delay or the scan starts too high).
    """
    taus = np.asarray(taus, dtype=float)
    if taus.ndim != 1 or taus.size < 1 or np.any(np.diff(taus) <= 0):
        raise ParameterError("taus", "a non-empty strictly increasing 1-d sequence", taus)
    kw = {"dt": dt, "T": T, "perturbation": perturbation, "rho": rho, "p_abs": p_abs}
    lo = None
    for tau in taus:
        osc, _ = delay_oscillates(alpha, float(tau), cell, n_p, gamma, VT, **kw)
        if osc:
            hi = float(tau)
            break
        lo = float(tau)
    else:
        return float("nan")
    if lo is None:
        return 0.0
    for _ in range(int(refine)):
        mid = 0.5 * (lo + hi)
        if mid != 0 and mid < dt:
            break
        if delay_oscillates(alpha, mid, cell, n_p, gamma, VT, **kw)[0]:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)
