"""Single-sweep RK4 kernel: all four stages of a time step in one pass over the rows, the stage
values held in small ring buffers of rows instead of full-lattice work arrays.

Private: call :func:`myometrium.engine.simulate` (backends ``"sweep"`` and ``"sweep-rows"`` of
:mod:`myometrium.backends`, what ``"auto"`` runs for L >= 4). Same contract as
:func:`.lattice.advance_members` (the run's arrays and the chunk's arguments of :mod:`.layout`) and
the same results bit for bit: every site evaluates exactly the
expressions of :func:`.lattice._first_site` / ``_mid_site`` / ``_last_site`` and
:func:`.lattice._finish_rows`, in the same order, on the same inputs.

Why
---
The four-pass kernel of :mod:`.lattice` streams ~20 full-lattice arrays per stage (one member at
L = 64 has 23 slots = 736 kB, more than a 512 kB L2). Only V needs neighbours: the
stage values of g, Vp, mu and the four RK4 accumulators are site-local. Here the sweep at position i
runs

    stage 1 on row i,  stage 2 on row i-1,  stage 3 on row i-2,  stage 4 (+ finish) on row i-3,

so a row's local stage state lives for four positions and each stage's V output is read by the next
stage within two positions: rings of 4 rows (+ 1 wrap row) hold them, in L1. Without delay, stages 2
and 3 recompute the site-local stage values from the old state and the V stage inputs (which the
rings hold anyway) instead of reading them back (``_c1`` .. ``_c3``): the same bits with about half
the ring traffic, 1.06x; for whole members (:func:`_sweep_step_flat`) every per-site array is
addressed in one flat view of the packed buffer at constant slot offsets, a further 1.10x
(BENCHMARKS.md). Per step the full arrays are read and written once (V, g, Vp, mu, n_p C_r, c gamma
and, in the analysis window, the window sums): 3.5x the four-pass kernel's rate (batch 16, L = 64,
Ice Lake-SP; BENCHMARKS.md).

Layout
------
R0 holds copies of the old V rows, R1..R3 the stage-1..3 V outputs; their rows carry periodic halo
columns (logical x at column x + 1), so each row is one branch-free vector loop over x in [0, L)
(the scalar edge sites of a peeled loop cost ~40% of a row at L = 64). The seven site-local rings
share one flat array with a compile-time row length (see ``_W``). Ring slots are indexed by the
unwrapped row index & 3.

Periodic wrap
-------------
Stage 2 of row 0 needs stage-1 V of row L - 1, which the sweep reaches last. A prologue (positions
-3 .. -1) computes stage 1 of rows L-3 .. L-1, stage 2 of rows L-2, L-1 and stage 3 of row L-1 from
the old state: halo rows for the start of the sweep, recomputed later as real rows (2.3% extra work
at L = 64; identical values, since their inputs are identical). At the end of the sweep, row L - 1
needs row 0's stage values and, for its stage 1, row 0's old V: both are kept in the rings' wrap
slot (``_WRAP``) when row 0 is computed. Needs L >= 4; smaller lattices use the four-pass kernel.

Bands of rows (``backend="sweep-rows"``)
----------------------------------------
:func:`advance_rows` splits the rows of one member into bands swept in parallel, in place, by
:func:`_band_step`. A band recomputes the stage values of the three rows beyond each of its ends
(stage 1 on 3 rows, stage 2 on 2, stage 3 on 1 per end: 12 extra row-stages per band and step)
from the old state instead of taking them from a wrap slot. The rows of a band that the others
read (its first and last four) keep their old state during the step: their new state goes to a
side buffer, copied in once every band is done; the other rows are overwritten as the band passes.
Same expressions on the same inputs, so the same bits for any number of bands.
"""

from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange, uint64

from .._numerics import fma, zeros_aligned
from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT, drift
from .lattice import _FAST, _lagrange4, _record
from .layout import (
    PAD, S_C, S_G, S_MU, S_NOISE, S_NP, S_S1, S_S2, S_SMU2, S_V, S_VP, S_VREF, STATUS_DIVERGED, STATUS_OK,
)
from .rk4 import laplacian, stage_first, stage_last, stage_mid
from .rng import STREAM_PROCESS, fill_field

__all__ = ["FIXED_L", "MIN_L", "advance_members", "advance_rows", "bands", "kernels_for"]

