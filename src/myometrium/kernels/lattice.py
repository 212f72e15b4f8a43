"""The plain compiled kernel for the periodic L x L lattice of Eq. (1): four full-lattice passes a
step, one per RK4 stage (backend ``"members"``).

Private: call :func:`myometrium.engine.simulate`. It is the compiled oracle of the production sweep
(:mod:`.sweep`, bit-identical by construction and by test), written for reading rather than speed,
and the kernel of lattices too small for the sweep (L = 2, 3). Kernels take the run's arrays and
one packed parameter record (:mod:`.layout`), write into the arrays they are given and report a
status per member; the engine validates inputs and raises.

Numerical scheme (documented choices)
-------------------------------------
* Drift: classical RK4 with step h. The gain alpha(t) is evaluated at the stage times t, t + h/2,
  t + h (the engine tabulates it at half steps), so a ramped schedule keeps fourth order; each
  site's gain is alpha(t) s_i, with s_i its gain sensitivity (slot ``S_GAIN``; 1 by default,
  and alpha * 1.0 is alpha exactly). Release times and refractory intervals switch the control
  slots between steps (:mod:`.control`).
* Noise: additive, on V only. After the deterministic RK4 update, V += sigma sqrt(h) xi with xi ~ N(0,1)
  from the counter-based generator of :mod:`.rng` (a function of member key, step and site), or
  the structured field of :mod:`.noise` (Ornstein-Uhlenbeck in time, Gaussian in space, sigma(t);
  :mod:`myometrium.model.noise`). For additive noise this "RK4 + increment" scheme
  has strong order 1 (the drift error is O(h^4); the noise enters exactly as in Euler--Maruyama,
  which is strong order 1 for additive noise); tests fit the order on a linear SDE.
* Delay tau > 0 (requires tau >= h): V is stored after each step in a ring buffer of m slots. The
  value V(t - tau + c h) needed at stage offset c in {0, 1/2, 1} is taken by 4-point (cubic) Lagrange
  interpolation on the stored steps that bracket it (error O(h^4), so RK4 keeps fourth order); the
  stencil is kept on t >= 0 where possible, and for t - tau <= 0 the history is the constant initial
  state V(0), taken exactly.
* Stencil: 5-point Laplacian with periodic wrap; the two edge columns are peeled so the interior loop
  has no branches and no modulo.
* Layout: the RK4 stage values and accumulators live in slots of the member's packed buffer
  (:mod:`.layout`); whole members run on separate threads (no synchronisation per step).
* The stage functions receive distinct, non-overlapping arrays and are compiled with Numba's internal
  ``noalias`` flag (see below), which lets LLVM vectorise the site loops; ``error_model="numpy"``
  removes Python's division checks. No fast-math: results are IEEE-exact and match the NumPy reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._numerics import FAST
from ..model.equations import P_D, P_DT, P_SIGMA, P_VMAX, P_VT
from .layout import (  # the packed per-member buffer P[b, slot, :L*L + PAD]
    S_AG, S_AMU, S_AV, S_AVP, S_C, S_D0, S_D1, S_D2, S_G, S_GAIN, S_MU, S_NOISE, S_NP, S_OU, S_S1, S_S2,
    S_SA, S_SB, S_SG, S_SMU, S_SMU2, S_SVP, S_V, S_VP, S_VREF, STATUS_DIVERGED, STATUS_OK,
)
from .control import control_events
from .noise import structure_field
from .rk4 import laplacian, stage_first, stage_last, stage_mid
from .rng import STREAM_PROCESS, fill_field

_FAST = FAST  # compile options of the stencil loops (see myometrium._numerics)



@njit(inline="always")
def _first_site(y, x, ym, yp, xm, xp, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                npb, cb, gs, rd, use_rd, alpha, coef, prm, VT):
    v = V[y, x]
    lap = laplacian(V[ym, x], V[yp, x], V[y, xm], V[y, xp], v)
    r = (rd[y, x] if use_rd else v) - VT
    AV[y, x], AG[y, x], AVP[y, x], AMU[y, x], SV[y, x], SG[y, x], SVP[y, x], SMU[y, x] = stage_first(
        v, g[y, x], Vp[y, x], mu[y, x], lap, npb[y, x], cb[y, x], alpha * gs[y, x], r, coef, prm)


@njit(inline="always")
def _mid_site(y, x, ym, yp, xm, xp, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
              npb, cb, gs, rd, use_rd, alpha, coef, prm, VT):
    v = SVi[y, x]
    lap = laplacian(SVi[ym, x], SVi[yp, x], SVi[y, xm], SVi[y, xp], v)
    r = (rd[y, x] if use_rd else v) - VT
    AV[y, x], AG[y, x], AVP[y, x], AMU[y, x], SVo[y, x], SG[y, x], SVP[y, x], SMU[y, x] = stage_mid(
        v, SG[y, x], SVP[y, x], SMU[y, x], lap, npb[y, x], cb[y, x], alpha * gs[y, x], r, coef,
        AV[y, x], AG[y, x], AVP[y, x], AMU[y, x], V[y, x], g[y, x], Vp[y, x], mu[y, x], prm)


@njit(inline="always")
def _last_site(y, x, ym, yp, xm, xp, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
               npb, cb, gs, rd, use_rd, alpha, h6, prm, VT, xi, sq):
    v = SVi[y, x]
    lap = laplacian(SVi[ym, x], SVi[yp, x], SVi[y, xm], SVi[y, xp], v)
    r = (rd[y, x] if use_rd else v) - VT
    V[y, x], g[y, x], Vp[y, x], mu[y, x] = stage_last(
        v, SG[y, x], SVP[y, x], SMU[y, x], lap, npb[y, x], cb[y, x], alpha * gs[y, x], r, h6,
        AV[y, x], AG[y, x], AVP[y, x], AMU[y, x], V[y, x], g[y, x], Vp[y, x], mu[y, x], xi, sq, prm)


@njit(**_FAST)
def _stage_first(y0, y1, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU, npb, cb, gs, rd, use_rd, alpha, coef,
                 prm):
    """RK4 stage 1 on rows [y0, y1): k1 = F(Y); acc = k1; S = Y + coef k1."""
    L = V.shape[1]
    VT = prm[P_VT]
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        _first_site(y, 0, ym, yp, L - 1, 1 % L, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                    npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)
        for x in range(1, L - 1):
            _first_site(y, x, ym, yp, x - 1, x + 1, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                        npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)
        if L > 1:
            _first_site(y, L - 1, ym, yp, L - 2, 0, V, g, Vp, mu, SV, SG, SVP, SMU, AV, AG, AVP, AMU,
                        npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)


@njit(**_FAST)
def _stage_mid(y0, y1, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, gs, rd, use_rd, alpha,
               coef, prm):
    """RK4 stages 2 and 3 on rows [y0, y1): k = F(S); acc += 2k; S' = Y + coef k (V goes to SVo)."""
    L = V.shape[1]
    VT = prm[P_VT]
    for y in range(y0, y1):
        ym = y - 1 if y > 0 else L - 1
        yp = y + 1 if y < L - 1 else 0
        _mid_site(y, 0, ym, yp, L - 1, 1 % L, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                  npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)
        for x in range(1, L - 1):
            _mid_site(y, x, ym, yp, x - 1, x + 1, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                      npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)
        if L > 1:
            _mid_site(y, L - 1, ym, yp, L - 2, 0, SVi, SVo, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                      npb, cb, gs, rd, use_rd, alpha, coef, prm, VT)


