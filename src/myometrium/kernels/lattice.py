"""Compiled RK4 kernels for the periodic L x L lattice of Eq. (1).

Private: call :func:`myometrium.engine.simulate`. Kernels take arrays and one packed parameter
record, write into the arrays they are given and report a status per member; the engine validates
inputs and raises.

Numerical scheme (documented choices)
-------------------------------------
* Drift: classical RK4 with step h. The gain alpha(t) is evaluated at the stage times t, t + h/2,
  t + h (the engine tabulates it at half steps), so a ramped schedule keeps fourth order.
* Noise: additive, on V only. After the deterministic RK4 update, V += sigma sqrt(h) xi with xi ~ N(0,1)
  from the counter-based generator of :mod:`.rng`. For additive noise this "RK4 + increment" scheme
  has strong order 1 (the drift error is O(h^4); the noise enters exactly as in Euler--Maruyama,
  which is strong order 1 for additive noise); tests fit the order on a linear SDE.
* Delay tau > 0 (requires tau >= h): V is stored after each step in a ring buffer of m slots. The
  value V(t - tau + c h) needed at stage offset c in {0, 1/2, 1} is taken by 4-point (cubic) Lagrange
  interpolation on the stored steps that bracket it (error O(h^4), so RK4 keeps fourth order); the
  stencil is kept on t >= 0 where possible, and for t - tau <= 0 the history is the constant initial
  state V(0), taken exactly.
* Stencil: 5-point Laplacian with periodic wrap; the two edge columns are peeled so the interior loop
  has no branches and no modulo.
* Layout: the RK4 stage values and accumulators live in per-member work buffers (9 L x L slots), so one
  member's working set (~13 arrays, 416 kB at L=64) stays in L2 cache. The member-parallel kernel runs
  whole members on separate threads (no synchronisation per step); the row-parallel kernel splits
  the rows of each stage of one large member across threads.
* The stage functions receive distinct, non-overlapping arrays and are compiled with Numba's internal
  ``noalias`` flag (see below), which lets LLVM vectorise the site loops; ``error_model="numpy"``
  removes Python's division checks. No fast-math: results are IEEE-exact and match the NumPy reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numba.core import cpu as _cpu
from numba.core.options import TargetOptions as _TargetOptions

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT, drift
from .rng import STREAM_PROCESS, normal_pair_fast

# Numba keeps an internal `noalias` compiler flag (it sets it itself for parfor bodies) but does not
# expose it as a decorator option. Every function compiled with _FAST below receives distinct,
# non-overlapping arrays (disjoint slots of one work array count as distinct), so marking their
# array arguments `noalias` is valid; it lets LLVM vectorise the stencil loops without run-time
# overlap checks.
if not hasattr(_cpu.CPUTargetOptions, "noalias"):
    _cpu.CPUTargetOptions.noalias = _TargetOptions.Mapping("noalias")

_FAST = dict(cache=True, error_model="numpy", noalias=True)

# workspace slots
W_SA, W_SB, W_G, W_VP, W_MU, W_AV, W_AG, W_AVP, W_AMU = range(9)
N_WORK = 9

STATUS_OK = 0
STATUS_DIVERGED = 1


@njit(inline="always")
def _first_site(y, x, ym, yp, xm, xp, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                npb, cb, rd, use_rd, alpha, coef, prm, VT):
    v = V[y, x]
    lap = V[ym, x] + V[yp, x] + V[y, xm] + V[y, xp] - 4.0 * v
    r = (rd[y, x] if use_rd else v) - VT
    gg = g[y, x]
    pp = Vp[y, x]
    mm = mu[y, x]
    dV, dg, dVp, dmu = drift(v, gg, pp, mm, lap, npb[y, x], cb[y, x], alpha, r, prm)
    AV[y, x] = dV
    AG[y, x] = dg
    AVP[y, x] = dVp
    AMU[y, x] = dmu
    SV[y, x] = v + coef * dV
    SG[y, x] = gg + coef * dg
    SVP[y, x] = pp + coef * dVp
    SMU[y, x] = mm + coef * dmu


@njit(inline="always")
def _mid_site(y, x, ym, yp, xm, xp, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
              npb, cb, rd, use_rd, alpha, coef, prm, VT):
    v = SVi[y, x]
    lap = SVi[ym, x] + SVi[yp, x] + SVi[y, xm] + SVi[y, xp] - 4.0 * v
    r = (rd[y, x] if use_rd else v) - VT
    dV, dg, dVp, dmu = drift(v, SG[y, x], SVP[y, x], SMU[y, x], lap, npb[y, x], cb[y, x], alpha, r, prm)
    AV[y, x] += 2.0 * dV
    AG[y, x] += 2.0 * dg
    AVP[y, x] += 2.0 * dVp
    AMU[y, x] += 2.0 * dmu
    SVo[y, x] = V[y, x] + coef * dV
    SG[y, x] = g[y, x] + coef * dg
    SVP[y, x] = Vp[y, x] + coef * dVp
    SMU[y, x] = mu[y, x] + coef * dmu


@njit(inline="always")
def _last_site(y, x, ym, yp, xm, xp, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
               npb, cb, rd, use_rd, alpha, h6, prm, VT, xi, sq):
    v = SVi[y, x]
    lap = SVi[ym, x] + SVi[yp, x] + SVi[y, xm] + SVi[y, xp] - 4.0 * v
    r = (rd[y, x] if use_rd else v) - VT
    dV, dg, dVp, dmu = drift(v, SG[y, x], SVP[y, x], SMU[y, x], lap, npb[y, x], cb[y, x], alpha, r, prm)
    V[y, x] = V[y, x] + h6 * (AV[y, x] + dV) + sq * xi
    g[y, x] = g[y, x] + h6 * (AG[y, x] + dg)
    Vp[y, x] = Vp[y, x] + h6 * (AVP[y, x] + dVp)
    mu[y, x] = mu[y, x] + h6 * (AMU[y, x] + dmu)


@njit(**_FAST)
def _stage_first(y0, y1, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU, npb, cb, rd, use_rd, alpha, coef, prm):
    """RK4 stage 1 on rows [y0, y1): k1 = F(Y); acc = k1; S = Y + coef k1."""
    L = V.shape[1]
    VT = prm[P_VT]
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        _first_site(y, 0, ym, yp, L - 1, 1 % L, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                    npb, cb, rd, use_rd, alpha, coef, prm, VT)
        for x in range(1, L - 1):
            _first_site(y, x, ym, yp, x - 1, x + 1, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                        npb, cb, rd, use_rd, alpha, coef, prm, VT)
        if L > 1:
            _first_site(y, L - 1, ym, yp, L - 2, 0, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                        npb, cb, rd, use_rd, alpha, coef, prm, VT)


@njit(**_FAST)
def _stage_mid(y0, y1, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, rd, use_rd, alpha, coef, prm):
    """RK4 stages 2 and 3 on rows [y0, y1): k = F(S); acc += 2k; S' = Y + coef k (V goes to SVo)."""
    L = V.shape[1]
    VT = prm[P_VT]
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        _mid_site(y, 0, ym, yp, L - 1, 1 % L, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                  npb, cb, rd, use_rd, alpha, coef, prm, VT)
        for x in range(1, L - 1):
            _mid_site(y, x, ym, yp, x - 1, x + 1, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                      npb, cb, rd, use_rd, alpha, coef, prm, VT)
        if L > 1:
            _mid_site(y, L - 1, ym, yp, L - 2, 0, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                      npb, cb, rd, use_rd, alpha, coef, prm, VT)


