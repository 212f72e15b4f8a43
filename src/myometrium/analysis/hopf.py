"""Hopf analysis of the single controlled cell: spectral abscissa, critical gain, slow passage.

* :func:`spectral_abscissa` / :func:`leading_eigenvalue` / :func:`q_of_alpha`: the rightmost
  eigenvalue of the Jacobian (SI Eq. A3) at the controlled fixed point, as a function of alpha.
* :func:`critical_gain`: alpha_c as the root of Lambda_max(alpha) = 0 (SI A1, "we use an equivalent
  and robust condition based on the spectral abscissa").
* :func:`critical_gain_routh_hurwitz`: the same threshold from the Routh--Hurwitz determinant
  Delta_3 = a1 a2 a3 - a3^2 - a1^2 a4 of the closed-form characteristic polynomial (no eigenvalue
  solver involved): an independent cross-check.
* :func:`alpha_c_grid`: alpha_c over a (C_r, n_p) grid (Fig. A1).
* :func:`predicted_onset`: the integral-balance prediction of the delayed Hopf onset for a slow
  linear ramp (Eq. 8).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 and SI A1 (Fig. A1); Sec. 3.2, Eq. (8).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import xarray as xr
from scipy import integrate, optimize

from ..errors import ParameterError
from ..model.cell import char_poly, controlled_fixed_point, controlled_fixed_points, jacobian
from ..params import CellParams
from ..validate import finite_real

__all__ = [
    "DEFAULT_ALPHA_MAX",
    "STATUSES",
    "HopfResult",
    "alpha_c_grid",
    "critical_gain",
    "critical_gain_routh_hurwitz",
    "hurwitz_determinants",
    "leading_eigenvalue",
    "predicted_onset",
    "q_of_alpha",
    "spectral_abscissa",
]

_DEFAULT_CELL = CellParams()

#: Possible values of :attr:`HopfResult.status`.
STATUSES = ("critical", "no_control_needed", "not_stabilisable")

#: Upper end of the alpha range searched for the critical gain. For the paper's parameters the
#: controlled cell is stable for every alpha above alpha_c: as alpha -> infinity two eigenvalues
#: tend to -eps and -(K + C_r) and the other two to the asymptote centroid
#: (f_V(V_T) - n_p C_r - gamma)/2 < 0. alpha_c is below 10 over the whole Fig. A1 grid; 500 leaves
#: a wide margin and is exposed as ``alpha_max``.
DEFAULT_ALPHA_MAX = 500.0


@dataclass(frozen=True)
class HopfResult:
    """Critical gain of the single cell.

    Attributes
    ----------
    alpha_c : float
        The critical gain (NaN unless ``status == "critical"``).
    status : {"critical", "no_control_needed", "not_stabilisable"}
        "no_control_needed": the fixed point is already stable for every alpha in [0, alpha_max];
        "not_stabilisable": it is still unstable at alpha_max.
    fixed_point : ndarray, shape (4,)
        (V*, g*, Vp*, mu*) at alpha_c (at alpha = 0 when no control is needed, at alpha_max when not
        stabilisable).
    omega_c : float
        |Im lambda| of the eigenvalue on the imaginary axis at alpha_c (the Hopf frequency; NaN
        unless critical).
    """

    alpha_c: float
    status: str
    fixed_point: np.ndarray = field(repr=False)
    omega_c: float = float("nan")

    def to_dict(self) -> dict:
        V, g, Vp, mu = (float(x) for x in self.fixed_point)
        return {
            "alpha_c": float(self.alpha_c),
            "status": self.status,
            "fixed_point": {"V": V, "g": g, "Vp": Vp, "mu": mu},
            "omega_c": float(self.omega_c),
        }


def _eigs(alpha: float, cell: CellParams, n_p: float, gamma: float, VT: float) -> np.ndarray:
    x = controlled_fixed_point(alpha, cell, n_p, VT)
    return np.linalg.eigvals(jacobian(x, alpha, cell, n_p, gamma))


def leading_eigenvalue(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> complex:
    """The eigenvalue of largest real part of the Jacobian at the controlled fixed point.

    Of a complex pair, the member with Im >= 0 is returned.
    """
    ev = _eigs(float(alpha), cell, n_p, gamma, VT)
    re = ev.real.max()
    cand = ev[np.abs(ev.real - re) <= 1e-12 * max(1.0, abs(re))]
    return complex(cand[np.argmax(cand.imag)])


def spectral_abscissa(
    alpha: float, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> float:
    """Lambda_max(alpha; C_r, n_p) = max_i Re lambda_i(J) at the controlled fixed point (SI A1)."""
    return float(_eigs(float(alpha), cell, n_p, gamma, VT).real.max())


def q_of_alpha(
    alpha, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
):
    """q(alpha) = Re lambda_max(alpha), vectorised over ``alpha`` (Sec. 3.2).

    Scalar in, scalar out; array in, array of the same shape out (batched fixed points and
    eigenvalues, no Python loop).
    """
    a = np.asarray(alpha, dtype=float)
    x = controlled_fixed_points(a.ravel(), cell, n_p, VT)
    J = jacobian(x, 0.0, cell, n_p, gamma)
    J[:, 3, 0] = gamma * a.ravel()
    out = np.linalg.eigvals(J).real.max(axis=-1).reshape(a.shape)
    return float(out) if out.ndim == 0 else out


def _alpha_grid(alpha_max: float, n: int) -> np.ndarray:
    """Bracketing grid: dense and linear on [0, 2] (where alpha_c lies for the paper's parameters),
    geometric above."""
    lo = np.linspace(0.0, min(2.0, alpha_max), max(n // 2, 2))
    hi = np.geomspace(2.0, alpha_max, max(n // 2, 2)) if alpha_max > 2.0 else np.zeros(0)
    return np.unique(np.concatenate([lo, hi]))


def _check_alpha_max(alpha_max: float) -> None:
    finite_real("alpha_max", alpha_max, lo=0.0, strict=True)


def critical_gain(
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_max: float = DEFAULT_ALPHA_MAX,
    n_grid: int = 240,
    xtol: float = 1e-13,
) -> HopfResult:
    """Critical gain alpha_c as the root of Lambda_max(alpha) = 0 (SI A1).

    Lambda_max is evaluated on a bracketing grid of [0, alpha_max]; alpha_c is the *largest* sign
    change from unstable to stable (so the cell is stable for every alpha in (alpha_c, alpha_max]),
    refined by Brent's method to ``xtol``.

    Returns
    -------
    HopfResult

    References
    ----------
    SI A1, "Hopf bifurcation test"; Fig. A1.
    """
    _check_alpha_max(alpha_max)
    grid = _alpha_grid(alpha_max, n_grid)
    lam = q_of_alpha(grid, cell, n_p, gamma, VT)
    if lam[-1] >= 0:
        return HopfResult(np.nan, "not_stabilisable", controlled_fixed_point(alpha_max, cell, n_p, VT))
    unstable = np.flatnonzero(lam >= 0)
    if unstable.size == 0:
        return HopfResult(np.nan, "no_control_needed", controlled_fixed_point(0.0, cell, n_p, VT))
    i = int(unstable[-1])
    a_c = optimize.brentq(
        lambda a: spectral_abscissa(a, cell, n_p, gamma, VT), grid[i], grid[i + 1], xtol=xtol, rtol=4 * np.finfo(float).eps
    )
    lead = leading_eigenvalue(a_c, cell, n_p, gamma, VT)
    return HopfResult(float(a_c), "critical", controlled_fixed_point(a_c, cell, n_p, VT), abs(lead.imag))


def hurwitz_determinants(
    alpha, cell: CellParams = _DEFAULT_CELL, n_p: float = 1.0, gamma: float = 1.0, VT: float = 0.0
) -> dict[str, float | np.ndarray]:
    """Coefficients a1..a4 of det(lambda I - J) and the Hurwitz determinants Delta_2, Delta_3 (SI A1).

    Stability <=> a1 > 0, Delta_2 = a1 a2 - a3 > 0, Delta_3 = a1 a2 a3 - a3^2 - a1^2 a4 > 0, a4 > 0.
    Scalar ``alpha`` gives floats, an array of gains gives arrays.
    """
    a = np.asarray(alpha, dtype=float)
    x = controlled_fixed_points(a.ravel(), cell, n_p, VT)
    cp = char_poly(x, a.ravel(), cell, n_p, gamma)
    a1, a2, a3, a4 = (cp[:, k].reshape(a.shape) for k in range(1, 5))
    out = {
        "a1": a1, "a2": a2, "a3": a3, "a4": a4,
        "Delta2": a1 * a2 - a3,
        "Delta3": a1 * a2 * a3 - a3**2 - a1**2 * a4,
    }
    if a.ndim == 0:
        out = {k: float(v) for k, v in out.items()}
    return out


def _rh_stable(h: dict) -> np.ndarray:
    return (h["a1"] > 0) & (h["a3"] > 0) & (h["a4"] > 0) & (h["Delta2"] > 0) & (h["Delta3"] > 0)


def critical_gain_routh_hurwitz(
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_max: float = DEFAULT_ALPHA_MAX,
    n_grid: int = 240,
    xtol: float = 1e-13,
) -> HopfResult:
    """Critical gain from the Routh--Hurwitz conditions: the root of Delta_3(alpha) = 0 (SI A1).

    Independent of :func:`critical_gain`: no eigenvalues are computed; the characteristic
    polynomial is the closed form of :func:`myometrium.model.cell.char_poly`. The largest change
    from Hurwitz-unstable to Hurwitz-stable on the grid is refined on Delta_3 (on a4 if that is the
    condition that changes, i.e. a real eigenvalue crossing zero). ``omega_c = sqrt(a3/a1)``, the
    frequency of the pair on the axis when Delta_3 = 0.
    """
    _check_alpha_max(alpha_max)
    grid = _alpha_grid(alpha_max, n_grid)
    hs = hurwitz_determinants(grid, cell, n_p, gamma, VT)
    st = _rh_stable(hs)
    if not st[-1]:
        return HopfResult(np.nan, "not_stabilisable", controlled_fixed_point(alpha_max, cell, n_p, VT))
    bad = np.flatnonzero(~st)
    if bad.size == 0:
        return HopfResult(np.nan, "no_control_needed", controlled_fixed_point(0.0, cell, n_p, VT))
    i = int(bad[-1])
    key = "Delta3" if hs["Delta3"][i] <= 0 < hs["Delta3"][i + 1] else "a4"
    a_c = optimize.brentq(
        lambda a: hurwitz_determinants(a, cell, n_p, gamma, VT)[key], grid[i], grid[i + 1], xtol=xtol,
        rtol=4 * np.finfo(float).eps,
    )
    h = hurwitz_determinants(a_c, cell, n_p, gamma, VT)
    om = float(np.sqrt(h["a3"] / h["a1"])) if key == "Delta3" and h["a3"] / h["a1"] > 0 else 0.0
    return HopfResult(float(a_c), "critical", controlled_fixed_point(a_c, cell, n_p, VT), om)


def alpha_c_grid(
    Cr_values,
    np_values,
    cell: CellParams = _DEFAULT_CELL,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_max: float = DEFAULT_ALPHA_MAX,
) -> xr.Dataset:
    """alpha_c over a (C_r, n_p) grid: the data of Fig. A1.

    Returns
    -------
    xarray.Dataset
        ``alpha_c`` (Cr, n_p) (NaN where no critical gain), ``status`` (Cr, n_p) as an index into
        :data:`STATUSES` (0 critical, 1 no control needed, 2 not stabilisable), ``Lambda0``, the
        spectral abscissa at alpha = 0, and ``destabilised_by_control``: cells stable at alpha = 0
        (the paper's grey, Lambda0 < 0) that weak control makes unstable on (alpha_1, alpha_c)
        (Lambda_max is not monotone in alpha there; :func:`critical_gain` reports the upper root).

    References
    ----------
    SI Fig. A1.
    """
    Cr_values = np.asarray(Cr_values, dtype=float)
    np_values = np.asarray(np_values, dtype=float)
    ac = np.full((Cr_values.size, np_values.size), np.nan)
    status = np.zeros(ac.shape, dtype=np.int8)
    lam0 = np.zeros(ac.shape)
    for i, cr in enumerate(Cr_values):
        c = cell.replace(Cr=float(cr))
        for j, npv in enumerate(np_values):
            r = critical_gain(c, float(npv), gamma, VT, alpha_max=alpha_max, xtol=1e-10)
            ac[i, j] = r.alpha_c
            status[i, j] = STATUSES.index(r.status)
            lam0[i, j] = spectral_abscissa(0.0, c, float(npv), gamma, VT)
    return xr.Dataset(
        {
            "alpha_c": (("Cr", "n_p"), ac, {"long_name": "critical gain alpha_c (root of Lambda_max = 0)"}),
            "status": (("Cr", "n_p"), status, {"long_name": "status index", "flag_meanings": " ".join(STATUSES)}),
            "Lambda0": (("Cr", "n_p"), lam0, {"long_name": "spectral abscissa at alpha = 0"}),
            "destabilised_by_control": (("Cr", "n_p"), (lam0 < 0) & (status == 0),
                                        {"long_name": "stable at alpha = 0 but unstable for some alpha > 0"}),
        },
        coords={"Cr": Cr_values, "n_p": np_values},
        attrs={"gamma": gamma, "VT": VT, "alpha_max": alpha_max, "cell": str(cell.to_dict())},
    )


def predicted_onset(
    alpha0: float,
    rate: float | None = None,
    cell: CellParams = _DEFAULT_CELL,
    n_p: float = 1.0,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_floor: float = 0.0,
) -> float:
    """alpha_onset of the delayed (slow-passage) Hopf onset for alpha(t) = alpha0 - r t (Eq. 8).

    Solves the integral balance

        int_{alpha_onset}^{alpha_c} q(alpha) d alpha = int_{alpha_c}^{alpha0} |q(alpha)| d alpha,

    q = Re lambda_max (:func:`q_of_alpha`), for alpha_onset in [alpha_floor, alpha_c].

    Parameters
    ----------
    alpha0 : float
        Start of the ramp (must exceed alpha_c).
    rate : float, optional
        The ramp rate r > 0. Eq. (8) holds in the slow limit, where both sides carry the same factor
        1/r, so the prediction does not depend on r; ``rate`` is only validated, so that callers can
        pass the ramp they simulate.
    alpha_floor : float
        Lowest alpha the ramp may reach (default 0, the physical bound alpha >= 0).

    Returns
    -------
    float
        alpha_onset; NaN if the accumulated decay cannot be balanced before ``alpha_floor``.

    References
    ----------
    Paper, Sec. 3.2, Eq. (8); Baer et al. (1989).
    """
    if rate is not None:
        finite_real("rate", rate, lo=0.0, strict=True)
    hr = critical_gain(cell, n_p, gamma, VT)
    if hr.status != "critical":
        raise ParameterError("cell", "a cell with a critical gain (status 'critical')", hr.status)
    a_c = hr.alpha_c
    if not alpha0 > a_c:
        raise ParameterError("alpha0", f"> alpha_c = {a_c:.6g}", alpha0)
    if alpha_floor >= a_c:
        raise ParameterError("alpha_floor", f"< alpha_c = {a_c:.6g}", alpha_floor)

    def q(a: float) -> float:
        return spectral_abscissa(a, cell, n_p, gamma, VT)

    kw = {"limit": 200, "epsabs": 1e-13, "epsrel": 1e-11}
    debt = integrate.quad(lambda a: -q(a), a_c, alpha0, **kw)[0]

    def balance(a: float) -> float:
        return integrate.quad(q, a, a_c, **kw)[0] - debt

    if balance(alpha_floor) < 0:
        return float("nan")
    return float(optimize.brentq(balance, alpha_floor, a_c, xtol=1e-12))
