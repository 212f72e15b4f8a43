"""The counter-based Gaussian generator (kernels/rng.py): accuracy of the float32 Box--Muller against
the float64 libm transform of the same words, the documented site mapping, distribution and
independence."""

import numpy as np
import pytest
from numba import njit, uint64
from scipy import stats

from myometrium.kernels.rng import normal_pair, normal_pair_fast, normals, words


@njit
def _pairs(n, key, stream, step):
    fast = np.empty((n, 2))
    exact = np.empty((n, 2))
    w = np.empty((n, 2), dtype=np.int64)
    for q in range(n):
        fast[q, 0], fast[q, 1] = normal_pair_fast(key, stream, step, q)
        exact[q, 0], exact[q, 1] = normal_pair(key, stream, step, q)
        w[q, 0], w[q, 1] = words(key, stream, step, q)
    return fast, exact, w


@pytest.fixture(scope="module")
def sample():
    return _pairs(1 << 20, np.uint64(2024), uint64(0), 3)


def test_float32_box_muller_matches_float64_libm(sample):
    """Same words, float32 polynomial transform vs float64 libm on 2^21 samples: |dz| < 2e-6 wherever
    the pair's radius exceeds 0.02, |dz| < 3e-5 everywhere (u1 next to 1 is resolved to float32
    spacing only, which matters for radii of order 1e-5 alone)."""
    fast, exact, _ = sample
    err = np.abs(fast - exact)
    radius = np.hypot(exact[:, 0], exact[:, 1])
    assert err.max() < 3e-5
    assert err[radius > 0.02].max() < 2e-6
    assert np.abs(exact).max() <= np.sqrt(-2 * np.log(2.0**-33)) + 1e-12  # documented tail cut 6.76


def test_words_are_distinct_within_a_step(sample):
    """For one seed the word hash is a bijection: the 2^21 words of a step are all different, and
    their bytes are uniform (chi-square over 256 bins)."""
    _, _, w = sample
    flat = w.ravel()
    assert np.unique(flat).size == flat.size
    assert flat.min() >= 0 and flat.max() < 2**32
    counts = np.bincount((flat & 0xFF).astype(np.int64), minlength=256)
    assert stats.chisquare(counts).pvalue > 1e-4
    counts = np.bincount((flat >> 24).astype(np.int64), minlength=256)
    assert stats.chisquare(counts).pvalue > 1e-4


def test_standard_normal(sample):
    z = sample[0].ravel()
    n = z.size
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1) < 5 * np.sqrt(2 / n)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / n)


def test_site_mapping_is_the_documented_one():
    """Flat site i of an n-site field: the cos branch of pair i if i < P = ceil(n/2), the sin branch
    of pair i - P otherwise (odd and even n), and a field split into parts is the same field."""
    from myometrium.kernels.rng import fill_field

    for L in (1, 4, 7):
        key, step = 99, 12
        field = normals(key, 0, step, L).ravel()
        n = L * L
        P = (n + 1) // 2
        for i in range(n):
            a, b = normal_pair_fast(np.uint64(key), uint64(0), step, i if i < P else i - P)
            assert field[i] == (a if i < P else b)
        parts = np.full(n, np.nan)
        for part in range(3):
            fill_field(parts, np.uint64(key), np.uint64(0), np.uint64(step), part, 3)
        np.testing.assert_array_equal(parts, field)


def test_independence_across_sites_steps_members_and_streams():
    """Correlations of neighbouring sites, consecutive steps, two members and the two streams are
    consistent with zero (|r| < 5 / sqrt(n))."""
    L, T = 64, 64
    f = np.stack([normals(7, 0, t, L) for t in range(T)])
    g = np.stack([normals(8, 0, t, L) for t in range(T)])
    o = np.stack([normals(7, 1, t, L) for t in range(T)])
    tol = 5 / np.sqrt(f.size)
    pairs = {
        "x-neighbour": (f[:, :, :-1], f[:, :, 1:]),
        "y-neighbour": (f[:, :-1, :], f[:, 1:, :]),
        "cos/sin branch": (f[:, : L // 2], f[:, L // 2:]),
        "next step": (f[:-1], f[1:]),
        "other member": (f, g),
        "other stream": (f, o),
    }
    for name, (a, b) in pairs.items():
        r = np.corrcoef(a.ravel(), b.ravel())[0, 1]
        assert abs(r) < tol, (name, r)
    # squares too (Box--Muller radius shared by the two branches of a pair must not leak)
    a, b = f[:, : L // 2] ** 2, f[:, L // 2:] ** 2
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < tol