@njit(**_FAST)
def _stage_last(y0, y1, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, gs, rd, use_rd, alpha, prm,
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
                   npb, cb, gs, rd, use_rd, alpha, h6, prm, VT, noise[base], sq)
        for x in range(1, L - 1):
            _last_site(y, x, ym, yp, x - 1, x + 1, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                       npb, cb, gs, rd, use_rd, alpha, h6, prm, VT, noise[base + x], sq)
        if L > 1:
            _last_site(y, L - 1, ym, yp, L - 2, 0, SVi, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU,
                       npb, cb, gs, rd, use_rd, alpha, h6, prm, VT, noise[base + L - 1], sq)


@njit(cache=True)
def _rk4_rows(y0, y1, stage, V, g, Vp, mu, SA, SB, SG, SVP, SMU, AV, AG, AVP, AMU, D0, D1, D2,
              npb, cb, gs, delayed, a0, ah, a1, p0, ph, p1, noise, sq):
    """Stage ``stage`` (0..3) of the RK4 step on rows [y0, y1) of one member; ``gs`` the gain
    sensitivities s_i (each site's gain is alpha s_i); ``p0``, ``ph``, ``p1`` the packed
    parameters at the stage times t, t + h/2, t + h (they differ in D(t) only)."""
    h = p0[P_DT]
    if stage == 0:
        _stage_first(y0, y1, V, g, Vp, mu, SA, SG, SVP, SMU, AV, AG, AVP, AMU, npb, cb, gs, D0, delayed, a0, 0.5 * h, p0)
    elif stage == 1:
        _stage_mid(y0, y1, SA, SB, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, gs, D1, delayed, ah, 0.5 * h, ph)
    elif stage == 2:
        _stage_mid(y0, y1, SB, SA, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, gs, D1, delayed, ah, h, ph)
    else:
        _stage_last(y0, y1, SA, SG, SVP, SMU, V, g, Vp, mu, AV, AG, AVP, AMU, npb, cb, gs, D2, delayed, a1, p1, noise, sq)


