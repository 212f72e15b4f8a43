"""Early-warning signals: rolling-window metrics, the Kendall-tau sentinel and its ROC evaluation.

Three layers, each usable on its own:

1. **Window metrics** (:func:`window_cell_stats`, :func:`window_metrics`): one analysis window of
   ``N`` samples for every cell, shape ``(cells, N)``, is preprocessed as the SI prescribes
   (:class:`Preprocessing`: DC removal, linear detrend, Hann taper, unit-variance standardisation
   for the spectral metrics only) and reduced to the SI's metrics ``avgpower_S``, ``maxpower_S``
   (time domain, taper-energy normalised, not standardised), ``avgpeak_S``, ``maxpeak_S``
   (one-sided periodogram ``2/N^2 |X_k|^2``, ``k = 1..floor(N/2)``, no DC) for
   ``S in {controlled, uncontrolled, all}``. The FFTs are batched over all cells of a block at once
   (``scipy.fft.rfft`` along the last axis).
2. **Rolling windows**: offline over a recorded trajectory (:func:`rolling_metrics`,
   :func:`rolling_metrics_from_recording`) and streaming during a run (:class:`RollingEWS`, an
   observer with a ring buffer of the last ``N_win`` steps, so memory does not grow with the run).
   Both emit window ``w`` over samples ``[w * stride, w * stride + N_win)`` of the recorded series
   and give identical numbers.
3. **The sentinel and its evaluation**: Kendall's ``tau_K`` between a metric and time over the most
   recent ``W`` windows (:func:`kendall_tau`, :func:`sentinel_tau`), the decision ``tau_K > theta``
   (:func:`sentinel_decision`), the exact null distribution of ``tau_K``
   (:func:`kendall_null_sf`, :func:`kendall_threshold`), and the classifier scores: ROC curve,
   AUC, FNR at FPR < 0.1 (:func:`roc_curve`, :func:`auc`, :func:`fnr_at_fpr`,
   :func:`evaluate_classifier`).

References
----------
Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox*, Sec. 3.3 (Eq. for
``\\overline{P}_S`` and ``tau_K``, Fig. 5) and SI "Early-warning signals: simulation and feature
extraction" (rolling windows, preprocessing, spectral and time-domain metrics, ROC/AUC, Fig. A8).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

import numpy as np
import scipy.fft
import xarray as xr

from ..errors import ParameterError
from ..observers import AbstractObserver, RunInfo
from ..params import AbstractSchedule
from ..validate import int_at_least

__all__ = [
    "DEFAULT_STRIDE",
    "DEFAULT_WINDOW",
    "METRICS",
    "SPECTRAL_METRICS",
    "SUBSETS",
    "Preprocessing",
    "RollingEWS",
    "auc",
    "evaluate_classifier",
    "fnr_at_fpr",
    "hann",
    "kendall_null_pmf",
    "kendall_null_sf",
    "kendall_tau",
    "kendall_threshold",
    "n_windows",
    "roc_curve",
    "roc_on_grid",
    "rolling_kendall",
    "rolling_metrics",
    "rolling_metrics_from_recording",
    "sentinel_decision",
    "sentinel_tau",
    "window_cell_stats",
    "window_metrics",
]

#: The metric kinds of the SI (each over the three subsets: 12 curves in all).
METRICS = ("avgpower", "maxpower", "avgpeak", "maxpeak")
#: The metrics read from the periodogram (the others from the time-domain power).
SPECTRAL_METRICS = ("avgpeak", "maxpeak")
#: Cell subsets S of Sec. 3.3: controlled (C), uncontrolled (U), all (L).
SUBSETS = ("controlled", "uncontrolled", "all")
#: SI: N_win = 4096 steps per window.
DEFAULT_WINDOW = 4096
#: SI: stride Delta = 512 steps between window ends.
DEFAULT_STRIDE = 512
#: Cells per FFT batch: the temporaries (~ BLOCK * N_win * 24 bytes, 6 MiB at N_win = 4096) stay in
#: cache between the fused preprocessing, the rfft and the peak search; 32..256 measured within the
#: timing noise of one another on the development machine, 4096 (one batch) ~2x slower.
DEFAULT_BLOCK = 64


def _check_pos_int(name: str, v, lo: int = 1) -> int:
    return int_at_least(name, v, lo)


@dataclass(frozen=True)
class Preprocessing:
    """Per-window preprocessing switches of the SI ("Rolling windows and preprocessing").

    Attributes
    ----------
    demean : subtract each cell's within-window mean (step 1).
    detrend : remove each cell's least-squares line (step 2; includes the mean).
    taper : multiply by the symmetric Hann window ``w_t = (1 - cos(2 pi t / (N - 1))) / 2`` (step 3).
        For the time-domain power the tapered mean square is divided by the taper energy
        ``E_w = mean(w_t^2)``, so that a stationary signal keeps its power.
    standardize : rescale each tapered segment to unit standard deviation before the FFT (step 4,
        spectral metrics only; the time-domain power is never standardised, SI).

    All four default to on: the SI lists them as the processing of every window, and the time-domain
    metric is defined on the "demeaned, optionally detrended" segment with the Hann taper.
    """

    demean: bool = True
    detrend: bool = True
    taper: bool = True
    standardize: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            if not isinstance(getattr(self, f.name), (bool, np.bool_)):
                raise ParameterError(f"preprocessing.{f.name}", "True or False", getattr(self, f.name))

    def to_dict(self) -> dict[str, bool]:
        return {f.name: bool(getattr(self, f.name)) for f in fields(self)}


def hann(N: int) -> np.ndarray:
    """Symmetric Hann taper ``w_t = (1 - cos(2 pi t / (N - 1))) / 2``, ``t = 0..N-1`` (SI, step 3)."""
    N = _check_pos_int("N", N, 2)
    t = np.arange(N)
    return 0.5 * (1.0 - np.cos(2.0 * np.pi * t / (N - 1)))


class _WindowKernel:
    """Precomputed per-N quantities (taper, its energy, centred time for the detrend) and the
    per-block computation: fused preprocessing (:func:`myometrium.kernels.ews.prep_rows`), batched
    ``scipy.fft.rfft`` of the block, periodogram peak (:func:`myometrium.kernels.ews.peak_rows`)."""

    def __init__(self, N: int, prep: Preprocessing):
        self.N = N
        self.prep = prep
        self.w = hann(N) if prep.taper else np.ones(N)
        self.Ew = float(np.mean(self.w**2)) if prep.taper else 1.0
        self.tc = np.arange(N, dtype=float) - 0.5 * (N - 1)

    def stats(self, x: np.ndarray, workers: int | None = None, start: int = 0, spectral: bool = True
              ) -> tuple[np.ndarray, np.ndarray]:
        """Per-cell time-domain power P_i and spectral peak p_i^max of a (cells, N) block.

        ``x`` may be a ring buffer whose oldest sample sits at column ``start``; it is not modified.
        ``spectral=False`` skips the FFT: the peaks are NaN, the powers the same bits.
        """
        from ..kernels.ews import peak_rows, prep_rows

        prep = self.prep
        N = self.N
        x = np.ascontiguousarray(x, dtype=np.float64)
        C = x.shape[0]
        y = np.empty((C, N))
        sq = np.empty(C)
        mean = np.empty(C)
        # demean -> detrend -> taper, and sum_t y_t^2, in two passes per row (SI steps 1-3)
        prep_rows(x, int(start), self.tc, self.w, bool(prep.demean), bool(prep.detrend), y, sq, mean)
        sq /= N
        # SI, time-domain power: P_i = (1/E_w) (1/N) sum_t (w_t x_t)^2 -- never standardised
        power = sq / self.Ew
        if not spectral:
            return power, np.full(C, np.nan)
        X = scipy.fft.rfft(y, axis=1, workers=workers, overwrite_x=True)
        pk = np.empty(C)
        dc = np.empty(C)
        # k = 1..floor(N/2): no DC
        peak_rows(X, N // 2, pk, dc)
        peak = pk * (2.0 / N**2)
        if prep.standardize:
            # unit-variance segment before the FFT <=> dividing |X_k|^2 by var(segment) (population
            # variance of the tapered segment, whose mean X_0 / N is not zero). A segment constant to
            # round-off (relative spread < 1e-12, e.g. a settled cell without observation noise) has
            # no defined standardised spectrum: NaN, ignored by the subset reductions.
            var = sq - (dc / N) ** 2
            floor = 1e-24 * (mean**2 + sq)
            with np.errstate(divide="ignore", invalid="ignore"):
                peak = np.where(var > floor, peak / var, np.nan)
        return power, peak


def window_cell_stats(
    x: np.ndarray,
    prep: Preprocessing = Preprocessing(),
    *,
    block: int = DEFAULT_BLOCK,
    workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell time-domain power ``P_i`` and periodogram peak ``p_i^max`` of one window.

    Parameters
    ----------
    x : (cells, N) array
        One analysis window of every cell (raw recorded V, e.g. with observation noise).
    prep : Preprocessing
        Which SI preprocessing steps to apply.
    block : int
        Cells per batched FFT (memory bound only; the result does not depend on it).
    workers : int, optional
        ``scipy.fft`` worker threads (``-1``: all cores).

    Returns
    -------
    power, peak : (cells,) arrays
        ``P_i = (1/E_w)(1/N) sum_t (w_t x_t)^2`` on the demeaned (detrended) segment and
        ``p_i^max = max_{k=1..N/2} 2 |X_k|^2 / N^2`` of the (standardised) tapered segment.

    References
    ----------
    SI, "Spectral metrics" and "Time-domain power metrics".
    """
    x = np.asarray(x)
    if x.ndim != 2:
        raise ParameterError("x", "a 2-D (cells, N) array", x.shape)
    N = x.shape[1]
    if N < 4:
        raise ParameterError("N (window length)", "at least 4 samples", N)
    block = _check_pos_int("block", block)
    ker = _WindowKernel(N, prep)
    power = np.empty(x.shape[0])
    peak = np.empty(x.shape[0])
    for c0 in range(0, x.shape[0], block):
        power[c0 : c0 + block], peak[c0 : c0 + block] = ker.stats(x[c0 : c0 + block], workers)
    return power, peak


