"""The arithmetic bound: the RK4 step of :mod:`.rk4` with nothing else, for the benchmarks.

:func:`advance_cells` advances independent sites, each coupled to nothing (its Laplacian is the
lattice expression on its own value, exactly 0, as in :mod:`.cell`), with the states in
registers for the whole run and the arrays in L1. Per site-step it issues the floating-point
operations of a deterministic lattice site-step (stencil, drift, the four stages, the noise
multiply-add) and none of the loads, stores, ring buffers, row set-up, guard or window sums of the
lattice kernels. Its rate is what this machine's vector units deliver for this arithmetic at the
time of measuring; the bench reports the engine's rate as a fraction of it (BENCHMARKS.md: 0.6 on
the Ice Lake-SP machine; on a shared VM the engine's rate drifts more than this probe's).

Same expressions as :func:`.cell._cell_chunk` for a constant gain without delay or noise, so the
same bits (tests/test_bench.py).
"""

from __future__ import annotations

from numba import njit, prange

from .._numerics import FAST
from ..model.equations import P_DT, P_VT
from .rk4 import laplacian, stage_first, stage_last, stage_mid


@njit(**FAST)
def _block(V, g, Vp, mu, npc, cg, alpha, prm, steps):
    h = prm[P_DT]
    h6 = h / 6.0
    half = 0.5 * h
    VT = prm[P_VT]
    for _ in range(steps):
        for x in range(V.shape[0]):
            v, G, P, M = V[x], g[x], Vp[x], mu[x]
            aV, ag, ap, am, sv, sg, sp, sm = stage_first(
                v, G, P, M, laplacian(v, v, v, v, v), npc[x], cg[x], alpha, v - VT, half, prm)
            aV, ag, ap, am, sv, sg, sp, sm = stage_mid(
                sv, sg, sp, sm, laplacian(sv, sv, sv, sv, sv), npc[x], cg[x], alpha, sv - VT, half,
                aV, ag, ap, am, v, G, P, M, prm)
            aV, ag, ap, am, sv, sg, sp, sm = stage_mid(
                sv, sg, sp, sm, laplacian(sv, sv, sv, sv, sv), npc[x], cg[x], alpha, sv - VT, h,
                aV, ag, ap, am, v, G, P, M, prm)
            V[x], g[x], Vp[x], mu[x] = stage_last(
                sv, sg, sp, sm, laplacian(sv, sv, sv, sv, sv), npc[x], cg[x], alpha, sv - VT, h6,
                aV, ag, ap, am, v, G, P, M, 0.0, 0.0, prm)


@njit(parallel=True, cache=True)
def advance_cells(S, alpha, prm, steps):
    """Advance the blocks ``S[b] = (V, g, Vp, mu, n_p C_r, c gamma)`` (each (6, n)) by ``steps`` RK4
    steps of gain ``alpha``, one block per thread at a time."""
    for b in prange(S.shape[0]):
        _block(S[b, 0], S[b, 1], S[b, 2], S[b, 3], S[b, 4], S[b, 5], alpha, prm, steps)