@njit(cache=True)
def _fill_noise(noise, key, step, sigma, part, nparts):
    """Part ``part`` of ``nparts`` of the N(0,1) field of ``step`` into the flat ``noise``; nothing
    when sigma == 0 (kernels.rng: the parts together are the whole field, whatever nparts)."""
    if sigma == 0.0:
        return
    fill_field(noise, key, STREAM_PROCESS, step, part, nparts)


@njit(inline="always")
def _lagrange4(f0, f1, f2, f3, s):
    """Cubic Lagrange interpolation through nodes 0, 1, 2, 3 at abscissa s."""
    return (
        -f0 * (s - 1.0) * (s - 2.0) * (s - 3.0) / 6.0
        + f1 * s * (s - 2.0) * (s - 3.0) / 2.0
        - f2 * s * (s - 1.0) * (s - 3.0) / 2.0
        + f3 * s * (s - 1.0) * (s - 2.0) / 6.0
    )


@njit(inline="always")
def delay_nodes(k, tau_steps, c, m):
    """Where V(t_k - tau + c h) is read from a ring buffer of m stored steps: (initial, i0, i1, i2,
    i3, u). ``initial``: t - tau + c h <= 0, the constant initial history (slot 0) is the value;
    else the cubic through the slots i0..i3 (steps j0..j0 + 3) at abscissa u."""
    s = k - tau_steps + c  # fractional step index of the delayed time (<= k since tau >= h)
    if s <= 0.0:
        return True, 0, 0, 0, 0, 0.0
    j0 = int(math.floor(s)) - 1
    j0 = max(j0, 0)  # keep the stencil on t >= 0 (the solution has a derivative jump at t = 0)
    if j0 + 3 > k:
        j0 = k - 3
    return False, j0 % m, (j0 + 1) % m, (j0 + 2) % m, (j0 + 3) % m, s - j0


@njit(cache=True)
def _fill_delayed(rd, hist, k, tau_steps, c, y0, y1):
    """rd[y, x] = V(t_k - tau + c h) for rows [y0, y1), by cubic interpolation on stored steps.

    hist[j % m, y * L + x] holds V after step j for the last m steps (constant initial history for
    j < 0)."""
    L = rd.shape[1]
    initial, i0, i1, i2, i3, u = delay_nodes(k, tau_steps, c, hist.shape[0])
    if initial:
        # constant initial history: exact, no interpolation across the kink at t = 0
        for y in range(y0, y1):
            for x in range(L):
                rd[y, x] = hist[0, y * L + x]
        return
    for y in range(y0, y1):
        for x in range(L):
            q = y * L + x
            rd[y, x] = _lagrange4(hist[i0, q], hist[i1, q], hist[i2, q], hist[i3, q], u)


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
                hist[slot, y * L + x] = V[y, x]
        if acc_on:
            for x in range(L):
                dv = V[y, x] - vref[y, x]
                s1[y, x] += dv
                s2[y, x] += dv * dv
                smu2[y, x] += mu[y, x] * mu[y, x]
    return bad


@njit(cache=True)
def _record(idx, rec_stride, recV, recMu, rec_mu_on, b, kk, k0, V, mu):
    """Store V (and mu) after global step kk when it is a multiple of ``rec_stride``."""
    if rec_stride > 0 and kk % rec_stride == 0:
        i = kk // rec_stride - k0 // rec_stride - 1
        recV[b, i] = V
        if rec_mu_on:
            recMu[b, i] = mu


@njit(inline="always")
def _views(Pb, L):
    """The named (L, L) views of one member's packed buffer (``noise`` is flat)."""
    m = L * L
    return (
        Pb[S_V, :m].reshape((L, L)), Pb[S_G, :m].reshape((L, L)), Pb[S_VP, :m].reshape((L, L)),
        Pb[S_MU, :m].reshape((L, L)), Pb[S_NP, :m].reshape((L, L)), Pb[S_C, :m].reshape((L, L)),
        Pb[S_SA, :m].reshape((L, L)), Pb[S_SB, :m].reshape((L, L)), Pb[S_SG, :m].reshape((L, L)),
        Pb[S_SVP, :m].reshape((L, L)), Pb[S_SMU, :m].reshape((L, L)), Pb[S_AV, :m].reshape((L, L)),
        Pb[S_AG, :m].reshape((L, L)), Pb[S_AVP, :m].reshape((L, L)), Pb[S_AMU, :m].reshape((L, L)),
        Pb[S_VREF, :m].reshape((L, L)), Pb[S_S1, :m].reshape((L, L)), Pb[S_S2, :m].reshape((L, L)),
        Pb[S_SMU2, :m].reshape((L, L)), Pb[S_NOISE, :m], Pb[S_D0, :m].reshape((L, L)),
        Pb[S_D1, :m].reshape((L, L)), Pb[S_D2, :m].reshape((L, L)),
    )


