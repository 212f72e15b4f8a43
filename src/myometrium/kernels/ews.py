"""Compiled helper of the streaming early-warning observer (private).

:class:`myometrium.analysis.ews.RollingEWS` keeps its ring buffer cells-major, ``(cells, N_win)``, so
that every analysis window is read as contiguous rows for the batched FFT. The engine hands over
chunks time-major, ``(n, cells)``; NumPy's strided assignment ``buf[:, p:p+n] = chunk.T`` touches one
cache line per element on the source side (measured 0.4-1.2 s per 1024 x 4096 chunk on a 2-core
machine, more than the RK4 step itself), while the tiled loop below keeps a 32 x 32 tile
of both arrays in L1 and is ~20x faster. Plain copies: results are bit-identical to the NumPy
assignment.
"""

from __future__ import annotations

import numba

__all__ = ["peak_rows", "prep_rows", "transpose_into"]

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


@numba.njit(cache=True, nogil=True)
def prep_rows(ring, start, tc, w, demean, detrend, out, sq, mean):  # pragma: no cover - compiled
    """Fused per-window preprocessing of every row (cell) of a ring buffer.

    Logical sample ``t`` of row ``c`` is ``ring[c, (start + t) % N]``. Writes
    ``out[c, t] = (x_t - m - b tc_t) w_t`` (``m``: row mean if ``demean or detrend``; ``b``: the
    least-squares slope against the centred time ``tc`` if ``detrend``), ``sq[c] = sum_t out^2`` and
    ``mean[c]`` the raw row mean.
    Two passes over the row instead of the seven NumPy passes and temporaries of the same sequence.
    """
    C, N = ring.shape
    head = N - start
    tc2 = 0.0
    for t in range(N):
        tc2 += tc[t] * tc[t]
    for c in range(C):
        s0 = 0.0
        s1 = 0.0
        for t in range(head):
            v = ring[c, start + t]
            s0 += v
            s1 += v * tc[t]
        for t in range(head, N):
            v = ring[c, t - head]
            s0 += v
            s1 += v * tc[t]
        mean[c] = s0 / N
        m = s0 / N if (demean or detrend) else 0.0
        b = s1 / tc2 if detrend else 0.0  # sum(tc) = 0: the slope needs no mean correction
        acc = 0.0
        for t in range(head):
            y = (ring[c, start + t] - m - b * tc[t]) * w[t]
            out[c, t] = y
            acc += y * y
        for t in range(head, N):
            y = (ring[c, t - head] - m - b * tc[t]) * w[t]
            out[c, t] = y
            acc += y * y
        sq[c] = acc


@numba.njit(cache=True, nogil=True)
def peak_rows(X, kmax, peak, dc):  # pragma: no cover - compiled
    """``peak[c] = max_{k=1..kmax} |X[c, k]|^2`` and ``dc[c] = Re X[c, 0]`` of rfft rows ``X``."""
    C = X.shape[0]
    for c in range(C):
        best = 0.0
        for k in range(1, kmax + 1):
            z = X[c, k]
            p = z.real * z.real + z.imag * z.imag
            if p > best:  # noqa: PLR1730 - a NaN bin never becomes the peak
                best = p
        peak[c] = best
        dc[c] = X[c, 0].real
