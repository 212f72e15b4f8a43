"""Noise-driven wave clusters: connected components of the activity field in (x, y, t).

Following the paper's Sec. 3.1 (after Sakaguchi 2024), a site-time point (i, t) is *active*,
``b_i(t) = 1``, when the instantaneous amplitude of site i exceeds a threshold **and** the amplitudes
of its four nearest neighbours (periodic lattice) exceed it too at the same step; the neighbour
condition removes single-site flickers caused by the noise. A *wave cluster* is a connected
component of ``b`` in the space-time volume with nearest-neighbour adjacency in x, y and t
(6-connectivity, periodic in x and y), and its size ``C`` is its number of site-time points.

Amplitude
---------
The paper says "instantaneous amplitude" without defining it. We use the deviation of V from a
causal exponential running mean,

    a_i(t_k) = | V_i(t_k) - m_i(t_{k-1}) |,   m_i(t_k) = m_i(t_{k-1}) + w (V_i(t_k) - m_i(t_{k-1})),

with ``w = 1 - exp(-dt_rec / T_m)`` (``dt_rec``: time between recorded frames). Why this choice:

* near the controlled fixed point the running mean sits on the site's own V* (which differs from
  site to site through n_p and the control), so the amplitude measures departures from *that* site's
  rest state, and a coherent noise-driven excursion (amplitude 0.05-0.2 near the boundary, ~0.7
  for a full oscillation) stands out against the noise floor (std of V about 0.02 at sigma = 0.05);
* it is causal and needs one L x L array of memory, so it streams over a run of any length, and it
  follows slow drifts (transients, a slowly ramped alpha) that a frozen baseline would not;
* ``T_m`` (default :data:`DEFAULT_TAU_MEAN` = 200 time units) is long compared with one excursion
  (~10-30 time units), so an excursion moves the mean by < 15 % of its height, and short compared
  with the equilibration (>= 400 time units in every profile), so the mean has forgotten its initial
  value (it is started at the first recorded frame) by the time clusters are counted. Measured at
  L = 32, n_c = 0.4, threshold 0.05: T_m = 50, 200 and a frozen warm-up mean give tail exponents
  2.19, 2.17, 2.28 -- the choice moves alpha by about the spread between thresholds 0.05 and 0.06.

The alternative ``|V - V*|`` with V* the site's mean over a warm-up window is available with
``tau_mean=None`` (the mean over the recorded frames before ``start``).

Streaming labelling
-------------------
Two implementations give the same clusters (sizes, spans, first and last frames), finalised at the
same pushes:

* :class:`ThresholdLabeller` (the default of :class:`WaveClusterObserver`, ``labeller="compiled"``)
  and its binary-volume face :class:`CompiledClusterLabeller`: compiled
  (:mod:`myometrium.kernels.clusters`), frame by frame, for every threshold of a member in one
  pass over the frame -- running mean and amplitude, the neighbour condition as the minimum of the
  amplitude over the five-point stencil, then a Hoshen-Kopelman-style union-find joining the
  frame's active sites to each other and to the clusters still open from the previous frame. A
  cluster is final as soon as no site of the current frame joins it; memory is a few L x L
  arrays per threshold plus the open clusters.
* :class:`StreamingClusterLabeller` (``labeller="scipy"``, the reference): labels each chunk of
  time with :func:`scipy.ndimage.label` (3-D, 6-connectivity) and merges labels across the periodic
  edges and across the boundary with the previous chunk through
  :func:`scipy.sparse.csgraph.connected_components` on the label-equivalence graph. A cluster is
  finalised as soon as it no longer touches the last time slice of the current chunk, so memory is
  one chunk plus one L x L slice of open labels, whatever the run length.

At L = 64 with Fig. 2d's five thresholds the compiled observer is 7 (oscillating, 8 % of
site-time active) to 18 (avalanches, 0.2 % active) times faster than the scipy one, and adds
0.5-1.1 times the kernel's time to a Fig. 2d task (``benchmarks/wave_clusters.py``, BENCHMARKS.md).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2d; H. Sakaguchi (2024), noise-induced waves in
excitable media (the cluster definition); J. Hoshen and R. Kopelman (1976), Phys. Rev. B 14, 3438
(cluster labelling with an equivalence forest).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import xarray as xr
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..errors import ParameterError
from ..observers import AbstractObserver, RunInfo
from ..validate import finite_real, int_at_least

__all__ = [
    "DEFAULT_TAU_MEAN",
    "DEFAULT_THRESHOLD",
    "LABELLERS",
    "STRUCTURE",
    "CompiledClusterLabeller",
    "StreamingClusterLabeller",
    "ThresholdLabeller",
    "WaveClusterObserver",
    "activity_volume",
    "cluster_sizes_from",
    "ema_amplitude",
    "label_cluster_sizes",
    "neighbour_condition",
    "wave_cluster_sizes",
]

#: Default activity threshold on the amplitude |V - running mean|. At sigma = 0.05 just above the
#: phase boundary (D = 1, alpha = alpha_c + 0.01, L = 32) the amplitude has median 0.017 and 99.9 %
#: quantile ~0.1: the noise drives small quasi-cycles, not full excitations. 0.05 (~2.5 noise std,
#: top ~1 % of site-steps) is "small" as the paper asks, and with the 4-neighbour condition the
#: active fraction of site-time is 0.02-0.4 %, far below 3-D percolation, so clusters stay finite.
#: Fig. 2d scans 0.03-0.08 around it.
DEFAULT_THRESHOLD = 0.05

#: Default time constant T_m (model time units) of the running mean (see module docstring).
DEFAULT_TAU_MEAN = 200.0

#: 6-connectivity in (t, y, x): nearest neighbours in space and time only.
STRUCTURE = ndimage.generate_binary_structure(3, 1)


def neighbour_condition(above: np.ndarray) -> np.ndarray:
    """``b = above & (all four periodic nearest neighbours above)`` over the last two axes.

    Parameters
    ----------
    above : bool array (..., y, x)
        Sites whose amplitude exceeds the threshold.

    Returns
    -------
    bool array of the same shape.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 ("all its nearest neighbours are also above threshold").
    """
    a = np.asarray(above, dtype=bool)
    if a.ndim < 2:
        raise ParameterError("above", "an array with at least 2 (y, x) axes", a.shape)
    b = a.copy()
    for ax in (-2, -1):
        b &= np.roll(a, 1, axis=ax)
        b &= np.roll(a, -1, axis=ax)
    return b


def _ema_weight(tau_mean: float, dt_rec: float) -> float:
    return float(-np.expm1(-dt_rec / tau_mean))


def ema_amplitude(V: np.ndarray, m_prev: np.ndarray, weight: float) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude ``|V_k - m_{k-1}|`` along axis 0 and the updated running mean.

    Parameters
    ----------
    V : array (n, ...)
        Frames in time order.
    m_prev : array (...)
        Running mean before the first frame.
    weight : float
        ``w = 1 - exp(-dt_rec / T_m)`` in ``m_k = m_{k-1} + w (V_k - m_{k-1})``.

    Returns
    -------
    amplitude : array (n, ...)
    m_last : array (...), the running mean after the last frame.
    """
    V = np.asarray(V, dtype=float)
    m = np.array(m_prev, dtype=float, copy=True)
    out = np.empty_like(V)
    d = np.empty_like(m)
    # a frame-by-frame loop of in-place array operations: ~6x faster than scipy.signal.lfilter
    # along a non-contiguous time axis, and it is the recursion written out
    for k in range(V.shape[0]):
        np.subtract(V[k], m, out=d)
        np.abs(d, out=out[k])
        d *= weight
        m += d
    return out, m


