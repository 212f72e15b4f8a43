"""Compiled streaming labelling of wave clusters (private helper of
:mod:`myometrium.analysis.wave_clusters`).

One pass over each frame does, for every activity threshold of one member at once: the amplitude
(the causal running mean of the module above, or an amplitude given by the caller), the 4-neighbour
condition, and a Hoshen-Kopelman-style union-find in (t, y, x) with 6-connectivity.

Per frame
---------
1. ``amp[s]`` for every site s (flat index ``y * Lx + x``); with the neighbour condition,
   ``pmin[s]`` = the minimum of ``amp`` over s and its four periodic nearest neighbours, so that
   ``b_k[s] = pmin[s] > th_k`` for every threshold (``amp[s] > th`` for all five points if and
   only if their minimum is; a NaN amplitude is stored as -1, inactive at every threshold >= 0,
   as ``NaN > th`` is False). The sites with ``pmin > min(th)`` are listed once (activity is sparse:
   0.02-0.4 % of site-time near the boundary), and each threshold walks that list only.
2. The nodes of a union-find are the clusters still open after the previous frame (ids
   ``0 .. m-1``) and the active sites of this frame (``m + i``). Every active site is joined to its
   left and upper active neighbours (periodic when asked: each undirected edge once, the wrap-around
   edges included) and to the open cluster that held the same site in the previous frame.
3. The components holding a site of this frame are this frame's open clusters, renumbered
   ``0 .. m'-1``: size = their sites plus the sizes of the open clusters they absorb, first frame
   = the earliest of those, covered rows and columns = the union (bit words). An open cluster that
   no site of this frame joined is final: its record (size, first frame, last frame = the previous
   frame, spans) goes to the output buffer.

Memory is one frame of amplitudes, one frame of open-cluster ids per threshold and two sets of
open-cluster records (this frame's and the previous one's), whatever the run length; the output
buffer is drained by the caller (:func:`advance` stops before a frame whose finalised clusters
might not fit). Integer work only past the amplitude, so the results are exact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["LabelState", "advance", "flush", "new_state"]

# columns of LabelState.cnt (one row per threshold)
N_OPEN, N_PREV, PARITY, ACTIVE, N_OUT, FRAMES = range(6)
# entries of LabelState.cfg
LY, LX, NEIGHBOURS, PERIODIC, NWY = range(5)
# columns of LabelState.out
OUT_SIZE, OUT_T0, OUT_T1, OUT_SPANS = range(4)


class LabelState(NamedTuple):
    """Everything the compiled labeller keeps between frames (one member, T thresholds).

    ``cfg`` int64 (5,): Ly, Lx, neighbour condition, periodic adjacency, words of the row bit set;
    ``ths`` float64 (T,); ``full`` uint64 (nw,): the row and column words with every bit set;
    ``cnt`` int64 (T, 6): open clusters, active sites of the last frame, which half of the
    double-buffered records is current, active points so far, records in ``out``, frames labelled;
    ``ids`` int64 (T, S): open-cluster id of each site of the last frame (-1: inactive);
    ``sites`` int64 (T, S): the last frame's active sites; ``csize``/``ct0`` int64 (T, 2, S) and
    ``ccov`` uint64 (T, 2, S, nw): size, first frame and covered rows | columns of the open
    clusters; ``out`` int64 (T, cap, 4): finalised (size, first, last, spans); the rest is
    per-frame work space (``parent``, ``root`` (2S), ``node``, ``cur``, ``gid``, ``amp``,
    ``pmin``, ``cand`` (S)); ``yof``, ``xof`` (S): row and column of each site (a table lookup
    instead of an integer division per site and threshold). The per-site index arrays are int32
    (S <= 2^30 is checked), so that a frame's work space stays in the first-level caches at L = 64.
    """

    cfg: np.ndarray
    ths: np.ndarray
    full: np.ndarray
    cnt: np.ndarray
    ids: np.ndarray
    sites: np.ndarray
    csize: np.ndarray
    ct0: np.ndarray
    ccov: np.ndarray
    out: np.ndarray
    parent: np.ndarray
    root: np.ndarray
    node: np.ndarray
    cur: np.ndarray
    gid: np.ndarray
    amp: np.ndarray
    pmin: np.ndarray
    cand: np.ndarray
    yof: np.ndarray
    xof: np.ndarray


def _words(n: int) -> int:
    return (n + 63) // 64


def _full_words(n: int) -> list[int]:
    w = [(1 << 64) - 1] * _words(n)
    if n % 64:
        w[-1] = (1 << (n % 64)) - 1
    return w


def new_state(Ly: int, Lx: int, thresholds, neighbours: bool, periodic: bool, capacity: int = 0) -> LabelState:
    """A fresh :class:`LabelState`; ``capacity`` records per threshold in ``out`` (at least
    ``2 Ly Lx``, so that a drained buffer always takes one frame's finalised clusters)."""
    S = Ly * Lx
    if 2 * S >= 2**31:
        raise ValueError(f"lattice of {S} sites: at most 2^30 sites per frame")
    T = len(thresholds)
    nw = _words(Ly) + _words(Lx)
    cap = max(int(capacity), 2 * S, 1024)
    return LabelState(
        cfg=np.array([Ly, Lx, int(bool(neighbours)), int(bool(periodic)), _words(Ly)], dtype=np.int64),
        ths=np.asarray(thresholds, dtype=np.float64).copy(),
        full=np.array(_full_words(Ly) + _full_words(Lx), dtype=np.uint64),
        cnt=np.zeros((T, 6), dtype=np.int64),
        ids=np.full((T, S), -1, dtype=np.int32),
        sites=np.zeros((T, S), dtype=np.int32),
        csize=np.zeros((T, 2, S), dtype=np.int64),
        ct0=np.zeros((T, 2, S), dtype=np.int64),
        ccov=np.zeros((T, 2, S, nw), dtype=np.uint64),
        out=np.zeros((T, cap, 4), dtype=np.int64),
        parent=np.zeros(2 * S, dtype=np.int32),
        root=np.full(2 * S, -1, dtype=np.int32),
        node=np.full(S, -1, dtype=np.int32),
        cur=np.zeros(S, dtype=np.int32),
        gid=np.zeros(S, dtype=np.int32),
        amp=np.zeros(S, dtype=np.float64),
        pmin=np.zeros(S, dtype=np.float64),
        cand=np.zeros(S, dtype=np.int32),
        yof=np.repeat(np.arange(Ly, dtype=np.int32), Lx),
        xof=np.tile(np.arange(Lx, dtype=np.int32), Ly),
    )


@njit(cache=True, nogil=True)
def _find(parent, a):  # pragma: no cover - compiled
    # path halving: every find shortens the path it walks, so the trees stay shallow
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, nogil=True)
def _union(parent, a, b):  # pragma: no cover - compiled
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
    elif rb < ra:
        parent[ra] = rb