def _reduce_subsets(power: np.ndarray, peak: np.ndarray, controlled: np.ndarray) -> np.ndarray:
    """(len(METRICS), len(SUBSETS)) array of avg/max of power and peak over each subset."""
    out = np.full((len(METRICS), len(SUBSETS)), np.nan)
    masks = (controlled, ~controlled, np.ones_like(controlled))
    for j, m in enumerate(masks):
        if not m.any():
            continue  # empty subset (n_c = 0 or 1): NaN
        p = power[m]
        out[0, j] = p.mean()
        out[1, j] = p.max()
        q = peak[m]
        q = q[np.isfinite(q)]
        if q.size:
            out[2, j] = q.mean()
            out[3, j] = q.max()
    return out


def window_metrics(
    x: np.ndarray,
    controlled: np.ndarray,
    prep: Preprocessing = Preprocessing(),
    *,
    block: int = DEFAULT_BLOCK,
    workers: int | None = None,
) -> np.ndarray:
    """The SI's metrics of one window for the three subsets.

    Parameters
    ----------
    x : (cells, N) array
        One window of every cell.
    controlled : (cells,) bool array
        The controlled set C.
    prep, block, workers : see :func:`window_cell_stats`.

    Returns
    -------
    (4, 3) array
        Rows :data:`METRICS` (avgpower, maxpower, avgpeak, maxpeak), columns :data:`SUBSETS`
        (controlled, uncontrolled, all). An empty subset gives NaN.

    Notes
    -----
    ``maxpeak_S`` is the maximum over the cells of S of the per-cell peak, as the SI's formula
    defines it (the SI's later prose, "averaged over the observed sites", describes avgpeak).

    References
    ----------
    SI, "Spectral metrics" (avgpeak_S, maxpeak_S), "Time-domain power metrics" (avgpower_S,
    maxpower_S); Sec. 3.3, Eq. for ``\\overline{P}_S``.
    """
    controlled = np.asarray(controlled, dtype=bool).ravel()
    x = np.asarray(x)
    if x.ndim != 2 or controlled.shape[0] != x.shape[0]:
        raise ParameterError("controlled", f"a bool mask of {x.shape[0]} cells", controlled.shape)
    power, peak = window_cell_stats(x, prep, block=block, workers=workers)
    return _reduce_subsets(power, peak, controlled)


