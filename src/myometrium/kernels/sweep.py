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

Modules
-------
This module holds the drivers (:func:`advance_members`, :func:`advance_rows`), the work space and
the fixed-L copies (:func:`kernels_for`). The per-site stage functions and the ring layout are in
:mod:`._sweep_sites`; the three sweep bodies (``_sweep_step``, ``_sweep_step_flat``,
``_band_step``) are in :mod:`._sweep_bodies`, a module generated from one template
(:mod:`._sweep_template`; regenerate with ``python -m myometrium.kernels._sweep_template``,
never edit it by hand). The template expands into straight-line code, the statements of each body
written out, since shared inline helpers for the repeated stage blocks measured 0.74-0.75x.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit, prange

from .._numerics import zeros_aligned
from ..model.equations import P_D, P_DT, P_SIGMA
from ._sweep_bodies import _band_step, _sweep_step, _sweep_step_flat
from ._sweep_sites import (
    _ALIGN, _FIXED_L, _NROW, _ROFF, _W, EDGE, _deferred, _deferred_slot, _row_len,
)
from .control import control_events
from .lattice import _record
from .layout import (
    S_C, S_G, S_GAIN, S_MU, S_NOISE, S_NP, S_OU, S_S1, S_S2, S_SMU2, S_V, S_VP, S_VREF, STATUS_DIVERGED,
    STATUS_OK,
)
from .noise import conv_x, conv_y, ou_update, structure_field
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


@njit(inline="always")
def _stage_params(prm):
    """The (3, N_PARAMS) packed parameters of a step's stage times t, t + h/2, t + h, each row a
    copy of ``prm``; :func:`_set_stage_params` writes D(t) and sigma(t) into them per step."""
    p3 = np.empty((3, prm.shape[0]))
    for i in range(3):
        p3[i, :] = prm
    return p3


@njit(inline="always")
def _set_stage_params(p3, b, j, Dtab, Stab):
    """D at the three stage times of step j of the chunk and sigma at its start, where they are
    tables ((B, 2n + 1), :class:`.layout.ChunkArgs`); a constant stays as packed."""
    if Dtab.shape[1] > 0:
        p3[0, P_D] = Dtab[b, 2 * j]
        p3[1, P_D] = Dtab[b, 2 * j + 1]
        p3[2, P_D] = Dtab[b, 2 * j + 2]
    if Stab.shape[1] > 0:
        p3[0, P_SIGMA] = Stab[b, 2 * j]


@njit(inline="always")
def _noise_on(prm, Stab, noise_on):
    """Whether the steps' noise fields are generated: a constant amplitude decides by itself (zero:
    the slot stays zero), a table by ``noise_on`` (the engine: not zero everywhere)."""
    return noise_on if Stab.shape[1] > 0 else prm[P_SIGMA] != 0.0


