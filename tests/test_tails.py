"""Power-law tail fits and the CCDF (Fig. 2d) against known synthetic laws and an exact MLE."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, special

from myometrium.analysis.tails import (
    ccdf,
    fit_power_law_tail,
    fit_truncated_power_law,
    ks_xmin_scan,
    truncated_power_law_log_norm,
)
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


# ------------------------------------------------------------------ two populations, model choice


def _mixture(seed, n_pl=3000, n_body=1500, n_giant=800):
    """Avalanches: a discrete power law alpha = 2.2 from x_min = 5 (numpy's zipf restricted to
    k >= 5 is exactly P(k) = k^-2.2 / zeta(2.2, 5)) over a body on 1..4 that is not that law;
    giant clusters: sizes log-uniform in [2e3, 2e4] (a lattice-spanning plateau), flagged."""
    rng = np.random.default_rng(seed)
    z = rng.zipf(2.2, size=40 * n_pl)
    pl = z[z >= 5][:n_pl]
    body = rng.choice([1, 2, 3, 4], p=[0.4, 0.3, 0.2, 0.1], size=n_body)
    giant = np.rint(np.exp(rng.uniform(np.log(2e3), np.log(2e4), size=n_giant))).astype(np.int64)
    x = np.concatenate([pl, body, giant])
    g = np.r_[np.zeros(n_pl + n_body, bool), np.ones(n_giant, bool)]
    perm = rng.permutation(x.size)
    return x[perm], g[perm]


def test_mixture_with_giant_clusters_recovers_exponent_and_xmin():
    # Tolerances: alpha within 3 standard errors sigma = (alpha - 1)/sqrt(n_tail) (~0.02 here) in
    # every realisation; the KS-selected x_min is itself a noisy estimator (Clauset et al. 2009,
    # Sec. 3.3): over 10 seeds it fell on 5 in 6, on 6-8 in 3 and once on 14, so we ask for the
    # median over 6 seeds to be exactly 5 and every x_min within [5, 15] (never in the body below
    # the true x_min, nor anywhere near the giant plateau).
    xmins = []
    for seed in range(6):
        x, g = _mixture(seed)
        f = fit_power_law_tail(x, giant=g)
        assert f.n_giant == 800 and f.n == x.size - 800
        assert abs(f.alpha - 2.2) < 3 * f.sigma
        assert 5 <= f.xmin <= 15 and f.xmax == x[~g].max()  # the fitted range is the avalanches'
        assert f.best == "power_law"
        xmins.append(f.xmin)
    assert np.median(xmins) == 5
    # without the flags the giant plateau spoils the scan (x_min in the plateau or in the body, and
    # an exponent many standard errors off): the separation is what makes the fit right
    x, g = _mixture(1)
    f0 = fit_power_law_tail(x)
    assert not (5 <= f0.xmin <= 15 and abs(f0.alpha - 2.2) < 3 * f0.sigma)


def test_giant_flags_must_match_sizes():
    with pytest.raises(ParameterError):
        fit_power_law_tail(np.arange(1, 100), giant=np.zeros(5, bool))


def test_truncated_power_law_normaliser_against_mpmath_lerch():
    # Z = sum_{k >= xmin} k^-a e^(-lam k) = e^(-lam xmin) Phi(e^-lam, a, xmin) (Lerch transcendent,
    # mpmath at 15 digits); the Euler-Maclaurin remainder must keep ln Z to 1e-9
    import mpmath

    for xmin in (1, 5, 37):
        for a in (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0, 2.2, 3.0, 4.7):
            for lam in (1e-8, 1e-5, 1e-3, 0.03, 0.7, 3.0):
                if lam < 1e-6 and a < 0.2:  # mpmath's series is slow there; not a fitted regime
                    continue
                ref = float(mpmath.log(mpmath.lerchphi(mpmath.exp(-lam), a, xmin))) - lam * xmin
                got = truncated_power_law_log_norm(a, lam, xmin)
                assert abs(got - ref) < 1e-9 * max(1.0, abs(ref)), (xmin, a, lam)


def _tpl_sample(rng, a, lam, xmin, n):
    """Exact rejection sampling of P(k) ~ k^-a e^(-lam k), k >= xmin: zipf(a) restricted to
    k >= xmin, kept with probability e^(-lam (k - xmin)) <= 1."""
    out, have = [], 0
    while have < n:
        z = rng.zipf(a, size=20 * n)
        z = z[z >= xmin]
        z = z[rng.random(z.size) < np.exp(-lam * (z - xmin))]
        out.append(z)
        have += z.size
    return np.concatenate(out)[:n]


def test_truncated_power_law_fit_against_powerlaw_package_and_truth():
    import contextlib
    import io
    import warnings

    import powerlaw

    rng = np.random.default_rng(11)
    # second implementation: powerlaw's own discrete truncated power law (mpmath Lerch normaliser,
    # slow, hence 300 points): same maximum to 1e-6 in ln L and to 1e-3 in the parameters (its
    # optimiser stops ~3e-5 from ours in alpha)
    x = _tpl_sample(rng, 1.8, 0.002, 3, 300)
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        F = powerlaw.Fit(x, discrete=True, xmin=3, verbose=0)
        tp = F.truncated_power_law
        ref_a, ref_l, ref_ll = float(tp.alpha), float(tp.Lambda), float(np.sum(tp.loglikelihoods(F.data)))
    a, lam = fit_truncated_power_law(x, xmin=3)
    ll = float(np.sum(-a * np.log(x) - lam * x - truncated_power_law_log_norm(a, lam, 3)))
    assert ll >= ref_ll - 1e-6
    assert abs(a - ref_a) < 1e-3 and abs(lam - ref_l) < 1e-3 * max(ref_l, 1e-3)
    # truth, on 4000 points: within ~3 standard errors (spread of the MLE over 20 seeds: 0.02 in
    # alpha, 2.5e-4 in lambda); the lowest BIC names the truncated law, and the nested
    # likelihood-ratio test rejects the pure power law
    x = _tpl_sample(rng, 1.8, 0.002, 3, 4000)
    f = fit_power_law_tail(x, xmin=3)
    assert abs(f.tpl_alpha - 1.8) < 0.06 and abs(f.tpl_lambda - 0.002) < 8e-4
    assert f.best == "truncated_power_law"
    assert f.vs_truncated[0] < 0 and f.vs_truncated[1] < 1e-3


def test_bic_prefers_power_law_on_power_law_and_exponential_on_geometric():
    f = fit_power_law_tail(np.random.default_rng(0).zipf(2.5, size=5000))
    assert f.best == "power_law"
    assert f.tpl_lambda < 1e-3  # the truncated fit relaxes to the power law
    assert f.vs_truncated[1] > 0.01  # and the nested test does not reject the power law
    g = fit_power_law_tail(np.random.default_rng(3).geometric(0.01, size=5000))
    assert g.best == "exponential"
