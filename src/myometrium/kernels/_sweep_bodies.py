# GENERATED FILE, DO NOT EDIT: written by myometrium/kernels/_sweep_template.py from its template
# (python -m myometrium.kernels._sweep_template); tests/test_sweep.py checks that it is up to date.
"""The three sweep bodies of :mod:`.sweep`, generated from one template
(:mod:`._sweep_template`): :func:`_sweep_step` (whole members, 2D views, any tau),
:func:`_sweep_step_flat` (whole members, tau = 0, one flat view of the packed buffer) and
:func:`_band_step` (a band of rows of one member). Each is written out as straight-line code; the
per-site functions they inline are in :mod:`._sweep_sites`.
"""

import math

from numba import njit, uint64

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT
from ._sweep_sites import (
    _FIXED_L, _GAIN, _LOCROW, _WRAP, _c1, _c2, _c3, _deferred, _deferred_slot, _delayed_row, _f4,
    _halo, _s1, _s2, _s4,
)
from .lattice import _FAST
from .layout import (
    PAD, S_C, S_G, S_GAIN, S_MU, S_NOISE, S_NP, S_S1, S_S2, S_SMU2, S_V, S_VP, S_VREF,
)

__all__ = ["_band_step", "_sweep_step", "_sweep_step_flat"]


@njit(**_FAST)
def _sweep_step(V, g, Vp, mu, npb, cb, gs, vref, s1, s2, smu2, hist, R0, R1, R2, R3, LOC, RD, XI, k,
                a0, ah, a1, p0, ph, p1, tau_steps, acc_on):
    """One RK4 step (stages, noise, guard, delay history, window sums) of one member by one sweep.

    ``p0``, ``ph``, ``p1`` are the packed parameters at the step's stage times t, t + h/2, t + h
    (they differ only in D(t); the step's noise amplitude is ``p0[P_SIGMA]``); the noise field XI
    is filled beforehand (``sweep._member_chunk``).

    Every array argument is a distinct allocation or a disjoint part of one (``noalias`` is valid).
    Rings are (5, w) with slots 0..3 by (unwrapped row) & 3 and slot ``_WRAP`` for row 0's values,
    kept for row L - 1. R0 holds copies of the old V rows, R1..R3 the stage V outputs; their rows
    carry periodic halo columns (logical x at column x + 1), so every row is one branch-free loop
    over x in [0, L). Returns the first bad flat site in row order or -1."""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
    # the row copies (into ring R0, into the delay history) loop to the run-time row length: with
    # L a constant LLVM unrolls them fully, into 64 scalar loads and stores, before its loop
    # vectoriser runs (6.5% of the time at L = 64, benchmarks/profile_loops.py); as loops they
    # become memcpy calls (1.07x, BENCHMARKS.md)
    n_row = V.shape[1]
    h = p0[P_DT]
    VT = p0[P_VT]
    vmax = p0[P_VMAX]
    sq = p0[P_SIGMA] * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    delayed = tau_steps > 0.0
    mh = hist.shape[0]
    hslot = (k + 1) % mh
    # old V rows -4 and -3 (that is L-4, L-3) for stage 1 of row -3
    for r in range(-4, -2):
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(-3, L + 3):
        # ---- stage 1 on row r = i (old V of row i + 1 brought into ring R0 first)
        r = i
        # (rows -3..-1 are the halo copies of rows L-3..L-1)
        if r <= L - 1:
            # old V of row L is row 0's, kept in the wrap slot before stage 4 overwrote it
            oq = (r + 1) & 3
            if r + 1 == L:
                for x in range(L + 2):
                    R0[oq, x] = R0[_WRAP, x]
            else:
                yq = (r + 1) % L
                for x in range(n_row):
                    R0[oq, x + 1] = V[yq, x]
                _halo(R0, oq, L)
                if r + 1 == 0:
                    for x in range(L + 2):
                        R0[_WRAP, x] = R0[oq, x]
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            if delayed:
                _delayed_row(RD, hist, k, tau_steps, 0.0, y, L)
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, RD, delayed, R1, LOC, bo, g0, half,
                        p0, VT)
            else:
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    _c1(x, R0, om, o, oq, g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x], R1, LOC,
                        bo, g0, half, p0, VT)
            _halo(R1, o, L)
            if r == 0:
                for x in range(L + 2):
                    R1[_WRAP, x] = R1[0, x]
        # ---- stage 2 on row i - 1
        r = i - 1
        if -2 <= r <= L - 1:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            oq = _WRAP if r == L - 1 else (r + 1) & 3
            if delayed:
                _delayed_row(RD, hist, k, tau_steps, 0.5, y, L)
                for x in range(L):
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _s2(x, R1, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R2, LOC, bo, gh,
                        half, ph, VT)
            else:
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _c2(x, R1, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x],
                        R2, LOC, bo, g0, gh, half, ph, VT)
            _halo(R2, o, L)
            if r == 0:
                for x in range(L + 2):
                    R2[_WRAP, x] = R2[0, x]
        # ---- stage 3 on row i - 2
        r = i - 2
        if -1 <= r <= L - 1:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            oq = _WRAP if r == L - 1 else (r + 1) & 3
            if delayed:
                _delayed_row(RD, hist, k, tau_steps, 0.5, y, L)
                for x in range(L):
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _s2(x, R2, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R3, LOC, bo, gh, h,
                        ph, VT)
            else:
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _c3(x, R1, R2, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R3, LOC, bo, g0, gh, half, h, ph, VT)
            _halo(R3, o, L)
            if r == 0:
                for x in range(L + 2):
                    R3[_WRAP, x] = R3[0, x]
        # ---- stage 4 and finish on row i - 3
        r = i - 3
        if r < 0:
            continue
        y = r
        o = r & 3
        om = (r - 1) & 3
        bo = uint64(o) * _LOCROW
        oq = _WRAP if r == L - 1 else (r + 1) & 3
        if delayed:
            _delayed_row(RD, hist, k, tau_steps, 1.0, y, L)
        nb = 0
        # stage 4 fused with the finish of lattice._finish_rows: the guard counts bad
        # sites (an integer sum vectorises; the first bad site is searched only if
        # there is one) and, in the analysis window, the window sums are updated
        # while V and mu are in registers
        if acc_on:
            for x in range(L):
                g1 = (a1 * gs[y, x] if _GAIN else a1)
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, g1, h6, p1, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mn * mn
        else:
            for x in range(L):
                g1 = (a1 * gs[y, x] if _GAIN else a1)
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, g1, h6, p1, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
        if nb > 0 and bad < 0:
            for x in range(L):
                if not (abs(V[y, x]) < vmax):
                    bad = y * L + x
                    break
        if delayed:
            for x in range(n_row):  # a loop, not 64 scalar copies (see n_row)
                hist[hslot, y * L + x] = V[y, x]
    return bad