def n_windows(n_samples: int, window: int, stride: int) -> int:
    """Number of complete windows ``[w * stride, w * stride + window)`` in ``n_samples`` samples."""
    return 0 if n_samples < window else (n_samples - window) // stride + 1


def _check_window(window: int, stride: int) -> tuple[int, int]:
    window = _check_pos_int("window", window, 4)
    stride = _check_pos_int("stride", stride)
    return window, stride


def _metric_dataarray(arr: np.ndarray, dims: tuple[str, ...], attrs: dict) -> xr.DataArray:
    return xr.DataArray(
        arr,
        dims=dims,
        coords={"metric": list(METRICS), "subset": list(SUBSETS)},
        attrs={"long_name": "early-warning metrics on rolling windows", **attrs},
    )


def rolling_metrics(
    traj: np.ndarray | xr.DataArray,
    controlled: np.ndarray,
    *,
    window: int = DEFAULT_WINDOW,
    stride: int = DEFAULT_STRIDE,
    prep: Preprocessing = Preprocessing(),
    block: int = DEFAULT_BLOCK,
    workers: int | None = None,
) -> xr.DataArray:
    """Rolling-window metrics of one recorded trajectory (offline).

    Parameters
    ----------
    traj : (time, y, x) or (time, cells) array or DataArray
        Recorded V (e.g. ``rec_V_obs`` of :class:`myometrium.observers.MemoryRecorder`, one member).
        If a DataArray with ``step``/``time`` coordinates, the window ends carry them.
    controlled : (y, x) or (cells,) bool array
    window, stride : int
        ``N_win`` and ``Delta`` of the SI (defaults 4096 and 512, in samples = steps at stride 1).

    Returns
    -------
    xarray.DataArray
        ``ews`` (window, metric, subset), coordinates ``window_end_index`` (sample index of the last
        sample of each window) and, where the input has them, ``window_end_step`` and
        ``window_end_time``.
    """
    window, stride = _check_window(window, stride)
    step_c = time_c = None
    if isinstance(traj, xr.DataArray):
        if "step" in traj.coords:
            step_c = np.asarray(traj["step"].values)
        if "time" in traj.coords:
            time_c = np.asarray(traj["time"].values)
        arr = np.asarray(traj.values)
    else:
        arr = np.asarray(traj)
    T = arr.shape[0]
    X = arr.reshape(T, -1)
    ctrl = np.asarray(controlled, dtype=bool).ravel()
    if ctrl.shape[0] != X.shape[1]:
        raise ParameterError("controlled", f"a mask of {X.shape[1]} cells", ctrl.shape)
    nw = n_windows(T, window, stride)
    out = np.full((nw, len(METRICS), len(SUBSETS)), np.nan)
    ends = np.array([w * stride + window - 1 for w in range(nw)], dtype=np.int64)
    for w in range(nw):
        seg = X[w * stride : w * stride + window].T
        out[w] = window_metrics(seg, ctrl, prep, block=block, workers=workers)
    da = _metric_dataarray(out, ("window", "metric", "subset"),
                           {"window_steps": window, "stride_steps": stride, **_prep_attrs(prep)})
    coords = {"window_end_index": ("window", ends)}
    if step_c is not None:
        coords["window_end_step"] = ("window", step_c[ends].astype(np.int64))
    if time_c is not None:
        coords["window_end_time"] = ("window", time_c[ends].astype(float))
    return da.assign_coords(coords)


