"""Onset and offset of sustained oscillations on slowly ramped runs (dynamic bifurcations).

On a run whose gain alpha(t) is slowly ramped down through the Hopf point and back up (Sec. 3.2,
Eq. 6), the paper's "alpha at which sustained oscillations are first observed" needs an explicit
criterion. The one implemented here:

1. **Block amplitude.** The (recorded or streamed) voltage is cut into consecutive blocks of
   ``window`` time units, aligned on global step multiples. In each block a straight line is fitted
   to V by least squares (this removes the slowly moving equilibrium V*(alpha(t)), which drifts by
   r dV*/dalpha per unit time) and the block amplitude is ``a = sqrt(2) * RMS(residual)``: the
   amplitude of V about its slowly moving equilibrium (exactly the amplitude for a sinusoid over an
   integer number of periods). Default ``window = 30`` time units, about one period 2 pi / omega_c
   of the single cell at alpha_c (omega_c = 0.224, period 28).
2. **Threshold.** A block is "oscillating" when ``a > threshold`` (default 1e-2 in V units: the
   developed limit cycle has a ~ 0.3, the noise-driven fluctuations of Fig. 3c (sigma <= 1e-5) stay
   below 1e-3, and the linear mode grows through a factor 10 within a few periods, so the onset in
   alpha moves by O(r / q) when the threshold moves by a decade; see the threshold table of Fig. 3a).
   With ``baseline_blocks > 0`` the threshold of each site is raised to
   ``max(threshold, baseline_factor * median(a over the first baseline_blocks blocks))``, for noisy
   runs whose fluctuation floor is not negligible (lattice with sigma = 0.05, Fig. 3d).
3. **Sustained.** The onset is the first run of ``k`` consecutive oscillating blocks (default 3,
   "sustained for about three periods"); the offset, on the way back, the first run of ``k``
   consecutive non-oscillating blocks after the onset.
4. **Time.** The onset (offset) time is the threshold crossing of log a, interpolated linearly
   between the centres of the last block below (above) and the first block of the run; the
   growth near onset is exponential, so log-linear interpolation removes most of the block
   quantisation (a block spans r * window in alpha: 3e-4 at r = 1e-5 but 0.03 at r = 1e-3).
   Before the first block there is nothing to interpolate from and the block centre is used.

The same state machine serves recorded series (:func:`detect_onset`) and streaming runs
(:class:`OnsetObserver`, an :class:`~myometrium.observers.AbstractObserver` that keeps one block of
samples per site and can stop a member once its onset is confirmed), so that long lattice runs keep
no trajectory.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (6)-(8) and Fig. 3; Baer, Erneux & Rinzel, SIAM J. Appl.
Math. 49 (1989) 55; Berglund & Gentz, *Noise-induced phenomena in slow-fast dynamical systems* (2006).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..errors import ParameterError
from ..observers import AbstractObserver, RunInfo
from ..params import AbstractSchedule
from ..validate import finite_real, int_at_least

__all__ = [
    "BlockAmplitude",
    "OnsetCriterion",
    "OnsetObserver",
    "OnsetResult",
    "SustainedRun",
    "alpha_at",
    "block_amplitude",
    "detect_onset",
]

_TINY = 1e-300  # floor under amplitudes before taking logs (an exactly constant block has a = 0)


@dataclass(frozen=True)
class OnsetCriterion:
    """Parameters of the onset/offset criterion (see the module docstring).

    Attributes
    ----------
    window : block length in model time units (default 30, about one period at alpha_c).
    threshold : block amplitude (V units) above which a block counts as oscillating.
    k : consecutive oscillating blocks that make the oscillation "sustained" (and consecutive quiet
        blocks that make the offset).
    baseline_blocks : number of initial blocks (after ``t_start``) used to measure each site's
        fluctuation floor; 0 switches the floor off. No detection happens during these blocks.
    baseline_factor : the per-site threshold is ``max(threshold, baseline_factor * floor)``.
    t_start : blocks ending before this time are ignored (burn-in of a lattice started from small
        random values).
    """

    window: float = 30.0
    threshold: float = 1.0e-2
    k: int = 3
    baseline_blocks: int = 0
    baseline_factor: float = 10.0
    t_start: float = 0.0

    def __post_init__(self) -> None:
        finite_real("window", self.window, lo=0.0, strict=True, allowed="> 0 (time units)")
        finite_real("threshold", self.threshold, lo=0.0, strict=True, allowed="> 0")
        int_at_least("k", self.k, 1)
        int_at_least("baseline_blocks", self.baseline_blocks, 0)
        finite_real("baseline_factor", self.baseline_factor, lo=0.0, strict=True, allowed="> 0")
        finite_real("t_start", self.t_start, lo=0.0, allowed=">= 0")

    def block_steps(self, dt: float, stride: int = 1) -> int:
        """Samples per block for step ``dt`` and recording ``stride`` (at least 3)."""
        n = round(self.window / (dt * stride))
        if n < 3:
            raise ParameterError(
                "window", f">= 3 samples (3 * dt * stride = {3 * dt * stride:g})", self.window
            )
        return n

    def to_dict(self) -> dict:
        return asdict(self)


class BlockAmplitude:
    """Streaming block amplitude ``sqrt(2) RMS(V - linear fit)`` over blocks of ``n`` samples.

    Feed samples with :meth:`push` (shape (n_samples, S) for S sites); completed blocks are returned
    as ``(index, amplitude[S])`` pairs. The current block is buffered (n x S values) and reduced only
    when complete, site by site along contiguous rows, so a site's amplitudes are the same bits
    however the samples were chunked and however many sites share the batch. The sums are taken of
    u = V - (first sample of the block), which avoids cancellation.
    """

    def __init__(self, n: int, n_sites: int):
        if n < 3:
            raise ParameterError("block samples", ">= 3", n)
        self.n = int(n)
        self.j = 0
        self.block = 0
        self.buf = np.zeros((int(n_sites), self.n))
        jj = np.arange(self.n, dtype=float)
        self._j = jj
        self._jbar = jj.mean()
        self._sxx = float(((jj - self._jbar) ** 2).sum())

    def push(self, x: np.ndarray) -> list[tuple[int, np.ndarray]]:
        out = []
        m = x.shape[0]
        i = 0
        while i < m:
            take = min(self.n - self.j, m - i)
            self.buf[:, self.j : self.j + take] = x[i : i + take].T
            self.j += take
            i += take
            if self.j == self.n:
                n = self.n
                u = self.buf - self.buf[:, :1]
                s1 = u.sum(axis=1)
                s2 = (u * u).sum(axis=1)
                sxy = (u * self._j).sum(axis=1) - self._jbar * s1
                rss = s2 - s1 * s1 / n - sxy * sxy / self._sxx
                out.append((self.block, np.sqrt(2.0 * np.maximum(rss, 0.0) / n)))
                self.block += 1
                self.j = 0
        return out


def _cross(a0, t0, a1, t1, thr):
    """Time where log a crosses log thr on the segment (t0, a0) -> (t1, a1); t1 where undefined."""
    la0 = np.log(np.maximum(a0, _TINY))
    la1 = np.log(np.maximum(a1, _TINY))
    lt = np.log(thr)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = (lt - la0) / (la1 - la0)
    ok = np.isfinite(s) & np.isfinite(a0) & (s >= 0) & (s <= 1)
    return np.where(ok, t0 + np.where(ok, s, 1.0) * (t1 - t0), t1)


class SustainedRun:
    """The onset/offset state machine of the criterion, vectorised over S sites.

    Call :meth:`step` once per block with the block amplitude, its centre time and a mask of the
    sites that are live. ``onset``/``offset`` hold the interpolated times (NaN until found).
    """

    def __init__(self, crit: OnsetCriterion, n_sites: int):
        self.crit = crit
        self.phase = np.zeros(n_sites, dtype=np.int8)  # 0 waiting, 1 oscillating, 2 stopped again
        self.run = np.zeros(n_sites, dtype=np.int64)
        self.cand = np.full(n_sites, np.nan)
        self.onset = np.full(n_sites, np.nan)
        self.offset = np.full(n_sites, np.nan)
        self.prev_a = np.full(n_sites, np.nan)
        self.prev_t = np.nan
        self.n_seen = 0
        self._base: list[np.ndarray] = []
        self.thr = np.full(n_sites, float(crit.threshold))
        self.floor = np.full(n_sites, np.nan)

    def step(self, a: np.ndarray, tc: float, live: np.ndarray | None = None) -> None:
        c = self.crit
        live = np.ones(a.shape, dtype=bool) if live is None else np.asarray(live, dtype=bool)
        if self.n_seen < c.baseline_blocks:
            self._base.append(np.array(a, copy=True))
            self.n_seen += 1
            if self.n_seen == c.baseline_blocks:
                self.floor = np.median(np.stack(self._base), axis=0)
                self.thr = np.maximum(c.threshold, c.baseline_factor * self.floor)
                self._base = []
            self.prev_a = np.where(live, a, self.prev_a)
            self.prev_t = tc
            return
        self.n_seen += 1
        for ph, cond, dest in ((0, a > self.thr, self.onset), (1, a < self.thr, self.offset)):
            sel = live & (self.phase == ph)
            hit = sel & cond
            start = hit & (self.run == 0)
            if start.any():
                self.cand[start] = _cross(
                    self.prev_a[start], self.prev_t, a[start], tc, self.thr[start]
                )
            self.run[sel] = np.where(cond[sel], self.run[sel] + 1, 0)
            done = sel & (self.run >= c.k)
            if done.any():
                dest[done] = self.cand[done]
                self.phase[done] = ph + 1
                self.run[done] = 0
        self.prev_a = np.where(live, a, self.prev_a)
        self.prev_t = tc


@dataclass(frozen=True)
class OnsetResult:
    """Onset/offset times found on recorded series (arrays over the leading axes of the input).

    ``block_time``/``amplitude`` are the block centres and block amplitudes the decision was made on.
    """

    onset_time: np.ndarray
    offset_time: np.ndarray
    block_time: np.ndarray
    amplitude: np.ndarray
    threshold: np.ndarray


def block_amplitude(v: np.ndarray, dt: float, window: float, *, stride: int = 1, t0: float = 0.0):
    """Block centres and block amplitudes of a recorded series.

    Parameters
    ----------
    v : array (..., n)
        Samples of V every ``stride`` steps of length ``dt``, the first at time ``t0``.
    dt, window, stride, t0 : see :class:`OnsetCriterion`.

    Returns
    -------
    t_centre : (n_blocks,) block centre times; amplitude : (..., n_blocks).
    """
    v = np.asarray(v, dtype=float)
    lead = v.shape[:-1]
    n = OnsetCriterion(window=window).block_steps(dt, stride)
    acc = BlockAmplitude(n, int(np.prod(lead, dtype=int)))
    blocks = acc.push(v.reshape(-1, v.shape[-1]).T)
    amp = np.stack([b for _, b in blocks], axis=-1) if blocks else np.zeros((acc.buf.shape[0], 0))
    h = dt * stride
    tc = t0 + h * (np.arange(len(blocks)) * n + 0.5 * (n - 1))
    return tc, amp.reshape(*lead, len(blocks))


def detect_onset(
    v: np.ndarray,
    dt: float,
    crit: OnsetCriterion | None = None,
    *,
    stride: int = 1,
    t0: float = 0.0,
) -> OnsetResult:
    """Onset and offset of sustained oscillation on recorded series ``v`` (..., n).

    The series must start where the criterion's blocks start (time ``t0``, a block boundary).

    References
    ----------
    Paper, Sec. 3.2 ("the value of alpha at which sustained oscillations are first observed").
    """
    crit = crit or OnsetCriterion()
    tc, amp = block_amplitude(v, dt, crit.window, stride=stride, t0=t0)
    lead = amp.shape[:-1]
    a2 = amp.reshape(-1, amp.shape[-1])
    sm = SustainedRun(crit, a2.shape[0])
    half = 0.5 * crit.block_steps(dt, stride) * dt * stride
    for j in range(a2.shape[1]):
        if tc[j] + half < crit.t_start:
            continue
        sm.step(a2[:, j], float(tc[j]))
    return OnsetResult(
        sm.onset.reshape(lead), sm.offset.reshape(lead), tc, amp, sm.thr.reshape(lead)
    )


def alpha_at(schedule: AbstractSchedule | Sequence[AbstractSchedule], t: np.ndarray) -> np.ndarray:
    """alpha(t) of one schedule, or of one schedule per leading entry of ``t`` (NaN stays NaN)."""
    t = np.asarray(t, dtype=float)
    if isinstance(schedule, AbstractSchedule):
        out = schedule.alpha(np.nan_to_num(t))
        return np.where(np.isfinite(t), out, np.nan)
    scheds = list(schedule)
    if t.shape[0] != len(scheds):
        raise ParameterError("schedules", f"one per member ({t.shape[0]})", len(scheds))
    return np.stack([alpha_at(s, t[i]) for i, s in enumerate(scheds)])


class OnsetObserver(AbstractObserver):
    """Streaming onset/offset detector: per-site onset and offset times, no trajectory kept.

    Parameters
    ----------
    criterion : OnsetCriterion
    stride : record V every ``stride`` steps (the block holds ``window / (dt stride)`` samples).
    field : ``"V"`` or ``"V_obs"``.
    stop : ``None``, ``"onset"`` or ``"offset"``: :meth:`finished` is True for a member once every one
        of its sites has an onset (offset), so ``simulate(..., until=obs)`` stops it.
    schedules : optional, one schedule per member (or one for all): adds ``onset_alpha`` and
        ``offset_alpha`` to the result.
    keep_series : keep the block amplitude of every site (member, block, y, x) -- only for small L.

    Result variables: ``onset_time``, ``offset_time`` (member, y, x); with schedules ``onset_alpha``,
    ``offset_alpha``; ``onset_threshold`` (the per-site threshold used); with ``keep_series``,
    ``block_amplitude`` (member, block, y, x) and coordinate ``block_time``.
    """

    def __init__(
        self,
        criterion: OnsetCriterion | None = None,
        stride: int = 1,
        field: str = "V",
        stop: str | None = None,
        schedules=None,
        keep_series: bool = False,
    ):
        self.crit = criterion or OnsetCriterion()
        int_at_least("stride", stride, 1)
        if field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", field)
        if stop not in (None, "onset", "offset"):
            raise ParameterError("stop", "None, 'onset' or 'offset'", stop)
        self.stride = int(stride)
        self.fields = (field,)
        self.field = field
        self.stop = stop
        self.schedules = schedules
        self.keep_series = bool(keep_series)

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        self.n = self.crit.block_steps(info.dt, self.stride)
        S = info.n_members * info.L * info.L
        self._acc = BlockAmplitude(self.n, S)
        self._sm = SustainedRun(self.crit, S)
        self._series: list[np.ndarray] = []
        self._tc: list[float] = []
        self._first: int | None = None
        self._live = np.ones(S, dtype=bool)

    def update(self, first_step: int, data: Mapping[str, np.ndarray], active: np.ndarray) -> None:
        x = data[self.field]
        B, m = x.shape[0], x.shape[1]
        if self._first is None:
            self._first = int(first_step)
        L2 = self.info.L * self.info.L
        live = np.repeat(np.asarray(active, dtype=bool), L2)
        flat = np.ascontiguousarray(np.moveaxis(x, 1, 0)).reshape(m, B * L2)
        h = self.info.dt * self.stride
        half = 0.5 * self.n * h
        for jb, a in self._acc.push(flat):
            tc = self.info.dt * self._first + h * (jb * self.n + 0.5 * (self.n - 1))
            if self.keep_series:
                self._series.append(np.where(live, a, np.nan))
                self._tc.append(tc)
            if tc + half < self.crit.t_start:
                continue
            self._sm.step(a, tc, live)

    def finished(self) -> np.ndarray | None:
        if self.stop is None:
            return None
        need = 1 if self.stop == "onset" else 2
        B, L = self.info.n_members, self.info.L
        return (self._sm.phase.reshape(B, L * L) >= need).all(axis=1)

    def result(self) -> xr.Dataset:
        B, L = self.info.n_members, self.info.L
        dims = ("member", "y", "x")
        on = self._sm.onset.reshape(B, L, L)
        off = self._sm.offset.reshape(B, L, L)
        out = {
            "onset_time": (
                dims,
                on,
                {"long_name": "onset time of sustained oscillation", "units": "time"},
            ),
            "offset_time": (
                dims,
                off,
                {"long_name": "offset time (oscillation stops again)", "units": "time"},
            ),
            "onset_threshold": (
                dims,
                self._sm.thr.reshape(B, L, L),
                {"long_name": "block-amplitude threshold used"},
            ),
        }
        if self.schedules is not None:
            sch = self.schedules
            if isinstance(sch, AbstractSchedule):
                sch = [sch] * B
            out["onset_alpha"] = (
                dims,
                alpha_at(list(sch), on.reshape(B, -1)).reshape(B, L, L),
                {"long_name": "alpha at onset"},
            )
            out["offset_alpha"] = (
                dims,
                alpha_at(list(sch), off.reshape(B, -1)).reshape(B, L, L),
                {"long_name": "alpha at offset"},
            )
        coords = {}
        if self.keep_series:
            arr = np.stack(self._series, axis=0) if self._series else np.zeros((0, B * L * L))
            out["block_amplitude"] = (
                ("member", "block", "y", "x"),
                np.moveaxis(arr.reshape(-1, B, L, L), 0, 1),
                {"long_name": "block amplitude sqrt(2) RMS(V - linear fit)"},
            )
            coords["block_time"] = ("block", np.asarray(self._tc))
        ds = xr.Dataset(out, coords=coords)
        ds.attrs["onset_criterion"] = str(self.crit.to_dict())
        return ds