#: Smallest lattice the sweep handles (ring of 4 rows); smaller ones run the four-pass kernel.
MIN_L = 4
#: Lattice sizes that get copies of the kernels compiled for that L alone (:func:`kernels_for`): with
#: the row length a constant, LLVM drops the remainder loops and run-time trip-count checks of the
#: ~10 row loops per sweep position, and the whole-member step addresses the state in one flat view
#: (:func:`_sweep_step_flat`). L = 64 (the paper's lattice): 1.08x for the fixed row length alone
#: (interleaved A/B, batch 16, deterministic and with noise; one member in bands 1.085x), 1.10x more
#: for the flat view. L = 32 (the smallest of the bench's scaling series, where the per-row
#: overheads weigh most): 1.28x [0.98, 1.42] (64 members, deterministic, 8 alternating rounds;
#: BENCHMARKS.md). Any other L runs the generic kernels; each size listed here costs its own
#: compilation (~40-70 s, cached on disk) the first time it is used.
FIXED_L = (64, 32)
_FIXED_L = 0  # 0: the row length is read from the arrays; the copies of kernels_for replace it by L
_WRAP = 4  # ring slots 0..3 hold rows by (row & 3); slot 4 keeps row 0's value for the wrap
_NROW = 5
#: The seven site-local rings (stage values of g, Vp, mu and the four RK4 accumulators) live in one
#: flat array LOC: slot o of the ring holds seven rows of _W doubles, field f of row-slot o at
#: LOC[o * _LOCROW + f + x]. _W is a compile-time constant, so one base pointer and constant offsets
#: address all seven in the stage loops (seven separate arrays need seven registers and spill; +3.5%
#: measured, BENCHMARKS.md); the indices are unsigned, since Numba's wraparound of signed indices
#: stops the loops from vectorising. _W must exceed the largest L the noise generator allows (5792).
#: _W = 6216 (49,728 bytes = 12 pages + 9 cache lines): the seven rows of a slot start 9 lines apart
#: modulo 4 kB, so at L = 64 (8 lines a row) they and the four slots in use spread over all 64 L1
#: sets without overfilling any (a spacing 1 line apart modulo 4 kB, as _W = 8200, puts up to 16
#: rows in one 8-way set), and fewer loads share their low 12 address bits with a store still in
#: flight ("4K aliasing"): 1.10-1.35e8 against 0.89-1.18e8 site-steps/s for _W = 8200 (batch 16,
#: L = 64).
_W = 6216
_LOCROW = np.uint64(7 * _W)
_SG, _SVP, _SMU, _AV, _AG, _AVP, _AMU = (np.uint64(f * _W) for f in range(7))
_RPAD = 24  # doubles between ring rows, so the ~30 rows in use do not share cache sets
#: Alignment: ring rows are a multiple of 8 doubles long and start 7 doubles past a 64-byte boundary,
#: so column 1 (logical x = 0), the centre of every stencil, and the site-local rows all start on a
#: cache line (with 512-bit vectors an unaligned load spans two lines).
_ALIGN = 8
_ROFF = 7


@njit(cache=True)
def _row_len(L):
    """Length of a ring row (halo columns and padding included), a multiple of _ALIGN."""
    return -(-(L + 2 + _RPAD) // _ALIGN) * _ALIGN


@njit(inline="always")
def _delayed_row(out, hist, k, tau_steps, c, y, L):
    """out[x] = V(t_k - tau + c h) at row y: the row restriction of lattice._fill_delayed."""
    m = hist.shape[0]
    s = k - tau_steps + c
    base = y * L
    if s <= 0.0:
        for x in range(L):
            out[x] = hist[0, base + x]
        return
    j0 = int(math.floor(s)) - 1
    j0 = max(j0, 0)
    if j0 + 3 > k:
        j0 = k - 3
    u = s - j0
    i0 = j0 % m
    i1 = (j0 + 1) % m
    i2 = (j0 + 2) % m
    i3 = (j0 + 3) % m
    for x in range(L):
        q = base + x
        out[x] = _lagrange4(hist[i0, q], hist[i1, q], hist[i2, q], hist[i3, q], u)


@njit(inline="always")
def _get(LOC, b, xu):
    """The seven site-local values (sg, sp, sm, aV, ag, ap, am) of ring slot base b at site xu."""
    return (LOC[b + _SG + xu], LOC[b + _SVP + xu], LOC[b + _SMU + xu], LOC[b + _AV + xu],
            LOC[b + _AG + xu], LOC[b + _AVP + xu], LOC[b + _AMU + xu])


@njit(inline="always")
def _put(LOC, b, xu, aV, ag, ap, am, sg, sp, sm):
    LOC[b + _AV + xu] = aV
    LOC[b + _AG + xu] = ag
    LOC[b + _AVP + xu] = ap
    LOC[b + _AMU + xu] = am
    LOC[b + _SG + xu] = sg
    LOC[b + _SVP + xu] = sp
    LOC[b + _SMU + xu] = sm


@njit(inline="always")
def _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, rd, use_rd, R1, LOC, b, alpha, coef, prm, VT):
    """Stage 1 at site (y, x) (lattice._first_site): V and its neighbours from the haloed copies of
    the old V rows in ring R0 (logical x at column x + 1), the outputs into ring slot o."""
    v = R0[o, x + 1]
    lap = laplacian(R0[om, x + 1], R0[oq, x + 1], R0[o, x], R0[o, x + 2], v)
    r = (rd[x] if use_rd else v) - VT
    aV, ag, ap, am, R1[o, x + 1], sg, sp, sm = stage_first(
        v, g[y, x], Vp[y, x], mu[y, x], lap, npb[y, x], cb[y, x], alpha, r, coef, prm)
    _put(LOC, b, uint64(x), aV, ag, ap, am, sg, sp, sm)


@njit(inline="always")
def _s2(x, Ri, om, o, oq, V, g, Vp, mu, npb, cb, y, rd, use_rd, Ro, LOC, b, alpha, coef, prm, VT):
    """Stages 2 and 3 at site (y, x) (lattice._mid_site): ring rows (om, o, oq) of Ri into Ro[o]."""
    xu = uint64(x)
    v = Ri[o, x + 1]
    lap = laplacian(Ri[om, x + 1], Ri[oq, x + 1], Ri[o, x], Ri[o, x + 2], v)
    r = (rd[x] if use_rd else v) - VT
    sg, sp, sm, aV, ag, ap, am = _get(LOC, b, xu)
    aV, ag, ap, am, Ro[o, x + 1], sg, sp, sm = stage_mid(
        v, sg, sp, sm, lap, npb[y, x], cb[y, x], alpha, r, coef, aV, ag, ap, am,
        V[y, x], g[y, x], Vp[y, x], mu[y, x], prm)
    _put(LOC, b, xu, aV, ag, ap, am, sg, sp, sm)