@njit(cache=True, nogil=True)
def _spans(full, cov, nwy):  # pragma: no cover - compiled
    """1 if the covered rows (words ``< nwy``) or the covered columns are all set."""
    rows = True
    for w in range(nwy):
        if cov[w] != full[w]:
            rows = False
            break
    if rows:
        return 1
    for w in range(nwy, full.size):
        if cov[w] != full[w]:
            return 0
    return 1


@njit(cache=True, nogil=True)
def _pmin_row(amp, pmin, y, Ly, Lx):  # pragma: no cover - compiled
    """``pmin`` of row ``y``: the minimum of ``amp`` over each site and its four periodic nearest
    neighbours (module docstring, step 1). ``amp`` holds no NaN (:func:`advance` maps NaN to
    -1), so plain minima do; row slices and a nested min, so that the interior of a row compiles
    to vector code. The neighbour condition is periodic always (``np.roll`` in
    ``neighbour_condition``), whatever the adjacency of the clusters."""
    r = y * Lx
    ru = (y - 1 if y > 0 else Ly - 1) * Lx
    rd = (y + 1 if y < Ly - 1 else 0) * Lx
    row = amp[r : r + Lx]
    up = amp[ru : ru + Lx]
    dn = amp[rd : rd + Lx]
    out = pmin[r : r + Lx]
    for x in range(1, Lx - 1):
        out[x] = min(min(min(row[x], up[x]), min(dn[x], row[x - 1])), row[x + 1])
    for x in (0, Lx - 1):
        xl = x - 1 if x > 0 else Lx - 1
        xr = x + 1 if x < Lx - 1 else 0
        out[x] = min(min(min(row[x], up[x]), min(dn[x], row[xl])), row[xr])


