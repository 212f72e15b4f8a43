"""Counter-based Gaussian numbers for use inside kernels.

A sample is a pure function of (key, stream, step, site), so the noise a member sees is independent
of batch composition, thread count, chunk length, kernel and executor.

Construction
------------
* Step seed: s = fmix(fmix(c * GOLDEN + key) ^ rotl(key, 32)) with c = (stream << 62) | step, where
  fmix is the SplitMix64 / MurmurHash3 64-bit finaliser (a bijection). One 64-bit seed per (member,
  stream, step), computed once per field; the key enters non-linearly, so two members' streams are not
  shifted copies of each other.
* Words: word j of a step is w_j = T(M(j ^ s_lo) + s_hi) (32-bit arithmetic), with M one
  multiply-xorshift round and T Wellons' "triple32" hash (three multiply-xorshift rounds, measured
  avalanche bias 0.021, the best known for that form). For one seed, j -> w_j is a bijection of 32-bit
  words, so the words of one step are distinct; both seed halves enter, so two steps or members share
  no field unless their 64-bit seeds collide. All of it vectorises with native 32-bit lanes (AVX2
  ``vpmulld``), unlike 64-bit multiplies.
* Pairs and sites: pair q uses words 2q (radius) and 2q + 1 (angle). A field of n = L * L sites
  (flat index i = y L + x) has P = ceil(n / 2) pairs; site i < P takes the cos branch of pair i, site
  i >= P the sin branch of pair i - P (for odd n the last pair's sin branch is unused). Any split of
  the pairs between threads gives the same numbers, and a field is filled by two long contiguous
  loops.
* Box--Muller in float32: u1 = (w >> 8 + ((w & 255) + 1/2) / 256) 2**-24 in (0, 1] (all 32 bits, so
  the smallest u1 is 2**-33 and |z| <= sqrt(66 ln 2) = 6.76: tails beyond 6.76 sigma, probability
  1.4e-11, are cut), theta = 2 pi w' 2**-32; ln by exponent/mantissa split and an atanh series, sin and
  cos by Taylor polynomials on [0, pi/2) plus the quadrant (Estrin's scheme with float32 FMAs). Float32 lanes are twice as many as float64
  ones, and the polynomials half as long. The sample differs from the exact (float64 libm)
  Box--Muller of the same words by less than 2e-6 wherever the pair's radius exceeds 0.02, and by
  less than 3e-5 anywhere (u1 next to 1 is resolved to float32 spacing, 6e-8, which matters only for
  radii ~1e-5; tested on 2**21 samples): far below any statistical effect. The result is
  widened to float64. Every operation is IEEE (no fast-math), so vector and scalar code, and every
  machine, give the same bits.

``normal_pair`` is the same transform in float64 with libm, kept as the reference of that test.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types, uint64

from .._numerics import FAST, fma32
from numba.extending import intrinsic

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_LO32 = np.uint64(0xFFFFFFFF)

STREAM_PROCESS = 0
STREAM_OBSERVATION = 1
#: pairs per step (words 2q, 2q + 1 < 2**25): ceil(L * L / 2) <= MAX_PAIRS, i.e. L <= 5792
MAX_PAIRS = 1 << 24
#: steps per stream (the step counter holds 62 bits; the engine keeps a margin)
MAX_STEPS = 1 << 38

_I32 = ir.IntType(32)
_F32 = ir.FloatType()


# ----------------------------------------------------------------------------- seeds and words
@njit(inline="always", cache=True)
def _fmix(z):
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


@njit(inline="always", cache=True)
def step_seed(key, stream, step):
    """The 64-bit seed of (key, stream, step)."""
    key = uint64(key)
    c = (uint64(stream) << uint64(62)) | uint64(step)
    k2 = (key << uint64(32)) | (key >> uint64(32))
    return _fmix(_fmix(c * _GOLDEN + key) ^ k2)


@intrinsic
def _word(typingctx, j, slo, shi):
    """w_j = triple32(M(j ^ s_lo) + s_hi) in 32-bit arithmetic (returned as int32 bits)."""
    sig = types.int32(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        j, lo, hi = (builder.trunc(a, _I32) for a in args)

        def k(v):
            return ir.Constant(_I32, v)

        x = builder.xor(j, lo)
        x = builder.mul(builder.xor(x, builder.lshr(x, k(16))), k(0x7FEB352D))
        x = builder.add(x, hi)
        x = builder.mul(builder.xor(x, builder.lshr(x, k(17))), k(0xED5AD4BB))
        x = builder.mul(builder.xor(x, builder.lshr(x, k(11))), k(0xAC4C1B51))
        x = builder.mul(builder.xor(x, builder.lshr(x, k(15))), k(0x31848BAB))
        return builder.xor(x, builder.lshr(x, k(14)))

    return sig, codegen


@intrinsic
def _field(typingctx, w, shift, mask):
    """(w >>> shift) & mask of the 32-bit word w, as float32 and as int64 (exact: results < 2**30)."""
    sig = types.Tuple((types.float32, types.int64))(types.int32, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        w, s, m = args
        v = builder.and_(builder.lshr(w, builder.trunc(s, _I32)), builder.trunc(m, _I32))
        out = (builder.sitofp(v, _F32), builder.zext(v, ir.IntType(64)))
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen


@intrinsic
def _frexp1(typingctx, x):
    """(m, e) with x = m 2**e, m in [1, 2), for a positive normal float32 x (bit manipulation)."""
    sig = types.UniTuple(types.float32, 2)(types.float32)

    def codegen(context, builder, signature, args):
        b = builder.bitcast(args[0], _I32)
        e = builder.sub(builder.lshr(b, ir.Constant(_I32, 23)), ir.Constant(_I32, 127))
        mb = builder.or_(builder.and_(b, ir.Constant(_I32, 0x007FFFFF)), ir.Constant(_I32, 0x3F800000))
        out = (builder.bitcast(mb, _F32), builder.sitofp(e, _F32))
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen


@njit(inline="always", cache=True)
def words(key, stream, step, pair):
    """The two 32-bit words (as int64 in [0, 2**32)) of ``pair`` at (key, stream, step)."""
    s = step_seed(key, stream, step)
    return words_seeded(int(s & _LO32), int(s >> uint64(32)), pair)


@njit(inline="always", cache=True)
def words_seeded(slo, shi, pair):
    """The two 32-bit words (as int64 in [0, 2**32)) of ``pair`` under the seed halves (slo, shi)."""
    w1 = _word(2 * pair, slo, shi)
    w2 = _word(2 * pair + 1, slo, shi)
    return _field(w1, 0, 0xFFFFFFFF)[1], _field(w2, 0, 0xFFFFFFFF)[1]


# ----------------------------------------------------------------------------- float32 Box--Muller
_F = np.float32
_ONE = _F(1.0)
_HALF = _F(0.5)
_TWO = _F(2.0)
_THREE = _F(3.0)
_MINUS_TWO = _F(-2.0)
_ZERO = _F(0.0)
_INV256 = _F(1.0 / 256.0)
_TWO_M24 = _F(2.0**-24)
_LN2 = _F(math.log(2.0))
_SQRT2 = _F(math.sqrt(2.0))
_HALF_PI_30 = _F(0.5 * math.pi / 2**30)
# atanh series of ln on [1/sqrt 2, sqrt 2]: ln m = 2 s (1 + z/3 + z^2/5 + z^3/7 + z^4/9), s = (m-1)/(m+1),
# z = s^2 <= 0.0295; next term z^5/11 < 2.1e-9 relative
_K3, _K5, _K7, _K9 = _F(1 / 3), _F(1 / 5), _F(1 / 7), _F(1 / 9)
# Taylor sin to x^11, cos to x^12 on [0, pi/2): truncation < 6e-8 (float32 epsilon)
_S3, _S5, _S7, _S9, _S11 = _F(-1 / 6), _F(1 / 120), _F(-1 / 5040), _F(1 / 362880), _F(-1 / 39916800)
_C2, _C4, _C6, _C8, _C10, _C12 = (_F(-1 / 2), _F(1 / 24), _F(-1 / 720), _F(1 / 40320), _F(-1 / 3628800),
                                  _F(1 / 479001600))


@njit(inline="always")
def _ln32(u):
    """ln u for a float32 u in (0, 1]."""
    m, e = _frexp1(u)
    big = m > _SQRT2
    m = m * _HALF if big else m
    e = e + _ONE if big else e
    s = (m - _ONE) / (m + _ONE)
    z = s * s
    z2 = z * z
    # Estrin's scheme with FMAs: a shorter dependency chain than Horner's (this loop is latency-bound)
    p = fma32(z2, fma32(_K9, z2, fma32(_K7, z, _K5)), fma32(_K3, z, _ONE))
    return fma32(e, _LN2, _TWO * s * p)


@njit(inline="always")
def _box_muller32(w1, w2):
    """The two N(0, 1) samples (cos and sin branch, float64) of the words w1 (radius), w2 (angle)."""
    c, s = _box_muller32f(w1, w2)
    return float(c), float(s)


@njit(inline="always")
def _box_muller32f(w1, w2):
    """The two samples of :func:`_box_muller32` as float32 (widening to float64 is exact)."""
    u1 = (_field(w1, 8, 0xFFFFFF)[0] + (_field(w1, 0, 0xFF)[0] + _HALF) * _INV256) * _TWO_M24
    rad = math.sqrt(max(_MINUS_TWO * _ln32(u1), _ZERO))  # math.sqrt: compiles for the CPU and CUDA targets
    q = _field(w2, 30, 3)[0]
    x = _field(w2, 0, 0x3FFFFFFF)[0] * _HALF_PI_30
    z = x * x
    z2 = z * z
    z4 = z2 * z2
    s = x * fma32(z4, fma32(_S11, z, _S9), fma32(z2, fma32(_S7, z, _S5), fma32(_S3, z, _ONE)))
    c = fma32(z4, fma32(z2, _C12, fma32(_C10, z, _C8)), fma32(z2, fma32(_C6, z, _C4), fma32(_C2, z, _ONE)))
    # theta = q pi/2 + x: cos theta = (c, -s, -c, s)[q], sin theta = (s, c, -s, -c)[q]
    odd = (q == _ONE) or (q == _THREE)
    cm = s if odd else c
    sm = c if odd else s
    cm = -cm if (q == _ONE or q == _TWO) else cm
    sm = -sm if q >= _TWO else sm
    return rad * cm, rad * sm


@njit(inline="always")
def seed_halves(key, stream, step):
    """The step seed of (key, stream, step) as the (low, high) 32-bit halves the word hash takes."""
    s = step_seed(key, stream, step)
    return int(s & _LO32), int(s >> uint64(32))


@njit(inline="always")
def normal_pair_seeded(slo, shi, pair):
    """The two samples of ``pair`` under the seed halves (slo, shi)."""
    return _box_muller32(_word(2 * pair, slo, shi), _word(2 * pair + 1, slo, shi))


@njit(inline="always")
def normal_pair_fast(key, stream, step, pair):
    """The two N(0, 1) samples (cos branch, sin branch) of ``pair`` at (key, stream, step)."""
    slo, shi = seed_halves(key, stream, step)
    return normal_pair_seeded(slo, shi, pair)


@njit(**FAST)
def _hash_pairs(w1, w2, slo, shi, q0):
    """w1[x], w2[x] = the two words of pair q0 + x (int32 bits)."""
    for x in range(w1.shape[0]):
        w1[x] = _word(2 * (q0 + x), slo, shi)
        w2[x] = _word(2 * (q0 + x) + 1, slo, shi)


@njit(**FAST)
def _transform_pairs(cos_out, sin_out, w1, w2):
    """cos_out[x], sin_out[x] = the Box--Muller samples (float32) of the words w1[x], w2[x]. A loop
    of float32 only: LLVM then takes 16 lanes of a 512-bit vector (with float64 outputs it took 8, the
    float64 width; 3.6 vs 2.9 ns a sample measured, BENCHMARKS.md)."""
    for x in range(cos_out.shape[0]):
        cos_out[x], sin_out[x] = _box_muller32f(w1[x], w2[x])


@njit(**FAST)
def _widen(out, a):
    """out[x] = a[x] (float32 to float64, exact)."""
    for x in range(out.shape[0]):
        out[x] = a[x]


@njit(cache=True)
def fill_pairs(out, slo, shi, p0, p1):
    """Samples of pairs [p0, p1) of the flat field ``out`` (n sites, P = ceil(n / 2) pairs): pair p
    gives site p its cos branch and site P + p its sin branch (if P + p < n). Two passes, words then
    transform, each one long vectorised loop with a short dependency chain (one fused pass is
    latency-bound; per-row calls pay more in call and view overhead than the 32 pairs of a row
    cost at L = 64)."""
    n = out.shape[0]
    P = (n + 1) // 2
    m = p1 - p0
    if m <= 0:
        return
    w = np.empty((2, m), dtype=np.int32)
    _hash_pairs(w[0], w[1], slo, shi, p0)
    both = min(p1, n - P) - p0  # pairs p0 .. p0 + both - 1 have both branches in the field
    if both > 0:
        f = np.empty((2, both), dtype=np.float32)
        _transform_pairs(f[0], f[1], w[0, :both], w[1, :both])
        _widen(out[p0:p0 + both], f[0])
        _widen(out[P + p0:P + p0 + both], f[1])
    for j in range(max(both, 0), m):  # the last pair of an odd field: cos branch only
        out[p0 + j] = _box_muller32(w[0, j], w[1, j])[0]


@njit(cache=True)
def fill_field(out, key, stream, step, part, nparts):
    """Part ``part`` of ``nparts`` (contiguous blocks of pairs) of the flat field of (key, stream,
    step): parts can be filled by different threads, together they give the whole field."""
    n = out.shape[0]
    P = (n + 1) // 2
    slo, shi = seed_halves(key, stream, step)
    fill_pairs(out, slo, shi, (part * P) // nparts, ((part + 1) * P) // nparts)


def normals(key: int, stream: int, step: int, L: int) -> np.ndarray:
    """NumPy-facing wrapper: the (L, L) field of samples of ``step`` (used by the reference, tests)."""
    out = np.empty(L * L)
    fill_field(out, np.uint64(key), np.uint64(stream), np.uint64(step), 0, 1)
    return out.reshape(L, L)


@njit(cache=True, error_model="numpy")
def add_normals(out, keys, stream, first_step, stride, scale):
    """out[b, j] += scale * xi(keys[b], stream, first_step + j * stride) for a record buffer of shape
    (B, n, L, L): observation noise that depends only on (member, step, site)."""
    B, n, L = out.shape[0], out.shape[1], out.shape[2]
    field = np.empty(L * L)
    for b in range(B):
        for j in range(n):
            fill_field(field, keys[b], stream, first_step + j * stride, 0, 1)
            flat = out[b, j].reshape(L * L)
            for i in range(L * L):
                flat[i] += scale * field[i]


# ----------------------------------------------------------------------------- float64 reference
@njit(cache=True)
def normal_pair(key, stream, step, pair):
    """The exact (float64, libm) Box--Muller transform of the same two words: the reference the
    float32 kernel version is tested against."""
    w1, w2 = words(key, stream, step, pair)
    u1 = (float(w1) + 0.5) * 2.0**-32
    rad = math.sqrt(-2.0 * math.log(u1))
    th = 2.0 * math.pi * float(w2) * 2.0**-32
    return rad * math.cos(th), rad * math.sin(th)