# ---- tau = 0: the site-local stage values recomputed instead of carried
# Without delay, stages 1-3 carry only aV through the rings: stage k recomputes the stage values of
# the site-local variables (g, Vp, mu) from the old state and the V stage inputs V_1 (the old V, in
# the state arrays), V_2 and V_3 (the centres of rings R1 and R2, kept there for the neighbours),
# and stage 3 leaves stage 4 its local stage values and accumulators through the rings. Same expressions
# (model.equations.drift, the fma of kernels/rk4's stage functions, the accumulators summed in the
# same order) on the same inputs, so the same bits; per 8 site-steps ~45 fewer loads and stores for
# ~20 more FP operations (BENCHMARKS.md). With a delay the measured error r of the mu chain is the
# delayed V of each stage, which would have to be kept for every stage: the carrying stage functions
# (_s1, _s2) serve that case.
@njit(inline="always")
def _loc1(v1, G, P, M, npc, cg, a, coef, VT, prm):
    """Stage 1's local derivatives at V_1 and the stage-2 local values."""
    _, kg, kp, km = drift(v1, G, P, M, 0.0, npc, cg, a, v1 - VT, prm)
    return kg, kp, km, fma(coef, kg, G), fma(coef, kp, P), fma(coef, km, M)


@njit(inline="always")
def _locn(vk, Gk, Pk, Mk, G, P, M, npc, cg, a, coef, VT, prm):
    """Stage k's local derivatives at (V_k, Gk, Pk, Mk) and the stage-(k+1) local values."""
    _, kg, kp, km = drift(vk, Gk, Pk, Mk, 0.0, npc, cg, a, vk - VT, prm)
    return kg, kp, km, fma(coef, kg, G), fma(coef, kp, P), fma(coef, km, M)


@njit(inline="always")
def _c1(x, R0, om, o, oq, G, P, M, npc, cg, R1, LOC, b, alpha, coef, prm, VT):
    """Stage 1 at column x of a row whose old local state is (G, P, M) and coefficients (npc, cg):
    only k1 of V is kept (ring field _AV), the stage-2 V goes to ring R1. The callers load the
    site's values from 2D views (:func:`_sweep_step`, :func:`_band_step`) or from the flat packed
    buffer (:func:`_sweep_step_flat`)."""
    v = R0[o, x + 1]
    lap = laplacian(R0[om, x + 1], R0[oq, x + 1], R0[o, x], R0[o, x + 2], v)
    dV, _, _, _ = drift(v, G, P, M, lap, npc, cg, alpha, v - VT, prm)
    LOC[b + _AV + uint64(x)] = dV
    R1[o, x + 1] = fma(coef, dV, v)


@njit(inline="always")
def _c2(x, R1, om, o, oq, v1, G, P, M, npc, cg, R2, LOC, b, a0, ah, half, prm, VT):
    """Stage 2 at column x, old state (v1, G, P, M): recomputes stage 1's local chain."""
    xu = uint64(x)
    _, _, _, G2, P2, M2 = _loc1(v1, G, P, M, npc, cg, a0, half, VT, prm)
    v = R1[o, x + 1]
    lap = laplacian(R1[om, x + 1], R1[oq, x + 1], R1[o, x], R1[o, x + 2], v)
    dV, _, _, _ = drift(v, G2, P2, M2, lap, npc, cg, ah, v - VT, prm)
    LOC[b + _AV + xu] = LOC[b + _AV + xu] + 2.0 * dV
    R2[o, x + 1] = fma(half, dV, v1)


@njit(inline="always")
def _c3(x, R1, R2, om, o, oq, v1, G, P, M, npc, cg, R3, LOC, b, a0, ah, half, h, prm, VT):
    """Stage 3 at column x: recomputes the local chain of stages 1 and 2, and hands stage 4 its
    local stage values and accumulators through the rings (stage 4 would otherwise recompute three
    stages)."""
    xu = uint64(x)
    k1g, k1p, k1m, G2, P2, M2 = _loc1(v1, G, P, M, npc, cg, a0, half, VT, prm)
    k2g, k2p, k2m, G3, P3, M3 = _locn(R1[o, x + 1], G2, P2, M2, G, P, M, npc, cg, ah, half, VT, prm)
    v = R2[o, x + 1]
    lap = laplacian(R2[om, x + 1], R2[oq, x + 1], R2[o, x], R2[o, x + 2], v)
    dV, k3g, k3p, k3m = drift(v, G3, P3, M3, lap, npc, cg, ah, v - VT, prm)
    _put(LOC, b, xu, LOC[b + _AV + xu] + 2.0 * dV, (k1g + 2.0 * k2g) + 2.0 * k3g,
         (k1p + 2.0 * k2p) + 2.0 * k3p, (k1m + 2.0 * k2m) + 2.0 * k3m,
         fma(h, k3g, G), fma(h, k3p, P), fma(h, k3m, M))
    R3[o, x + 1] = fma(h, dV, v1)