def _prep_attrs(prep: Preprocessing) -> dict[str, int]:
    return {f"prep_{k}": int(v) for k, v in prep.to_dict().items()}


def rolling_metrics_from_recording(
    rec: xr.Dataset,
    field: str = "rec_V_obs",
    *,
    window: int = DEFAULT_WINDOW,
    stride: int = DEFAULT_STRIDE,
    prep: Preprocessing = Preprocessing(),
    block: int = DEFAULT_BLOCK,
    workers: int | None = None,
) -> xr.Dataset:
    """:func:`rolling_metrics` for every member of a :func:`myometrium.engine.simulate` result that
    holds a full-lattice recording (``field`` (member, time, y, x)) and ``controlled``.

    Returns the same layout as :class:`RollingEWS`: ``ews`` (member, window, metric, subset) with
    ``window_end_step`` / ``window_end_time``.
    """
    if field not in rec:
        raise ParameterError("field", f"a variable of the dataset ({sorted(rec.data_vars)})", field)
    per = []
    for i in range(rec.sizes["member"]):
        da = rolling_metrics(rec[field].isel(member=i), rec["controlled"].isel(member=i).values,
                             window=window, stride=stride, prep=prep, block=block, workers=workers)
        per.append(da)
    ews = xr.concat(per, dim="member").assign_coords(member=rec["member"].values)
    coords = {k: ews.coords[k].isel(member=0, drop=True) if "member" in ews.coords[k].dims else ews.coords[k]
              for k in ("window_end_step", "window_end_time") if k in ews.coords}
    ews = ews.drop_vars([*coords, "window_end_index"], errors="ignore")
    return xr.Dataset({"ews": ews}, coords=coords)


# ----------------------------------------------------------------------------- streaming observer


