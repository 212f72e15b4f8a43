"""The SIMD width Numba compiles the kernels for (no physics, no numerics here).

On CPUs with AVX-512 (Intel Skylake-SP and later server parts), LLVM's tuning for the CPU sets
``prefer-256-bit``: its vectoriser then uses 256-bit registers although 512-bit ones exist. The RK4
stage loops of :mod:`myometrium.kernels` are bound by floating-point throughput, and 512-bit vectors
make the engine 1.23x faster deterministic and 1.33x faster with noise on an Intel Skylake-SP and
1.1-1.5x on an Ice Lake-SP (2 vCPUs; batch 16, L = 64, alternating runs; BENCHMARKS.md). So
at import the package asks Numba for the host's features with ``-prefer-256-bit`` appended, before
anything is compiled.

Results do not depend on this choice: every kernel is element-wise IEEE 754 arithmetic with its
fused multiply-adds written out (:mod:`myometrium._numerics`; no fast-math, no reassociated
reductions), so the lane count changes no rounding. ``tests/test_codegen.py`` runs the engine in
two processes, one per width, and compares the bits.

Choosing: ``MYOMETRIUM_VECTOR_WIDTH=auto`` (default: 512-bit where the CPU has AVX-512F, nothing
changed elsewhere) or ``256`` (LLVM's own choice). A user's own ``NUMBA_CPU_NAME`` or
``NUMBA_CPU_FEATURES`` always wins. The setting is made through ``NUMBA_CPU_FEATURES`` in
``os.environ`` (so child processes inherit it), and is process-wide (Numba has one code generator per
process), so it also applies to the user's own ``@njit`` code compiled in the same process; and it
takes effect only if nothing was compiled before ``import myometrium`` (otherwise Numba's code
generator already exists and the kernels use its width).
"""

from __future__ import annotations

import os
import warnings

ENV = "MYOMETRIUM_VECTOR_WIDTH"
_MARK = "MYOMETRIUM_SIMD_APPLIED"  # marks a NUMBA_CPU_FEATURES that this module set
CHOICES = ("auto", "256")

#: What :func:`configure` decided, for the benchmark report: "512", "default", "user" or "too-late".
state = "unset"


def configure() -> str:
    """Set Numba's CPU features for the process (see the module docstring); returns the decision."""
    global state
    from numba.core import config
    from numba.core.registry import cpu_target

    choice = os.environ.get(ENV, "auto").strip().lower()
    if choice not in CHOICES:
        warnings.warn(f"{ENV} must be one of {', '.join(CHOICES)}; got {choice!r}: using 'auto'",
                      stacklevel=2)
        choice = "auto"
    if os.environ.get(_MARK) == "512" and os.environ.get("NUMBA_CPU_FEATURES"):
        state = "512"  # set by this module in a parent process (a worker of the process pool)
    elif os.environ.get("NUMBA_CPU_FEATURES") is not None or os.environ.get("NUMBA_CPU_NAME"):
        state = "user"
    elif "_toplevel_target_context" in cpu_target.__dict__:
        state = "too-late"  # something was compiled before import myometrium
    elif choice == "256":
        state = "default"
    else:
        import llvmlite.binding as ll

        try:
            ll.initialize_native_target()
            features = ll.get_host_cpu_features()
        except RuntimeError:  # LLVM cannot read the host's features: leave Numba's default
            state = "default"
            return state
        if features.get("avx512f", False) and config.ENABLE_AVX:
            flat = features.flatten() + ",-prefer-256-bit"
            # in the environment too: Numba re-reads its settings from the environment whenever a
            # NUMBA_* variable changes (the process pool's workers set NUMBA_NUM_THREADS), which would
            # reset a value set only in numba.config; and spawned workers inherit it, so they load
            # the parent's cached kernels instead of compiling their own
            os.environ["NUMBA_CPU_FEATURES"] = flat
            os.environ[_MARK] = "512"
            config.CPU_FEATURES = flat
            state = "512"
        else:
            state = "default"
    return state