@njit(cache=True)
def _member_chunk(b, Pb, histb, L, k0, n, alpha_row, prm, key, tau_steps, acc_on,
                  rec_stride, recV, recMu, rec_mu_on, out, events, vr, tr_steps, Dtab, Stab, noise_on, ou, xoff, xw):
    """Advance member ``b`` (packed buffer ``Pb``) by ``n`` steps; on divergence fill ``out`` =
    (step, flat site) and return the bad V value's index flag (1), else 0. With ``events`` the
    control switches (:func:`.control.control_events`) run before each step.

    ``Dtab``, ``Stab``: D(t) and sigma(t) at the chunk's half steps ((B, 2n + 1), or (1, 0) when
    constant, :class:`.layout.ChunkArgs`); ``noise_on``, ``ou``, ``xoff``, ``xw``: the noise
    structure (:class:`.layout.RunArrays`, :mod:`.noise`)."""
    (V, g, Vp, mu, npb, cb, SA, SB, SG, SVP, SMU, AV, AG, AVP, AMU,
     vref, s1, s2, smu2, noise, D0, D1, D2) = _views(Pb, L)
    gs = Pb[S_GAIN, :L * L].reshape((L, L))
    ou_state = Pb[S_OU, :L * L]
    tmp = np.empty(L * L if xw.shape[0] > 0 else 0)
    structured = ou.shape[0] > 0 or xw.shape[0] > 0
    gen = noise_on if Stab.shape[1] > 0 else prm[P_SIGMA] != 0.0
    p3 = np.empty((3, prm.shape[0]))
    for i in range(3):
        p3[i, :] = prm
    sigma = prm[P_SIGMA]
    sqh = math.sqrt(prm[P_DT])
    delayed = tau_steps > 0.0
    for j in range(n):
        k = k0 + j
        a0 = alpha_row[2 * j]
        ah = alpha_row[2 * j + 1]
        a1 = alpha_row[2 * j + 2]
        if events:
            control_events(Pb, L * L, k, prm[P_DT], vr, tr_steps)
        if Dtab.shape[1] > 0:
            p3[0, P_D] = Dtab[b, 2 * j]
            p3[1, P_D] = Dtab[b, 2 * j + 1]
            p3[2, P_D] = Dtab[b, 2 * j + 2]
        if Stab.shape[1] > 0:
            sigma = Stab[b, 2 * j]
        sq = sigma * sqh
        if delayed:
            _fill_delayed(D0, histb, k, tau_steps, 0.0, 0, L)
            _fill_delayed(D1, histb, k, tau_steps, 0.5, 0, L)
            _fill_delayed(D2, histb, k, tau_steps, 1.0, 0, L)
        if gen:
            _fill_noise(noise, key, k, 1.0, 0, 1)
            if structured:
                structure_field(noise, ou_state, tmp, L, k, ou, xoff, xw)
        for stage in range(4):
            _rk4_rows(0, L, stage, V, g, Vp, mu, SA, SB, SG, SVP, SMU, AV, AG, AVP, AMU, D0, D1, D2,
                      npb, cb, gs, delayed, a0, ah, a1, p3[0], p3[1], p3[2], noise, sq)
        bad = _finish_rows(V, mu, k, 0, L, histb, delayed, acc_on, vref, s1, s2, smu2, prm)
        if bad >= 0:
            out[0] = k + 1
            out[1] = bad
            return 1
        _record(j, rec_stride, recV, recMu, rec_mu_on, b, k + 1, k0, V, mu)
    return 0


@njit(parallel=True, cache=True)
def advance_members(run, chunk):
    """Advance every active member by ``chunk.n`` steps from step ``chunk.k0``, one member per thread.

    ``run`` is the run's :class:`.layout.RunArrays` (packed buffer, delay ring buffer, recorders
    with ``chunk.n // rec_stride + 1`` frames, status arrays), ``chunk`` the
    :class:`.layout.ChunkArgs`. ``status``/``bad_step``/``bad_site`` report divergence.
    """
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
                         rec_stride, recV, recMu, rec_mu_on, out, run.events, run.ev_vr, run.ev_tr,
                         chunk.D, chunk.sigma, run.noise_on, run.ou, run.xoff, run.xw):
            status[b] = STATUS_DIVERGED
            bad_step[b] = out[0]
            bad_site[b] = out[1]