@njit(**_FAST)
def _sweep_step_flat(Pf, V, R0, R1, R2, R3, LOC, k, a0, ah, a1, p0, ph, p1, acc_on, SS):
    """:func:`_sweep_step` for tau = 0: the same sweep, the same values, bit for bit. ``Pf`` is the
    member's packed buffer as one flat array (slots ``SS`` doubles apart), ``V`` its V slot as an
    (L, L) view (for the row copies into ring R0 and the guard search).

    The recomputing stage functions (``_c1`` .. ``_c4``) with every per-site array of the member
    (state, coefficients, window sums, noise field) addressed in one flat view of its packed buffer
    at slot offsets that are compile-time constants in the kernels_for copies (slot length
    L*L + PAD): one base register and one index for all eleven arrays instead of a pointer each
    (which LLVM recomputed and spilled for every row loop). 1.10x [1.05, 1.16] against the same
    stage functions on 2D views (batch 16, L = 64, interleaved A/B; BENCHMARKS.md). Only in those
    copies (``sweep._member_chunk`` routes to it when ``_FIXED_L`` is set): with run-time offsets
    LLVM cannot tell the eleven arrays apart and the loops lose their vectorisation (L = 32 and 128
    ran at half their rate); the generic kernels run :func:`_sweep_step`."""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
    S = uint64(_FIXED_L * _FIXED_L + PAD if _FIXED_L else SS)  # constant in the copies
    oV, oG, oP, oM = uint64(S_V) * S, uint64(S_G) * S, uint64(S_VP) * S, uint64(S_MU) * S
    oN, oC, oX = uint64(S_NP) * S, uint64(S_C) * S, uint64(S_NOISE) * S
    oR, o1, o2, o3 = uint64(S_VREF) * S, uint64(S_S1) * S, uint64(S_S2) * S, uint64(S_SMU2) * S
    oS = uint64(S_GAIN) * S
    # the row copies (into ring R0, into the delay history) loop to the run-time row length: with
    # L a constant LLVM unrolls them fully, into 64 scalar loads and stores, before its loop
    # vectoriser runs (6.5% of the time at L = 64, benchmarks/profile_loops.py); as loops they
    # become memcpy calls (1.07x, BENCHMARKS.md)
    n_row = V.shape[1]
    h = p0[P_DT]
    VT = p0[P_VT]
    vmax = p0[P_VMAX]
    sq = p0[P_SIGMA] * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    # old V rows -4 and -3 (that is L-4, L-3) for stage 1 of row -3
    for r in range(-4, -2):
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(-3, L + 3):
        # ---- stage 1 on row r = i (old V of row i + 1 brought into ring R0 first)
        r = i
        # (rows -3..-1 are the halo copies of rows L-3..L-1)
        if r <= L - 1:
            # old V of row L is row 0's, kept in the wrap slot before stage 4 overwrote it
            oq = (r + 1) & 3
            if r + 1 == L:
                for x in range(L + 2):
                    R0[oq, x] = R0[_WRAP, x]
            else:
                yq = (r + 1) % L
                for x in range(n_row):
                    R0[oq, x + 1] = V[yq, x]
                _halo(R0, oq, L)
                if r + 1 == 0:
                    for x in range(L + 2):
                        R0[_WRAP, x] = R0[oq, x]
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            qy = uint64(y * L)
            for x in range(L):
                q = qy + uint64(x)
                g0 = (a0 * Pf[oS + q] if _GAIN else a0)
                _c1(x, R0, om, o, oq, Pf[oG + q], Pf[oP + q], Pf[oM + q], Pf[oN + q], Pf[oC + q],
                    R1, LOC, bo, g0, half, p0, VT)
            _halo(R1, o, L)
            if r == 0:
                for x in range(L + 2):
                    R1[_WRAP, x] = R1[0, x]
        # ---- stage 2 on row i - 1
        r = i - 1
        if -2 <= r <= L - 1:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            oq = _WRAP if r == L - 1 else (r + 1) & 3
            qy = uint64(y * L)
            for x in range(L):
                q = qy + uint64(x)
                g0 = (a0 * Pf[oS + q] if _GAIN else a0)
                gh = (ah * Pf[oS + q] if _GAIN else ah)
                _c2(x, R1, om, o, oq, Pf[oV + q], Pf[oG + q], Pf[oP + q], Pf[oM + q], Pf[oN + q],
                    Pf[oC + q], R2, LOC, bo, g0, gh, half, ph, VT)
            _halo(R2, o, L)
            if r == 0:
                for x in range(L + 2):
                    R2[_WRAP, x] = R2[0, x]
        # ---- stage 3 on row i - 2
        r = i - 2
        if -1 <= r <= L - 1:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            bo = uint64(o) * _LOCROW
            oq = _WRAP if r == L - 1 else (r + 1) & 3
            qy = uint64(y * L)
            for x in range(L):
                q = qy + uint64(x)
                g0 = (a0 * Pf[oS + q] if _GAIN else a0)
                gh = (ah * Pf[oS + q] if _GAIN else ah)
                _c3(x, R1, R2, om, o, oq, Pf[oV + q], Pf[oG + q], Pf[oP + q], Pf[oM + q],
                    Pf[oN + q], Pf[oC + q], R3, LOC, bo, g0, gh, half, h, ph, VT)
            _halo(R3, o, L)
            if r == 0:
                for x in range(L + 2):
                    R3[_WRAP, x] = R3[0, x]
        # ---- stage 4 and finish on row i - 3
        r = i - 3
        if r < 0:
            continue
        y = r
        o = r & 3
        om = (r - 1) & 3
        bo = uint64(o) * _LOCROW
        oq = _WRAP if r == L - 1 else (r + 1) & 3
        qy = uint64(y * L)
        nb = 0
        # stage 4 fused with the finish of lattice._finish_rows: the guard counts bad
        # sites (an integer sum vectorises; the first bad site is searched only if
        # there is one) and, in the analysis window, the window sums are updated
        # while V and mu are in registers
        if acc_on:
            for x in range(L):
                q = qy + uint64(x)
                g1 = (a1 * Pf[oS + q] if _GAIN else a1)
                vn, mn = _f4(x, R3, om, o, oq, Pf, q, oV, oG, oP, oM, oN, oC, oX, LOC, bo, g1, h6,
                             p1, VT, sq)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - Pf[oR + q]
                Pf[o1 + q] += dv
                Pf[o2 + q] += dv * dv
                Pf[o3 + q] += mn * mn
        else:
            for x in range(L):
                g1 = (a1 * Pf[oS + qy + uint64(x)] if _GAIN else a1)
                vn, mn = _f4(x, R3, om, o, oq, Pf, qy + uint64(x), oV, oG, oP, oM, oN, oC, oX, LOC,
                             bo, g1, h6, p1, VT, sq)
                nb += 0 if abs(vn) < vmax else 1
        if nb > 0 and bad < 0:
            for x in range(L):
                if not (abs(V[y, x]) < vmax):
                    bad = y * L + x
                    break
    return bad


