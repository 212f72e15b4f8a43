"""Heavy tails of discrete size distributions: CCDF and power-law tail fits (Clauset et al. 2009).

The power law ``P(C) ~ C^(-alpha)`` for ``C >= x_min`` is fitted by discrete maximum likelihood with
the ``powerlaw`` package (Alstott et al. 2014), ``x_min`` chosen by minimising the Kolmogorov-Smirnov
distance between the data above ``x_min`` and the fitted law. The fitted law is then compared with
a lognormal and an exponential on the same tail by Vuong's normalised log-likelihood-ratio test:
``R > 0`` favours the power law, ``R < 0`` the alternative, and ``p`` is the probability of a
``|R|`` at least this large if both fitted equally well (small ``p``: the sign of R is meaningful).

Note that ``alpha`` is the exponent of the probability mass function; the CCDF P(C >= x) then
falls as ``x^(1 - alpha)``.

References
----------
Ferro, Somazzi & Sornette, Fig. 2d ("the tails of these CCDFs are approximately power-law");
A. Clauset, C. R. Shalizi, M. E. J. Newman, SIAM Review 51, 661 (2009);
J. Alstott, E. Bullmore, D. Plenz, PLoS ONE 9, e85777 (2014).
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["DEFAULT_MIN_TAIL", "TailFit", "ccdf", "fit_power_law_tail", "ks_xmin_scan"]

#: Fewest points allowed above x_min during the x_min search. The KS minimisation otherwise tends to
#: pick an x_min in the last few points, where any law fits; 50 keeps the standard error of alpha
#: below ~ (alpha - 1) / sqrt(50) ~ 0.15 for alpha ~ 2.
DEFAULT_MIN_TAIL = 50


@dataclass(frozen=True)
class TailFit:
    """Result of :func:`fit_power_law_tail`.

    Attributes
    ----------
    alpha : exponent of P(C) ~ C^-alpha above ``xmin`` (NaN if not fittable).
    sigma : its asymptotic standard error (alpha - 1) / sqrt(n_tail).
    xmin : lower end of the fitted tail.
    n : number of sizes given; ``n_tail``: number >= xmin.
    ks : Kolmogorov-Smirnov distance of the tail fit.
    vs_lognormal, vs_exponential : (R, p) log-likelihood ratio (power law vs the alternative, summed
        over the tail; > 0 favours the power law) and its Vuong p-value.
    """

    alpha: float
    sigma: float
    xmin: float
    n: int
    n_tail: int
    ks: float
    vs_lognormal: tuple[float, float]
    vs_exponential: tuple[float, float]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["vs_lognormal"] = {"R": self.vs_lognormal[0], "p": self.vs_lognormal[1]}
        d["vs_exponential"] = {"R": self.vs_exponential[0], "p": self.vs_exponential[1]}
        return d

    @property
    def ok(self) -> bool:
        return math.isfinite(self.alpha)

    @property
    def power_law_preferred(self) -> bool:
        """The tail is 'approximately power law' in Clauset's operational sense: the exponential is
        rejected (R > 0, p < 0.1) and the lognormal is not significantly better (not R < 0 with
        p < 0.1)."""
        if not self.ok:
            return False
        re, pe = self.vs_exponential
        rl, pl = self.vs_lognormal
        return bool(re > 0 and pe < 0.1 and not (rl < 0 and pl < 0.1))

    def describe(self) -> str:
        if not self.ok:
            return f"no fit (n={self.n})"
        return (f"alpha={self.alpha:.2f}+-{self.sigma:.2f}, xmin={self.xmin:g}, n_tail={self.n_tail}, "
                f"vs lognormal R={self.vs_lognormal[0]:.2f} (p={self.vs_lognormal[1]:.2g}), "
                f"vs exponential R={self.vs_exponential[0]:.2f} (p={self.vs_exponential[1]:.2g})")


_NAN2 = (math.nan, math.nan)


def _clean_sizes(sizes) -> np.ndarray:
    x = np.asarray(sizes)
    if x.ndim != 1:
        x = x.ravel()
    if x.size and (not np.all(np.isfinite(x)) or np.any(x < 0)):
        raise ParameterError("sizes", "finite, non-negative values", "negative or non-finite entries")
    return x[x > 0].astype(np.float64)


def fit_power_law_tail(
    sizes,
    *,
    discrete: bool = True,
    xmin: float | None = None,
    min_tail: int = DEFAULT_MIN_TAIL,
    max_points: int | None = 200_000,
    rng: np.random.Generator | int = 0,
    xmin_search: str = "histogram",
) -> TailFit:
    """Fit ``P(C) ~ C^-alpha`` above ``x_min`` and compare it with a lognormal and an exponential.

    Parameters
    ----------
    sizes : array of positive integers (zeros are dropped)
    discrete : bool
        Discrete power law (default; cluster sizes are integers).
    xmin : float, optional
        Fix x_min instead of selecting it by KS minimisation.
    min_tail : int
        The x_min search only considers x_min leaving at least this many points in the tail.
    max_points : int or None
        If more sizes are given, a random subsample of this many (drawn with ``rng``) is fitted, to
        bound the run time of the x_min search; the KS/ML estimates are unaffected beyond their
        statistical error.
    rng : Generator or int
        For the subsample.
    xmin_search : {"histogram", "powerlaw"}
        How x_min is selected when not given, both by minimising the KS distance over every
        distinct value leaving >= ``min_tail`` points: ``"histogram"`` (default) runs the scan on
        the histogram of distinct sizes (:func:`ks_xmin_scan`: exact discrete MLE and the exact
        discrete KS distance per candidate, cost ~ distinct values^2), then fits with ``powerlaw``
        at that x_min; ``"powerlaw"`` lets ``powerlaw.Fit`` scan (cost ~ n x distinct values:
        ~13 s for 9e4 wave clusters with 400 distinct sizes, against 0.3 s).

    Returns
    -------
    TailFit (all NaN if fewer than ``min_tail`` sizes or fewer than 3 distinct values).

    References
    ----------
    Clauset, Shalizi & Newman (2009); the ``powerlaw`` package (Alstott et al. 2014).
    """
    import powerlaw

    if isinstance(min_tail, bool) or not isinstance(min_tail, (int, np.integer)) or min_tail < 2:
        raise ParameterError("min_tail", "an integer >= 2", min_tail)
    x = _clean_sizes(sizes)
    n = int(x.size)
    if max_points is not None and n > max_points:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        x = gen.choice(x, size=int(max_points), replace=False)
    if x.size < min_tail or np.unique(x).size < 3:
        return TailFit(math.nan, math.nan, math.nan, n, 0, math.nan, _NAN2, _NAN2)
    if xmin_search not in ("histogram", "powerlaw"):
        raise ParameterError("xmin_search", "'histogram' or 'powerlaw'", xmin_search)
    xs = np.sort(x)
    if xmin is None and xmin_search == "histogram" and discrete:
        found = ks_xmin_scan(xs, min_tail=min_tail)[0]
        xmin = found if math.isfinite(found) else float(xs[0])
    if xmin is None:
        hi = xs[-min_tail]  # largest x_min candidate with >= min_tail points at or above it
        lo = xs[0]
        # powerlaw's search drops the last candidate and gives up (NaN x_min) below 2 candidates:
        # with fewer than 3 distinct values in [lo, hi] there is nothing to select, fix x_min = lo
        n_cand = np.unique(xs[(xs >= lo) & (xs <= hi)]).size
        xmin_arg = (lo, hi + 0.5) if n_cand >= 3 else lo
    else:
        xmin_arg = float(xmin)
    # powerlaw prints progress and warns about optimiser details; keep the library silent
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        with np.errstate(all="ignore"):
            try:
                fit = powerlaw.Fit(xs, discrete=discrete, xmin=xmin_arg, verbose=0)
                pl = fit.power_law
            except ValueError:  # e.g. no data in the fitted range of a degenerate sample
                return TailFit(math.nan, math.nan, math.nan, n, 0, math.nan, _NAN2, _NAN2)
            alpha, sigma = float(pl.alpha), float(pl.sigma)
            n_tail = int(np.sum(xs >= fit.xmin))
            ks = float(pl.D)
            try:
                ln = tuple(float(v) for v in fit.distribution_compare("power_law", "lognormal"))
            except (ValueError, FloatingPointError, ZeroDivisionError):
                ln = _NAN2
            try:
                ex = tuple(float(v) for v in fit.distribution_compare("power_law", "exponential"))
            except (ValueError, FloatingPointError, ZeroDivisionError):
                ex = _NAN2
    return TailFit(alpha, sigma, float(fit.xmin), n, n_tail, ks, ln, ex)  # type: ignore[arg-type]


def ks_xmin_scan(sizes, *, min_tail: int = DEFAULT_MIN_TAIL) -> tuple[float, float, float]:
    """Clauset's x_min selection for a discrete power law, computed on the histogram of sizes.

    For every distinct value ``u_j`` leaving at least ``min_tail`` points (and 2 distinct values)
    at or above it, the exact discrete maximum-likelihood exponent of
    ``P(C = k) = k^-alpha / zeta(alpha, u_j)`` is found by bounded scalar minimisation of the
    histogram log-likelihood, and the KS distance between the empirical and fitted CDFs over
    k >= u_j is evaluated at every jump of either (the data's distinct values and the integers
    just below them). The candidate with the smallest distance wins.

    Returns
    -------
    (xmin, alpha, D) : the selected x_min, its exponent and KS distance (NaN if no candidate).

    References
    ----------
    Clauset, Shalizi & Newman (2009), Sec. 3.3.
    """
    from scipy import optimize, special

    x = np.sort(_clean_sizes(sizes))
    if x.size == 0 or np.any(x != np.round(x)):
        raise ParameterError("sizes", "positive integers for a discrete fit", "non-integer values")
    u, c = np.unique(x, return_counts=True)
    n_tail = np.cumsum(c[::-1])[::-1]
    s_tail = np.cumsum((c * np.log(u))[::-1])[::-1]
    best = (math.nan, math.nan, math.inf)
    for j in range(u.size - 1):  # at least 2 distinct values in every tail
        n = int(n_tail[j])
        if n < min_tail:
            break
        xm, S = float(u[j]), float(s_tail[j])
        res = optimize.minimize_scalar(lambda a, S=S, n=n, xm=xm: a * S + n * math.log(special.zeta(a, xm)),
                                       bounds=(1.0 + 1e-6, 12.0), method="bounded", options={"xatol": 1e-7})
        a = float(res.x)
        z0 = special.zeta(a, xm)
        uu, cc = u[j:], c[j:]
        emp = np.cumsum(cc) / n
        fit_at = 1.0 - special.zeta(a, uu + 1.0) / z0  # F(k) = P(C <= k), k = data values
        fit_before = 1.0 - special.zeta(a, uu[1:]) / z0  # F(u_{k+1} - 1): just before the next jump
        D = max(float(np.max(np.abs(emp - fit_at))), float(np.max(np.abs(emp[:-1] - fit_before), initial=0.0)))
        if D < best[2]:
            best = (xm, a, D)
    return best if math.isfinite(best[2]) else (math.nan, math.nan, math.nan)


def ccdf(sizes) -> tuple[np.ndarray, np.ndarray]:
    """Empirical complementary CDF ``P(C >= x)`` at each distinct size ``x`` (ascending).

    Returns
    -------
    x : distinct positive sizes, ascending
    p : fraction of sizes >= x (p[0] = 1)
    """
    x = _clean_sizes(sizes)
    if x.size == 0:
        return np.zeros(0), np.zeros(0)
    u, counts = np.unique(x, return_counts=True)
    tail = np.cumsum(counts[::-1])[::-1]
    return u, tail / x.size