@njit(inline="always")
def _c4(x, Ri, om, o, oq, v1, G, P, M, npc, cg, xi, rd, use_rd, LOC, b, alpha, h6, prm, VT, sq):
    """Stage 4 at column x (lattice._last_site) of a site with old state (v1, G, P, M) and noise
    sample xi: returns the new state (V, g, Vp, mu)."""
    v = Ri[o, x + 1]
    lap = laplacian(Ri[om, x + 1], Ri[oq, x + 1], Ri[o, x], Ri[o, x + 2], v)
    r = (rd[x] if use_rd else v) - VT
    sg, sp, sm, aV, ag, ap, am = _get(LOC, b, uint64(x))
    return stage_last(v, sg, sp, sm, lap, npc, cg, alpha, r, h6, aV, ag, ap, am, v1, G, P, M, xi, sq,
                      prm)


@njit(inline="always")
def _s4(x, Ri, om, o, oq, V, g, Vp, mu, Vn, gn_, Vpn, mun, npb, cb, y, rd, use_rd, LOC, b, alpha, h6,
        prm, VT, xi, sq, yo):
    """Stage 4 at site (y, x) on 2D views: the new state into row yo of (Vn, gn_, Vpn, mun): the
    old-state arrays themselves at yo = y for the in-place sweeps, a band's side buffer for the rows
    it defers (:func:`_band_step`)."""
    vn, gn, pn, mn = _c4(x, Ri, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x],
                         xi[y, x], rd, use_rd, LOC, b, alpha, h6, prm, VT, sq)
    Vn[yo, x] = vn
    gn_[yo, x] = gn
    Vpn[yo, x] = pn
    mun[yo, x] = mn
    return vn, mn


@njit(inline="always")
def _halo(R, o, L):
    """Periodic halo columns of ring row o: column 0 = logical x = L - 1, column L + 1 = x = 0."""
    R[o, 0] = R[o, L]
    R[o, L + 1] = R[o, 1]


@njit(**_FAST)
def _sweep_step(V, g, Vp, mu, npb, cb, vref, s1, s2, smu2, hist,
                R0, R1, R2, R3, LOC, RD, XI,
                k, a0, ah, a1, prm, key, tau_steps, acc_on):
    """One RK4 step (stages, noise, guard, delay history, window sums) of one member by one sweep.

    Every array argument is a distinct allocation or a disjoint part of one (``noalias`` is valid).
    Rings are (5, w) with slots 0..3 by (unwrapped row) & 3 and slot ``_WRAP`` for row 0's values,
    kept for row L - 1. R0 holds copies of the old V rows, R1..R3 the stage V outputs; their rows
    carry periodic halo columns (logical x at column x + 1), so every row is one branch-free loop
    over x in [0, L). Returns the first bad flat site in row order or -1."""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
    # the row copies (into ring R0, into the delay history) loop to the run-time row length: with L
    # a constant LLVM unrolls them fully, into 64 scalar loads and stores, before its loop vectoriser
    # runs (6.5% of the time at L = 64, benchmarks/profile_loops.py); as loops they become memcpy
    # calls (1.07x, BENCHMARKS.md)
    n_row = V.shape[1]
    h = prm[P_DT]
    VT = prm[P_VT]
    vmax = prm[P_VMAX]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    delayed = tau_steps > 0.0
    mh = hist.shape[0]
    hslot = (k + 1) % mh
    if sigma != 0.0:  # the step's noise field (kernels.rng); with sigma = 0 the slot stays zero
        fill_field(XI.reshape(L * L), key, STREAM_PROCESS, k, 0, 1)
    # old V rows -4 and -3 (that is L-4, L-3) for stage 1 of row -3
    for r in range(-4, -2):
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(-3, L + 3):
        # ---- stage 1 on row r = i (rows -3..-1 are the halo copies of rows L-3..L-1)
        r = i
        if r <= L - 1:
            # bring in old V of row r + 1 (row L is row 0, saved before stage 4 overwrote it)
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
                    _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, RD, delayed, R1, LOC, bo, a0, half,
                        prm, VT)
            else:
                for x in range(L):
                    _c1(x, R0, om, o, oq, g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x], R1,
                        LOC, bo, a0, half, prm, VT)
            _halo(R1, o, L)
            if r == 0:
                for x in range(L + 2):
                    R1[_WRAP, x] = R1[0, x]
        # ---- stage 2 on row i - 1 (stages 2 and 3 are written out twice on purpose: the same code as
        # one inline helper called twice measured 10% slower, 1.15e8 vs 1.28e8 site-steps/s)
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
                    _s2(x, R1, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R2, LOC, bo, ah, half,
                        prm, VT)
            else:
                for x in range(L):
                    _c2(x, R1, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R2, LOC, bo, a0, ah, half, prm, VT)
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
                    _s2(x, R2, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R3, LOC, bo, ah, h,
                        prm, VT)
            else:
                for x in range(L):
                    _c3(x, R1, R2, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R3, LOC, bo, a0, ah, half, h, prm, VT)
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
        # stage 4 fused with the finish of lattice._finish_rows: the guard counts bad sites (an
        # integer sum vectorises; the first bad site is searched only if there is one) and, in the
        # analysis window, the window sums are updated while V and mu are in registers
        nb = 0
        if acc_on:
            for x in range(L):
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed, LOC, bo, a1,
                             h6, prm, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mn * mn
        else:
            for x in range(L):
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed, LOC, bo, a1,
                             h6, prm, VT, XI, sq, y)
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


