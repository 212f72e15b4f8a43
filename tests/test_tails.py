"""Power-law tail fits and the CCDF (Fig. 2d) against known synthetic laws and an exact MLE."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, special

from myometrium.analysis.tails import ccdf, fit_power_law_tail, ks_xmin_scan
from myometrium.errors import ParameterError


@pytest.mark.parametrize("a,seed", [(1.8, 0), (2.5, 1)])
def test_recovers_exponent_of_discrete_power_law(a, seed):
    # numpy's zipf(a) is exactly the discrete power law P(k) = k^-a / zeta(a), k >= 1.
    # Tolerance: 3 standard errors (sigma = (alpha-1)/sqrt(n) ~ 0.011-0.02 at n = 5000); over 24
    # seeds the standardised error stayed within +-2.2, so 3 sigma is a 0.3 % two-sided test.
    x = np.random.default_rng(seed).zipf(a, size=5000)
    f = fit_power_law_tail(x)
    assert f.ok and f.n == 5000
    assert abs(f.alpha - a) < 3 * f.sigma
    assert f.xmin <= 3  # true x_min is 1; the KS search may stop a little above it
    assert f.vs_exponential[0] > 0 and f.vs_exponential[1] < 0.01


def test_fixed_xmin_equals_exact_discrete_mle():
    # second implementation: maximise -alpha sum(log x) - n log zeta(alpha, xmin) with scipy.
    # powerlaw's optimiser stops within ~1e-5 of it; 1e-3 is 1/20 of the statistical error.
    rng = np.random.default_rng(2)
    for xmin in (1, 5):
        z = rng.zipf(2.3, size=200_000)
        x = z[z >= xmin][:5000]
        s, n = np.log(x).sum(), x.size
        r = optimize.minimize_scalar(lambda al, s=s, n=n, xmin=xmin: al * s + n * np.log(special.zeta(al, xmin)),
                                     bounds=(1.01, 6.0), method="bounded", options={"xatol": 1e-9})
        f = fit_power_law_tail(x, xmin=xmin)
        assert f.xmin == xmin and f.n_tail == n
        assert abs(f.alpha - r.x) < 1e-3


def test_tail_above_xmin_with_exponential_body():
    # power-law tail (alpha = 2) from k0 = 20, plus a geometric body below it: the KS search must
    # land near k0 (within a factor 2: the body's upper end mimics a continuation of the tail) and
    # recover alpha within 3 standard errors; the exponential is rejected, the lognormal is not
    # significantly better.
    rng = np.random.default_rng(1)
    z = rng.zipf(2.0, size=400_000)
    tail = z[z >= 20]
    body = 1 + rng.geometric(0.15, size=20_000)
    x = np.concatenate([tail, body[body < 20]])
    f = fit_power_law_tail(x)
    assert 10 <= f.xmin <= 40
    assert abs(f.alpha - 2.0) < 3 * f.sigma
    assert f.power_law_preferred


def test_exponential_data_is_not_called_a_power_law():
    g = np.random.default_rng(3).geometric(0.01, size=5000)
    f = fit_power_law_tail(g)
    assert f.vs_exponential[0] < 0 and f.vs_exponential[1] < 0.05
    assert not f.power_law_preferred


def test_too_few_points_and_bad_input():
    f = fit_power_law_tail([1, 2, 3, 4])
    assert not f.ok and f.n == 4
    with pytest.raises(ParameterError):
        fit_power_law_tail([1, -2, 3])
    with pytest.raises(ParameterError):
        fit_power_law_tail(np.arange(1, 100), min_tail=1)


def test_subsample_is_deterministic():
    x = np.random.default_rng(4).zipf(2.2, size=3000)
    f1 = fit_power_law_tail(x, max_points=1000, rng=7)
    f2 = fit_power_law_tail(x, max_points=1000, rng=7)
    assert f1 == f2 and f1.n == 3000 and f1.n_tail <= 1000


def test_ccdf_against_brute_force():
    x = np.random.default_rng(5).integers(0, 30, size=500)  # zeros are not sizes and are dropped
    u, p = ccdf(x)
    pos = x[x > 0]
    np.testing.assert_array_equal(u, np.unique(pos))
    np.testing.assert_allclose(p, [(pos >= v).mean() for v in u], rtol=0, atol=1e-15)
    assert p[0] == 1.0 and np.all(np.diff(p) < 0)
    assert ccdf([])[0].size == 0


def test_few_distinct_values_in_search_range_fall_back_to_fixed_xmin():
    # a measured wave-cluster sample (n_c = 1, threshold 0.06): the 50-point tail floor leaves only
    # x_min in {1, 2} to search, where powerlaw's search returns NaN; we fix x_min = 1 instead
    vals = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 15, 18, 23, 24, 31, 37, 49]
    cnts = [320, 47, 18, 5, 5, 2, 3, 3, 1, 3, 1, 1, 1, 1, 1, 1, 1]
    f = fit_power_law_tail(np.repeat(vals, cnts))
    assert f.ok and f.xmin == 1 and f.n_tail == 414
    assert 2.0 < f.alpha < 3.0  # a finite, plausible exponent (it is 2.53 +- 0.08)


def _brute_force_ks_scan(x, min_tail):
    """Reference: per candidate, the exact discrete MLE on the raw sample and the KS distance on the
    full integer grid xmin..max (empirical CDF by searchsorted)."""
    x = np.sort(np.asarray(x, dtype=float))
    best = (np.nan, np.nan, np.inf)
    for xm in np.unique(x)[:-1]:
        t = x[x >= xm]
        if t.size < min_tail:
            break
        s_, n = np.log(t).sum(), t.size
        a = optimize.minimize_scalar(lambda al, s_=s_, n=n, xm=xm: al * s_ + n * np.log(special.zeta(al, xm)),
                                     bounds=(1.0 + 1e-6, 12.0), method="bounded", options={"xatol": 1e-7}).x
        k = np.arange(xm, t.max() + 1)
        emp = np.searchsorted(t, k, side="right") / n
        theo = 1 - special.zeta(a, k + 1) / special.zeta(a, xm)
        D = np.abs(emp - theo).max()
        if D < best[2]:
            best = (xm, a, D)
    return best


def test_histogram_xmin_scan_against_brute_force_and_powerlaw_search():
    # the default x_min scan works on the histogram and evaluates the KS distance only at the jumps;
    # the brute-force reference uses the raw sample and every integer: identical selection, alpha
    # to the optimiser tolerance (1e-5), D to rounding. powerlaw's own search uses a different
    # (one-sided, data-points-only) KS convention, so it is only required to give a consistent
    # exponent (within 2 combined standard errors).
    rng = np.random.default_rng(8)
    z = rng.zipf(2.2, size=60_000)
    body = 1 + rng.geometric(0.3, size=3000)
    samples = [rng.zipf(2.2, size=3000), np.concatenate([z[z >= 10][:2000], body[body < 10]])]
    for x in samples:
        xm, a, D = ks_xmin_scan(x, min_tail=50)
        rx, ra, rD = _brute_force_ks_scan(x, 50)
        assert xm == rx and abs(a - ra) < 1e-5 and abs(D - rD) < 1e-9
        f1 = fit_power_law_tail(x)
        f2 = fit_power_law_tail(x, xmin_search="powerlaw")
        assert f1.xmin == xm
        assert abs(f1.alpha - f2.alpha) < 2 * np.hypot(f1.sigma, f2.sigma)
    with pytest.raises(ParameterError):
        fit_power_law_tail(samples[0], xmin_search="nope")
