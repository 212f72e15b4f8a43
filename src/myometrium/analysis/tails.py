"""Heavy tails of discrete size distributions: CCDF and power-law tail fits (Clauset et al. 2009).

The power law ``P(C) ~ C^(-alpha)`` for ``C >= x_min`` is fitted by discrete maximum likelihood with
the ``powerlaw`` package (Alstott et al. 2014), ``x_min`` chosen by minimising the Kolmogorov-Smirnov
distance between the data above ``x_min`` and the fitted law. The fitted law is then compared with
a truncated power law, a lognormal and an exponential on the same tail by the log-likelihood ratio,
normalised as Vuong's statistic (``R > 0`` favours the power law, ``R < 0`` the alternative, and
``p`` is the probability of a ``|R|`` at least this large if both fitted equally well; the truncated
power law nests the power law, so its ``p`` is Wilks' chi-squared test with one degree of freedom),
and by the Bayesian information criterion ``BIC = k ln n_tail - 2 ln L`` of each candidate (k free
parameters), as spatialwarnings' ``patchdistr_sews`` does: the lowest BIC is the preferred law.

Two populations
---------------
The clusters of a noisy lattice near its phase boundary are of two kinds: the noise-driven
avalanches, whose size distribution has the tail the paper fits, and *giant* clusters -- those that
span the lattice or last the whole observation window, the trace of realisations that still
oscillate. A giant cluster's size is set by the lattice and the window, not by avalanche dynamics;
pooled with the avalanches they make a plateau in the CCDF over which no x_min scan can find the
avalanches' tail. :func:`fit_power_law_tail` takes the giant flag of each size (``giant=``, from
:meth:`myometrium.analysis.wave_clusters.StreamingClusterLabeller.giant`) and fits the avalanche
population only; ``xmin`` and ``xmax`` of the result are the range the laws were fitted on, the
only range over which a fitted law may be drawn. An oscillating realisation need not leave
spanning clusters (at L = 20 an oscillating patch repeats clusters on a quarter of the lattice);
Fig. 2d also sets apart, realisation by realisation, the runs below their own deterministic
boundary (:func:`myometrium.experiments.noise.clusters_near_boundary`).

Note that ``alpha`` is the exponent of the probability mass function; the CCDF P(C >= x) then
falls as ``x^(1 - alpha)``.

References
----------
Ferro, Somazzi & Sornette, Fig. 2d ("the tails of these CCDFs are approximately power-law");
A. Clauset, C. R. Shalizi, M. E. J. Newman, SIAM Review 51, 661 (2009);
J. Alstott, E. Bullmore, D. Plenz, PLoS ONE 9, e85777 (2014);
Q. H. Vuong, Econometrica 57, 307 (1989);
A. Genin et al., spatialwarnings, Methods Ecol. Evol. 9, 2067 (2018) (``patchdistr_sews``).
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["CANDIDATES", "DEFAULT_MIN_TAIL", "TailFit", "ccdf", "fit_power_law_tail", "fit_truncated_power_law",
           "ks_xmin_scan", "truncated_power_law_log_norm"]

#: Fewest points allowed above x_min during the x_min search. The KS minimisation otherwise tends to
#: pick an x_min in the last few points, where any law fits; 50 keeps the standard error of alpha
#: below ~ (alpha - 1) / sqrt(50) ~ 0.15 for alpha ~ 2.
DEFAULT_MIN_TAIL = 50

#: The laws compared on the fitted tail and their numbers of free parameters (x_min is shared by all
#: and not counted): P(C) ~ C^-alpha; ~ C^-alpha e^(-lambda C); lognormal (mu, sigma); ~ e^(-lambda C).
CANDIDATES = {"power_law": 1, "truncated_power_law": 2, "lognormal": 2, "exponential": 1}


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
    vs_lognormal, vs_exponential, vs_truncated : (R, p) normalised log-likelihood ratio (power law
        vs the alternative over the tail; > 0 favours the power law) and its p-value (Vuong's; for
        the nested truncated power law, Wilks' chi-squared with one degree of freedom).
    xmax : largest size in the tail: the fit covers [xmin, xmax].
    n_giant : number of sizes flagged giant (spanning or whole-window clusters), left out of the fit.
    bic : BIC = k ln n_tail - 2 ln L of each law of :data:`CANDIDATES`, in that order.
    tpl_alpha, tpl_lambda : parameters of the truncated power law C^-alpha e^(-lambda C).
    """

    alpha: float
    sigma: float
    xmin: float
    n: int
    n_tail: int
    ks: float
    vs_lognormal: tuple[float, float]
    vs_exponential: tuple[float, float]
    xmax: float = math.nan
    n_giant: int = 0
    vs_truncated: tuple[float, float] = (math.nan, math.nan)
    bic: tuple[float, ...] = (math.nan,) * len(CANDIDATES)
    tpl_alpha: float = math.nan
    tpl_lambda: float = math.nan

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("vs_lognormal", "vs_exponential", "vs_truncated"):
            d[k] = {"R": getattr(self, k)[0], "p": getattr(self, k)[1]}
        d["bic"] = dict(zip(CANDIDATES, self.bic))
        d["best"] = self.best
        return d

    @property
    def best(self) -> str:
        """The candidate law with the lowest BIC ("" if none was fitted)."""
        b = np.asarray(self.bic, dtype=float)
        if not np.isfinite(b).any():
            return ""
        return list(CANDIDATES)[int(np.nanargmin(b))]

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
        return (f"alpha={self.alpha:.2f}+-{self.sigma:.2f}, xmin={self.xmin:g}, xmax={self.xmax:g}, "
                f"n_tail={self.n_tail}, n_giant={self.n_giant}, "
                f"vs truncated R={self.vs_truncated[0]:.2f} (p={self.vs_truncated[1]:.2g}), "
                f"vs lognormal R={self.vs_lognormal[0]:.2f} (p={self.vs_lognormal[1]:.2g}), "
                f"vs exponential R={self.vs_exponential[0]:.2f} (p={self.vs_exponential[1]:.2g}), "
                f"lowest BIC: {self.best}")


