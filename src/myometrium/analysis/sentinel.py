"""The closed-loop sentinel: the early-warning statistic of Sec. 3.3 computed online, acting on alpha.

:class:`SentinelController` is a :class:`myometrium.controllers.AbstractController`. It owns a
streaming :class:`~myometrium.analysis.ews.RollingEWS` (the SI's rolling windows of the observed
voltage, N_win = 4,096 steps every Delta = 512 steps), keeps the chosen metric on the chosen subset
(default the paper's avgpower on the controlled cells, ``\\overline{P}_C``) over the most recent
``W`` windows, and updates Kendall's tau_K of that series against time incrementally, one window
at a time (the concordant-minus-discordant count changes by the pairs of the window that leaves
and of the window that enters: O(W) integer operations, exactly :func:`~.ews.kendall_tau` of the
same W values). At every decision (every ``stride`` steps, default Delta) a member whose tau_K
exceeds theta, and whose last pulse is at least ``refractory`` time units old, fires a hormonal
pulse at t* (the decision time), which acts on the steps after t*:

``law="rate"`` (the paper's Eq. in Sec. 4)
    d alpha / dt = -r + kappa u(t), u = 1 on [t*, t* + w) and 0 otherwise, with -r the drift of
    the member's open-loop schedule: alpha(t) = alpha_sched(t) + kappa * clip(t - t*, 0, w)
    summed over the member's pulses (each pulse raises alpha by kappa w for good).
``law="exp"`` (the paper's equivalent transient offset)
    alpha(t) = alpha_sched(t) + Delta alpha * exp(-(t - t*) / tau_p) for t >= t*, summed over
    pulses.

Defaults (:class:`SentinelParams`). The paper gives the metric (avgpower), the subsets, N_win,
Delta and the rule "tau_K > theta triggers a pulse" (Sec. 3.3); it gives no number for theta,
kappa, w, the refractory time or the online look-back W. Chosen here, and parameters:

* ``W = 24`` windows: an online sentinel needs a memory much shorter than the run; 24 windows
  span 24 Delta + N_win = 16,384 steps (1,638 time units), 41 % of the SI's ramp. The exact null
  P(tau_K > 0.5) for 24 independent points is 2.5e-4 (:func:`~.ews.kendall_null_sf`); overlapping
  windows widen it, so the null ensemble measures the false-pulse rate.
* ``theta = 0.5``: a trend that a two-thirds majority of the pairs agree on.
* ``kappa = 1e-3`` per time unit, ``w = 51.2`` time units (one Delta at dt = 0.1): a pulse raises
  alpha by kappa w = 0.05, a quarter of the SI's transition ramp span (0.2), i.e. 1,000 time units of
  the SI's drift r = 5e-5.
* ``refractory = 409.6`` time units (N_win at dt = 0.1): the next pulse waits until a whole window
  lies after the previous one, so the statistic has seen the pulse's effect.
* ``Delta alpha = 0.05``, ``tau_p = 1000`` time units for the exponential law (the same initial
  lift as one rate pulse, relaxing over the SI's drift time for 0.05).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel, tau_K, Fig. 5) and Sec. 4 (actuation channel).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..controllers import AbstractController, ScheduleGains
from ..errors import ParameterError
from ..observers import RunInfo
from ..params import AbstractSchedule
from .ews import DEFAULT_STRIDE, DEFAULT_WINDOW, METRICS, SPECTRAL_METRICS, SUBSETS, Preprocessing, RollingEWS

__all__ = ["LAWS", "SentinelController", "SentinelParams", "pulse_offset"]

#: pulse laws: the rate form d alpha/dt = -r + kappa u(t), and the transient exponential offset
LAWS = ("rate", "exp")


def _num(name: str, v, lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise ParameterError(name, "a finite number", v)
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ParameterError(name, f"{'>' if lo_open else '>='} {lo:g}", v)
    if hi is not None and v > hi:
        raise ParameterError(name, f"<= {hi:g}", v)
    return float(v)


def _int(name: str, v, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ParameterError(name, f"an integer >= {lo}", v)
    return int(v)


@dataclass(frozen=True)
class SentinelParams:
    """Parameters of the closed-loop sentinel (module docstring: defaults and why).

    Attributes
    ----------
    theta : decision threshold on tau_K, in [-1, 1].
    kappa : pulse height of the rate law (per time unit), >= 0.
    width : pulse width w (time units), > 0.
    refractory : least time between two pulses of a member (time units), >= 0.
    law : "rate" (d alpha/dt = -r + kappa u) or "exp" (alpha + Delta alpha e^{-(t - t*)/tau_p}).
    delta_alpha, tau_p : the exponential law's lift (>= 0) and relaxation time (> 0).
    metric, subset : the statistic (one of METRICS) and the cells it is averaged on (SUBSETS).
    W : look-back of tau_K in windows (>= 3).
    window, ews_stride : N_win and Delta of the rolling windows (steps).
    stride : steps between decisions; must divide ``ews_stride`` (a decision between two windows
        would read nothing new) and hence ``window``.
    field : the observed field ("V_obs": V plus the observation noise sigma_obs, as the SI; or "V").
    alpha_max : optional cap on alpha (the gain the hormone can reach); None: no cap.
    """

    theta: float = 0.5
    kappa: float = 1.0e-3
    width: float = 51.2
    refractory: float = 409.6
    law: str = "rate"
    delta_alpha: float = 0.05
    tau_p: float = 1000.0
    metric: str = "avgpower"
    subset: str = "controlled"
    W: int = 24
    window: int = DEFAULT_WINDOW
    ews_stride: int = DEFAULT_STRIDE
    stride: int = DEFAULT_STRIDE
    field: str = "V_obs"
    alpha_max: float | None = None

    def __post_init__(self) -> None:
        _num("theta", self.theta, -1.0, 1.0)
        _num("kappa", self.kappa, 0.0)
        _num("width", self.width, 0.0, lo_open=True)
        _num("refractory", self.refractory, 0.0)
        if self.law not in LAWS:
            raise ParameterError("law", f"one of {LAWS}", self.law)
        _num("delta_alpha", self.delta_alpha, 0.0)
        _num("tau_p", self.tau_p, 0.0, lo_open=True)
        if self.metric not in METRICS:
            raise ParameterError("metric", f"one of {METRICS}", self.metric)
        if self.subset not in SUBSETS:
            raise ParameterError("subset", f"one of {SUBSETS}", self.subset)
        _int("W", self.W, 3)
        _int("window", self.window, 4)
        _int("ews_stride", self.ews_stride, 1)
        _int("stride", self.stride, 1)
        if self.ews_stride % self.stride or self.window % self.stride:
            raise ParameterError("stride", f"a divisor of the rolling window's stride ({self.ews_stride}) "
                                 f"and length ({self.window})", self.stride)
        if self.field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", self.field)
        if self.alpha_max is not None:
            _num("alpha_max", self.alpha_max, 0.0)

    @property
    def lift(self) -> float:
        """The largest rise of alpha one pulse can give (kappa w, or Delta alpha)."""
        return self.kappa * self.width if self.law == "rate" else self.delta_alpha

    def to_dict(self) -> dict:
        return asdict(self)


def pulse_offset(s: np.ndarray, p: SentinelParams) -> np.ndarray:
    """The rise of alpha at time ``s`` after a pulse (0 for s < 0): kappa clip(s, 0, w) or
    Delta alpha e^{-s / tau_p} (Sec. 4)."""
    s = np.asarray(s, dtype=float)
    if p.law == "rate":
        return p.kappa * np.clip(s, 0.0, p.width)
    with np.errstate(over="ignore"):
        return np.where(s >= 0.0, p.delta_alpha * np.exp(-np.maximum(s, 0.0) / p.tau_p), 0.0)


class SentinelController(AbstractController):
    """The early-warning sentinel of Sec. 3.3 with the actuation channel of Sec. 4, per member.

    Parameters
    ----------
    params : SentinelParams
    prep : Preprocessing
        The rolling windows' preprocessing (SI: all steps on).

    Notes
    -----
    :meth:`result` gives ``ctrl_ews`` (member, ctrl_window, metric, subset: every rolling metric
    the observer computed; the periodogram metrics are NaN unless the trigger's metric is one of
    them, since the FFT is skipped otherwise), ``ctrl_metric`` and ``ctrl_tau`` (member, ctrl_window: the online metric
    and tau_K at each window end, NaN before W windows), ``ctrl_alpha`` (member, decision: alpha
    at each decision step, the pulse fired there included), ``n_pulses`` (member) and every pulse
    as ``pulse_member`` (global member id), ``pulse_step``, ``pulse_time`` (pulse). All of it is a function of one
    member's observations, so a member gives the same bits in any batch.
    """

    def __init__(self, params: SentinelParams | None = None, prep: Preprocessing = Preprocessing()):
        self.params = params if params is not None else SentinelParams()
        if not isinstance(self.params, SentinelParams):
            raise ParameterError("params", "a SentinelParams instance", type(self.params).__name__)
        self.stride = self.params.stride
        # the periodogram only where the trigger reads it (avgpower, the default, needs no FFT)
        self._ews = RollingEWS(window=self.params.window, stride=self.params.ews_stride, prep=prep,
                               field=self.params.field, spectral=self.params.metric in SPECTRAL_METRICS)

    @property
    def observers(self):
        return (self._ews,)

    def start(self, schedules: Sequence[AbstractSchedule], dt: float, info: RunInfo) -> None:
        p = self.params
        B = info.n_members
        ctrl = info.controlled.reshape(B, -1).astype(bool)
        n_sub = {"controlled": ctrl.sum(1), "uncontrolled": (~ctrl).sum(1), "all": np.full(B, ctrl.shape[1])}
        if (n_sub[p.subset] == 0).any():
            raise ParameterError("subset", "a set of cells that is not empty in every member "
                                 f"(a member has no {p.subset} cells)", p.subset)
        self.dt = float(dt)
        self.B = B
        self._ids = np.asarray(info.member_ids if info.member_ids is not None else range(B), dtype=np.int64)
        self._base = ScheduleGains(schedules, dt)
        self._mi = METRICS.index(p.metric)
        self._si = SUBSETS.index(p.subset)
        self._seen = 0  # windows of the RollingEWS consumed
        self._ring = np.full((B, p.W), np.nan)  # last W metric values, oldest at column _head
        self._head = 0
        self._n = 0  # values in the ring
        self._S = np.zeros(B, dtype=np.int64)  # concordant - discordant pairs of the ring
        self._metric: list[np.ndarray] = []
        self._all: list[np.ndarray] = []  # every window's 4 x 3 metrics (the curves the statistic is one of)
        self._tau: list[np.ndarray] = []
        self._wend: list[int] = []
        self._alpha: list[np.ndarray] = []
        self._dsteps: list[int] = []
        self._last = np.full(B, -np.inf)  # time of each member's last pulse
        self._pulses: list[list[float]] = [[] for _ in range(B)]  # pulse times t* per member
        self._pulse_rows: list[tuple[int, int]] = []  # (step, member index) in firing order

    # --------------------------------------------------------------------- the online statistic
    def _push(self, y: np.ndarray) -> np.ndarray:
        """Add one window's metric (B,), update the pair count, return tau_K (NaN before W values)."""
        W = self.params.W
        if self._n == W:
            old = self._ring[:, self._head]
            rest = np.delete(self._ring, self._head, axis=1)
            # the oldest value leaves: its pairs with the later values go
            self._S -= _sign_count(rest - old[:, None])
            self._S += _sign_count(y[:, None] - rest)
            self._ring[:, self._head] = y
            self._head = (self._head + 1) % W
        else:
            prev = self._ring[:, : self._n]
            self._S += _sign_count(y[:, None] - prev)
            self._ring[:, self._n] = y
            self._n += 1
        if self._n < W:
            return np.full(self.B, np.nan)
        tau = self._S / (W * (W - 1) / 2)
        return np.where(np.isnan(self._ring).any(axis=1), np.nan, tau)

    def decide(self, k: int, active: np.ndarray) -> None:
        p = self.params
        ews = self._ews
        tau = np.full(self.B, np.nan)
        while self._seen < len(ews._out):
            y = ews._out[self._seen][:, self._mi, self._si]
            tau = self._push(np.asarray(y, dtype=float))
            self._metric.append(y.copy())
            self._all.append(np.array(ews._out[self._seen], copy=True))
            self._tau.append(tau)
            self._wend.append(int(ews._ends[self._seen]))
            self._seen += 1
        t = k * self.dt
        # each member fires on its own tau_K and its own refractory clock
        with np.errstate(invalid="ignore"):
            fire = active & (tau > p.theta) & (t - self._last >= p.refractory - 1e-9 * self.dt)
        for b in np.flatnonzero(fire):
            self._pulses[b].append(t)
            self._last[b] = t
            self._pulse_rows.append((int(k), int(b)))
        self._alpha.append(self._alpha_at(np.array([t]))[:, 0])
        self._dsteps.append(int(k))

    # --------------------------------------------------------------------- the gains
    def _alpha_at(self, t: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
        """alpha of every member at times t (B, len(t)): open-loop part plus the pulses' offsets."""
        if base is None:
            base = np.stack([np.asarray(s.alpha(t), dtype=float) for s in
                             (self._base._unique[i] for i in self._base._index)])
        out = np.array(base, dtype=float, copy=True)
        for b, times in enumerate(self._pulses):
            for ts in times:
                out[b] += pulse_offset(t - ts, self.params)
        if self.params.alpha_max is not None:
            np.minimum(out, self.params.alpha_max, out=out)
        return out

    def table(self, k0: int, n: int) -> np.ndarray:
        t = (k0 + 0.5 * np.arange(2 * n + 1)) * self.dt
        return np.ascontiguousarray(self._alpha_at(t, self._base.table(k0, n)))

    def maximum(self, steps: int) -> float:
        """Open-loop maximum plus the most the pulses can add: one lift per refractory time (at most one
        per decision), or the cap."""
        p = self.params
        T = steps * self.dt
        n_dec = steps // p.stride
        n_max = n_dec if p.refractory <= 0 else min(n_dec, int(T // p.refractory) + 1)
        bound = self._base.maximum(steps) + n_max * p.lift
        return min(bound, p.alpha_max) if p.alpha_max is not None else bound

    # --------------------------------------------------------------------- the result
    def result(self) -> xr.Dataset:
        B = self.B
        nw = len(self._wend)
        metric = np.stack(self._metric, axis=1) if nw else np.zeros((B, 0))
        tau = np.stack(self._tau, axis=1) if nw else np.zeros((B, 0))
        curves = np.stack(self._all, axis=1) if nw else np.zeros((B, 0, len(METRICS), len(SUBSETS)))
        nd = len(self._dsteps)
        alpha = np.stack(self._alpha, axis=1) if nd else np.zeros((B, 0))
        rows = np.asarray(self._pulse_rows, dtype=np.int64).reshape(-1, 2)
        wend = np.asarray(self._wend, dtype=np.int64)
        dsteps = np.asarray(self._dsteps, dtype=np.int64)
        attrs = {"sentinel": json.dumps(self.params.to_dict())}
        return xr.Dataset(
            {
                "ctrl_metric": (("member", "ctrl_window"), metric,
                                {"long_name": f"online {self.params.metric}_{self.params.subset}"}),
                "ctrl_ews": (("member", "ctrl_window", "metric", "subset"), curves,
                             {"long_name": "online rolling EWS metrics (all metrics and subsets)"}),
                "ctrl_tau": (("member", "ctrl_window"), tau,
                             {"long_name": "online Kendall tau_K over the last W windows", "W": self.params.W}),
                "ctrl_alpha": (("member", "decision"), alpha, {"long_name": "alpha at each decision step"}),
                "n_pulses": (("member",), np.array([len(x) for x in self._pulses], dtype=np.int64),
                             {"long_name": "hormonal pulses fired", **attrs}),
                "pulse_member": (("pulse",), self._ids[rows[:, 1]], {"long_name": "member pulsed"}),
                "pulse_step": (("pulse",), rows[:, 0], {"long_name": "step of the pulse (t* / dt)"}),
                "pulse_time": (("pulse",), rows[:, 0] * self.dt, {"long_name": "pulse time t*"}),
            },
            coords={"ctrl_window_end_step": ("ctrl_window", wend), "metric": list(METRICS),
                    "subset": list(SUBSETS),
                    "decision_step": ("decision", dsteps)},
        )

    def drain(self) -> dict[str, np.ndarray]:
        """Hand over the records gathered since the last drain (or the start) and forget them.

        For a controller kept alive across many runs (the explorer's
        :class:`myometrium.app.session.SentinelChain`): memory then stays flat however long it
        runs. What decides the next pulses (the last W values, the pair count, the pulse times,
        the rolling windows' ring) is kept; :meth:`result` afterwards holds only what came after.

        Returns
        -------
        dict
            ``window_end_step`` (n,), ``metric`` and ``tau`` (B, n): each new window; ``decision_step``
            (m,), ``alpha`` (B, m): each new decision; ``pulse_step``, ``pulse_member`` (global id)
            (p,): each new pulse, in firing order.
        """
        B = self.B
        rows = np.asarray(self._pulse_rows, dtype=np.int64).reshape(-1, 2)
        out = {
            "window_end_step": np.asarray(self._wend, dtype=np.int64),
            "metric": np.stack(self._metric, axis=1) if self._metric else np.zeros((B, 0)),
            "tau": np.stack(self._tau, axis=1) if self._tau else np.zeros((B, 0)),
            "decision_step": np.asarray(self._dsteps, dtype=np.int64),
            "alpha": np.stack(self._alpha, axis=1) if self._alpha else np.zeros((B, 0)),
            "pulse_step": rows[:, 0].copy(),
            "pulse_member": self._ids[rows[:, 1]],
        }
        for lst in (self._metric, self._all, self._tau, self._wend, self._alpha, self._dsteps, self._pulse_rows):
            lst.clear()
        # the rolling windows decide() has consumed go too
        del self._ews._out[: self._seen], self._ews._ends[: self._seen]
        self._seen = 0
        return out


def _sign_count(d: np.ndarray) -> np.ndarray:
    """Row sums of sign(d) as integers (NaN counts 0; a NaN in the ring makes tau NaN anyway)."""
    return (np.greater(d, 0).sum(axis=1) - np.less(d, 0).sum(axis=1)).astype(np.int64)
