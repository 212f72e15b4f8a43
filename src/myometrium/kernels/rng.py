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


@njit(cache=True)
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
                a, c = normal_pair(keys[b], stream, step, q)
                flat[2 * q] += scale * a
                if 2 * q + 1 < m:
                    flat[2 * q + 1] += scale * c