_NAN2 = (math.nan, math.nan)


def _split_giant(sizes, giant) -> tuple[np.ndarray, int]:
    """The sizes not flagged giant, and the number of positive sizes that are."""
    x = np.asarray(sizes).ravel()
    if giant is None:
        return x, 0
    g = np.asarray(giant).ravel()
    if g.shape != x.shape or g.dtype.kind not in "bui":
        raise ParameterError("giant", f"a boolean array of the sizes' shape {x.shape}", g.shape)
    g = g.astype(bool)
    return x[~g], int(np.sum(g & (x > 0)))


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
    giant=None,
    discrete: bool = True,
    xmin: float | None = None,
    min_tail: int = DEFAULT_MIN_TAIL,
    max_points: int | None = 200_000,
    rng: np.random.Generator | int = 0,
    xmin_search: str = "histogram",
) -> TailFit:
    """Fit ``P(C) ~ C^-alpha`` above ``x_min`` and compare it with the other :data:`CANDIDATES`.

    Parameters
    ----------
    sizes : array of positive integers (zeros are dropped)
    giant : bool array of the shape of ``sizes``, optional
        Sizes that are not avalanches (clusters spanning the lattice or lasting the whole window,
        module docstring): left out of the fit and counted in ``n_giant``.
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
    TailFit (all NaN if fewer than ``min_tail`` sizes or fewer than 3 distinct values). ``n`` counts
    the avalanche sizes (giant ones excluded).

    References
    ----------
    Clauset, Shalizi & Newman (2009); the ``powerlaw`` package (Alstott et al. 2014); Ferro,
    Somazzi & Sornette, Fig. 2d.
    """
    import powerlaw

    if isinstance(min_tail, bool) or not isinstance(min_tail, (int, np.integer)) or min_tail < 2:
        raise ParameterError("min_tail", "an integer >= 2", min_tail)
    x, n_giant = _split_giant(sizes, giant)
    x = _clean_sizes(x)
    n = int(x.size)
    if max_points is not None and n > max_points:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        x = gen.choice(x, size=int(max_points), replace=False)
    if x.size < min_tail or np.unique(x).size < 3:
        return TailFit(math.nan, math.nan, math.nan, n, 0, math.nan, _NAN2, _NAN2, n_giant=n_giant)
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
                return TailFit(math.nan, math.nan, math.nan, n, 0, math.nan, _NAN2, _NAN2, n_giant=n_giant)
            alpha, sigma = float(pl.alpha), float(pl.sigma)
            tail = np.asarray(fit.data, dtype=np.float64)
            n_tail = int(tail.size)
            ks = float(pl.D)
            ll = {"power_law": np.asarray(pl.loglikelihoods(tail), dtype=np.float64)}
            for name in ("lognormal", "exponential"):
                try:
                    ll[name] = np.asarray(getattr(fit, name).loglikelihoods(tail), dtype=np.float64)
                except (ValueError, FloatingPointError, ZeroDivisionError):
                    ll[name] = np.full(n_tail, np.nan)
            # powerlaw's discrete truncated power law normalises through mpmath's Lerch function
            # (~18 s for 5e3 points); the MLE below on the same tail takes milliseconds
            tpl_a, tpl_l = fit_truncated_power_law(tail, xmin=float(fit.xmin), start_alpha=alpha)
            if math.isfinite(tpl_a):
                ll["truncated_power_law"] = (-tpl_a * np.log(tail) - tpl_l * tail
                                             - truncated_power_law_log_norm(tpl_a, tpl_l, float(fit.xmin)))
            else:
                ll["truncated_power_law"] = np.full(n_tail, np.nan)

            def compare(name: str) -> tuple[float, float]:
                a, b = ll["power_law"], ll[name]
                if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) or np.all(a == b):
                    return _NAN2
                r, p = powerlaw.loglikelihood_ratio(a.copy(), b.copy(), nested=name == "truncated_power_law",
                                                    normalized_ratio=True)
                return float(r), float(p)

            ln, ex, tr = compare("lognormal"), compare("exponential"), compare("truncated_power_law")
            bic = tuple(float(k * math.log(n_tail) - 2.0 * np.sum(ll[c])) if np.all(np.isfinite(ll[c]))
                        else math.nan for c, k in CANDIDATES.items())
    return TailFit(alpha, sigma, float(fit.xmin), n, n_tail, ks, ln, ex, xmax=float(tail.max()),
                   n_giant=n_giant, vs_truncated=tr, bic=bic, tpl_alpha=tpl_a, tpl_lambda=tpl_l)


