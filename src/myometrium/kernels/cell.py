"""Kernel for batches of isolated cells (L = 1): the whole RK4 step in registers.

For L = 1 the lattice machinery (stage buffers, row loops, array views, several calls per step)
costs ~1 us per step and member, twenty times the arithmetic. Here each member's four variables
stay in registers for the whole chunk. Every floating-point expression is the one the lattice
kernel evaluates for a 1 x 1 periodic lattice (including the Laplacian (V+V+V+V)-4V, evaluated like any
other site's), so the two paths give identical bits; ``tests/test_engine.py`` checks it.
Same contract as :func:`myometrium.kernels.lattice.advance_members`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..model.equations import P_DT, P_SIGMA, P_VMAX, P_VT
from .lattice import _lagrange4
from .control import site_events
from .layout import (
    S_C, S_CBASE, S_G, S_GAIN, S_KCROSS, S_MU, S_NP, S_S1, S_S2, S_SMU2, S_TREL, S_V, S_VLAST, S_VP,
    S_VREF, STATUS_DIVERGED, STATUS_OK,
)
from .rk4 import laplacian, stage_first, stage_last, stage_mid
from .rng import STREAM_PROCESS, normal_pair_fast


@njit(inline="always")
def _delayed(histb, k, tau_steps, c):
    """V(t_k - tau + c h) exactly as lattice._fill_delayed computes it for a 1 x 1 lattice."""
    m = histb.shape[0]
    s = k - tau_steps + c
    if s <= 0.0:
        return histb[0, 0]
    j0 = int(math.floor(s)) - 1
    j0 = max(j0, 0)
    if j0 + 3 > k:
        j0 = k - 3
    u = s - j0
    return _lagrange4(histb[j0 % m, 0], histb[(j0 + 1) % m, 0], histb[(j0 + 2) % m, 0], histb[(j0 + 3) % m, 0], u)


@njit(inline="always")
def _lap1(v):
    return laplacian(v, v, v, v, v)


@njit(cache=True, error_model="numpy")
def _cell_chunk(b, Pb, histb, k0, n, alpha_row, prm, key, tau_steps, acc_on, rec_stride, recV, recMu,
                rec_mu_on, out, events, vr, tr_steps):
    V = Pb[S_V, 0]
    g = Pb[S_G, 0]
    Vp = Pb[S_VP, 0]
    mu = Pb[S_MU, 0]
    npb = Pb[S_NP, 0]
    cb = Pb[S_C, 0]
    vref = Pb[S_VREF, 0]
    s1 = Pb[S_S1, 0]
    s2 = Pb[S_S2, 0]
    smu2 = Pb[S_SMU2, 0]
    gs = Pb[S_GAIN, 0]  # gain sensitivity s: the cell's gain is alpha s
    vlast = Pb[S_VLAST, 0]
    kcross = Pb[S_KCROSS, 0]
    trel = Pb[S_TREL, 0]
    cbase = Pb[S_CBASE, 0]
    h = prm[P_DT]
    h6 = prm[P_DT] / 6.0
    VT = prm[P_VT]
    vmax = prm[P_VMAX]
    sigma = prm[P_SIGMA]
    sq = sigma * math.sqrt(prm[P_DT])
    delayed = tau_steps > 0.0
    m = histb.shape[0]
    status = 0
    for j in range(n):
        k = k0 + j
        a0 = alpha_row[2 * j]
        ah = alpha_row[2 * j + 1]
        a1 = alpha_row[2 * j + 2]
        if events:  # the control switches of kernels.control, in registers
            gs, cb, vlast, kcross = site_events(k, h, V, vlast, trel, kcross, cbase, gs, vr, tr_steps)
        r0 = rh = r1 = 0.0
        if delayed:
            r0 = _delayed(histb, k, tau_steps, 0.0)
            rh = _delayed(histb, k, tau_steps, 0.5)
            r1 = _delayed(histb, k, tau_steps, 1.0)
        xi = 0.0
        if sigma != 0.0:
            xi, _unused = normal_pair_fast(key, STREAM_PROCESS, k, 0)
        # the four stages of kernels.rk4 on a 1 x 1 periodic lattice (its own four neighbours)
        r = (r0 if delayed else V) - VT
        aV, ag, aVp, amu, sV, sg, sVp, smu = stage_first(V, g, Vp, mu, _lap1(V), npb, cb, a0 * gs, r, 0.5 * h, prm)
        r = (rh if delayed else sV) - VT
        aV, ag, aVp, amu, sV, sg, sVp, smu = stage_mid(sV, sg, sVp, smu, _lap1(sV), npb, cb, ah * gs, r, 0.5 * h,
                                                       aV, ag, aVp, amu, V, g, Vp, mu, prm)
        r = (rh if delayed else sV) - VT
        aV, ag, aVp, amu, sV, sg, sVp, smu = stage_mid(sV, sg, sVp, smu, _lap1(sV), npb, cb, ah * gs, r, h,
                                                       aV, ag, aVp, amu, V, g, Vp, mu, prm)
        r = (r1 if delayed else sV) - VT
        V, g, Vp, mu = stage_last(sV, sg, sVp, smu, _lap1(sV), npb, cb, a1 * gs, r, h6, aV, ag, aVp, amu,
                                  V, g, Vp, mu, xi, sq, prm)
        if not (abs(V) < vmax):
            out[0] = k + 1
            out[1] = 0
            status = 1
            break
        if delayed:
            histb[(k + 1) % m, 0] = V
        if acc_on:
            dv = V - vref
            s1 += dv
            s2 += dv * dv
            smu2 += mu * mu
        kk = k + 1
        if rec_stride > 0 and kk % rec_stride == 0:
            i = kk // rec_stride - k0 // rec_stride - 1
            recV[b, i, 0, 0] = V
            if rec_mu_on:
                recMu[b, i, 0, 0] = mu
    Pb[S_V, 0] = V
    Pb[S_G, 0] = g
    Pb[S_VP, 0] = Vp
    Pb[S_MU, 0] = mu
    Pb[S_S1, 0] = s1
    Pb[S_S2, 0] = s2
    Pb[S_SMU2, 0] = smu2
    Pb[S_GAIN, 0] = gs
    Pb[S_C, 0] = cb
    Pb[S_VLAST, 0] = vlast
    Pb[S_KCROSS, 0] = kcross
    return status


@njit(parallel=True, cache=True)
def advance_cells(run, chunk):
    """Advance every active isolated cell (``run.L`` must be 1) by ``chunk.n`` steps; members across
    threads. Arguments as :func:`.lattice.advance_members`."""
    P = run.P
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
        if _cell_chunk(b, P[b], hist[b], k0, n, alpha_tab[b], prm, keys[b], tau_steps, acc_on,
                       rec_stride, recV, recMu, rec_mu_on, out, run.events, run.ev_vr, run.ev_tr):
            status[b] = STATUS_DIVERGED
            bad_step[b] = out[0]
            bad_site[b] = out[1]
