"""Counter-based Gaussian numbers for use inside kernels.

A sample is a pure function of (key, stream, step, pair index), so the noise a member sees is
independent of batch composition, thread count, chunk length and executor. The construction:

* counter c = (stream << 62) | (step << 24) | pair  (pair < 2**24, so L**2 <= 2**25 sites; the step
  field holds 38 bits = 2.7e11 steps; both limits are checked by the engine);
* 64 random bits u = fmix(fmix(c * GOLDEN + key) ^ rotl(key, 32)), where fmix is the SplitMix64 /
  MurmurHash3 finaliser (a bijection of 64-bit words): for one key the map c -> u is a bijection, and
  the key enters non-linearly, so the streams of two keys are not shifted copies of each other;
* Box--Muller on the two 32-bit halves, u1 in (0, 1] (offset by half an ulp of 2**-32, so the
  largest |z| is sqrt(-2 ln 2**-33) = 6.76: tails beyond 6.76 sigma, probability 1.4e-11, are cut),
  giving two independent standard normals for each pair of sites (cos and sin branches).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_TWO_M32 = 1.0 / 4294967296.0
_TWO_PI = 2.0 * math.pi

STREAM_PROCESS = 0
STREAM_OBSERVATION = 1
MAX_PAIRS = 1 << 24
MAX_STEPS = 1 << 38


@njit(inline="always", cache=True)
def _fmix(z):
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(inline="always", cache=True)
def random_bits(key, stream, step, pair):
    c = (uint64(stream) << uint64(62)) | (uint64(step) << uint64(24)) | uint64(pair)
    k2 = (key << uint64(32)) | (key >> uint64(32))
    return _fmix(_fmix(c * _GOLDEN + key) ^ k2)


@njit(inline="always", cache=True)
def normal_pair(key, stream, step, pair):
    """Two independent N(0, 1) samples for (key, stream, step, pair)."""
    u = random_bits(key, stream, step, pair)
    u1 = (float(u >> uint64(32)) + 0.5) * _TWO_M32
    u2 = float(u & uint64(0xFFFFFFFF)) * _TWO_M32
    rad = math.sqrt(-2.0 * math.log(u1))
    th = _TWO_PI * u2
    return rad * math.cos(th), rad * math.sin(th)


@njit(cache=True)
def fill_normals(out, key, stream, step):
    """Fill the flat array ``out`` (n sites) with the N(0,1) samples of ``step``: site i takes the
    cos branch of pair i // 2 if i is even, the sin branch if odd."""
    n = out.shape[0]
    npairs = n // 2
    for q in range(npairs):
        a, b = normal_pair(key, stream, step, q)
        out[2 * q] = a
        out[2 * q + 1] = b
    if n % 2 == 1:
        a, b = normal_pair(key, stream, step, npairs)
        out[n - 1] = a


def normals(key: int, stream: int, step: int, n: int) -> np.ndarray:
    """NumPy-facing wrapper: the ``n`` samples of ``step`` (used by the reference and tests)."""
    out = np.empty(n)
    fill_normals(out, np.uint64(key), np.uint64(stream), np.uint64(step))
    return out


# ----------------------------------------------------------------------------- vectorisable variant
# The kernels use `normal_pair_fast`: the same Box--Muller map of the same random bits, with ln, sin
# and cos computed by exact range reduction and polynomials (pure arithmetic and selects, so LLVM
# vectorises a loop over sites; libm calls would keep it scalar). It agrees with `normal_pair` to
# ~1e-15 relative (tested), i.e. it is the same generator up to round-off.

_LN2 = 0.6931471805599453
_SQRT2 = 1.4142135623730951
_HALF_PI = 1.5707963267948966
_TWO_M30 = 1.0 / 1073741824.0


