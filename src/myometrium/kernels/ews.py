"""Compiled helper of the streaming early-warning observer (private).

:class:`myometrium.analysis.ews.RollingEWS` keeps its ring buffer cells-major, ``(cells, N_win)``, so
that every analysis window is read as contiguous rows for the batched FFT. The engine hands over
chunks time-major, ``(n, cells)``; NumPy's strided assignment ``buf[:, p:p+n] = chunk.T`` touches one
cache line per element on the source side (measured 0.4-1.2 s per 1024 x 4096 chunk on the 2-core
development machine, more than the RK4 step itself), while the tiled loop below keeps a 32 x 32 tile
of both arrays in L1 and is ~20x faster. Plain copies: results are bit-identical to the NumPy
assignment.
"""

from __future__ import annotations

import numba

__all__ = ["transpose_into"]

#: tile edge: 32 x 32 doubles = 8 kB per array, within L1 for source and destination together
_TILE = 32


@numba.njit(cache=True, nogil=True)
def transpose_into(src, dst, col):  # pragma: no cover - compiled
    """``dst[c, col + t] = src[t, c]`` for ``src`` of shape (n, cells), ``dst`` (cells, >= col + n)."""
    n, C = src.shape
    for c0 in range(0, C, _TILE):
        c1 = min(c0 + _TILE, C)
        for t0 in range(0, n, _TILE):
            t1 = min(t0 + _TILE, n)
            for c in range(c0, c1):
                for t in range(t0, t1):
                    dst[c, col + t] = src[t, c]