@njit(cache=True, nogil=True)
def _candidates(st):  # pragma: no cover - compiled
    """The sites with ``pmin`` above the lowest threshold, in raster order (the order
    :func:`_label_frame` relies on); returns their number."""
    pmin = st.pmin
    cand = st.cand
    lo = st.ths[0]
    for j in range(1, st.ths.size):
        lo = min(lo, st.ths[j])
    nc = 0
    for s in range(pmin.size):
        if pmin[s] > lo:
            cand[nc] = s
            nc += 1
    return nc


@njit(cache=True, nogil=True)
def _label_frame(st, j, nc):  # pragma: no cover - compiled
    """Steps 2-3 of the module docstring for threshold ``j`` (the frame's ``pmin`` and candidate
    list are ready)."""
    Ly = st.cfg[LY]
    Lx = st.cfg[LX]
    periodic = st.cfg[PERIODIC] != 0
    nwy = st.cfg[NWY]
    nw = st.full.size
    th = st.ths[j]
    cnt = st.cnt
    t = cnt[j, FRAMES]
    m = cnt[j, N_OPEN]
    p = cnt[j, PARITY]
    q = 1 - p
    ids = st.ids[j]
    parent = st.parent
    root = st.root
    node = st.node
    cur = st.cur
    gid = st.gid
    pmin = st.pmin
    cand = st.cand
    one = np.uint64(1)

    n = 0
    for i in range(nc):
        s = cand[i]
        if pmin[s] > th:
            cur[n] = s
            node[s] = m + n
            n += 1
    for a in range(m + n):
        parent[a] = a
    for i in range(n):
        s = cur[i]
        a = m + i
        y = st.yof[s]
        x = st.xof[s]
        nb = -1
        if x > 0:
            nb = s - 1
        elif periodic and Lx > 1:
            nb = s + Lx - 1
        if nb >= 0 and node[nb] >= 0:
            if x > 0 and x < Lx - 1 and y < Ly - 1:
                # no wrap-around edge reaches this site from an earlier one, so a is still a tree
                # of its own: hang it on the neighbour's root
                parent[a] = _find(parent, node[nb])
            else:
                _union(parent, a, node[nb])
        nb = -1
        if y > 0:
            nb = s - Lx
        elif periodic and Ly > 1:
            nb = s + (Ly - 1) * Lx
        if nb >= 0 and node[nb] >= 0:
            _union(parent, a, node[nb])
        if ids[s] >= 0:
            _union(parent, a, ids[s])

    size_new = st.csize[j, q]
    t0_new = st.ct0[j, q]
    cov_new = st.ccov[j, q]
    mq = 0
    for i in range(n):
        s = cur[i]
        r = _find(parent, m + i)
        g = root[r]
        if g < 0:
            g = mq
            mq += 1
            root[r] = g
            size_new[g] = 0
            t0_new[g] = t
            for w in range(nw):
                cov_new[g, w] = np.uint64(0)
        gid[i] = g
        size_new[g] += 1
        y = st.yof[s]
        x = st.xof[s]
        cov_new[g, y >> 6] |= one << np.uint64(y & 63)
        cov_new[g, nwy + (x >> 6)] |= one << np.uint64(x & 63)

    size_old = st.csize[j, p]
    t0_old = st.ct0[j, p]
    cov_old = st.ccov[j, p]
    out = st.out[j]
    for a in range(m):
        g = root[_find(parent, a)]
        if g < 0:  # joined by no site of this frame: final, last seen in the previous frame
            o = cnt[j, N_OUT]
            out[o, OUT_SIZE] = size_old[a]
            out[o, OUT_T0] = t0_old[a]
            out[o, OUT_T1] = t - 1
            out[o, OUT_SPANS] = _spans(st.full, cov_old[a], nwy)
            cnt[j, N_OUT] = o + 1
        else:
            size_new[g] += size_old[a]
            t0_new[g] = min(t0_new[g], t0_old[a])
            for w in range(nw):
                cov_new[g, w] |= cov_old[a, w]

    for a in range(m + n):
        root[a] = -1
    prev = st.sites[j]
    for i in range(cnt[j, N_PREV]):
        ids[prev[i]] = -1
    for i in range(n):
        s = cur[i]
        ids[s] = gid[i]
        node[s] = -1
        prev[i] = s
    cnt[j, N_PREV] = n
    cnt[j, N_OPEN] = mq
    cnt[j, PARITY] = q
    cnt[j, ACTIVE] += n
    cnt[j, FRAMES] = t + 1