@njit(cache=True)
def _member_chunk(b, Pb, histb, L, k0, n, alpha_row, prm, key, tau_steps, acc_on,
                  rec_stride, recV, recMu, rec_mu_on, out, wsb, events, vr, tr_steps, Dtab, Stab, noise_on, ou,
                  xoff, xw):
    """Advance member ``b`` by ``n`` steps (see lattice._member_chunk); ``wsb`` is its work space.
    Every ring value is written before it is read in a step, so the work space carries nothing from
    one chunk to the next (results do not depend on its contents). Per step, before the sweep: the
    stage parameters (D(t), sigma(t) where they are tables) and the step's noise field, white
    (:func:`.rng.fill_field`) then structured (:func:`.noise.structure_field`) where asked."""
    m = L * L
    V = Pb[S_V, :m].reshape((L, L))
    g = Pb[S_G, :m].reshape((L, L))
    Vp = Pb[S_VP, :m].reshape((L, L))
    mu = Pb[S_MU, :m].reshape((L, L))
    npb = Pb[S_NP, :m].reshape((L, L))
    cb = Pb[S_C, :m].reshape((L, L))
    gs = Pb[S_GAIN, :m].reshape((L, L))
    vref = Pb[S_VREF, :m].reshape((L, L))
    s1 = Pb[S_S1, :m].reshape((L, L))
    s2 = Pb[S_S2, :m].reshape((L, L))
    smu2 = Pb[S_SMU2, :m].reshape((L, L))
    LOC, R0, R1, R2, R3, RD = _rings(wsb, L)
    xi_flat = Pb[S_NOISE, :m]
    XI = xi_flat.reshape((L, L))  # the step's noise field
    ou_flat = Pb[S_OU, :m]
    tmp = np.empty(m if xw.shape[0] > 0 else 0)
    structured = ou.shape[0] > 0 or xw.shape[0] > 0
    gen = _noise_on(prm, Stab, noise_on)
    p3 = _stage_params(prm)
    p0 = p3[0]
    ph = p3[1]
    p1 = p3[2]
    Pf = Pb.reshape(Pb.shape[0] * Pb.shape[1])  # made here: a reshape inside a noalias kernel loses noalias
    for j in range(n):
        k = k0 + j
        if events:
            control_events(Pb, m, k, prm[P_DT], vr, tr_steps)
        _set_stage_params(p3, b, j, Dtab, Stab)
        if gen:
            fill_field(xi_flat, key, STREAM_PROCESS, k, 0, 1)
            if structured:
                structure_field(xi_flat, ou_flat, tmp, L, k, ou, xoff, xw)
        if _FIXED_L == 0 or tau_steps > 0.0:
            bad = _sweep_step(V, g, Vp, mu, npb, cb, gs, vref, s1, s2, smu2, histb,
                              R0, R1, R2, R3, LOC, RD, XI,
                              k, alpha_row[2 * j], alpha_row[2 * j + 1], alpha_row[2 * j + 2], p0, ph, p1,
                              tau_steps, acc_on)
        else:
            bad = _sweep_step_flat(Pf, V, R0, R1, R2, R3, LOC, k, alpha_row[2 * j], alpha_row[2 * j + 1],
                                   alpha_row[2 * j + 2], p0, ph, p1, acc_on, Pb.shape[1])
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
    Dtab = chunk.D
    Stab = chunk.sigma
    noise_on = run.noise_on
    ou = run.ou
    xoff = run.xoff
    xw = run.xw
    B = P.shape[0]
    for b in prange(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        out = np.zeros(2, dtype=np.int64)
        if _member_chunk(b, P[b], hist[b], L, k0, n, alpha_tab[b], prm, keys[b], tau_steps, acc_on,
                         rec_stride, recV, recMu, rec_mu_on, out, ws[b], run.events, run.ev_vr, run.ev_tr,
                         Dtab, Stab, noise_on, ou, xoff, xw):
            status[b] = STATUS_DIVERGED
            bad_step[b] = out[0]
            bad_site[b] = out[1]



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
    and its structure (:mod:`.noise`) in parallel parts, then the bands, then the rows they
    deferred. Band t holds rows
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
    Dtab = chunk.D
    Stab = chunk.sigma
    ou = run.ou
    xoff = run.xoff
    xw = run.xw
    B = P.shape[0]
    m = L * L
    G = nbands
    bads = np.full(G, -1, dtype=np.int64)
    gen = _noise_on(prm, Stab, run.noise_on)
    tmp = np.empty(m if xw.shape[0] > 0 else 0)
    p3 = _stage_params(prm)
    p0 = p3[0]
    ph = p3[1]
    p1 = p3[2]
    for b in range(B):
        if not active[b] or status[b] != STATUS_OK:
            continue
        Pb = P[b]
        histb = hist[b]
        key = keys[b]
        V, g, Vp, mu = _state(Pb, m, L, S_V, S_G, S_VP, S_MU)
        npb = Pb[S_NP, :m].reshape((L, L))
        cb = Pb[S_C, :m].reshape((L, L))
        gs = Pb[S_GAIN, :m].reshape((L, L))
        vref = Pb[S_VREF, :m].reshape((L, L))
        s1 = Pb[S_S1, :m].reshape((L, L))
        s2 = Pb[S_S2, :m].reshape((L, L))
        smu2 = Pb[S_SMU2, :m].reshape((L, L))
        xi_flat = Pb[S_NOISE, :m]
        XI = xi_flat.reshape((L, L))
        ou_flat = Pb[S_OU, :m]
        for j in range(n):
            k = k0 + j
            a0 = alpha_tab[b, 2 * j]
            ah = alpha_tab[b, 2 * j + 1]
            a1 = alpha_tab[b, 2 * j + 2]
            if run.events:
                control_events(Pb, m, k, prm[P_DT], run.ev_vr, run.ev_tr)
            _set_stage_params(p3, b, j, Dtab, Stab)
            if gen:
                for t in prange(G):
                    fill_field(xi_flat, key, STREAM_PROCESS, k, t, G)
                # the structure of kernels.noise in the same parts (rows of band t): each pass
                # reads the whole output of the one before, so the passes are separate loops
                if xw.shape[0] > 0:
                    for t in prange(G):
                        conv_x(xi_flat, tmp, L, xoff, xw, (t * L) // G, ((t + 1) * L) // G)
                    for t in prange(G):
                        conv_y(tmp, xi_flat, L, xoff, xw, (t * L) // G, ((t + 1) * L) // G)
                if ou.shape[0] > 0:
                    for t in prange(G):
                        ou_update(xi_flat, ou_flat, ou, k, ((t * L) // G) * L, (((t + 1) * L) // G) * L)
            for t in prange(G):
                LOC, R0, R1, R2, R3, RD = _rings(ws[t], L)
                bads[t] = _band_step(V, g, Vp, mu, D[t, 0], D[t, 1], D[t, 2], D[t, 3], npb, cb, gs, vref,
                                     s1, s2, smu2, histb, R0, R1, R2, R3, LOC, RD, XI,
                                     (t * L) // G, ((t + 1) * L) // G, k, a0, ah, a1, p0, ph, p1,
                                     tau_steps, acc_on)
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


def kernels_for(L: int, gain: bool = False):
    """``(advance_members, advance_rows)`` for lattice size ``L``: copies compiled with L fixed (see
    :data:`FIXED_L`) if L is listed there, else the generic kernels. Same expressions in the same
    order, so the same bits (tests/test_sweep.py). ``gain``: copies whose sites take the gain
    alpha s_i (``_GAIN``, see :mod:`._sweep_template`), for runs with gain sensitivities or
    release times (:class:`myometrium.params.ControlMapParams`); without, the gain is alpha and the
    sensitivity slot is never read."""
    L = int(L)
    fixed = L in FIXED_L
    if not fixed and not gain:
        return advance_members, advance_rows
    key = (L if fixed else 0, bool(gain))
    if key not in _BY_L:
        tag = (f"_L{L}" if fixed else "") + ("_gain" if gain else "")
        glob = {"_GAIN": 1 if gain else 0}
        if fixed:
            glob["_FIXED_L"] = L
        step = _copy(_sweep_step, f"_sweep_step{tag}", **glob)
        flat = _copy(_sweep_step_flat, f"_sweep_step_flat{tag}", **glob)
        chunk = _copy(_member_chunk, f"_member_chunk{tag}", _FIXED_L=L if fixed else 0, _sweep_step=step,
                      _sweep_step_flat=flat)
        members = _copy(advance_members, f"advance_members{tag}", _member_chunk=chunk)
        band = _copy(_band_step, f"_band_step{tag}", **glob)
        rows = _copy(advance_rows, f"advance_rows{tag}", _band_step=band)
        _BY_L[key] = (members, rows)
    return _BY_L[key]
