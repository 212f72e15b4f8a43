"""Wavefront (row-pipelined) RK4 kernels: one sweep over the rows per time step.

Private: call :func:`myometrium.engine.simulate` with ``backend="fused"`` or ``"fused-rows"``.
Same contract as :func:`.lattice.advance_members` / :func:`.lattice.advance_rows` (same arguments,
same packed buffer ``P[b, slot, :L*L + PAD]``, same delay ring buffer, recorders, accumulators,
guard and status arrays), and the same results bit for bit.

Why
---
:mod:`.lattice` advances a member by four full-lattice passes per step (one per RK4 stage). Once a
member's ~23 slots no longer fit in L2 (L >= 128), each pass streams the whole member from L3/DRAM
again. Here stage ``s`` of row ``y`` runs as soon as stage ``s - 1`` of rows ``y - 1 .. y + 1`` is
done: the sweep at position ``i`` runs stage 0 of row ``i``, stage 1 of row ``i - 1``, stage 2 of row
``i - 2``, stage 3 of row ``i - 3`` and then finishes row ``i - 3`` (guard, delay history, window
accumulators). Only ~5 rows of each slot are in use at a time, so they stay in L1/L2.

Bit-identity
------------
Every stage is the lead's own :func:`.lattice._rk4_rows` called on a block of rows (so the per-site
floating-point expressions are those of ``_first_site / _mid_site / _last_site``), the delayed
values of a block are filled by :func:`.lattice._fill_delayed` on it, the step's noise field by
:func:`.lattice._fill_noise` before the sweep (in parallel parts for the row kernel), and every
stage reads exactly the values the four-pass order gives it. Dependencies of the
in-place buffers (S1, S3 = stage-0 / stage-2 output share slot SA; S2 = SB; V is overwritten by
stage 3):

* read after write: stage s of row y reads the stage-(s-1) output of rows y-1, y, y+1;
* write after read: stage 2 of row y overwrites SA[y], still read by stage 1 of rows y +- 1; stage 3
  of row y overwrites V[y], still read by stage 0 of rows y +- 1.

The lag of one row per stage satisfies both inside a band of rows (the sweep advances by blocks of
``block_rows(L)`` rows: stage s works on rows [i - s, i - s + R) at sweep position i). At a *cut* (the periodic wrap at
row 0, and the band edges of the row-parallel kernel) the items that would need the other side are
postponed: in a band [a, b), stage s of row y runs in the sweep iff ``s <= min(y - a, b - 1 - y)``;
the rest, stage s of rows ``c - s .. c + s - 1`` around each cut c, runs afterwards in stage order
(the *cut epilogue*), followed by the finish of rows ``c - 3 .. c + 2``. Stage 0 never waits, and
stage 3 of the rows next to a cut is postponed, so the sweep of one band only reads the OLD V of the
neighbouring band's edge row (the wrap row included): no copies of wrap rows are needed. Bands are
>= 8 rows so the epilogues of different cuts touch disjoint rows (stencil reads included) and can
run in parallel. Lattices with L < 8, and a single band whose block of rows is the whole lattice
(L <= 64 by default), use the plain four-pass order. :func:`plan` returns the
schedule as data; ``tests/test_fused.py`` replays it against these rules for every L up to 40.

The row-parallel kernel runs the bands' sweeps in parallel, then the cut epilogues in parallel: two
parallel regions per step instead of the five of :func:`.lattice.advance_rows`.

The divergence guard reports the smallest bad flat site of the step (the four-pass kernels report
the first in row order, the same site), after the whole step has been completed as there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..model.equations import P_DT, P_SIGMA
from .lattice import (
    _FAST,
    S_AG,
    S_AMU,
    S_AV,
    S_AVP,
    S_C,
    S_D0,
    S_D1,
    S_D2,
    S_G,
    S_MU,
    S_NOISE,
    S_NP,
    S_S1,
    S_S2,
    S_SA,
    S_SB,
    S_SG,
    S_SMU,
    S_SMU2,
    S_SVP,
    S_V,
    S_VP,
    S_VREF,
    STATUS_DIVERGED,
    STATUS_OK,
    _fill_delayed,
    _fill_noise,
    _finish_rows,
    _record,
    _rk4_rows,
)

__all__ = ["BLOCK_SITES", "FINISH", "MIN_BAND", "advance_members", "advance_rows", "block_rows", "plan"]

#: Smallest band of rows the wavefront runs on (periodic: the whole lattice). With bands of >= 7 rows
#: the cut epilogues (rows c-3 .. c+2, stencil reads c-4 .. c+3) of two cuts are disjoint; 8 leaves a
#: margin. Smaller lattices use the plain four-pass order.
MIN_BAND = 8
#: Sites per sweep item (rows advanced at a time = BLOCK_SITES // L, at least 1). Measured (one
#: thread, CPU ns per site-step, load ~10 on 2 cores; "members" = four-pass kernel):
#:   BLOCK_SITES   64    256   1024  4096 | 2048  4096  8192  16384 32768
#:   L=256        31.0  30.8  27.5  25.7  | 24.8  24.2  23.9  24.4  24.8   (members 31.3 | 26.3)
#:   L=512        35.6  35.7  34.5  32.8  | 32.7  32.4  32.1  32.5  34.0   (members 51.5 | 50.1)
#: The per-call cost of the stage functions on single rows outweighs the L2 fit of a 5-row window;
#: the window of a few 4096-site blocks still fits L3. For L <= 64 a block is the whole lattice: the
#: member kernel then runs the plain four-pass order.
BLOCK_SITES = 4096
#: Item code of "finish row y" (guard, delay history, window accumulators); 0..3 are RK4 stages.
FINISH = 4


@njit(cache=True)
def _add(items, g, j, s, y0, y1):
    """Append item (s, rows [y0, y1)) to group g at position j; return the next position."""
    items[g, j, 0] = s
    items[g, j, 1] = y0
    items[g, j, 2] = y1
    return j + 1


@njit(cache=True)
def _add_wrapped(items, g, j, s, y0, y1, L):
    """Append rows [y0, y1) taken modulo L (y0 >= -L, y1 <= 2L, y1 - y0 <= L) as one or two items."""
    if y0 < 0:
        j = _add(items, g, j, s, y0 + L, L)
        y0 = 0
    if y1 > L:
        j = _add(items, g, j, s, 0, y1 - L)
        y1 = L
    if y1 > y0:
        j = _add(items, g, j, s, y0, y1)
    return j


@njit(cache=True)
def plan(L, nblocks, rows):
    """The schedule of one time step for an L x L lattice split into up to ``nblocks`` row bands,
    the sweep advancing by ``rows`` rows at a time.

    Returns ``(sweep, n_sweep, epi, n_epi)``: ``sweep[g, :n_sweep[g]]`` and ``epi[g, :n_epi[g]]``
    are items (code, y0, y1) on rows [y0, y1): code 0..3 = RK4 stage (stage 0 also fills the rows'
    delayed values), ``FINISH`` = finish the rows. All sweeps may run in parallel, then
    all epilogues.
    """
    G = max(1, min(nblocks, L // MIN_BAND))
    R = max(1, rows)
    if L < MIN_BAND or (G == 1 and R >= L):
        # plain order (each stage on all rows, then finish): small lattices, and one band whose
        # block would be the whole lattice anyway (the cut epilogue would only add calls)
        sweep = np.zeros((1, 5, 3), dtype=np.int64)
        for s in range(5):
            _add(sweep, 0, s, s, 0, L)
        return sweep, np.array([5], dtype=np.int64), np.zeros((1, 1, 3), dtype=np.int64), np.zeros(1, dtype=np.int64)
    nmax = 5 * ((L // G + 1) // R + 2) + 5
    sweep = np.zeros((G, nmax, 3), dtype=np.int64)
    n_sweep = np.zeros(G, dtype=np.int64)
    epi = np.zeros((G, 32, 3), dtype=np.int64)
    n_epi = np.zeros(G, dtype=np.int64)
    for g in range(G):
        a = (g * L) // G
        b = ((g + 1) * L) // G
        j = 0
        # sweep position i: stage s on rows [i - s, i - s + R), clipped to the rows where stage s runs
        # in the sweep, [a + s, b - s); stage 3 rows are then finished
        for i in range(a, b + 3, R):
            for s in range(4):
                y0 = max(i - s, a + s)
                y1 = min(i - s + R, b - s)
                if y1 > y0:
                    j = _add(sweep, g, j, s, y0, y1)
                    if s == 3:
                        j = _add(sweep, g, j, FINISH, y0, y1)
        n_sweep[g] = j
        # the cut at row a (between band g - 1, or the periodic wrap, and band g): stage s of rows
        # a - s .. a + s - 1 in stage order, then finish rows a - 3 .. a + 2
        j = 0
        for s in range(1, 4):
            j = _add_wrapped(epi, g, j, s, a - s, a + s, L)
        j = _add_wrapped(epi, g, j, FINISH, a - 3, a + 3, L)
        n_epi[g] = j
    return sweep, n_sweep, epi, n_epi


@njit(cache=True)
def _views(Pb, L):
    m = L * L
    return (
        Pb[S_V, :m].reshape((L, L)), Pb[S_G, :m].reshape((L, L)), Pb[S_VP, :m].reshape((L, L)),
        Pb[S_MU, :m].reshape((L, L)), Pb[S_NP, :m].reshape((L, L)), Pb[S_C, :m].reshape((L, L)),
        Pb[S_SA, :m].reshape((L, L)), Pb[S_SB, :m].reshape((L, L)), Pb[S_SG, :m].reshape((L, L)),
        Pb[S_SVP, :m].reshape((L, L)), Pb[S_SMU, :m].reshape((L, L)), Pb[S_AV, :m].reshape((L, L)),
        Pb[S_AG, :m].reshape((L, L)), Pb[S_AVP, :m].reshape((L, L)), Pb[S_AMU, :m].reshape((L, L)),
        Pb[S_VREF, :m].reshape((L, L)), Pb[S_S1, :m].reshape((L, L)), Pb[S_S2, :m].reshape((L, L)),
        Pb[S_SMU2, :m].reshape((L, L)), Pb[S_D0, :m].reshape((L, L)), Pb[S_D1, :m].reshape((L, L)),
        Pb[S_D2, :m].reshape((L, L)),
    )


@njit(cache=True)
def _run_items(items, cnt, W, noise, histb, L, k, a0, ah, a1, prm, key, tau_steps, acc_on):
    """Run ``items[:cnt]`` of step ``k`` on one member (slot views ``W = _views(Pb, L)``, made once
    per chunk); return the smallest bad flat site or -1."""
    (V, g, Vp, mu, npb, cb, SA, SB, SG, SVP, SMU, AV, AG, AVP, AMU, vref, s1, s2, smu2, D0, D1, D2) = W
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(prm[P_DT])
    delayed = tau_steps > 0.0
    bad = -1
    for j in range(cnt):
        s = items[j, 0]
        y0 = items[j, 1]
        y1 = items[j, 2]
        if s == FINISH:
            r = _finish_rows(V, mu, k, y0, y1, histb, delayed, acc_on, vref, s1, s2, smu2, prm)
            if r >= 0 and (bad < 0 or r < bad):
                bad = r
            continue
        if s == 0 and delayed:
            _fill_delayed(D0, histb, k, tau_steps, 0.0, y0, y1)
            _fill_delayed(D1, histb, k, tau_steps, 0.5, y0, y1)
            _fill_delayed(D2, histb, k, tau_steps, 1.0, y0, y1)
        _rk4_rows(y0, y1, s, V, g, Vp, mu, SA, SB, SG, SVP, SMU, AV, AG, AVP, AMU, D0, D1, D2,
                  npb, cb, delayed, a0, ah, a1, prm, noise, sq)
    return bad


@njit(cache=True)
def _min_bad(bad, r):
    return r if r >= 0 and (bad < 0 or r < bad) else bad


@njit(cache=True)
def _member_chunk(b, Pb, histb, L, k0, n, alpha_row, prm, key, tau_steps, acc_on,
                  rec_stride, recV, recMu, rec_mu_on, out, sweep, n_sweep, epi, n_epi):
    """:func:`.lattice._member_chunk` with the wavefront schedule (one band, one cut)."""
    m = L * L
    W = _views(Pb, L)
    noise = Pb[S_NOISE, :m]
    for j in range(n):
        k = k0 + j
        a0 = alpha_row[2 * j]
        ah = alpha_row[2 * j + 1]
        a1 = alpha_row[2 * j + 2]
        _fill_noise(noise, key, k, prm[P_SIGMA], 0, 1)
        bad = _run_items(sweep[0], n_sweep[0], W, noise, histb, L, k, a0, ah, a1, prm, key, tau_steps, acc_on)
        if n_epi[0] > 0:
            bad = _min_bad(bad, _run_items(epi[0], n_epi[0], W, noise, histb, L, k, a0, ah, a1, prm, key,
                                           tau_steps, acc_on))
        if bad >= 0:
            out[0] = k + 1
            out[1] = bad
            return 1
        _record(j, rec_stride, recV, recMu, rec_mu_on, b, k + 1, k0,
                Pb[S_V, :m].reshape((L, L)), Pb[S_MU, :m].reshape((L, L)))
    return 0


@njit(parallel=True, cache=True)
def advance_members_tiled(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                          rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site, rows):
    """:func:`advance_members` with the sweep advancing ``rows`` rows at a time."""
    B = P.shape[0]
    sweep, n_sweep, epi, n_epi = plan(L, 1, rows)
    for b in prange(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        out = np.zeros(2, dtype=np.int64)
        if _member_chunk(b, P[b], hist[b], L, k0, n, alpha_tab[b], prm, keys[b], tau_steps, acc_on,
                         rec_stride, recV, recMu, rec_mu_on, out, sweep, n_sweep, epi, n_epi):
            status[b] = STATUS_DIVERGED
            bad_step[b] = out[0]
            bad_site[b] = out[1]


@njit(parallel=True, cache=True)
def advance_rows_tiled(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                       rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site, nblocks, rows):
    """:func:`advance_rows` with the sweep advancing ``rows`` rows at a time."""
    B = P.shape[0]
    m = L * L
    sweep, n_sweep, epi, n_epi = plan(L, nblocks, rows)
    G = n_sweep.shape[0]
    bads = np.full(2 * G, -1, dtype=np.int64)
    for b in range(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        Pb = P[b]
        histb = hist[b]
        key = keys[b]
        W = _views(Pb, L)
        noise = Pb[S_NOISE, :m]
        for j in range(n):
            k = k0 + j
            a0 = alpha_tab[b, 2 * j]
            ah = alpha_tab[b, 2 * j + 1]
            a1 = alpha_tab[b, 2 * j + 2]
            for t in prange(G):
                _fill_noise(noise, key, k, prm[P_SIGMA], t, G)
            for t in prange(G):
                bads[t] = _run_items(sweep[t], n_sweep[t], W, noise, histb, L, k, a0, ah, a1, prm, key,
                                     tau_steps, acc_on)
            for t in prange(G):
                bads[G + t] = _run_items(epi[t], n_epi[t], W, noise, histb, L, k, a0, ah, a1, prm, key,
                                         tau_steps, acc_on)
            bad = -1
            for t in range(2 * G):
                bad = _min_bad(bad, bads[t])
            if bad >= 0:
                status[b] = STATUS_DIVERGED
                bad_step[b] = k + 1
                bad_site[b] = bad
                break
            _record(j, rec_stride, recV, recMu, rec_mu_on, b, k + 1, k0,
                    Pb[S_V, :m].reshape((L, L)), Pb[S_MU, :m].reshape((L, L)))


def block_rows(L: int) -> int:
    """Rows the sweep advances at a time: about ``BLOCK_SITES`` sites per item (at least one row)."""
    return max(1, BLOCK_SITES // max(L, 1))


def advance_members(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                    rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site) -> None:
    """Same contract and results as :func:`.lattice.advance_members` (one member per thread), each
    member advanced by one wavefront sweep per step."""
    advance_members_tiled(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                          rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site, block_rows(L))


def advance_rows(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                 rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site, nblocks) -> None:
    """Same contract and results as :func:`.lattice.advance_rows`: members one after another, the
    rows of each split into up to ``nblocks`` bands (>= ``MIN_BAND`` rows) swept in parallel, then
    the cut epilogues in parallel."""
    advance_rows_tiled(P, L, alpha_tab, prm, keys, active, k0, n, hist, tau_steps, acc_on,
                       rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site, nblocks, block_rows(L))