#: Terms summed exactly in the truncated power law's normaliser; the rest by Euler-Maclaurin.
_TPL_HEAD = 2048


def _upper_gamma(s: float, z: float) -> float:
    """The upper incomplete gamma function Gamma(s, z) for real s of either sign and z > 0:
    scipy's regularised one for s > 0, else the recurrence Gamma(s, z) = (Gamma(s+1, z) - z^s e^-z)/s
    downward from s + n in (0, 1] (from E1(z) = Gamma(0, z) for an integer s)."""
    from scipy import special

    if s > 0:
        return float(special.gammaincc(s, z) * special.gamma(s))
    n = int(math.floor(-s)) + 1
    t = s + n
    if abs(t - 1.0) < 1e-12 or abs(t) < 1e-12:
        t, g = 0.0, float(special.exp1(z))
    else:
        g = float(special.gammaincc(t, z) * special.gamma(t))
    while t > s + 0.5:
        t -= 1.0
        g = (g - z**t * math.exp(-z)) / t
    return g


def truncated_power_law_log_norm(alpha: float, lam: float, xmin: float) -> float:
    """``ln Z``, ``Z = sum_{k >= xmin} k^-alpha e^(-lam k)`` over integers k (lam > 0, any real alpha).

    The first :data:`_TPL_HEAD` terms are summed (shifted by their largest log, so nothing
    overflows); the rest, from K = xmin + 2048 on, by Euler-Maclaurin: the integral
    ``lam^(alpha-1) Gamma(1-alpha, lam K)`` + f(K)/2 - f'(K)/12. The next term, f^(3)(K)/720, is
    below f(K) (alpha/K + lam)^3 / 720 ~ 1e-8 f(K) wherever the remainder is not already negligible
    (lam K > 60: dropped). Agrees with mpmath's Lerch transcendent, ``Z = e^(-lam xmin)
    Phi(e^-lam, alpha, xmin)``, to 1e-9 (tests).
    """
    k = float(xmin) + np.arange(_TPL_HEAD, dtype=np.float64)
    logf = -alpha * np.log(k) - lam * k
    c = float(logf.max())
    head = float(np.exp(logf - c).sum())
    K = float(xmin) + _TPL_HEAD
    z = lam * K
    if z > 60.0:
        return c + math.log(head)
    fK = math.exp(-alpha * math.log(K) - lam * K - c)
    integ = math.exp((alpha - 1.0) * math.log(lam) - c) * _upper_gamma(1.0 - alpha, z)
    return c + math.log(head + integ + fK / 2.0 + fK * (alpha / K + lam) / 12.0)