class RollingEWS(AbstractObserver):
    """Streaming rolling-window EWS metrics: ring buffer of the last ``window`` recorded steps.

    Records ``"V_obs"`` (V plus the observation noise ``NoiseParams.sigma_obs`` that the engine adds)
    at every step, keeps the last ``window`` samples of every cell in a ring buffer (memory
    ``members * cells * window * 8`` bytes, independent of the run length: 128 MiB for one member at
    L = 64, N_win = 4096), and every ``stride`` steps once ``window`` samples exist computes
    :func:`window_metrics` for each active member.

    Parameters
    ----------
    window, stride : int
        N_win = 4096 and Delta = 512 steps (SI).
    prep : Preprocessing
        Per-window preprocessing switches (all on by default, SI).
    schedules : schedule or list of schedules, optional
        alpha(t) of the run (one for all members or one per member): with it, :meth:`result` carries
        ``alpha_end``, alpha at each window end.
    field : {"V_obs", "V"}
        The recorded field (``"V_obs"``: the SI's noisy observation; ``"V"``: noise-free).
    block, workers : FFT batching (see :func:`window_cell_stats`).
    spectral : bool
        Compute the periodogram peaks (avgpeak, maxpeak). ``False`` skips the FFT, about 60 % of a
        window's cost at N_win = 4,096; those two metrics are then NaN and the time-domain ones
        (avgpower, maxpower) are the same bits. For a consumer that reads only the latter, such as
        the closed-loop sentinel on avgpower.

    Notes
    -----
    Window ``w`` covers recorded samples ``[w * stride, w * stride + window)`` counted from the
    first step of the run, exactly as :func:`rolling_metrics` over a recording of the same run.
    ``result()`` holds ``ews`` (member, window, metric, subset), ``window_end_step`` and
    ``window_end_time`` (window) and, given schedules, ``alpha_end`` (member, window); members
    stopped early get NaN for windows they did not reach. Wall time spent in the metrics is
    :attr:`metric_wall_s` (and ``attrs["ews_metric_wall_s"]`` of ``result()``; ``simulate`` keeps
    only its own attributes when it merges observer results).

    References
    ----------
    SI, "Rolling windows and preprocessing"; Sec. 3.3.
    """

    stride = 1

    def __init__(
        self,
        window: int = DEFAULT_WINDOW,
        stride: int = DEFAULT_STRIDE,
        prep: Preprocessing = Preprocessing(),
        schedules: AbstractSchedule | Sequence[AbstractSchedule] | None = None,
        field: str = "V_obs",
        block: int = DEFAULT_BLOCK,
        workers: int | None = None,
        spectral: bool = True,
    ):
        self.window, self.every = _check_window(window, stride)
        self.spectral = bool(spectral)
        if field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", field)
        if not isinstance(prep, Preprocessing):
            raise ParameterError("prep", "a Preprocessing instance", type(prep).__name__)
        self.fields = (field,)
        self.field = field
        self.prep = prep
        self.schedules = schedules
        self.block = _check_pos_int("block", block)
        self.workers = workers

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        B, L = info.n_members, info.L
        self._cells = L * L
        self._ctrl = info.controlled.reshape(B, -1).astype(bool)
        self._buf = np.zeros((B, self._cells, self.window))  # cells-major: windows read contiguously
        self._pos = 0  # next write column
        self._count = 0  # samples seen
        self._ker = _WindowKernel(self.window, self.prep)
        self._out: list[np.ndarray] = []
        self._ends: list[int] = []
        self._wall = 0.0
        if self.schedules is None:
            self._sched = None
        elif isinstance(self.schedules, AbstractSchedule):
            self._sched = [self.schedules] * B
        else:
            s = list(self.schedules)
            if len(s) != B:
                raise ParameterError("schedules", f"one schedule or a list of {B}", f"list of {len(s)}")
            self._sched = s

    @property
    def metric_wall_s(self) -> float:
        """Wall time spent so far computing window metrics (seconds)."""
        return float(self._wall)

    def _write(self, seg: np.ndarray) -> None:
        # seg: (B, n, cells), n <= window - pos handled by the caller's split; tiled transpose into
        # the cells-major ring (NumPy's strided assignment is ~20x slower, see kernels.ews)
        from ..kernels.ews import transpose_into

        n = seg.shape[1]
        for b in range(seg.shape[0]):
            transpose_into(np.ascontiguousarray(seg[b]), self._buf[b], self._pos)
        self._pos = (self._pos + n) % self.window
        self._count += n

    def update(self, first_step: int, data: Mapping[str, np.ndarray], active: np.ndarray) -> None:
        x = data[self.field]
        B, n = x.shape[0], x.shape[1]
        x = x.reshape(B, n, -1)
        j = 0
        while j < n:
            # the next emission happens when count reaches window + m * every
            if self._count < self.window:
                to_emit = self.window - self._count
            else:
                to_emit = self.every - ((self._count - self.window) % self.every)
            take = min(n - j, to_emit, self.window - self._pos)
            self._write(x[:, j : j + take])
            j += take
            if self._count >= self.window and (self._count - self.window) % self.every == 0:
                self._emit(first_step + j - 1, active)

    def _emit(self, end_step: int, active: np.ndarray) -> None:
        t0 = time.perf_counter()
        B = self._buf.shape[0]
        res = np.full((B, len(METRICS), len(SUBSETS)), np.nan)
        p = self._pos  # oldest sample sits at column p
        for b in range(B):
            if not active[b]:
                continue
            power = np.empty(self._cells)
            peak = np.empty(self._cells)
            for c0 in range(0, self._cells, self.block):
                c1 = min(c0 + self.block, self._cells)
                # read straight from the ring: oldest sample at column p
                power[c0:c1], peak[c0:c1] = self._ker.stats(self._buf[b, c0:c1], self.workers, start=p,
                                                            spectral=self.spectral)
            res[b] = _reduce_subsets(power, peak, self._ctrl[b])
            self._member_window(b, power)
        self._out.append(res)
        self._ends.append(int(end_step))
        self._wall += time.perf_counter() - t0

    def _member_window(self, b: int, power: np.ndarray) -> None:
        """Called with each active member's per-cell power map of the window being emitted: the
        hook where a subclass adds statistics of its own (nothing here)."""

    def result(self) -> xr.Dataset:
        B = self.info.n_members
        ends = np.asarray(self._ends, dtype=np.int64)
        arr = np.stack(self._out, axis=1) if self._out else np.zeros((B, 0, len(METRICS), len(SUBSETS)))
        da = _metric_dataarray(arr, ("member", "window", "metric", "subset"),
                               {"window_steps": self.window, "stride_steps": self.every,
                                "field": self.field, **_prep_attrs(self.prep)})
        tend = ends * self.info.dt
        ds = xr.Dataset(
            {"ews": da},
            coords={"window_end_step": ("window", ends), "window_end_time": ("window", tend)},
            attrs={"ews_metric_wall_s": self._wall},
        )
        if self._sched is not None:
            alpha = np.stack([np.asarray(s.alpha(tend), dtype=float) for s in self._sched]) if len(ends) \
                else np.zeros((B, 0))
            ds["alpha_end"] = xr.DataArray(alpha, dims=("member", "window"),
                                           attrs={"long_name": "alpha at the window end"})
        return ds


