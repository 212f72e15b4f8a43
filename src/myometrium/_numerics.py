"""Low-level numerical primitives for compiled code (no physics here).

``fma(a, b, c)`` is the IEEE 754 fused multiply-add, a * b + c with one rounding, emitted as LLVM's
``llvm.fma.f64`` intrinsic. It is *not* fast-math: the result is fully specified by IEEE 754-2008, the
same in vectorised and scalar code and on every machine (without hardware FMA, LLVM calls the
correctly rounded libm ``fma``). Fast-math ``contract`` would let the compiler fuse wherever it
likes, so results would depend on how a loop was compiled; here every fusion is written out, so
every kernel that evaluates the same expression gets the same bits.

Why the kernels use it: the RK4 stage arithmetic has 28 additions and 17 multiplications per site
and stage, so on a core with two add and two multiply pipes (AMD Zen 1) it is bound by the
additions; written as FMAs the multiply-adds balance the pipes (1.06x, BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cpu as _cpu
from numba.core.options import TargetOptions as _TargetOptions
from numba.extending import intrinsic

# Numba keeps an internal `noalias` compiler flag (it sets it itself for parfor bodies) but does not
# expose it as a decorator option. Every function compiled with FAST receives distinct,
# non-overlapping arrays (disjoint slots of one work array count as distinct), so marking their
# array arguments `noalias` is valid; it lets LLVM vectorise the stencil loops without run-time
# overlap checks.
if not hasattr(_cpu.CPUTargetOptions, "noalias"):
    _cpu.CPUTargetOptions.noalias = _TargetOptions.Mapping("noalias")

FAST = dict(cache=True, error_model="numpy", noalias=True)


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c with a single rounding (float64)."""
    if not all(isinstance(t, types.Float) for t in (a, b, c)):
        return None
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        x, y, z = (context.cast(builder, v, t, types.float64) for v, t in zip(args, signature.args))
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, [x, y, z])

    return sig, codegen


@intrinsic
def fma32(typingctx, a, b, c):
    """a * b + c with a single rounding (float32; ``llvm.fma.f32``)."""
    if not all(t == types.float32 for t in (a, b, c)):
        return None
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        f = ir.FloatType()
        fn = builder.module.declare_intrinsic("llvm.fma", [f], ir.FunctionType(f, [f, f, f]))
        return builder.call(fn, list(args))

    return sig, codegen


#: Bytes: a cache line, and the width of a 512-bit vector.
ALIGN_BYTES = 64


def zeros_aligned(shape, dtype=np.float64) -> np.ndarray:
    """``np.zeros(shape)`` whose first element starts on a 64-byte boundary (NumPy guarantees 16).

    The kernels' arrays are laid out so that their rows start on cache lines; with 512-bit vectors an
    unaligned load spans two lines (the aligned layout measured 1.3x faster for the sweep kernel,
    BENCHMARKS.md)."""
    dt = np.dtype(dtype)
    n = int(np.prod(shape))
    raw = np.zeros(n * dt.itemsize + ALIGN_BYTES, dtype=np.uint8)
    off = (-raw.ctypes.data) % ALIGN_BYTES
    return raw[off:off + n * dt.itemsize].view(dt).reshape(shape)


def arpack_start(n: int) -> np.ndarray:
    """A fixed start vector for ARPACK (``scipy.sparse.linalg.eigs``/``eigsh``, ``v0``) of length n.

    Without ``v0`` ARPACK starts from a random vector of its own, so repeated calls differ at
    round-off, and a gain found from the eigenvalues (alpha_lin) then differs in its last bits from
    run to run, and so does every simulation started from it. A vector drawn once from a fixed
    seed keeps the results the same bits on every run; a random one (not, say, all ones) is
    unlikely to be orthogonal to the wanted eigenvector."""
    return np.random.default_rng(20260101).standard_normal(int(n))