@njit(cache=True, nogil=True)
def advance(st, src, is_field, mean, weight, skip):  # pragma: no cover - compiled
    """Consume frames ``src`` (n, Ly, Lx) in order; returns how many were consumed.

    ``is_field``: ``src`` is the recorded field V and the amplitude is ``|V_k - m|`` with the
    running mean ``mean`` (Ly, Lx) updated in place as ``m += w (V_k - m)`` (the arithmetic of
    :func:`myometrium.analysis.wave_clusters.ema_amplitude`, operation for operation, so the
    amplitudes are the same bits); otherwise ``src`` is the amplitude itself (``mean`` unused).
    Frames ``k < skip`` only update the running mean. Stops early (returns k) before a labelled
    frame whose finalised clusters might not fit in ``out``: drain it and call again with the rest.
    """
    n = src.shape[0]
    Ly = st.cfg[LY]
    Lx = st.cfg[LX]
    T = st.ths.size
    cap = st.out.shape[1]
    amp = st.amp
    pmin = st.pmin
    neighbours = st.cfg[NEIGHBOURS] != 0
    for k in range(n):
        if k >= skip:
            for j in range(T):
                if cap - st.cnt[j, N_OUT] < st.cnt[j, N_OPEN]:
                    return k
        # a NaN amplitude is stored as -1: inactive at every threshold (>= 0), as NaN > th is
        # False, and the neighbour minimum needs no NaN test
        label = k >= skip
        if is_field:
            # pmin of row y - 1 right after amp of row y, while both are in the first-level cache
            for y in range(Ly):
                for x in range(Lx):
                    d = src[k, y, x] - mean[y, x]
                    a = abs(d)
                    amp[y * Lx + x] = -1.0 if math.isnan(a) else a
                    mean[y, x] += d * weight
                if label and neighbours and y >= 2:
                    _pmin_row(amp, pmin, y - 1, Ly, Lx)
            if label and neighbours:
                _pmin_row(amp, pmin, Ly - 1, Ly, Lx)
                _pmin_row(amp, pmin, 0, Ly, Lx)
        elif label:
            for y in range(Ly):
                for x in range(Lx):
                    a = src[k, y, x]
                    amp[y * Lx + x] = -1.0 if math.isnan(a) else a
            if neighbours:
                for y in range(Ly):
                    _pmin_row(amp, pmin, y, Ly, Lx)
        if not label:
            continue
        if not neighbours:
            pmin[:] = amp
        nc = _candidates(st)
        for j in range(T):
            _label_frame(st, j, nc)
    return n


@njit(cache=True, nogil=True)
def flush(st):  # pragma: no cover - compiled
    """Finalise every open cluster (last frame = the last frame labelled) and clear the open state.
    Needs room in ``out`` for the open clusters (drain it first)."""
    nwy = st.cfg[NWY]
    for j in range(st.ths.size):
        cnt = st.cnt
        p = cnt[j, PARITY]
        t1 = cnt[j, FRAMES] - 1
        out = st.out[j]
        for a in range(cnt[j, N_OPEN]):
            o = cnt[j, N_OUT]
            out[o, OUT_SIZE] = st.csize[j, p, a]
            out[o, OUT_T0] = st.ct0[j, p, a]
            out[o, OUT_T1] = t1
            out[o, OUT_SPANS] = _spans(st.full, st.ccov[j, p, a], nwy)
            cnt[j, N_OUT] = o + 1
        ids = st.ids[j]
        for i in range(cnt[j, N_PREV]):
            ids[st.sites[j, i]] = -1
        cnt[j, N_OPEN] = 0
        cnt[j, N_PREV] = 0