# ----------------------------------------------------------------------------- whole members, tau = 0
# The in-place sweep without delay: the recomputing stage functions (_c1 .. _c4 above) with every
# per-site array of the member (state, coefficients, window sums, noise field) addressed in one flat
# view of its packed buffer at slot offsets that are compile-time constants in the kernels_for copies
# (slot length L*L + PAD): one base register and one index for all eleven arrays instead of a
# pointer each (which LLVM recomputed and spilled for every row loop). 1.10x [1.05, 1.16] against
# the same stage functions on 2D views (batch 16, L = 64, interleaved A/B; BENCHMARKS.md). Only in
# those copies (_member_chunk routes to it when _FIXED_L is set): with run-time offsets LLVM cannot
# tell the eleven arrays apart and the loops lose their vectorisation (L = 32 and 128 ran at half
# their rate); the generic kernels run _sweep_step with the same stage functions on 2D views.
@njit(inline="always")
def _f4(x, Ri, om, o, oq, Pf, q, oV, oG, oP, oM, oN, oC, oX, LOC, b, alpha, h6, prm, VT, sq):
    """:func:`_s4` on the flat packed buffer (site q, slot offsets oV ..), without delay."""
    vn, gn, pn, mn = _c4(x, Ri, om, o, oq, Pf[oV + q], Pf[oG + q], Pf[oP + q], Pf[oM + q],
                         Pf[oN + q], Pf[oC + q], Pf[oX + q], LOC, False, LOC, b, alpha, h6, prm, VT, sq)
    Pf[oV + q] = vn
    Pf[oG + q] = gn
    Pf[oP + q] = pn
    Pf[oM + q] = mn
    return vn, mn


@njit(**_FAST)
def _sweep_step_flat(Pf, V, R0, R1, R2, R3, LOC, k, a0, ah, a1, prm, key, acc_on, SS):
    """:func:`_sweep_step` for tau = 0: the same sweep, the same values, bit for bit. ``Pf`` is the
    member's packed buffer as one flat array (slots ``SS`` doubles apart), ``V`` its V slot as an
    (L, L) view (for the row copies into ring R0 and the guard search)."""
    L = _FIXED_L if _FIXED_L else V.shape[1]
    S = uint64(_FIXED_L * _FIXED_L + PAD if _FIXED_L else SS)  # a compile-time constant in the copies
    oV, oG, oP, oM = uint64(S_V) * S, uint64(S_G) * S, uint64(S_VP) * S, uint64(S_MU) * S
    oN, oC, oX = uint64(S_NP) * S, uint64(S_C) * S, uint64(S_NOISE) * S
    oR, o1, o2, o3 = uint64(S_VREF) * S, uint64(S_S1) * S, uint64(S_S2) * S, uint64(S_SMU2) * S
    n_row = V.shape[1]
    h = prm[P_DT]
    VT = prm[P_VT]
    vmax = prm[P_VMAX]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    if sigma != 0.0:
        fill_field(Pf[oX:oX + uint64(L * L)], key, STREAM_PROCESS, k, 0, 1)
    for r in range(-4, -2):
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(-3, L + 3):
        r = i
        if r <= L - 1:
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
                _c1(x, R0, om, o, oq, Pf[oG + q], Pf[oP + q], Pf[oM + q], Pf[oN + q], Pf[oC + q], R1,
                    LOC, bo, a0, half, prm, VT)
            _halo(R1, o, L)
            if r == 0:
                for x in range(L + 2):
                    R1[_WRAP, x] = R1[0, x]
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
                _c2(x, R1, om, o, oq, Pf[oV + q], Pf[oG + q], Pf[oP + q], Pf[oM + q], Pf[oN + q],
                    Pf[oC + q], R2, LOC, bo, a0, ah, half, prm, VT)
            _halo(R2, o, L)
            if r == 0:
                for x in range(L + 2):
                    R2[_WRAP, x] = R2[0, x]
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
                _c3(x, R1, R2, om, o, oq, Pf[oV + q], Pf[oG + q], Pf[oP + q], Pf[oM + q], Pf[oN + q],
                    Pf[oC + q], R3, LOC, bo, a0, ah, half, h, prm, VT)
            _halo(R3, o, L)
            if r == 0:
                for x in range(L + 2):
                    R3[_WRAP, x] = R3[0, x]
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
        if acc_on:
            for x in range(L):
                q = qy + uint64(x)
                vn, mn = _f4(x, R3, om, o, oq, Pf, q, oV, oG, oP, oM, oN, oC, oX, LOC, bo, a1, h6,
                             prm, VT, sq)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - Pf[oR + q]
                Pf[o1 + q] += dv
                Pf[o2 + q] += dv * dv
                Pf[o3 + q] += mn * mn
        else:
            for x in range(L):
                vn, mn = _f4(x, R3, om, o, oq, Pf, qy + uint64(x), oV, oG, oP, oM, oN, oC, oX, LOC,
                             bo, a1, h6, prm, VT, sq)
                nb += 0 if abs(vn) < vmax else 1
        if nb > 0 and bad < 0:
            for x in range(L):
                if not (abs(V[y, x]) < vmax):
                    bad = y * L + x
                    break
    return bad


def workspace_size(L: int) -> int:
    """Doubles of work space one member needs (see :func:`advance_members`): a multiple of 8."""
    w = _row_len(L)
    return _NROW * 7 * _W + 4 * _NROW * w + w + _ALIGN


def workspace(B: int, L: int) -> np.ndarray:
    """Zeroed (B, workspace_size(L)) work space whose rows start on 64-byte boundaries."""
    return zeros_aligned((B, workspace_size(L)))


