"""Hopf threshold alpha_c^(2cell)(D, n_c) of the two-cell heterogeneous mean-field model (SI Eq. A8).

The paper compares the lattice's system-wide onset alpha_50 with the gain at which the fixed point
of the two-unit model (:mod:`myometrium.model.meanfield`) loses stability, max Re lambda = 0.

Choice of n_p (not stated in the paper)
---------------------------------------
Each mean-field unit stands for an average myocyte of the lattice, whose passive load n_p,i is
Poisson with mean f = 0.7. The natural mean-field value is therefore the mean load, n_p = f = 0.7
(:data:`DEFAULT_NP`), which is what we use by default. The alternative n_p = 1 (the load of the
isolated cell of Sec. 3.1 and of the oscillating seeds of SI A2.1) is available through ``n_p``;
the phase-boundary analysis compares both with the lattice's alpha_50.

References
----------
Ferro, Somazzi & Sornette, SI "Two-cell heterogeneous mean-field model" and "Robust control onset
estimator (alpha_50)", Figs. A6-A7.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import optimize

from ..model.meanfield import controlled_fixed_points, jacobian
from ..params import CellParams
from ..validate import finite_real

__all__ = [
    "DEFAULT_ALPHA_MAX",
    "DEFAULT_NP",
    "alpha_c_two_cell",
    "alpha_c_two_cell_curve",
    "meanfield_spectral_abscissa",
]

#: Passive cells per mean-field unit: the lattice mean f = 0.7 (see the module docstring).
DEFAULT_NP = 0.7
#: Upper end of the alpha search. The lattice needs alpha_c below ~2 for n_c >= 0.1; the
#: mean-field threshold diverges as n_c -> 0 (the free unit then only feels D n_c of control).
DEFAULT_ALPHA_MAX = 200.0

_DEFAULT_CELL = CellParams()


def meanfield_spectral_abscissa(
    alpha: float,
    D: float,
    nc: float,
    n_p: float = DEFAULT_NP,
    cell: CellParams = _DEFAULT_CELL,
    gamma: float = 1.0,
    VT: float = 0.0,
) -> float:
    """max Re lambda of the 7x7 Jacobian at the two-cell fixed point (SI Eq. A8)."""
    x = controlled_fixed_points(float(alpha), D, nc, cell, n_p, VT)[0]
    return float(np.linalg.eigvals(jacobian(x, float(alpha), D, nc, cell, n_p, gamma)).real.max())


def alpha_c_two_cell(
    D: float,
    nc: float,
    n_p: float = DEFAULT_NP,
    cell: CellParams = _DEFAULT_CELL,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_max: float = DEFAULT_ALPHA_MAX,
    n_grid: int = 160,
    xtol: float = 1e-12,
) -> float:
    """alpha_c^(2cell)(D, n_c): the gain above which the two-cell fixed point is stable.

    The spectral abscissa is scanned on a grid of [0, alpha_max] (linear to 2, geometric above)
    and the largest unstable -> stable sign change refined by Brent's method.

    Returns
    -------
    float
        alpha_c^(2cell); 0.0 if the fixed point is stable already at alpha = 0; NaN if it is still
        unstable at ``alpha_max`` (no Hopf point in range, e.g. n_c = 0, where the free unit is
        isolated and no control reaches it).

    Examples
    --------
    >>> round(alpha_c_two_cell(D=1.0, nc=0.7), 4)
    0.0938

    References
    ----------
    SI Sec. "Robust control onset estimator": "We locate the Hopf point by solving
    max Re lambda(alpha, D, n_c) = 0 at the fixed point."
    """
    finite_real("D", D, lo=0.0)
    finite_real("n_c", nc, lo=0.0, hi=1.0, allowed="in [0, 1]")
    finite_real("n_p", n_p, lo=0.0)
    lo = np.linspace(0.0, min(2.0, alpha_max), n_grid // 2)
    hi = np.geomspace(2.0, alpha_max, n_grid // 2) if alpha_max > 2 else np.zeros(0)
    grid = np.unique(np.concatenate([lo, hi]))

    def f(a: float) -> float:
        return meanfield_spectral_abscissa(a, D, nc, n_p, cell, gamma, VT)

    xs = controlled_fixed_points(grid, D, nc, cell, n_p, VT)
    J = jacobian(xs, 0.0, D, nc, cell, n_p, gamma)
    J[:, 3, 0] = gamma * grid
    lam = np.linalg.eigvals(J).real.max(axis=-1)
    if lam[-1] >= 0:
        return float("nan")
    bad = np.flatnonzero(lam >= 0)
    if bad.size == 0:
        return 0.0
    i = int(bad[-1])
    return float(optimize.brentq(f, grid[i], grid[i + 1], xtol=xtol))


def alpha_c_two_cell_curve(
    D_values,
    nc_values,
    n_p: float = DEFAULT_NP,
    cell: CellParams = _DEFAULT_CELL,
    gamma: float = 1.0,
    VT: float = 0.0,
    *,
    alpha_max: float = DEFAULT_ALPHA_MAX,
) -> xr.DataArray:
    """alpha_c^(2cell) over D x n_c, a DataArray with dims (D, nc) (the dashed curves of Fig. A7)."""
    D_values = np.atleast_1d(np.asarray(D_values, dtype=float))
    nc_values = np.atleast_1d(np.asarray(nc_values, dtype=float))
    out = np.array(
        [[alpha_c_two_cell(d, n, n_p, cell, gamma, VT, alpha_max=alpha_max) for n in nc_values] for d in D_values]
    )
    return xr.DataArray(
        out,
        dims=("D", "nc"),
        coords={"D": D_values, "nc": nc_values},
        name="alpha_c_2cell",
        attrs={"long_name": "two-cell mean-field Hopf threshold", "n_p": n_p, "gamma": gamma, "VT": VT},
    )