def fit_truncated_power_law(tail, *, xmin: float, start_alpha: float | None = None) -> tuple[float, float]:
    """Discrete maximum-likelihood fit of ``P(C) ~ C^-alpha e^(-lambda C)``, ``C >= xmin``.

    The law is an exponential family in (alpha, lambda) with sufficient statistics (sum ln C,
    sum C), so its log-likelihood ``-alpha S_ln - lambda S - n ln Z(alpha, lambda)`` is concave and
    a local optimiser (Nelder-Mead over alpha in [-1, 10] and ln lambda, from three starts) finds the
    maximum. lambda is kept above 1e-6 / max(C): below it the law is the pure power law over the
    data's range.

    Returns
    -------
    (alpha, lambda), NaN if no size is >= xmin.

    References
    ----------
    Clauset, Shalizi & Newman (2009), Table 1 (power law with cut-off).
    """
    from scipy import optimize

    x = np.asarray(tail, dtype=np.float64)
    x = x[x >= xmin]
    if x.size == 0:
        return math.nan, math.nan
    n, s_ln, s_x = x.size, float(np.log(x).sum()), float(x.sum())
    lo, hi = math.log(1e-6 / float(x.max())), math.log(10.0)

    def nll(p: np.ndarray) -> float:
        a, lam = float(p[0]), math.exp(float(p[1]))
        v = (a * s_ln + lam * s_x + n * truncated_power_law_log_norm(a, lam, xmin)) / n
        return v if math.isfinite(v) else 1e300

    a0 = 2.0 if start_alpha is None or not math.isfinite(start_alpha) else float(start_alpha)
    a0 = min(max(a0, -1.0), 10.0)
    # the last start is the power law itself (lambda at its floor), so the fit never ends below it
    starts = [(a0, min(max(-math.log(float(x.max())), lo), hi)),
              (1.0, min(max(-math.log(float(x.mean())), lo), hi)), (a0, lo)]
    best = None
    for st in starts:
        r = optimize.minimize(nll, np.array(st), method="Nelder-Mead", bounds=[(-1.0, 10.0), (lo, hi)],
                              options={"xatol": 1e-9, "fatol": 1e-13, "maxiter": 4000})
        if best is None or r.fun < best.fun:
            best = r
    return float(best.x[0]), float(math.exp(best.x[1]))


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