@njit(inline="always")
def _rings(wsb, L):
    """The views of one work space row: the flat site-local rings, then the four V rings (5 padded
    rows each) and the delayed values of one row; rows padded so the rows in use do not alias in
    cache."""
    nloc = _NROW * 7 * _W
    LOC = wsb[:nloc]
    w = _row_len(L)
    rw = _NROW * w
    r0 = nloc + _ROFF
    R0 = wsb[r0 + 0 * rw:r0 + 1 * rw].reshape((_NROW, w))
    R1 = wsb[r0 + 1 * rw:r0 + 2 * rw].reshape((_NROW, w))
    R2 = wsb[r0 + 2 * rw:r0 + 3 * rw].reshape((_NROW, w))
    R3 = wsb[r0 + 3 * rw:r0 + 4 * rw].reshape((_NROW, w))
    RD = wsb[r0 + 4 * rw + 1:r0 + 4 * rw + 1 + L]
    return LOC, R0, R1, R2, R3, RD


@njit(cache=True)
def _member_chunk(b, Pb, histb, L, k0, n, alpha_row, prm, key, tau_steps, acc_on,
                  rec_stride, recV, recMu, rec_mu_on, out, wsb):
    """Advance member ``b`` by ``n`` steps (see lattice._member_chunk); ``wsb`` is its work space.
    Every ring value is written before it is read in a step, so the work space carries nothing from
    one chunk to the next (results do not depend on its contents)."""
    m = L * L
    V = Pb[S_V, :m].reshape((L, L))
    g = Pb[S_G, :m].reshape((L, L))
    Vp = Pb[S_VP, :m].reshape((L, L))
    mu = Pb[S_MU, :m].reshape((L, L))
    npb = Pb[S_NP, :m].reshape((L, L))
    cb = Pb[S_C, :m].reshape((L, L))
    vref = Pb[S_VREF, :m].reshape((L, L))
    s1 = Pb[S_S1, :m].reshape((L, L))
    s2 = Pb[S_S2, :m].reshape((L, L))
    smu2 = Pb[S_SMU2, :m].reshape((L, L))
    LOC, R0, R1, R2, R3, RD = _rings(wsb, L)
    XI = Pb[S_NOISE, :m].reshape((L, L))  # the step's noise field
    Pf = Pb.reshape(Pb.shape[0] * Pb.shape[1])  # made here: a reshape inside a noalias kernel loses noalias
    for j in range(n):
        k = k0 + j
        if _FIXED_L == 0 or tau_steps > 0.0:
            bad = _sweep_step(V, g, Vp, mu, npb, cb, vref, s1, s2, smu2, histb,
                              R0, R1, R2, R3, LOC, RD, XI,
                              k, alpha_row[2 * j], alpha_row[2 * j + 1], alpha_row[2 * j + 2], prm, key,
                              tau_steps, acc_on)
        else:
            bad = _sweep_step_flat(Pf, V, R0, R1, R2, R3, LOC, k, alpha_row[2 * j], alpha_row[2 * j + 1],
                                   alpha_row[2 * j + 2], prm, key, acc_on, Pb.shape[1])
        if bad >= 0:
            out[0] = k + 1
            out[1] = bad
            return 1
        _record(j, rec_stride, recV, recMu, rec_mu_on, b, k + 1, k0, V, mu)
    return 0