# ----------------------------------------------------------------------------- Kendall tau sentinel


def kendall_tau(y: np.ndarray, axis: int = -1) -> np.ndarray:
    """Kendall's tau-a between ``y`` and its (strictly increasing) time index along ``axis``.

    ``tau_K = (#concordant - #discordant) / C(W, 2)`` exactly as Sec. 3.3 and the SI write it
    (tau-a: tied pairs count zero in the numerator). Time has no ties, so when ``y`` has none either
    tau-a equals tau-b (``scipy.stats.kendalltau``'s default). Any NaN in a series gives NaN.

    Parameters
    ----------
    y : array (..., W, ...)
    axis : int
        Time axis.

    Returns
    -------
    array
        ``y`` with ``axis`` removed.

    References
    ----------
    Sec. 3.3, Eq. for tau_K; SI, "Turning metric curves into a classifier".
    """
    y = np.moveaxis(np.asarray(y, dtype=float), axis, -1)
    W = y.shape[-1]
    if W < 2:
        return np.full(y.shape[:-1], np.nan)
    iu, ju = np.triu_indices(W, k=1)
    # O(W^2) pairs, vectorised over all leading dims; W is the number of windows (~ 10^2)
    s = np.sign(y[..., ju] - y[..., iu]).sum(axis=-1)
    tau = s / (W * (W - 1) / 2)
    return np.where(np.isnan(y).any(axis=-1), np.nan, tau)


def rolling_kendall(y: np.ndarray, W: int, axis: int = -1) -> np.ndarray:
    """tau_K over the most recent ``W`` points at every point (NaN until ``W`` points exist).

    This is the sentinel as it would run online: its value at window ``w`` uses windows
    ``w - W + 1 .. w``.
    """
    W = _check_pos_int("W", W, 2)
    y = np.moveaxis(np.asarray(y, dtype=float), axis, -1)
    n = y.shape[-1]
    out = np.full(y.shape, np.nan)
    for e in range(W - 1, n):
        out[..., e] = kendall_tau(y[..., e - W + 1 : e + 1])
    return np.moveaxis(out, -1, axis)