class _ClusterRecords:
    """Finalised clusters of one streamed volume: sizes, spans, first and last frames (shared by
    :class:`StreamingClusterLabeller` and :class:`CompiledClusterLabeller`)."""

    def __init__(self, shape: Sequence[int]):
        if len(shape) != 2 or any(int(s) < 1 for s in shape):
            raise ParameterError("shape", "(Ly, Lx) with both >= 1", tuple(shape))
        self.shape = (int(shape[0]), int(shape[1]))
        self.sizes: list[np.ndarray] = []
        self.spans: list[np.ndarray] = []
        self.first_frame: list[np.ndarray] = []
        self.last_frame: list[np.ndarray] = []
        self.active_points = 0
        self.frames = 0

    def all_sizes(self) -> np.ndarray:
        """Sizes of every finalised cluster so far (int64)."""
        return np.concatenate(self.sizes) if self.sizes else np.zeros(0, dtype=np.int64)

    def all_extents(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(spans, first_frame, last_frame)`` of every finalised cluster, in the order of
        :meth:`all_sizes`: whether it spans the lattice (:class:`StreamingClusterLabeller`) and its
        first and last frame (0 = the first frame pushed)."""
        if not self.sizes:
            return np.zeros(0, dtype=bool), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        return np.concatenate(self.spans), np.concatenate(self.first_frame), np.concatenate(self.last_frame)

    def giant(self) -> np.ndarray:
        """Which finalised clusters are not avalanches, in the order of :meth:`all_sizes`: those
        spanning the lattice, and those lasting the whole window (from the first frame pushed to
        the last), the trace of a realisation that still oscillates. The window test is meant for
        after :meth:`flush`.

        References
        ----------
        Ferro, Somazzi & Sornette, Fig. 2d (the avalanche population whose tail is fitted).
        """
        spans, t0, t1 = self.all_extents()
        return spans | ((t0 == 0) & (t1 == self.frames - 1))


class StreamingClusterLabeller(_ClusterRecords):
    """Connected components of a binary (t, y, x) volume fed chunk by chunk along t.

    Parameters
    ----------
    shape : (Ly, Lx)
        Spatial shape of every frame.
    periodic : bool
        Wrap-around adjacency in y and x (the lattice of Eq. 1 is periodic).

    Notes
    -----
    Each pushed chunk is labelled with ``scipy.ndimage.label`` (6-connectivity). The nodes of a
    label-equivalence graph are the clusters still open from the previous chunk and the new local
    labels; its edges join labels facing each other across the periodic edges of the chunk and
    open clusters to the labels of the chunk's first slice that touch them in time. Components of
    that graph (``scipy.sparse.csgraph.connected_components``) are the merged clusters; those that
    reach the chunk's last slice stay open, the others are final.

    Besides its size, every finalised cluster records its time span (first and last frame, counted
    from the first frame pushed) and whether it *spans the lattice*: whether its sites, projected on
    the x axis (or on the y axis), cover all ``Lx`` columns (all ``Ly`` rows). The lattice is
    periodic, so it has no edges a cluster could touch; covering every column is the periodic
    counterpart of touching both opposite edges (a cluster that wraps around the torus covers every
    column, and so does a wave that has crossed the whole lattice without closing on itself): its
    size is then bounded by the lattice and not by its own dynamics. Coverage is taken over the
    cluster's whole life, and joined across chunks and periodic edges like the sizes.

    Attributes
    ----------
    sizes : list of int arrays
        Sizes of the finalised clusters, in order of finalisation (see :meth:`all_sizes`).
    spans, first_frame, last_frame : lists of arrays
        The same clusters' spanning flag and first and last frames (see :meth:`all_extents`).
    active_points : int
        Total number of active site-time points pushed (equals the sum of all sizes after
        :meth:`flush`).
    """

    def __init__(self, shape: Sequence[int], periodic: bool = True):
        super().__init__(shape)
        self.periodic = bool(periodic)
        self._last = np.zeros(self.shape, dtype=np.int64)  # open ids 1..m on the last slice, 0 none
        self._open = np.zeros(0, dtype=np.int64)  # size of open cluster j+1
        self._open_t0 = np.zeros(0, dtype=np.int64)  # its first frame
        self._open_cov = np.zeros((0, self.shape[0] + self.shape[1]), dtype=bool)  # rows | columns covered

    @property
    def n_open(self) -> int:
        return int(self._open.size)

    def push(self, b: np.ndarray) -> np.ndarray:
        """Add frames ``b`` (n, Ly, Lx) bool; returns the sizes finalised by this chunk."""
        b = np.asarray(b, dtype=bool)
        if b.ndim != 3 or b.shape[1:] != self.shape:
            raise ParameterError("b", f"a bool array (n, {self.shape[0]}, {self.shape[1]})", b.shape)
        if b.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        f0 = self.frames  # global index of this chunk's first frame
        self.frames += b.shape[0]
        lab, k = ndimage.label(b, structure=STRUCTURE)
        m = self._open.size
        local = np.bincount(lab.ravel(), minlength=k + 1)[1:]
        self.active_points += int(local.sum())
        Ly = self.shape[0]
        tt, yy, xx = np.nonzero(lab)
        ll = lab[tt, yy, xx] - 1
        cov_local = np.zeros((k, Ly + self.shape[1]), dtype=bool)
        cov_local[ll, yy] = True
        cov_local[ll, Ly + xx] = True
        t0_local = np.full(k, np.iinfo(np.int64).max, dtype=np.int64)
        t1_local = np.full(k, -1, dtype=np.int64)
        np.minimum.at(t0_local, ll, tt + f0)
        np.maximum.at(t1_local, ll, tt + f0)

        ii: list[np.ndarray] = []
        jj: list[np.ndarray] = []
        if self.periodic:
            for lo, hi in ((lab[:, 0, :], lab[:, -1, :]), (lab[:, :, 0], lab[:, :, -1])):
                both = (lo > 0) & (hi > 0)
                ii.append(lo[both] - 1 + m)
                jj.append(hi[both] - 1 + m)
        if m:
            both = (self._last > 0) & (lab[0] > 0)
            ii.append(self._last[both] - 1)
            jj.append(lab[0][both] - 1 + m)
        n_nodes = m + k
        weights = np.concatenate([self._open, local]).astype(np.float64)
        if n_nodes == 0:
            self._last[:] = 0
            return np.zeros(0, dtype=np.int64)
        i = np.concatenate(ii) if ii else np.zeros(0, dtype=np.int64)
        j = np.concatenate(jj) if jj else np.zeros(0, dtype=np.int64)
        graph = coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n_nodes, n_nodes)).tocsr()
        n_comp, comp = connected_components(graph, directed=False)
        total = np.rint(np.bincount(comp, weights=weights, minlength=n_comp)).astype(np.int64)
        t0 = np.full(n_comp, np.iinfo(np.int64).max, dtype=np.int64)
        t1 = np.full(n_comp, -1, dtype=np.int64)
        np.minimum.at(t0, comp, np.concatenate([self._open_t0, t0_local]))
        np.maximum.at(t1, comp, np.concatenate([np.full(m, f0 - 1, dtype=np.int64), t1_local]))
        member = coo_matrix((np.ones(n_nodes, dtype=np.int32), (comp, np.arange(n_nodes))),
                            shape=(n_comp, n_nodes)).tocsr()
        cov = (member @ np.concatenate([self._open_cov, cov_local]).astype(np.int32)) > 0

        last = lab[-1]
        on_last = last > 0
        last_comp = comp[last[on_last] - 1 + m]
        still_open = np.zeros(n_comp, dtype=bool)
        still_open[last_comp] = True
        done = total[~still_open]
        self._finalise(done, cov[~still_open], t0[~still_open], t1[~still_open])
        new_id = np.cumsum(still_open)  # component -> 1..m' for the open ones
        self._last = np.zeros(self.shape, dtype=np.int64)
        self._last[on_last] = new_id[last_comp]
        self._open = total[still_open]
        self._open_t0 = t0[still_open]
        self._open_cov = cov[still_open]
        return done

    def _finalise(self, sizes: np.ndarray, cov: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> None:
        Ly = self.shape[0]
        self.sizes.append(sizes)
        self.spans.append(cov[:, :Ly].all(axis=1) | cov[:, Ly:].all(axis=1))
        self.first_frame.append(t0)
        self.last_frame.append(t1)

    def flush(self) -> np.ndarray:
        """Finalise the clusters still open (end of the run); returns their sizes."""
        done = self._open.copy()
        self._finalise(done, self._open_cov, self._open_t0, np.full(done.size, self.frames - 1, dtype=np.int64))
        self._open = np.zeros(0, dtype=np.int64)
        self._open_t0 = np.zeros(0, dtype=np.int64)
        self._open_cov = np.zeros((0, self._open_cov.shape[1]), dtype=bool)
        self._last[:] = 0
        return done


class ThresholdLabeller:
    """Compiled streaming wave clusters of one member at several activity thresholds in one pass.

    Parameters
    ----------
    shape : (Ly, Lx)
        Spatial shape of every frame.
    thresholds : sequence of float
        Activity thresholds on the amplitude.
    neighbours : bool
        Apply the 4-neighbour condition (periodic, as :func:`neighbour_condition`).
    periodic : bool
        Wrap-around adjacency of the clusters in y and x.

    Notes
    -----
    Frame by frame, a Hoshen-Kopelman-style union-find in (t, y, x) with 6-connectivity
    (:mod:`myometrium.kernels.clusters`): the open clusters of the previous frame and the active
    sites of the current one are joined, the clusters that no site of the current frame touches
    are final. Memory is a few L x L arrays per threshold plus the open clusters, whatever the run
    length. ``records[k]`` holds threshold k's finalised clusters with the interface of
    :class:`StreamingClusterLabeller` (``all_sizes``, ``all_extents``, ``giant``,
    ``active_points``, ``frames``); they are the same clusters, finalised at the same frames.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2d; J. Hoshen and R. Kopelman (1976), Phys. Rev.
    B 14, 3438 (cluster labelling with an equivalence forest).
    """

    def __init__(self, shape: Sequence[int], thresholds: Sequence[float], *, neighbours: bool = True,
                 periodic: bool = True):
        from ..kernels import clusters as kc

        self.records = [_ClusterRecords(shape) for _ in thresholds]
        if not self.records:
            raise ParameterError("thresholds", "at least one value", thresholds)
        self.shape = self.records[0].shape
        self.thresholds = tuple(_check_threshold(t) for t in thresholds)
        self._kc = kc
        self._st = kc.new_state(self.shape[0], self.shape[1], self.thresholds, neighbours, periodic)
        self._dummy = np.zeros((1, 1))

    @property
    def n_open(self) -> np.ndarray:
        """Open clusters per threshold."""
        return self._st.cnt[:, self._kc.N_OPEN].copy()

    def _check(self, a: np.ndarray, name: str) -> np.ndarray:
        if a.ndim != 3 or a.shape[1:] != self.shape:
            raise ParameterError(name, f"an array (n, {self.shape[0]}, {self.shape[1]})", a.shape)
        return a

    def _drain(self) -> None:
        kc, st = self._kc, self._st
        for k, rec in enumerate(self.records):
            n = int(st.cnt[k, kc.N_OUT])
            if n:
                o = st.out[k, :n]
                rec.sizes.append(o[:, kc.OUT_SIZE].copy())
                rec.spans.append(o[:, kc.OUT_SPANS] != 0)
                rec.first_frame.append(o[:, kc.OUT_T0].copy())
                rec.last_frame.append(o[:, kc.OUT_T1].copy())
                st.cnt[k, kc.N_OUT] = 0
            rec.active_points = int(st.cnt[k, kc.ACTIVE])
            rec.frames = int(st.cnt[k, kc.FRAMES])

    def _run(self, src: np.ndarray, is_field: bool, mean: np.ndarray, weight: float, skip: int) -> None:
        k = 0
        n = src.shape[0]
        while k < n:
            k += int(self._kc.advance(self._st, src[k:], is_field, mean, weight, max(skip - k, 0)))
            self._drain()

    def push_amplitude(self, amp: np.ndarray) -> None:
        """Add frames of amplitude ``amp`` (n, Ly, Lx)."""
        a = self._check(np.ascontiguousarray(amp, dtype=np.float64), "amp")
        self._run(a, False, self._dummy, 0.0, 0)

    def push_field(self, V: np.ndarray, mean: np.ndarray, weight: float, skip: int = 0) -> None:
        """Add frames of the field ``V`` (n, Ly, Lx), amplitude ``|V_k - m_{k-1}|`` against the
        running mean ``mean`` (Ly, Lx, float64 C-contiguous, updated in place as
        :func:`ema_amplitude` does, to the same bits); frames ``k < skip`` only update the mean."""
        v = self._check(np.ascontiguousarray(V, dtype=np.float64), "V")
        if mean.shape != self.shape or mean.dtype != np.float64 or not mean.flags.c_contiguous:
            raise ParameterError("mean", f"a C-contiguous float64 array {self.shape}", mean.shape)
        self._run(v, True, mean, float(weight), int(skip))

    def flush(self) -> None:
        """Finalise the clusters still open (end of the run)."""
        self._drain()
        self._kc.flush(self._st)
        self._drain()


class CompiledClusterLabeller(_ClusterRecords):
    """Connected components of a binary (t, y, x) volume fed chunk by chunk along t, compiled.

    The same interface and the same results as :class:`StreamingClusterLabeller` (sizes, spans,
    first and last frames, finalised by the same pushes), computed frame by frame by the
    union-find of :class:`ThresholdLabeller` (a binary frame is its own amplitude, threshold 1/2,
    no neighbour condition).

    Parameters
    ----------
    shape : (Ly, Lx)
        Spatial shape of every frame.
    periodic : bool
        Wrap-around adjacency in y and x.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 (wave-cluster size C).
    """

    def __init__(self, shape: Sequence[int], periodic: bool = True):
        super().__init__(shape)
        self.periodic = bool(periodic)
        self._lab = ThresholdLabeller(self.shape, (0.5,), neighbours=False, periodic=self.periodic)
        rec = self._lab.records[0]
        # one record object: the labeller's lists are this object's lists
        self.sizes, self.spans, self.first_frame, self.last_frame = rec.sizes, rec.spans, rec.first_frame, rec.last_frame

    @property
    def n_open(self) -> int:
        return int(self._lab.n_open[0])

    def _sync(self, n0: int) -> np.ndarray:
        rec = self._lab.records[0]
        self.active_points, self.frames = rec.active_points, rec.frames
        new = self.sizes[n0:]
        return np.concatenate(new) if new else np.zeros(0, dtype=np.int64)

    def push(self, b: np.ndarray) -> np.ndarray:
        """Add frames ``b`` (n, Ly, Lx) bool; returns the sizes finalised by this chunk."""
        b = np.asarray(b, dtype=bool)
        if b.ndim != 3 or b.shape[1:] != self.shape:
            raise ParameterError("b", f"a bool array (n, {self.shape[0]}, {self.shape[1]})", b.shape)
        n0 = len(self.sizes)
        if b.shape[0]:
            self._lab.push_amplitude(b.astype(np.float64))
        return self._sync(n0)

    def flush(self) -> np.ndarray:
        """Finalise the clusters still open (end of the run); returns their sizes."""
        n0 = len(self.sizes)
        self._lab.flush()
        return self._sync(n0)


#: The labellers :class:`WaveClusterObserver` and :func:`label_cluster_sizes` can use.
LABELLERS = {"compiled": CompiledClusterLabeller, "scipy": StreamingClusterLabeller}


def _check_labeller(name: str) -> str:
    if name not in LABELLERS:
        raise ParameterError("labeller", "one of " + ", ".join(repr(k) for k in LABELLERS), name)
    return name


def _check_chunk(chunk: int | None, n: int) -> int:
    if chunk is None:
        return max(n, 1)
    return int_at_least("chunk", chunk, 1, allowed="an integer >= 1 or None")


def label_cluster_sizes(b: np.ndarray, *, chunk: int | None = None, periodic: bool = True,
                        labeller: str = "compiled") -> np.ndarray:
    """Sizes of the 6-connected clusters of a binary (t, y, x) volume, periodic in y and x.

    The volume is fed to the labeller (``"compiled"``: :class:`CompiledClusterLabeller`,
    ``"scipy"``: :class:`StreamingClusterLabeller`) ``chunk`` frames at a time (whole volume if
    ``None``); the result depends on neither. Sizes are sorted in decreasing order.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 (wave-cluster size C).
    """
    b = np.asarray(b, dtype=bool)
    if b.ndim != 3:
        raise ParameterError("b", "a (t, y, x) array", b.shape)
    step = _check_chunk(chunk, b.shape[0])
    lab = LABELLERS[_check_labeller(labeller)](b.shape[1:], periodic=periodic)
    for t0 in range(0, b.shape[0], step):
        lab.push(b[t0 : t0 + step])
    lab.flush()
    return np.sort(lab.all_sizes())[::-1]


def activity_volume(
    V: np.ndarray,
    threshold: float = DEFAULT_THRESHOLD,
    *,
    dt: float = 0.1,
    tau_mean: float | None = DEFAULT_TAU_MEAN,
    start: int = 0,
    neighbours: bool = True,
) -> np.ndarray:
    """The binary activity field b (t, y, x) of a recorded V (t, y, x), frames ``start`` onwards.

    With ``tau_mean`` the running mean starts at ``V[0]`` and runs over all frames; with
    ``tau_mean=None`` the baseline is the per-site mean of ``V[:start]`` (``start >= 1`` needed).
    ``dt`` is the time between frames.
    """
    V = np.asarray(V, dtype=float)
    if V.ndim != 3:
        raise ParameterError("V", "a (t, y, x) array", V.shape)
    _check_threshold(threshold)
    if not (0 <= start < V.shape[0]):
        raise ParameterError("start", f"in [0, {V.shape[0] - 1}]", start)
    if tau_mean is None:
        if start < 1:
            raise ParameterError("start", ">= 1 frame of warm-up when tau_mean=None", start)
        amp = np.abs(V[start:] - V[:start].mean(axis=0))
    else:
        _check_tau(tau_mean)
        amp, _ = ema_amplitude(V, V[0], _ema_weight(tau_mean, dt))
        amp = amp[start:]
    above = amp > threshold
    return neighbour_condition(above) if neighbours else above


def wave_cluster_sizes(
    V: np.ndarray,
    threshold: float = DEFAULT_THRESHOLD,
    *,
    dt: float = 0.1,
    tau_mean: float | None = DEFAULT_TAU_MEAN,
    start: int = 0,
    neighbours: bool = True,
    chunk: int | None = None,
    labeller: str = "compiled",
) -> np.ndarray:
    """Wave-cluster sizes C of a full recorded volume V (t, y, x) (offline counterpart of
    :class:`WaveClusterObserver`; same amplitude, same neighbour condition, same labelling).

    Returns the sizes sorted in decreasing order.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2d.
    """
    b = activity_volume(V, threshold, dt=dt, tau_mean=tau_mean, start=start, neighbours=neighbours)
    return label_cluster_sizes(b, chunk=chunk, labeller=labeller)


def _check_threshold(th) -> float:
    return finite_real("threshold", th, lo=0.0, allowed="a finite number >= 0")


def _check_tau(tau) -> float:
    return finite_real("tau_mean", tau, lo=0.0, strict=True, allowed="a finite number > 0 (model time units) or None")


class WaveClusterObserver(AbstractObserver):
    """Streaming wave-cluster sizes of every member, for one or several activity thresholds.

    Parameters
    ----------
    threshold : float or sequence of float
        Activity threshold(s) on the amplitude |V - m| (default :data:`DEFAULT_THRESHOLD`). Several
        thresholds share one run (the amplitude is computed once), which is how Fig. 2d's threshold
        dependence is measured.
    tau_mean : float or None
        Time constant T_m of the running mean, in model time units (default
        :data:`DEFAULT_TAU_MEAN`). ``None``: frozen baseline = mean of V over the recorded frames up
        to ``start`` (needs ``start > k_start``).
    start : int, optional
        Clusters are counted over recorded states after global steps ``> start`` (default: the
        run's T_eq, i.e. the same window (T_eq, T] as Eqs. (5)-(6)). The running mean runs from the
        first step, so by T_eq it has forgotten the initial condition.
    neighbours : bool
        Apply the 4-neighbour condition (default True, as in the paper).
    field : {"V", "V_obs"}
        Which recorded field to use.
    labeller : {"compiled", "scipy"}
        ``"compiled"`` (default): one :class:`ThresholdLabeller` per member, amplitude, neighbour
        condition and labelling of every threshold in one compiled pass over each frame;
        ``"scipy"``: the amplitude in NumPy and one :class:`StreamingClusterLabeller` per member
        and threshold (``scipy.ndimage.label`` per chunk). Both give the same Dataset.

    Output (merged into :func:`myometrium.engine.simulate`'s Dataset)
    -----------------------------------------------------------------
    ``wave_cluster_size`` (member, activity_threshold, wave_cluster), int64, sorted in decreasing
    order (among equal sizes the giant ones first, so that the layout depends on neither the
    labeller nor the engine's chunks), padded with 0 beyond
    ``wave_n_clusters`` (member, activity_threshold); ``wave_cluster_giant`` (same dims), bool: the
    cluster spans the lattice or lasts the whole window (:meth:`StreamingClusterLabeller.giant`);
    ``wave_active_points`` (member,
    activity_threshold): number of active site-time points (= sum of sizes); ``wave_window_frames``
    (member): number of frames counted. Use :func:`cluster_sizes_from` to get the sizes.

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.1 and Fig. 2d.
    """

    fields = ("V",)
    stride = 1

    def __init__(
        self,
        threshold: float | Sequence[float] = DEFAULT_THRESHOLD,
        *,
        tau_mean: float | None = DEFAULT_TAU_MEAN,
        start: int | None = None,
        neighbours: bool = True,
        field: str = "V",
        labeller: str = "compiled",
    ):
        ths = [threshold] if np.ndim(threshold) == 0 else list(threshold)
        if not ths:
            raise ParameterError("threshold", "at least one value", threshold)
        self.thresholds = tuple(_check_threshold(t) for t in ths)
        self.tau_mean = None if tau_mean is None else _check_tau(tau_mean)
        if start is not None and (isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 0):
            raise ParameterError("start", "an integer step >= 0 or None (T_eq)", start)
        self.start = start
        self.neighbours = bool(neighbours)
        if field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", field)
        self.field = field
        self.fields = (field,)
        self.stride = 1
        self.labeller = _check_labeller(labeller)

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        self._start = info.t_eq if self.start is None else int(self.start)
        if self.tau_mean is None and self._start <= info.k_start:
            raise ParameterError("start", f"> k_start={info.k_start} (warm-up frames) when tau_mean=None", self._start)
        B, L = info.n_members, info.L
        self._w = None if self.tau_mean is None else _ema_weight(self.tau_mean, info.dt * self.stride)
        self._m: np.ndarray | None = None  # running mean (B, L, L)
        self._sum = np.zeros((B, L, L))
        self._cnt = np.zeros(B, dtype=np.int64)
        if self.labeller == "compiled":
            self._eng = [ThresholdLabeller((L, L), self.thresholds, neighbours=self.neighbours) for _ in range(B)]
            self._lab = [eng.records for eng in self._eng]
        else:
            self._eng = None
            self._lab = [[StreamingClusterLabeller((L, L)) for _ in self.thresholds] for _ in range(B)]
        self._frames = np.zeros(B, dtype=np.int64)
        self._flushed = False

    def update(self, first_step: int, data: Mapping[str, np.ndarray], active: np.ndarray) -> None:
        x = np.asarray(data[self.field], dtype=float)
        n = x.shape[1]
        if n == 0:
            return
        steps = first_step + self.stride * np.arange(n)
        j0 = int(np.searchsorted(steps, self._start, side="right"))  # first frame counted
        for b in np.flatnonzero(np.asarray(active, dtype=bool)):
            xb = x[b]
            if self._eng is not None and self._w is not None:  # fused: mean, amplitude, labels
                if self._m is None:
                    self._m = np.array(x[:, 0], dtype=np.float64, order="C")  # a copy, never a view
                self._eng[b].push_field(xb, self._m[b], self._w, skip=j0)
                self._frames[b] += max(n - j0, 0)
                continue
            if self._w is not None:
                if self._m is None:
                    self._m = x[:, 0].copy()
                amp, self._m[b] = ema_amplitude(xb, self._m[b], self._w)
                amp = amp[j0:]
            else:
                if j0 > 0:
                    self._sum[b] += xb[:j0].sum(axis=0)
                    self._cnt[b] += j0
                if j0 >= n:
                    continue
                amp = np.abs(xb[j0:] - self._sum[b] / max(self._cnt[b], 1))
            if amp.shape[0] == 0:
                continue
            self._frames[b] += amp.shape[0]
            if self._eng is not None:
                self._eng[b].push_amplitude(amp)
                continue
            for k, th in enumerate(self.thresholds):
                above = amp > th
                self._lab[b][k].push(neighbour_condition(above) if self.neighbours else above)

    def result(self) -> xr.Dataset:
        if not self._flushed:
            if self._eng is not None:
                for eng in self._eng:
                    eng.flush()
            else:
                for row in self._lab:
                    for lab in row:
                        lab.flush()
            self._flushed = True
        B, T = len(self._lab), len(self.thresholds)
        # decreasing size, giant first among equal sizes: a layout fixed by the clusters alone
        order = [[np.lexsort((~lab.giant(), -lab.all_sizes())) for lab in row] for row in self._lab]
        sizes = [[lab.all_sizes()[o] for lab, o in zip(row, orow)] for row, orow in zip(self._lab, order)]
        giant = [[lab.giant()[o] for lab, o in zip(row, orow)] for row, orow in zip(self._lab, order)]
        counts = np.array([[s.size for s in row] for row in sizes], dtype=np.int64).reshape(B, T)
        nmax = int(counts.max()) if counts.size else 0
        arr = np.zeros((B, T, nmax), dtype=np.int64)
        garr = np.zeros((B, T, nmax), dtype=bool)
        for b in range(B):
            for k in range(T):
                arr[b, k, : counts[b, k]] = sizes[b][k]
                garr[b, k, : counts[b, k]] = giant[b][k]
        pts = np.array([[lab.active_points for lab in row] for row in self._lab], dtype=np.int64).reshape(B, T)
        attrs = {"tau_mean": np.nan if self.tau_mean is None else self.tau_mean,
                 "baseline": "running mean" if self.tau_mean is not None else "warm-up mean",
                 "neighbours": int(self.neighbours), "start_step": self._start, "field": self.field}
        return xr.Dataset(
            {
                "wave_cluster_size": (("member", "activity_threshold", "wave_cluster"), arr,
                                      {"long_name": "wave-cluster size C (site-time points), sorted, 0-padded",
                                       **attrs}),
                "wave_cluster_giant": (("member", "activity_threshold", "wave_cluster"), garr,
                                       {"long_name": "cluster spans the lattice or lasts the whole window "
                                                     "(not an avalanche; StreamingClusterLabeller.giant)"}),
                "wave_n_clusters": (("member", "activity_threshold"), counts,
                                    {"long_name": "number of wave clusters"}),
                "wave_active_points": (("member", "activity_threshold"), pts,
                                       {"long_name": "active site-time points (sum of C)"}),
                "wave_window_frames": (("member",), self._frames.copy(),
                                       {"long_name": "frames counted for wave clusters"}),
            },
            coords={"activity_threshold": np.asarray(self.thresholds)},
        )


def cluster_sizes_from(ds: xr.Dataset, threshold: float | None = None, member=None) -> np.ndarray:
    """Unpadded wave-cluster sizes from a :class:`WaveClusterObserver` result, pooled over members.

    Parameters
    ----------
    ds : Dataset with ``wave_cluster_size`` and ``wave_n_clusters``.
    threshold : float, optional
        Which activity threshold (nearest); needed when there are several.
    member : int or sequence, optional
        Member label(s) to pool (default all).
    """
    for v in ("wave_cluster_size", "wave_n_clusters"):
        if v not in ds:
            raise ParameterError("ds", "a Dataset with wave_cluster_size and wave_n_clusters", sorted(ds.data_vars))
    size, cnt = ds["wave_cluster_size"], ds["wave_n_clusters"]
    if "activity_threshold" in size.dims:
        if threshold is None:
            if size.sizes["activity_threshold"] != 1:
                raise ParameterError("threshold", "one of the thresholds " + str(list(ds.activity_threshold.values)), None)
            size, cnt = size.isel(activity_threshold=0), cnt.isel(activity_threshold=0)
        else:
            size = size.sel(activity_threshold=threshold, method="nearest")
            cnt = cnt.sel(activity_threshold=threshold, method="nearest")
    if member is not None:
        size, cnt = size.sel(member=member), cnt.sel(member=member)
    s = np.atleast_2d(size.values)
    c = np.atleast_1d(cnt.values)
    return np.concatenate([s[i, : c[i]] for i in range(c.size)]) if c.size else np.zeros(0, dtype=np.int64)