@njit(**_FAST)
def _stage_last(y0, y1, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, rd, use_rd, alpha, prm,
                noise, sq):
    """RK4 stage 4 on rows [y0, y1): Y <- Y + h/6 (acc + F(S)) + sq * noise."""
    L = V.shape[1]
    VT = prm[P_VT]
    h6 = prm[P_DT] / 6.0
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        base = y * L
        _last_site(y, 0, ym, yp, L - 1, 1 % L, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                   npb, cb, rd, use_rd, alpha, h6, prm, VT, noise[base], sq)
        for x in range(1, L - 1):
            _last_site(y, x, ym, yp, x - 1, x + 1, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                       npb, cb, rd, use_rd, alpha, h6, prm, VT, noise[base + x], sq)
        if L > 1:
            _last_site(y, L - 1, ym, yp, L - 2, 0, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                       npb, cb, rd, use_rd, alpha, h6, prm, VT, noise[base + L - 1], sq)


@njit(cache=True)
def _rk4_rows(y0, y1, stage, V, g, Vp, mu, ws, wd, npb, cb, delayed, a0, ah, a1, prm, noise, sq):
    """Stage ``stage`` (0..3) of the RK4 step on rows [y0, y1) of one member."""
    h = prm[P_DT]
    if stage == 0:
        _stage_first(y0, y1, V, g, Vp, mu, ws[W_SA], ws[W_G], ws[W_VP], ws[W_MU],
                     ws[W_AV], ws[W_AG], ws[W_AVP], ws[W_AMU], npb, cb, wd[0], delayed, a0, 0.5 * h, prm)
    elif stage == 1:
        _stage_mid(y0, y1, ws[W_SA], ws[W_SB], ws[W_G], ws[W_VP], ws[W_MU], V, g, Vp, mu,
                   ws[W_AV], ws[W_AG], ws[W_AVP], ws[W_AMU], npb, cb, wd[1], delayed, ah, 0.5 * h, prm)
    elif stage == 2:
        _stage_mid(y0, y1, ws[W_SB], ws[W_SA], ws[W_G], ws[W_VP], ws[W_MU], V, g, Vp, mu,
                   ws[W_AV], ws[W_AG], ws[W_AVP], ws[W_AMU], npb, cb, wd[1], delayed, ah, h, prm)
    else:
        _stage_last(y0, y1, ws[W_SA], ws[W_G], ws[W_VP], ws[W_MU], V, g, Vp, mu,
                    ws[W_AV], ws[W_AG], ws[W_AVP], ws[W_AMU], npb, cb, wd[2], delayed, a1, prm, noise, sq)