def sentinel_tau(ews: xr.DataArray, W: int | None = None, dim: str = "window") -> xr.DataArray:
    """The sentinel's score: tau_K of each metric curve over its last ``W`` windows.

    Parameters
    ----------
    ews : DataArray with dimension ``dim``
        Metric curves (e.g. ``ews`` (member, window, metric, subset) from :class:`RollingEWS`, already
        restricted to the windows the sentinel may see).
    W : int, optional
        Number of most recent windows. ``None``: all windows of ``ews`` along ``dim``.

    Returns
    -------
    DataArray
        ``tau_K``, ``ews`` without ``dim``.
    """
    n = ews.sizes[dim]
    if W is None:
        W = n
    W = _check_pos_int("W", W, 2)
    if W > n:
        raise ParameterError("W", f"at most the number of windows ({n})", W)
    tail = ews.isel({dim: slice(n - W, n)})
    tau = xr.apply_ufunc(kendall_tau, tail, input_core_dims=[[dim]], kwargs={"axis": -1})
    tau.attrs = {"long_name": "Kendall tau-a of the metric against time", "W": W}
    return tau


def sentinel_decision(tau, theta: float):
    """The sentinel's decision: flag "approaching transition" when ``tau_K > theta`` (Sec. 3.3)."""
    return tau > theta


