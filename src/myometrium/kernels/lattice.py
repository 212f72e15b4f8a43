"""Compiled RK4 kernels for the periodic L x L lattice of Eq. (1).

Private: call :func:`myometrium.engine.simulate`. Kernels take arrays and one packed parameter
record, write into the arrays they are given and return a status per member; the engine validates
inputs and raises.

Numerical scheme (documented choices)
-------------------------------------
* Drift: classical RK4 with step h. The gain alpha(t) is evaluated at the stage times t, t + h/2,
  t + h (the engine tabulates it at half steps), so a ramped schedule keeps fourth order.
* Noise: additive, on V only. After the deterministic RK4 update, V += sigma sqrt(h) xi with xi ~ N(0,1)
  from the counter-based generator of :mod:`.rng`. For additive noise this "RK4 + increment" scheme
  has strong order 1 (the drift error is O(h^4); the noise enters exactly as in Euler--Maruyama,
  which is strong order 1 for additive noise); tests fit the order on an Ornstein--Uhlenbeck problem.
* Delay tau > 0 (requires tau >= h): V is stored after each step in a ring buffer of m slots. The
  value V(t - tau + c h) needed at stage offset c in {0, 1/2, 1} is taken by 4-point (cubic) Lagrange
  interpolation on the stored steps that bracket it (error O(h^4), so RK4 keeps fourth order);
  for t - tau < 0 the history is the constant initial state V(0).
* Stencil: 5-point Laplacian with periodic wrap; edges are peeled so the interior loop has no
  branches and no modulo.
* The RK4 state is kept in per-member work buffers so each member's arrays stay in L2 cache; the
  member-parallel kernel runs whole members on separate threads (no synchronisation per step),
  the row-parallel kernel splits rows of a single large member across threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT, drift
from .rng import STREAM_PROCESS, normal_pair

# workspace slots
W_SA, W_SB, W_G, W_VP, W_MU, W_AV, W_AG, W_AVP, W_AMU = range(9)
N_WORK = 9

STATUS_OK = 0
STATUS_DIVERGED = 1


@njit(inline="always", cache=True)
def _site(mode, y, x, lap, Vin, gin, vpin, muin, V, g, Vp, mu, npb, cb, alpha, r, prm, ws, coef, xi, sq):
    """One RK4 stage at one site.

    mode 0: first stage (acc = k, out = base + coef k); 1: middle stage (acc += 2k, out = base + coef k);
    2: last stage (state = base + h/6 (acc + k) + sq * xi).
    """
    dV, dg, dVp, dmu = drift(
        Vin[y, x], gin[y, x], vpin[y, x], muin[y, x], lap, npb[y, x], cb[y, x], alpha, r, prm
    )
    if mode == 0:
        ws[W_AV, y, x] = dV
        ws[W_AG, y, x] = dg
        ws[W_AVP, y, x] = dVp
        ws[W_AMU, y, x] = dmu
        return V[y, x] + coef * dV, g[y, x] + coef * dg, Vp[y, x] + coef * dVp, mu[y, x] + coef * dmu
    elif mode == 1:
        ws[W_AV, y, x] += 2.0 * dV
        ws[W_AG, y, x] += 2.0 * dg
        ws[W_AVP, y, x] += 2.0 * dVp
        ws[W_AMU, y, x] += 2.0 * dmu
        return V[y, x] + coef * dV, g[y, x] + coef * dg, Vp[y, x] + coef * dVp, mu[y, x] + coef * dmu
    else:
        h6 = prm[P_DT] / 6.0
        return (
            V[y, x] + h6 * (ws[W_AV, y, x] + dV) + sq * xi,
            g[y, x] + h6 * (ws[W_AG, y, x] + dg),
            Vp[y, x] + h6 * (ws[W_AVP, y, x] + dVp),
            mu[y, x] + h6 * (ws[W_AMU, y, x] + dmu),
        )


@njit(cache=True)
def _stage_rows(
    mode, y0, y1, Vin, gin, vpin, muin, Vout, gout, vpout, muout, V, g, Vp, mu,
    npb, cb, alpha, rd, use_rd, prm, ws, coef, noise, sq,
):
    """Apply one RK4 stage to rows [y0, y1). ``rd`` holds V(t - tau + c h) when ``use_rd``."""
    L = V.shape[0]
    VT = prm[P_VT]
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        base = y * L
        # the two edge columns wrap around (for L == 1 the single site is its own neighbour)
        for e in range(2 if L > 1 else 1):
            x = 0 if e == 0 else L - 1
            xm = x - 1 if x > 0 else L - 1
            xp = x + 1 if x < L - 1 else 0
            vc = Vin[y, x]
            lap = Vin[ym, x] + Vin[yp, x] + Vin[y, xm] + Vin[y, xp] - 4.0 * vc
            r = (rd[y, x] if use_rd else vc) - VT
            a, b, c, d = _site(mode, y, x, lap, Vin, gin, vpin, muin, V, g, Vp, mu, npb, cb, alpha, r,
                               prm, ws, coef, noise[base + x], sq)
            Vout[y, x] = a
            gout[y, x] = b
            vpout[y, x] = c
            muout[y, x] = d
        for x in range(1, L - 1):
            vc = Vin[y, x]
            lap = Vin[ym, x] + Vin[yp, x] + Vin[y, x - 1] + Vin[y, x + 1] - 4.0 * vc
            r = (rd[y, x] if use_rd else vc) - VT
            a, b, c, d = _site(mode, y, x, lap, Vin, gin, vpin, muin, V, g, Vp, mu, npb, cb, alpha, r,
                               prm, ws, coef, noise[base + x], sq)
            Vout[y, x] = a
            gout[y, x] = b
            vpout[y, x] = c
            muout[y, x] = d


@njit(cache=True)
def _fill_noise(noise, key, step, sigma, i0, i1):
    """N(0,1) samples of ``step`` for sites [i0, i1) (i0 even), or zeros when sigma == 0."""
    if sigma == 0.0:
        return
    n = noise.shape[0]
    for q in range(i0 // 2, (i1 + 1) // 2):
        a, b = normal_pair(key, STREAM_PROCESS, step, q)
        noise[2 * q] = a
        if 2 * q + 1 < n:
            noise[2 * q + 1] = b


@njit(inline="always", cache=True)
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
        i0 = 0
        for y in range(y0, y1):
            for x in range(L):
                rd[y, x] = hist[i0, y, x]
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
def _finish_rows(V, g, Vp, mu, k, y0, y1, hist, delayed, acc_on, vref, s1, s2, smu2, prm):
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
    h = prm[P_DT]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(h)
    delayed = tau_steps > 0.0
    if delayed:
        _fill_delayed(wd[0], hist, k, tau_steps, 0.0, 0, L)
        _fill_delayed(wd[1], hist, k, tau_steps, 0.5, 0, L)
        _fill_delayed(wd[2], hist, k, tau_steps, 1.0, 0, L)
    _fill_noise(noise, key, k, sigma, 0, L * L)
    Sa, Sb, Sg, Svp, Smu = ws[W_SA], ws[W_SB], ws[W_G], ws[W_VP], ws[W_MU]
    _stage_rows(0, 0, L, V, g, Vp, mu, Sa, Sg, Svp, Smu, V, g, Vp, mu, npb, cb, a0, wd[0], delayed,
                prm, ws, 0.5 * h, noise, sq)
    _stage_rows(1, 0, L, Sa, Sg, Svp, Smu, Sb, Sg, Svp, Smu, V, g, Vp, mu, npb, cb, ah, wd[1], delayed,
                prm, ws, 0.5 * h, noise, sq)
    _stage_rows(1, 0, L, Sb, Sg, Svp, Smu, Sa, Sg, Svp, Smu, V, g, Vp, mu, npb, cb, ah, wd[1], delayed,
                prm, ws, h, noise, sq)
    _stage_rows(2, 0, L, Sa, Sg, Svp, Smu, V, g, Vp, mu, V, g, Vp, mu, npb, cb, a1, wd[2], delayed,
                prm, ws, h, noise, sq)
    return _finish_rows(V, g, Vp, mu, k, 0, L, hist, delayed, acc_on, vref, s1, s2, smu2, prm)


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
    recorders (B, n // rec_stride, L, L). Returns nothing; ``status`` etc. report divergence.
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
    h = prm[P_DT]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(h)
    delayed = tau_steps > 0.0
    bads = np.full(nblocks, -1, dtype=np.int64)
    for b in range(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        Vb, gb, Vpb, mub = V[b], g[b], Vp[b], mu[b]
        wsb, wdb, nz = ws[b], wd[b], noise[b]
        Sa, Sb, Sg, Svp, Smu = wsb[W_SA], wsb[W_SB], wsb[W_G], wsb[W_VP], wsb[W_MU]
        for j in range(n):
            k = k0 + j
            a0 = alpha_tab[b, 2 * j]
            ah = alpha_tab[b, 2 * j + 1]
            a1 = alpha_tab[b, 2 * j + 2]
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                if delayed:
                    _fill_delayed(wdb[0], hist[b], k, tau_steps, 0.0, y0, y1)
                    _fill_delayed(wdb[1], hist[b], k, tau_steps, 0.5, y0, y1)
                    _fill_delayed(wdb[2], hist[b], k, tau_steps, 1.0, y0, y1)
                _fill_noise(nz, keys[b], k, sigma, y0 * L, y1 * L)
                _stage_rows(0, y0, y1, Vb, gb, Vpb, mub, Sa, Sg, Svp, Smu, Vb, gb, Vpb, mub, npf[b], ctrl[b],
                            a0, wdb[0], delayed, prm, wsb, 0.5 * h, nz, sq)
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                _stage_rows(1, y0, y1, Sa, Sg, Svp, Smu, Sb, Sg, Svp, Smu, Vb, gb, Vpb, mub, npf[b], ctrl[b],
                            ah, wdb[1], delayed, prm, wsb, 0.5 * h, nz, sq)
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                _stage_rows(1, y0, y1, Sb, Sg, Svp, Smu, Sa, Sg, Svp, Smu, Vb, gb, Vpb, mub, npf[b], ctrl[b],
                            ah, wdb[1], delayed, prm, wsb, h, nz, sq)
            for t in prange(nblocks):
                y0 = (t * L) // nblocks
                y1 = ((t + 1) * L) // nblocks
                _stage_rows(2, y0, y1, Sa, Sg, Svp, Smu, Vb, gb, Vpb, mub, Vb, gb, Vpb, mub, npf[b], ctrl[b],
                            a1, wdb[2], delayed, prm, wsb, h, nz, sq)
                bads[t] = _finish_rows(Vb, gb, Vpb, mub, k, y0, y1, hist[b], delayed, acc_on, vref[b],
                                       s1[b], s2[b], smu2[b], prm)
            bad = -1
            for t in range(nblocks):
                if bads[t] >= 0 and bad < 0:
                    bad = bads[t]
            if bad >= 0:
                status[b] = STATUS_DIVERGED
                bad_step[b] = k + 1
                bad_site[b] = bad
                bad_val[b] = Vb.ravel()[bad]
                break
            _record(b, j, k0, rec_stride, recV, recMu, rec_mu_on, Vb, mub)
