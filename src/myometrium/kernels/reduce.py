"""Compiled reductions for the streaming observers (:mod:`myometrium.observers`).

:func:`block_sums` adds the sums over time of ``d = V - V_ref`` and ``d * d`` of a run of recorded
steps to per-site accumulators, in one pass and without temporaries: the same arithmetic, in the same
order, as ``b1 += (x[:, j:j+n] - ref[:, None]).sum(axis=1)`` (NumPy sums a non-contiguous axis one
slice after the other, the first slice as the start), which allocated two (B, n, L, L) temporaries
and took ~65% of a run with :class:`~myometrium.observers.RollingPower` (BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True)
def block_sums(x, ref, j, n, b1, b2):
    """b1[b] += sum_t (x[b, t] - ref[b]) and b2[b] += sum_t (x[b, t] - ref[b])^2 over t in
    [j, j + n), t in order, for every member b (``x``: (B, steps, L, L); ``ref``, ``b1``, ``b2``:
    (B, L, L); one member per thread; n >= 1)."""
    B, ny, nx = ref.shape
    for b in prange(B):
        s = np.empty((ny, nx))
        q = np.empty((ny, nx))
        for y in range(ny):
            for i in range(nx):
                d = x[b, j, y, i] - ref[b, y, i]
                s[y, i] = d
                q[y, i] = d * d
        for t in range(j + 1, j + n):
            for y in range(ny):
                for i in range(nx):
                    d = x[b, t, y, i] - ref[b, y, i]
                    s[y, i] += d
                    q[y, i] += d * d
        for y in range(ny):
            for i in range(nx):
                b1[b, y, i] += s[y, i]
                b2[b, y, i] += q[y, i]