@njit(**_FAST)
def _band_step(V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, gs, vref, s1, s2, smu2, hist, R0, R1, R2, R3,
               LOC, RD, XI, y0, y1, k, a0, ah, a1, p0, ph, p1, tau_steps, acc_on):
    """Rows [y0, y1) of one RK4 step, in place: the sweep of :func:`_sweep_step` on a band of rows.
    A band computes the stage values of the three rows on either side that its own rows need (stage
    1 on rows y0-3 .. y1+2, stage 2 on y0-2 .. y1+1, stage 3 on y0-1 .. y1, stage 4 on its rows)
    from the old state, periodic in y, and needs no wrap slot. What the other bands read of a band
    (the old V of its first and last four rows, the old g, Vp, mu of its first and last three) must
    stay old until every band is done, so the new state of its first and last EDGE rows
    (``_deferred``) goes to the side buffer (Dv, Dg, Dp, Dm) and is copied in after the bands
    (``sweep._write_deferred``); every other row is written in place. The noise field XI is filled
    beforehand. Returns the first bad flat site of the band in row order or -1.

    In place because a second state buffer costs memory traffic: with old and new state in two
    buffers the bands run 0.84-0.89x this one at L = 512 and ~0.95x at L = 256, but 1.05x at
    L = 64, where the deferred rows' copy costs ~3 us a step (BENCHMARKS.md)."""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
    # the row copies (into ring R0, into the delay history) loop to the run-time row length: with
    # L a constant LLVM unrolls them fully, into 64 scalar loads and stores, before its loop
    # vectoriser runs (6.5% of the time at L = 64, benchmarks/profile_loops.py); as loops they
    # become memcpy calls (1.07x, BENCHMARKS.md)
    n_row = V.shape[1]
    h = p0[P_DT]
    VT = p0[P_VT]
    vmax = p0[P_VMAX]
    sq = p0[P_SIGMA] * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    delayed = tau_steps > 0.0
    mh = hist.shape[0]
    hslot = (k + 1) % mh
    # old V rows y0-4, y0-3 for stage 1 of row y0-3
    for r in range(y0 - 4, y0 - 2):
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(y0 - 3, y1 + 3):
        # ---- stage 1 on row r = i (old V of row i + 1 brought into ring R0 first)
        r = i
        oq = (r + 1) & 3
        yq = (r + 1) % L
        for x in range(n_row):
            R0[oq, x + 1] = V[yq, x]
        _halo(R0, oq, L)
        y = r % L
        o = r & 3
        om = (r - 1) & 3
        bo = uint64(o) * _LOCROW
        if delayed:
            _delayed_row(RD, hist, k, tau_steps, 0.0, y, L)
            for x in range(L):
                g0 = (a0 * gs[y, x] if _GAIN else a0)
                _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, RD, delayed, R1, LOC, bo, g0, half, p0,
                    VT)
        else:
            for x in range(L):
                g0 = (a0 * gs[y, x] if _GAIN else a0)
                _c1(x, R0, om, o, oq, g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x], R1, LOC, bo,
                    g0, half, p0, VT)
        _halo(R1, o, L)
        # ---- stage 2 on row i - 1
        r = i - 1
        if r >= y0 - 2:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            oq = (r + 1) & 3
            bo = uint64(o) * _LOCROW
            if delayed:
                _delayed_row(RD, hist, k, tau_steps, 0.5, y, L)
                for x in range(L):
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _s2(x, R1, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R2, LOC, bo, gh,
                        half, ph, VT)
            else:
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _c2(x, R1, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x],
                        R2, LOC, bo, g0, gh, half, ph, VT)
            _halo(R2, o, L)
        # ---- stage 3 on row i - 2
        r = i - 2
        if r >= y0 - 1:
            y = r % L
            o = r & 3
            om = (r - 1) & 3
            oq = (r + 1) & 3
            bo = uint64(o) * _LOCROW
            if delayed:
                _delayed_row(RD, hist, k, tau_steps, 0.5, y, L)
                for x in range(L):
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _s2(x, R2, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R3, LOC, bo, gh, h,
                        ph, VT)
            else:
                for x in range(L):
                    g0 = (a0 * gs[y, x] if _GAIN else a0)
                    gh = (ah * gs[y, x] if _GAIN else ah)
                    _c3(x, R1, R2, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R3, LOC, bo, g0, gh, half, h, ph, VT)
            _halo(R3, o, L)
        # ---- stage 4 and finish on row i - 3 (the band's rows: in place, or deferred)
        r = i - 3
        if r < y0:
            continue
        y = r % L
        o = r & 3
        om = (r - 1) & 3
        oq = (r + 1) & 3
        bo = uint64(o) * _LOCROW
        if delayed:
            _delayed_row(RD, hist, k, tau_steps, 1.0, y, L)
        nb = 0
        # the stage-4 block is written twice, for deferred rows (new state into the side buffer,
        # row yo) and for the rest (in place, row y), with fixed arrays in each: choosing the output
        # arrays per row costs reference counting on counters both threads share (BENCHMARKS.md)
        if _deferred(y, y0, y1):  # read by the other bands: its new state waits in the side buffer
            yo = _deferred_slot(y, y0, y1)
            # stage 4 fused with the finish of lattice._finish_rows: the guard counts bad
            # sites (an integer sum vectorises; the first bad site is searched only if
            # there is one) and, in the analysis window, the window sums are updated
            # while V and mu are in registers
            if acc_on:
                for x in range(L):
                    g1 = (a1 * gs[y, x] if _GAIN else a1)
                    vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, y, RD,
                                 delayed, LOC, bo, g1, h6, p1, VT, XI, sq, yo)
                    nb += 0 if abs(vn) < vmax else 1
                    dv = vn - vref[y, x]
                    s1[y, x] += dv
                    s2[y, x] += dv * dv
                    smu2[y, x] += mn * mn
            else:
                for x in range(L):
                    g1 = (a1 * gs[y, x] if _GAIN else a1)
                    vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, y, RD,
                                 delayed, LOC, bo, g1, h6, p1, VT, XI, sq, yo)
                    nb += 0 if abs(vn) < vmax else 1
            if nb > 0 and bad < 0:
                for x in range(L):
                    if not (abs(Dv[yo, x]) < vmax):
                        bad = y * L + x
                        break
            if delayed:
                for x in range(n_row):  # a loop, not 64 scalar copies (see n_row)
                    hist[hslot, y * L + x] = Dv[yo, x]
            continue
        # stage 4 fused with the finish of lattice._finish_rows: the guard counts bad
        # sites (an integer sum vectorises; the first bad site is searched only if
        # there is one) and, in the analysis window, the window sums are updated
        # while V and mu are in registers
        if acc_on:
            for x in range(L):
                g1 = (a1 * gs[y, x] if _GAIN else a1)
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, g1, h6, p1, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mn * mn
        else:
            for x in range(L):
                g1 = (a1 * gs[y, x] if _GAIN else a1)
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, g1, h6, p1, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
        if nb > 0 and bad < 0:
            for x in range(L):
                if not (abs(V[y, x]) < vmax):
                    bad = y * L + x
                    break
        if delayed:
            for x in range(n_row):  # a loop, not 64 scalar copies (see n_row)
                hist[hslot, y * L + x] = V[y, x]
    return bad