@njit(inline="always")
def _ln_odd(n):
    """ln(n) for an integer 1 <= n < 2**34 given as float64 (exact): range reduction by powers of two,
    then ln x = 2 atanh(s), s = (x - 1)/(x + 1), |s| <= 0.1716, odd series to s**23 (< 1e-18)."""
    x = n
    k = 0.0
    c = x >= 4294967296.0
    x = x * 2.3283064365386963e-10 if c else x
    k = k + 32.0 if c else k
    c = x >= 65536.0
    x = x * 1.52587890625e-05 if c else x
    k = k + 16.0 if c else k
    c = x >= 256.0
    x = x * 0.00390625 if c else x
    k = k + 8.0 if c else k
    c = x >= 16.0
    x = x * 0.0625 if c else x
    k = k + 4.0 if c else k
    c = x >= 4.0
    x = x * 0.25 if c else x
    k = k + 2.0 if c else k
    c = x >= 2.0
    x = x * 0.5 if c else x
    k = k + 1.0 if c else k
    c = x > _SQRT2
    x = x * 0.5 if c else x
    k = k + 1.0 if c else k
    s = (x - 1.0) / (x + 1.0)
    z = s * s
    p = 1.0 / 23.0
    p = p * z + 1.0 / 21.0
    p = p * z + 1.0 / 19.0
    p = p * z + 1.0 / 17.0
    p = p * z + 1.0 / 15.0
    p = p * z + 1.0 / 13.0
    p = p * z + 1.0 / 11.0
    p = p * z + 1.0 / 9.0
    p = p * z + 1.0 / 7.0
    p = p * z + 1.0 / 5.0
    p = p * z + 1.0 / 3.0
    p = p * z + 1.0
    return k * _LN2 + 2.0 * s * p


@njit(inline="always")
def _sincos_quarter(x):
    """sin x, cos x for 0 <= x < pi/2 by Taylor polynomials to x**23 / x**22 (error < 3e-16)."""
    z = x * x
    s = -1.0 / 25852016738884976640000.0
    s = s * z + 1.0 / 51090942171709440000.0
    s = s * z - 1.0 / 121645100408832000.0
    s = s * z + 1.0 / 355687428096000.0
    s = s * z - 1.0 / 1307674368000.0
    s = s * z + 1.0 / 6227020800.0
    s = s * z - 1.0 / 39916800.0
    s = s * z + 1.0 / 362880.0
    s = s * z - 1.0 / 5040.0
    s = s * z + 1.0 / 120.0
    s = s * z - 1.0 / 6.0
    s = s * z + 1.0
    c = 1.0 / 1124000727777607680000.0
    c = c * z - 1.0 / 2432902008176640000.0
    c = c * z + 1.0 / 6402373705728000.0
    c = c * z - 1.0 / 20922789888000.0
    c = c * z + 1.0 / 87178291200.0
    c = c * z - 1.0 / 479001600.0
    c = c * z + 1.0 / 3628800.0
    c = c * z - 1.0 / 40320.0
    c = c * z + 1.0 / 720.0
    c = c * z - 1.0 / 24.0
    c = c * z + 0.5
    c = 1.0 - z * c
    return x * s, c


@njit(inline="always")
def normal_pair_fast(key, stream, step, pair):
    """Same samples as :func:`normal_pair` (to round-off), written so that loops vectorise."""
    u = random_bits(key, stream, step, pair)
    hi = u >> uint64(32)
    lo = u & uint64(0xFFFFFFFF)
    # u1 = (hi + 0.5) / 2**32 = (2 hi + 1) / 2**33
    n = float(hi) * 2.0 + 1.0
    ln_u1 = _ln_odd(n) - 33.0 * _LN2
    rad = math.sqrt(-2.0 * ln_u1)
    # theta = 2 pi lo / 2**32 = quadrant * pi/2 + x, x in [0, pi/2)
    q = lo >> uint64(30)
    x = float(lo & uint64(0x3FFFFFFF)) * _TWO_M30 * _HALF_PI
    s, c = _sincos_quarter(x)
    odd = (q & uint64(1)) == uint64(1)
    cm = s if odd else c
    sm = c if odd else s
    cs = -1.0 if (q == uint64(1) or q == uint64(2)) else 1.0
    ss = -1.0 if q >= uint64(2) else 1.0
    return rad * cs * cm, rad * ss * sm


@njit(cache=True, error_model="numpy")
def add_normals(out, keys, stream, first_step, stride, scale):
    """out[b, j] += scale * xi(keys[b], stream, first_step + j * stride, site) for a record
    buffer of shape (B, n, L, L): observation noise that depends only on (member, step, site)."""
    B, n = out.shape[0], out.shape[1]
    for b in range(B):
        for j in range(n):
            m = out.shape[2] * out.shape[3]
            flat = out[b, j].reshape(m)
            step = first_step + j * stride
            for q in range((m + 1) // 2):
                a, c = normal_pair_fast(keys[b], stream, step, q)
                flat[2 * q] += scale * a
                if 2 * q + 1 < m:
                    flat[2 * q + 1] += scale * c
