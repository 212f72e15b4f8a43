"""The explicit cost functional of the controller and its minimiser (the paper's Sec. 4 future work).

J(alpha; n_c, D, sigma) = lambda * P(alpha) + mu_bar(alpha), with P the oscillatory power (the mean
over cells of the per-cell power p_i of Eq. 5 over the analysis window) and mu_bar the control
effort of Eq. (6), both measured on noisy runs. lambda prices oscillatory activity in units of
control effort. For each n_c the minimiser alpha*(n_c; lambda) is the grid point of least J (resolution: the grid
step). Optionally it is refined by the vertex of the parabola through the grid minimum and its two
neighbours (exact for a quadratic J, error O(h^2) for a smooth one); not by default, because the
measured J has a kink at the boundary: the power falls by two decades between neighbouring grid
points there, and a parabola through such points dips below every sample. The paper's picture, a
controller "hovering" just to the right of the boundary, is then the measured distance
alpha* - alpha_c(n_c).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 (Eq. 6, Fig. 2c), Sec. 4 ("the cost functional was treated
implicitly: an explicit optimization problem combining a penalty for oscillatory power with
metabolic expenditure ... could yield quantitative predictions for alpha(n_c)").
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError

__all__ = ["cost", "grid_minimiser"]


def cost(power: np.ndarray, mu_bar: np.ndarray, lam: float) -> np.ndarray:
    """J = lambda * power + mu_bar (elementwise); lambda >= 0."""
    if isinstance(lam, bool) or not np.isfinite(lam) or lam < 0:
        raise ParameterError("lambda", "a finite number >= 0", lam)
    return float(lam) * np.asarray(power, dtype=float) + np.asarray(mu_bar, dtype=float)


def grid_minimiser(alpha: np.ndarray, J: np.ndarray, refine: bool = False) -> tuple[float, float, int]:
    """The minimiser of J sampled on an increasing grid ``alpha`` (1-D).

    Returns ``(alpha_star, J_star, i)``: i is the grid index of the smallest finite J, alpha_star and
    J_star the grid point and its J, or with ``refine`` (and i not at an end of the grid) the vertex
    of the parabola through the three points around i (clipped to the neighbours' interval). NaN
    and -1 where no J is finite.
    """
    a = np.asarray(alpha, dtype=float)
    j = np.asarray(J, dtype=float)
    if a.ndim != 1 or j.shape != a.shape:
        raise ParameterError("alpha/J", "1-D arrays of one length", (a.shape, j.shape))
    if a.size > 1 and np.any(np.diff(a) <= 0):
        raise ParameterError("alpha", "strictly increasing", a.tolist())
    ok = np.isfinite(j)
    if not ok.any():
        return float("nan"), float("nan"), -1
    i = int(np.nanargmin(np.where(ok, j, np.nan)))
    if refine and 0 < i < a.size - 1 and ok[i - 1] and ok[i + 1]:
        x0, x1, x2 = a[i - 1 : i + 2]
        y0, y1, y2 = j[i - 1 : i + 2]
        # Lagrange parabola through the three points; vertex where its derivative vanishes
        d = (x0 - x1) * (x0 - x2) * (x1 - x2)
        A = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / d
        Bc = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / d
        if A > 0:
            xv = float(np.clip(-Bc / (2 * A), x0, x2))
            C = y1 - A * x1 * x1 - Bc * x1
            return xv, float(A * xv * xv + Bc * xv + C), i
    return float(a[i]), float(j[i]), i
