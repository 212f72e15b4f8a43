"""The per-site functions and ring layout of the single-sweep RK4 kernel (:mod:`.sweep`): the
stage functions the sweep bodies (:mod:`._sweep_bodies`) inline at every site, the site-local ring
layout they address, and the band helpers of :func:`._sweep_bodies._band_step`.

Private to the sweep. Every site evaluates exactly the expressions of :func:`.lattice._first_site` /
``_mid_site`` / ``_last_site`` and :func:`.lattice._finish_rows` (see :mod:`.sweep` for the layout,
the periodic wrap and why).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64

from .._numerics import fma
from ..model.equations import drift
from .lattice import _lagrange4
from .rk4 import laplacian, stage_first, stage_last, stage_mid

_FIXED_L = 0  # 0: the row length is read from the arrays; the copies of kernels_for replace it by L
_GAIN = 0  # 0: every site's gain is alpha; 1 (the copies of kernels_for): alpha s_i, s_i in slot S_GAIN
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


# ---- the flat view (tau = 0, whole members; _sweep_bodies._sweep_step_flat)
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


# ---- bands of rows (_sweep_bodies._band_step)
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