@njit(parallel=True, cache=True)
def advance_members(run, chunk, ws):
    """Same contract and results as :func:`.lattice.advance_members` (one member per thread), plus
    ``ws`` (B, workspace_size(L)): work space the caller allocates once per run with
    :func:`workspace` (allocated per member and chunk, its 2.3 MB cost 40% at L = 16 with 16-step
    chunks)."""
    P = run.P
    L = run.L
    alpha_tab = chunk.alpha
    prm = run.prm
    keys = run.keys
    active = run.active
    k0 = chunk.k0
    n = chunk.n
    hist = run.hist
    tau_steps = run.tau_steps
    acc_on = chunk.acc_on
    rec_stride = run.rec_stride
    recV = run.recV
    recMu = run.recMu
    rec_mu_on = run.rec_mu_on
    status = run.status
    bad_step = run.bad_step
    bad_site = run.bad_site
    B = P.shape[0]
    for b in prange(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        out = np.zeros(2, dtype=np.int64)
        if _member_chunk(b, P[b], hist[b], L, k0, n, alpha_tab[b], prm, keys[b], tau_steps, acc_on,
                         rec_stride, recV, recMu, rec_mu_on, out, ws[b]):
            status[b] = STATUS_DIVERGED
            bad_step[b] = out[0]
            bad_site[b] = out[1]


# ----------------------------------------------------------------------------- one member, rows in bands
@njit(**_FAST)
def _band_step(V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, vref, s1, s2, smu2, hist,
               R0, R1, R2, R3, LOC, RD, XI, y0, y1, k, a0, ah, a1, prm, tau_steps, acc_on):
    """Rows [y0, y1) of one RK4 step, in place: the sweep of :func:`_sweep_step` on a band of rows.
    A band computes the stage values of the three rows on either side that its own rows need (stage
    1 on rows y0-3 .. y1+2, stage 2 on y0-2 .. y1+1, stage 3 on y0-1 .. y1, stage 4 on its rows)
    from the old state, periodic in y, and needs no wrap slot. What the other bands read of a band
    (the old V of its first and last four rows, the old g, Vp, mu of its first and last three) must
    stay old until every band is done, so the new state of its first and last EDGE rows
    (:func:`_deferred`) goes to the side buffer (Dv, Dg, Dp, Dm) and is copied in after the bands
    (:func:`_write_deferred`); every other row is written in place. The noise field XI is filled
    beforehand. Returns the first bad flat site of the band in row order or -1.

    In place because a second state buffer costs memory traffic: with old and new state in two
    buffers the bands run 0.84-0.89x this one at L = 512 and ~0.95x at L = 256, but 1.05x at
    L = 64, where the deferred rows' copy costs ~3 us a step (BENCHMARKS.md).
    Its stage blocks repeat those of :func:`_sweep_step` on purpose: the row loops of both moved
    into shared inline helpers (a mid-stage row and a last-stage row) measured 0.74-0.75x (batch 16,
    L = 64, deterministic and with noise, interleaved A/B in one process)."""
    L = _FIXED_L if _FIXED_L else V.shape[1]  # a compile-time constant in the copies of kernels_for
    # row copies to the run-time row length, as in _sweep_step
    n_row = V.shape[1]
    h = prm[P_DT]
    VT = prm[P_VT]
    vmax = prm[P_VMAX]
    sq = prm[P_SIGMA] * math.sqrt(h)
    h6 = h / 6.0
    half = 0.5 * h
    delayed = tau_steps > 0.0
    mh = hist.shape[0]
    hslot = (k + 1) % mh
    for r in range(y0 - 4, y0 - 2):  # old V rows y0-4, y0-3 for stage 1 of row y0-3
        o = r & 3
        yy = r % L
        for x in range(n_row):
            R0[o, x + 1] = V[yy, x]
        _halo(R0, o, L)
    bad = -1
    for i in range(y0 - 3, y1 + 3):
        # ---- stage 1 on row i (old V of row i + 1 brought into the ring first)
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
                _s1(x, R0, om, o, oq, g, Vp, mu, npb, cb, y, RD, delayed, R1, LOC, bo, a0, half, prm,
                    VT)
        else:
            for x in range(L):
                _c1(x, R0, om, o, oq, g[y, x], Vp[y, x], mu[y, x], npb[y, x], cb[y, x], R1, LOC,
                    bo, a0, half, prm, VT)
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
                    _s2(x, R1, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R2, LOC, bo, ah, half,
                        prm, VT)
            else:
                for x in range(L):
                    _c2(x, R1, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R2, LOC, bo, a0, ah, half, prm, VT)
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
                    _s2(x, R2, om, o, oq, V, g, Vp, mu, npb, cb, y, RD, delayed, R3, LOC, bo, ah, h,
                        prm, VT)
            else:
                for x in range(L):
                    _c3(x, R1, R2, om, o, oq, V[y, x], g[y, x], Vp[y, x], mu[y, x], npb[y, x],
                        cb[y, x], R3, LOC, bo, a0, ah, half, h, prm, VT)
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
            if acc_on:
                for x in range(L):
                    vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, y, RD, delayed,
                                 LOC, bo, a1, h6, prm, VT, XI, sq, yo)
                    nb += 0 if abs(vn) < vmax else 1
                    dv = vn - vref[y, x]
                    s1[y, x] += dv
                    s2[y, x] += dv * dv
                    smu2[y, x] += mn * mn
            else:
                for x in range(L):
                    vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, Dv, Dg, Dp, Dm, npb, cb, y, RD, delayed,
                                 LOC, bo, a1, h6, prm, VT, XI, sq, yo)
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
        if acc_on:
            for x in range(L):
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, a1, h6, prm, VT, XI, sq, y)
                nb += 0 if abs(vn) < vmax else 1
                dv = vn - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mn * mn
        else:
            for x in range(L):
                vn, mn = _s4(x, R3, om, o, oq, V, g, Vp, mu, V, g, Vp, mu, npb, cb, y, RD, delayed,
                             LOC, bo, a1, h6, prm, VT, XI, sq, y)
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


#: Rows at each end of a band whose new state waits in a side buffer until every band is done: the
#: other bands read the old V of up to four rows beyond their ends (and g, Vp, mu of three).
EDGE = 4


@njit(inline="always")
def _deferred(y, y0, y1):
    """Whether row y of band [y0, y1) is one of its first or last EDGE rows, which others read."""
    return y - y0 < EDGE or y1 - y <= EDGE


@njit(inline="always")
def _deferred_slot(y, y0, y1):
    """The side-buffer row of deferred row y: its first EDGE rows, then its last EDGE."""
    return y - y0 if y - y0 < EDGE else EDGE + y - (y1 - EDGE)


@njit(cache=True)
def _write_deferred(V, g, Vp, mu, D, G, L):
    """Copy the rows every band deferred (side buffer ``D[t]`` = rows of V, g, Vp, mu) into the state."""
    for t in range(G):
        y0 = (t * L) // G
        y1 = ((t + 1) * L) // G
        for y in range(y0, y1):
            if _deferred(y, y0, y1):
                j = _deferred_slot(y, y0, y1)
                for x in range(L):
                    V[y, x] = D[t, 0, j, x]
                    g[y, x] = D[t, 1, j, x]
                    Vp[y, x] = D[t, 2, j, x]
                    mu[y, x] = D[t, 3, j, x]


def deferred_space(G: int, L: int) -> np.ndarray:
    """Side buffers of the G bands (:func:`_band_step`): (G, 4, 2 EDGE, L)."""
    return np.zeros((G, 4, 2 * EDGE, L))