@njit(**_FAST)
def _fill_noise(noise, key, step, sigma, i0, i1):
    """N(0,1) samples of ``step`` for sites [i0, i1); nothing when sigma == 0."""
    if sigma == 0.0:
        return
    n = noise.shape[0]
    for q in range(i0 // 2, (i1 + 1) // 2):
        a, b = normal_pair_fast(key, STREAM_PROCESS, step, q)
        noise[2 * q] = a
        if 2 * q + 1 < n:
            noise[2 * q + 1] = b


@njit(inline="always")
def _lagrange4(f0, f1, f2, f3, s):
    """Cubic Lagrange interpolation through nodes 0, 1, 2, 3 at abscissa s."""
    return (
        -f0 * (s - 1.0) * (s - 2.0) * (s - 3.0) / 6.0
        + f1 * s * (s - 2.0) * (s - 3.0) / 2.0
        - f2 * s * (s - 1.0) * (s - 3.0) / 2.0
        + f3 * s * (s - 1.0) * (s - 2.0) / 6.0
    )


@njit(cache=True)
def _fill_delayed(rd, hist, k, tau_steps, c, y0, y1):
    """rd[y, x] = V(t_k - tau + c h) for rows [y0, y1), by cubic interpolation on stored steps.

    hist[j % m] holds V after step j for the last m steps (constant initial history for j < 0)."""
    m = hist.shape[0]
    L = rd.shape[1]
    s = k - tau_steps + c  # fractional step index of the delayed time (<= k since tau >= h)
    if s <= 0.0:
        # constant initial history: exact, no interpolation across the kink at t = 0
        for y in range(y0, y1):
            for x in range(L):
                rd[y, x] = hist[0, y, x]
        return
    j0 = int(math.floor(s)) - 1
    if j0 < 0:
        j0 = 0  # keep the stencil on t >= 0 (the solution has a derivative jump at t = 0)
    if j0 + 3 > k:
        j0 = k - 3
    u = s - j0
    i0 = j0 % m
    i1 = (j0 + 1) % m
    i2 = (j0 + 2) % m
    i3 = (j0 + 3) % m
    for y in range(y0, y1):
        for x in range(L):
            rd[y, x] = _lagrange4(hist[i0, y, x], hist[i1, y, x], hist[i2, y, x], hist[i3, y, x], u)


@njit(cache=True)
def _finish_rows(V, mu, k, y0, y1, hist, delayed, acc_on, vref, s1, s2, smu2, prm):
    """After a step: guard, history, window accumulators. Returns the first bad flat site or -1."""
    L = V.shape[0]
    vmax = prm[P_VMAX]
    bad = -1
    m = hist.shape[0]
    slot = (k + 1) % m
    for y in range(y0, y1):
        for x in range(L):
            v = V[y, x]
            if not (abs(v) < vmax) and bad < 0:
                bad = y * L + x
        if delayed:
            for x in range(L):
                hist[slot, y, x] = V[y, x]
        if acc_on:
            for x in range(L):
                dv = V[y, x] - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mu[y, x] * mu[y, x]
    return bad


@njit(cache=True)
def _member_step(
    k, V, g, Vp, mu, npb, cb, a0, ah, a1, prm, key, hist, tau_steps, ws, wd, noise,
    acc_on, vref, s1, s2, smu2,
):
    """Advance one member by one step (k -> k + 1). Returns the bad flat site or -1."""
    L = V.shape[0]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(prm[P_DT])
    delayed = tau_steps > 0.0
    if delayed:
        _fill_delayed(wd[0], hist, k, tau_steps, 0.0, 0, L)
        _fill_delayed(wd[1], hist, k, tau_steps, 0.5, 0, L)
        _fill_delayed(wd[2], hist, k, tau_steps, 1.0, 0, L)
    _fill_noise(noise, key, k, sigma, 0, L * L)
    for stage in range(4):
        _rk4_rows(0, L, stage, V, g, Vp, mu, ws, wd, npb, cb, delayed, a0, ah, a1, prm, noise, sq)
    return _finish_rows(V, mu, k, 0, L, hist, delayed, acc_on, vref, s1, s2, smu2, prm)


@njit(cache=True)
def _record(b, j, k0, rec_stride, recV, recMu, rec_mu_on, V, mu):
    """Store V (and mu) after global step k0 + j + 1 when it is a multiple of ``rec_stride``."""
    kk = k0 + j + 1
    if rec_stride > 0 and kk % rec_stride == 0:
        idx = kk // rec_stride - k0 // rec_stride - 1
        recV[b, idx] = V
        if rec_mu_on:
            recMu[b, idx] = mu


@njit(parallel=True, cache=True)
def advance_members(
    V, g, Vp, mu, npf, ctrl, alpha_tab, prm, keys, active, k0, n, hist, tau_steps,
    acc_on, vref, s1, s2, smu2, rec_stride, recV, recMu, rec_mu_on, ws, wd, noise,
    status, bad_step, bad_site, bad_val,
):
    """Advance every active member by ``n`` steps from step ``k0``, one member per thread.

    Arrays are (B, L, L) except ``alpha_tab`` (B, 2n + 1) with alpha at half steps of this chunk,
    ``hist`` (B, m, L, L), ``ws`` (B, 9, L, L), ``wd`` (B, 3, L, L), ``noise`` (B, L*L) and the
    recorders (B, n // rec_stride + 1, L, L). ``status`` etc. report divergence.
    """
    B = V.shape[0]
    for b in prange(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        for j in range(n):
            k = k0 + j
            bad = _member_step(
                k, V[b], g[b], Vp[b], mu[b], npf[b], ctrl[b],
                alpha_tab[b, 2 * j], alpha_tab[b, 2 * j + 1], alpha_tab[b, 2 * j + 2],
                prm, keys[b], hist[b], tau_steps, ws[b], wd[b], noise[b],
                acc_on, vref[b], s1[b], s2[b], smu2[b],
            )
            if bad >= 0:
                status[b] = STATUS_DIVERGED
                bad_step[b] = k + 1
                bad_site[b] = bad
                bad_val[b] = V[b].ravel()[bad]
                break
            _record(b, j, k0, rec_stride, recV, recMu, rec_mu_on, V[b], mu[b])


@njit(parallel=True, cache=True)
def advance_rows(
    V, g, Vp, mu, npf, ctrl, alpha_tab, prm, keys, active, k0, n, hist, tau_steps,
    acc_on, vref, s1, s2, smu2, rec_stride, recV, recMu, rec_mu_on, ws, wd, noise,
    status, bad_step, bad_site, bad_val, nblocks,
):
    """Same contract as :func:`advance_members`, for few large members: the rows of each stage are
    split into ``nblocks`` blocks run on separate threads (members are processed one after another)."""
    B = V.shape[0]
    L = V.shape[1]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(prm[P_DT])
    delayed = tau_steps > 0.0
    bads = np.full(nblocks, -1, dtype=np.int64)
    for b in range(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        for j in range(n):
            k = k0 + j
            a0 = alpha_tab[b, 2 * j]
            ah = alpha_tab[b, 2 * j + 1]
            a1 = alpha_tab[b, 2 * j + 2]
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                if delayed:
                    _fill_delayed(wd[b, 0], hist[b], k, tau_steps, 0.0, y0, y1)
                    _fill_delayed(wd[b, 1], hist[b], k, tau_steps, 0.5, y0, y1)
                    _fill_delayed(wd[b, 2], hist[b], k, tau_steps, 1.0, y0, y1)
                _fill_noise(noise[b], keys[b], k, sigma, y0 * L, y1 * L)
                _rk4_rows(y0, y1, 0, V[b], g[b], Vp[b], mu[b], ws[b], wd[b], npf[b], ctrl[b], delayed,
                          a0, ah, a1, prm, noise[b], sq)
            for stage in range(1, 4):
                for t in prange(nblocks):
                    y0 = (t * L) // nblocks
                    y1 = ((t + 1) * L) // nblocks
                    _rk4_rows(y0, y1, stage, V[b], g[b], Vp[b], mu[b], ws[b], wd[b], npf[b], ctrl[b],
                              delayed, a0, ah, a1, prm, noise[b], sq)
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                bads[t] = _finish_rows(V[b], mu[b], k, y0, y1, hist[b], delayed, acc_on, vref[b],
                                       s1[b], s2[b], smu2[b], prm)
            bad = -1
            for t in range(nblocks):
                if bads[t] >= 0 and bad < 0:
                    bad = bads[t]
            if bad >= 0:
                status[b] = STATUS_DIVERGED
                bad_step[b] = k + 1
                bad_site[b] = bad
                bad_val[b] = V[b].ravel()[bad]
                break
            _record(b, j, k0, rec_stride, recV, recMu, rec_mu_on, V[b], mu[b])