def kendall_null_pmf(W: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact null distribution of tau_K for ``W`` points without ties.

    Under H0 (exchangeable series) the number of discordant pairs is the number of inversions of a
    uniform random permutation, whose counts are the Mahonian numbers; computed here by the
    convolution recursion in probabilities (no big integers).

    Returns
    -------
    tau_values, pmf : arrays
        Support ``1 - 4 d / (W (W - 1))`` for ``d = 0..C(W,2)`` inversions, increasing in tau, and
        their probabilities.
    """
    W = _check_pos_int("W", W, 2)
    M = W * (W - 1) // 2
    p = np.zeros(M + 1)
    p[0] = 1.0
    top = 0
    for k in range(2, W + 1):
        # adding the k-th element adds 0..k-1 inversions, uniformly
        c = np.cumsum(p[: top + k])
        new = c.copy()
        new[k:] -= c[:-k]
        top += k - 1
        p[: top + 1] = new[: top + 1] / k
    d = np.arange(M + 1)
    tau = 1.0 - 4.0 * d / (W * (W - 1))
    return tau[::-1].copy(), p[::-1].copy()


def kendall_null_sf(W: int, theta: float) -> float:
    """P(tau_K > theta) under the null of no trend (no ties), exactly: the sentinel's false-positive
    rate on a stationary series of ``W`` independent points."""
    tau, p = kendall_null_pmf(W)
    return float(p[tau > theta + 1e-12].sum())


def kendall_threshold(W: int, fpr: float) -> float:
    """Smallest threshold theta on the null support with ``P(tau_K > theta) <= fpr``.

    A threshold for the sentinel that guarantees a false-positive rate of at most ``fpr`` on
    stationary series of ``W`` independent points. Overlapping windows are not independent, so on
    real metric curves the null is wider; use the null class of the ensemble to calibrate there.
    """
    if not 0.0 < fpr < 1.0:
        raise ParameterError("fpr", "in (0, 1)", fpr)
    tau, p = kendall_null_pmf(W)
    sf = 1.0 - np.cumsum(p)  # sf[i] = P(tau > tau[i])
    ok = np.flatnonzero(sf <= fpr + 1e-15)
    return float(tau[ok[0]])


# ----------------------------------------------------------------------------- classifier scores


def _clean_scores(pos, neg) -> tuple[np.ndarray, np.ndarray] | None:
    pos = np.asarray(pos, dtype=float).ravel()
    neg = np.asarray(neg, dtype=float).ravel()
    if pos.size == 0 or neg.size == 0 or np.isnan(pos).any() or np.isnan(neg).any():
        return None
    return pos, neg


def roc_curve(pos, neg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC of the rule ``score > theta`` over every distinct threshold.

    Parameters
    ----------
    pos, neg : arrays
        Scores (tau_K) of the positive (transition) and negative (null) class.

    Returns
    -------
    fpr, tpr, thresholds : arrays
        ``thresholds`` decreasing from the largest score (nothing flagged: (0, 0)) to ``-inf``
        (everything flagged: (1, 1)); ``TPR(theta) = #pos > theta / #pos``, same for FPR (Sec. 3.3).
    """
    c = _clean_scores(pos, neg)
    if c is None:
        return np.array([np.nan]), np.array([np.nan]), np.array([np.nan])
    pos, neg = c
    thr = np.concatenate([np.unique(np.concatenate([pos, neg]))[::-1], [-np.inf]])
    ps = np.sort(pos)
    ns = np.sort(neg)
    tpr = (pos.size - np.searchsorted(ps, thr, side="right")) / pos.size
    fpr = (neg.size - np.searchsorted(ns, thr, side="right")) / neg.size
    return fpr, tpr, thr


def auc(pos, neg) -> float:
    """Area under the ROC curve = P(score_pos > score_neg) + P(tie) / 2 (Mann-Whitney U / (n_p n_n)).

    NaN if a class is empty or holds NaN scores.
    """
    c = _clean_scores(pos, neg)
    if c is None:
        return float("nan")
    pos, neg = c
    from scipy.stats import rankdata

    r = rankdata(np.concatenate([pos, neg]))  # mid-ranks for ties
    u = r[: pos.size].sum() - pos.size * (pos.size + 1) / 2
    return float(u / (pos.size * neg.size))


def fnr_at_fpr(pos, neg, max_fpr: float = 0.1) -> float:
    """Smallest false-negative rate over thresholds whose false-positive rate is below ``max_fpr``.

    "FNR @ FPR < 0.1" of Fig. 5b / Fig. A8b: with ``N`` negatives, at most ``ceil(0.1 N) - 1`` may be
    flagged (strict inequality, as the paper writes ``FPR < 0.1``).
    """
    if not 0.0 < max_fpr <= 1.0:
        raise ParameterError("max_fpr", "in (0, 1]", max_fpr)
    fpr, tpr, _ = roc_curve(pos, neg)
    if np.isnan(fpr).any():
        return float("nan")
    ok = fpr < max_fpr
    return float(1.0 - tpr[ok].max())


def roc_on_grid(pos, neg, fpr_grid: np.ndarray) -> np.ndarray:
    """The ROC step curve sampled on ``fpr_grid``: the largest TPR reachable with FPR <= f."""
    fpr, tpr, _ = roc_curve(pos, neg)
    if np.isnan(fpr).any():
        return np.full(np.shape(fpr_grid), np.nan)
    return np.array([tpr[fpr <= f + 1e-12].max() for f in np.asarray(fpr_grid, float)])


def evaluate_classifier(
    tau: xr.DataArray,
    class_dim: str = "cls",
    positive: str = "transition",
    negative: str = "null",
    member_dim: str = "member",
    max_fpr: float = 0.1,
    fpr_grid: np.ndarray | None = None,
) -> xr.Dataset:
    """AUC and FNR @ FPR < ``max_fpr`` of the sentinel for every remaining coordinate.

    Parameters
    ----------
    tau : DataArray
        tau_K scores with dimensions ``class_dim`` (labels ``positive`` / ``negative``),
        ``member_dim`` and any others (metric, subset, nc, ...), which are kept.

    fpr_grid : array, optional
        FPR values at which the ROC curve is stored (default 0, 0.01, ..., 1).

    Returns
    -------
    xarray.Dataset
        ``auc`` and ``fnr_at_fpr`` over the other dimensions, and the ROC curve ``roc_tpr``
        (..., fpr) sampled on ``fpr_grid`` (:func:`roc_on_grid`).

    References
    ----------
    Sec. 3.3 (TPR, FPR, ROC, AUC), Fig. 5a-b and Fig. A8a-b.
    """
    # the classes hold different members: compare them by position, not by member label
    pos = tau.sel({class_dim: positive}).drop_vars([class_dim, member_dim], errors="ignore")
    neg = tau.sel({class_dim: negative}).drop_vars([class_dim, member_dim], errors="ignore")

    def _auc(p, n):
        return auc(p, n)

    def _fnr(p, n):
        return fnr_at_fpr(p, n, max_fpr)

    kw = {"input_core_dims": [[member_dim], [member_dim]], "vectorize": True}
    a = xr.apply_ufunc(_auc, pos, neg, **kw)
    f = xr.apply_ufunc(_fnr, pos, neg, **kw)
    grid = np.round(np.linspace(0.0, 1.0, 101), 12) if fpr_grid is None else np.asarray(fpr_grid, float)

    def _roc(p, n):
        return roc_on_grid(p, n, grid)

    r = xr.apply_ufunc(_roc, pos, neg, input_core_dims=[[member_dim], [member_dim]],
                       output_core_dims=[["fpr"]], vectorize=True)
    r = r.assign_coords(fpr=grid)
    a.attrs = {"long_name": "area under the ROC curve of the tau_K sentinel"}
    f.attrs = {"long_name": f"false-negative rate at FPR < {max_fpr:g}", "max_fpr": max_fpr}
    r.attrs = {"long_name": "ROC curve: largest TPR with FPR <= fpr"}
    return xr.Dataset({"auc": a, "fnr_at_fpr": f, "roc_tpr": r})