@njit(inline="always")
def _state(Pb, m, L, i0, i1, i2, i3):
    return (Pb[i0, :m].reshape((L, L)), Pb[i1, :m].reshape((L, L)), Pb[i2, :m].reshape((L, L)),
            Pb[i3, :m].reshape((L, L)))


def bands(L: int, nthreads: int) -> int:
    """Bands of rows one member is split into by :func:`advance_rows`: one per thread, each of at
    least one row."""
    return max(1, min(int(nthreads), int(L)))


@njit(parallel=True, cache=True)
def advance_rows(run, chunk, ws, nbands, D):
    """Same contract and results as :func:`advance_members`, for members one after another, the rows
    of each split into ``nbands`` bands (``ws`` has one work space row per band) swept in parallel
    and in place (:func:`_band_step`; ``D`` from :func:`deferred_space`): per step, the noise field
    in parallel parts, then the bands, then the rows they deferred. Band t holds rows
    [t L // G, (t + 1) L // G); any G gives the same bits."""
    P = run.P
    L = run.L
    alpha_tab = chunk.alpha
    prm = run.prm
    keys = run.keys
    active = run.active
    k0 = chunk.k0
    n = chunk.n
    hist = run.hist
    tau_steps = run.tau_steps
    acc_on = chunk.acc_on
    rec_stride = run.rec_stride
    recV = run.recV
    recMu = run.recMu
    rec_mu_on = run.rec_mu_on
    status = run.status
    bad_step = run.bad_step
    bad_site = run.bad_site
    B = P.shape[0]
    m = L * L
    G = nbands
    bads = np.full(G, -1, dtype=np.int64)
    sigma = prm[P_SIGMA]
    for b in range(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        Pb = P[b]
        histb = hist[b]
        key = keys[b]
        V, g, Vp, mu = _state(Pb, m, L, S_V, S_G, S_VP, S_MU)
        npb = Pb[S_NP, :m].reshape((L, L))
        cb = Pb[S_C, :m].reshape((L, L))
        vref = Pb[S_VREF, :m].reshape((L, L))
        s1 = Pb[S_S1, :m].reshape((L, L))
        s2 = Pb[S_S2, :m].reshape((L, L))
        smu2 = Pb[S_SMU2, :m].reshape((L, L))
        xi_flat = Pb[S_NOISE, :m]
        XI = xi_flat.reshape((L, L))
        for j in range(n):
            k = k0 + j
            a0 = alpha_tab[b, 2 * j]
            ah = alpha_tab[b, 2 * j + 1]
            a1 = alpha_tab[b, 2 * j + 2]
            if sigma != 0.0:
                for t in prange(G):
                    fill_field(xi_flat, key, STREAM_PROCESS, k, t, G)
            for t in prange(G):
                LOC, R0, R1, R2, R3, RD = _rings(ws[t], L)
                bads[t] = _band_step(V, g, Vp, mu, D[t, 0], D[t, 1], D[t, 2], D[t, 3], npb, cb, vref,
                                     s1, s2, smu2, histb, R0, R1, R2, R3, LOC, RD, XI,
                                     (t * L) // G, ((t + 1) * L) // G, k, a0, ah, a1, prm, tau_steps,
                                     acc_on)
            _write_deferred(V, g, Vp, mu, D, G, L)
            bad = -1
            for t in range(G):
                if bads[t] >= 0:
                    bad = bads[t]
                    break
            if bad >= 0:
                status[b] = STATUS_DIVERGED
                bad_step[b] = k + 1
                bad_site[b] = bad
                break
            _record(j, rec_stride, recV, recMu, rec_mu_on, b, k + 1, k0, V, mu)


# ----------------------------------------------------------------------------- copies for fixed L
def _copy(disp, name, **glob):
    """A new Numba dispatcher of ``disp``'s Python function, compiled with the module globals in
    ``glob`` replaced: Numba freezes a global's value into the machine code, so a global integer
    becomes a compile-time constant. The copy has its own qualified name, hence its own entries in
    Numba's on-disk cache."""
    f = disp.py_func
    g = dict(f.__globals__)
    g.update(glob)
    nf = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    nf.__qualname__ = name
    nf.__module__ = f.__module__
    nf.__doc__ = f.__doc__
    opts = {k: v for k, v in disp.targetoptions.items() if k != "nopython"}  # njit sets it
    return njit(cache=True, **opts)(nf)


_BY_L = {}


def kernels_for(L: int):
    """``(advance_members, advance_rows)`` for lattice size ``L``: copies compiled with L fixed (see
    :data:`FIXED_L`) if L is listed there, else the generic kernels. Same expressions in the same
    order, so the same bits (tests/test_sweep.py)."""
    L = int(L)
    if L not in FIXED_L:
        return advance_members, advance_rows
    if L not in _BY_L:
        step = _copy(_sweep_step, f"_sweep_step_L{L}", _FIXED_L=L)
        flat = _copy(_sweep_step_flat, f"_sweep_step_flat_L{L}", _FIXED_L=L)
        chunk = _copy(_member_chunk, f"_member_chunk_L{L}", _FIXED_L=L, _sweep_step=step,
                      _sweep_step_flat=flat)
        members = _copy(advance_members, f"advance_members_L{L}", _member_chunk=chunk)
        band = _copy(_band_step, f"_band_step_L{L}", _FIXED_L=L)
        rows = _copy(advance_rows, f"advance_rows_L{L}", _band_step=band)
        _BY_L[L] = (members, rows)
    return _BY_L[L]
