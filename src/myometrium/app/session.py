"""The explorer's run: the lattice advanced a few steps at a time through :func:`simulate`.

No physics here: each call of :meth:`LiveRun.advance` is one :func:`myometrium.engine.simulate`
call on the current state (a :class:`myometrium.tissue.Tissue` whose initial state is the last
final state), with the schedule shifted to the run's clock (:class:`Shifted`). Between calls the
run keeps the state, the clock, running statistics (:class:`myometrium.live.RunningStats`: f_o,
the rolling power and mu_bar, memory flat) and a ring of recent frames for the V(t) of a clicked
site.

What chaining calls changes, and what it does not:

* Without noise and delay the chained run is the one long run, bit for bit (each step depends
  on the state alone; tests/test_explorer.py checks it against a single call).
* Noise: the engine's noise is a counter-based stream keyed by (member key, step) and every call
  counts steps from 0, so each call gets its own key (stream 2 of ``SeedSequence(seed)``, counted
  by call). The noise is as white and as strong as in one long run, not the same numbers.
* Delay (tau > 0): a call starts its delay buffer from its initial V; the public API carries no
  history between calls, so the explorer offers no tau (use ``simulate`` or ``animate``).
* The pathways' time-dependent inputs are read on the run's clock, offset by the time already
  played K dt: alpha(t), D(t) and sigma(t) through :class:`Shifted` on the step grid (the values
  of one long call, bit for bit, on a ramp too), the release times as t_i' = (k_i - K) dt, with
  k_i the step at which one long run releases site i (:func:`release_steps`) and 0 for a site
  released already (the engine releases it at the call's first step, and its gain stays 0).
  Without noise a chained run with a D(t) ramp or a release is the one long run, bit for bit;
  with noise (a sigma(t) ramp, ell_n > 0) it is one run driven by the calls' white fields
  (tests/test_explorer.py checks both).
* The noise's correlation time tau_n and the refractory controller carry state inside one call
  (the Ornstein-Uhlenbeck variable, the clock of the last crossing) that a new call starts
  afresh, and ``simulate`` takes no initial value for it: :class:`Settings` refuses them.

The closed loop (``Settings.closed_loop``: the sentinel of Sec. 3.3 firing hormonal pulses,
:class:`myometrium.analysis.sentinel.SentinelController`) needs state that outlives a call: the
rolling windows' ring of the last N_win frames, the last W metric values and their Kendall pair
count, the pulse times and the refractory clock. The run keeps one ``SentinelController`` alive
and feeds it call by call (:class:`SentinelChain`), rather than copying its state out and back in
at every call: the sentinel's own code is then the only code that updates that state, so the
chained run cannot drift from what ``simulate(controller=SentinelController(...))`` does.
:class:`SentinelChain` shows the sentinel the clock of one long run (step indices shifted by the
steps already run), and :meth:`LiveRun.advance` ends a call at every multiple of the sentinel's
decision stride (a frame that spans one is cut there), so the sentinel decides at the same steps
as in one long call. Without noise the chained closed loop is the one long run, bit for bit: the
V field, alpha(t), every window's tau_K and every pulse time (tests/test_explorer.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..analysis.sentinel import SentinelController, SentinelParams
from ..controllers import AbstractController
from ..engine import DEFAULT_P_TH, simulate, tissues_for
from ..errors import ParameterError
from ..live import RunningStats
from ..model.stability import max_stable_dt
from ..observers import AbstractObserver, RunInfo
from ..params import (
    AbstractSchedule,
    BurnInRamp,
    CellParams,
    Constant,
    ControlMapParams,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from ..tissue import Tissue, member_rng, realise_control_map

__all__ = ["REALISATION_KEYS", "RELEASE_KEYS", "LiveRun", "SentinelChain", "Settings", "Shifted",
           "release_steps"]

#: Settings that define the quenched realisation: changing one draws a new tissue and restarts.
REALISATION_KEYS = ("L", "nc", "f", "seed")

#: Settings that define the release times: changing one redraws them (stream 2 of the seed, as
#: :func:`myometrium.engine.tissues_for` draws them) and keeps the state and the clock.
RELEASE_KEYS = ("release", "release_t0", "release_t1", "release_speed")

#: The explorer's release kinds (``"map"``, an array of times, has no control on the page).
RELEASES = ("none", "uniform", "front")

#: Allowed value of a parameter whose state a fresh ``simulate`` call re-initialises.
NOT_CARRIED = "0 in the explorer (its state is not carried across frames)"

#: Sentinel parameters that act on the running sentinel; a change of any other one (or of dt)
#: starts a new sentinel (kappa and w would rewrite the lift of the pulses already fired, the
#: metric and subset the meaning of the tau_K history).
SENTINEL_LIVE_KEYS = ("theta", "refractory")


@dataclass(frozen=True)
class Shifted(AbstractSchedule):
    """``base`` seen from a clock that started at ``t0``: alpha(t) = base.alpha(t + t0).

    With ``dt`` > 0, ``t0`` is read as a whole number of steps K = round(t0 / dt), and a time on
    the half-step grid of a call, t = (j / 2) dt, is read as ((j / 2) + K) dt: the very number the
    engine stamps on that stage in one long call (``(k0 + j / 2) dt``, :class:`myometrium.controllers.ScheduleGains`),
    where t + t0 would differ from it at round-off. A chain of calls then sees the schedule's values
    of one long call bit for bit, on a ramp too. Other times are read as t + t0.

    Parameters
    ----------
    base : AbstractSchedule
        The schedule on the run's clock (its values: alpha, D or sigma).
    t0 : float
        The time already played.
    dt : float
        The step (0: the plain shift t + t0).

    Examples
    --------
    >>> from myometrium.params import BurnInRamp
    >>> ramp = BurnInRamp(1.0, 0.5, t_burn=0.0, t_ramp=3.0)
    >>> t_long = (7 + 0.5 * np.arange(5)) * 0.1      # steps 7, 8 of one long call
    >>> t_call = (0 + 0.5 * np.arange(5)) * 0.1      # the same steps in a call from step 7
    >>> bool((Shifted(ramp, 7 * 0.1, 0.1).alpha(t_call) == ramp.alpha(t_long)).all())
    True
    """

    base: AbstractSchedule = field(default_factory=lambda: Tabulated())
    t0: float = 0.0
    dt: float = 0.0
    kind: ClassVar[str] = "shifted"

    def alpha(self, t):
        t = np.asarray(t, dtype=float)
        if not self.dt > 0:
            return self.base.alpha(t + self.t0)
        k = float(round(self.t0 / self.dt))
        u = 2.0 * t / self.dt
        m = np.rint(u)
        # on the grid: 2 t / dt is within a few ulp of the integer 2 k0 + j (|.| < 2^50)
        on = np.abs(u - m) <= 1e-6
        return self.base.alpha(np.where(on, (0.5 * m + k) * self.dt, t + self.t0))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t0": self.t0, "dt": self.dt, "base": self.base.to_dict()}


def release_steps(release: np.ndarray, dt: float) -> np.ndarray:
    """The step k_i at which each site is released: the first k >= 0 with k dt >= t_i (the
    kernels' rule, :mod:`myometrium.kernels.control`), as float64 (inf: never).

    Computed from ceil(t_i / dt) and corrected by one step either way where the product k dt
    rounds across t_i, so that it is the kernels' comparison itself.

    Examples
    --------
    >>> release_steps(np.array([0.0, 0.3, 0.31, np.inf]), 0.1).tolist()
    [0.0, 3.0, 4.0, inf]
    """
    t = np.asarray(release, dtype=float)
    fin = np.isfinite(t)
    k = np.where(fin, np.ceil(np.where(fin, t, 0.0) / dt), np.inf)
    for _ in range(2):
        down = fin & (k > 0) & ((k - 1.0) * dt >= t)
        k = np.where(down, k - 1.0, k)
        up = fin & (k * dt < t)
        k = np.where(up, k + 1.0, k)
    return k


@dataclass(frozen=True)
class Settings:
    """What the explorer's controls set (paper defaults; Eq. 1's parameters).

    ``t_withdraw``: time at which the gain falls from ``alpha`` to 0 over ``t_fall`` (control
    withdrawn at term); ``None``: constant gain.

    ``closed_loop``: the sentinel (``sentinel``, :class:`~myometrium.analysis.sentinel.SentinelParams`,
    its defaults those of the paper's closed loop) adds hormonal pulses to that alpha(t).

    Pathways (each on the run's clock, continued across the chained calls by :class:`LiveRun`):

    * coupling that changes: ``D_target`` (``None``: D constant) reached from ``D`` by a linear
      ramp of ``D_ramp`` time units starting at ``D_t0`` (:class:`~myometrium.params.BurnInRamp`
      whose values are D; ``SimulationConfig.D_schedule``);
    * control that is released (regional progesterone withdrawal): ``release`` ``"none"``,
      ``"uniform"`` (t_i uniform in [``release_t0``, ``release_t1``]) or ``"front"`` (from the
      fundal edge at ``release_t0``, ``release_speed`` rows per time unit),
      :class:`~myometrium.params.ControlMapParams`;
    * noise amplitude that changes: ``sigma_target`` (``None``: constant) reached from ``sigma``
      the same way (``sigma_t0``, ``sigma_ramp``; ``SimulationConfig.sigma_schedule``), and a
      spatial correlation length ``ell_n`` (:class:`~myometrium.params.NoiseParams`).

    ``tau_n`` (the noise's correlation time) and ``refractory_t`` (the refractory controller) must
    be 0: their state (the Ornstein-Uhlenbeck variable, the crossing clock) lives inside one
    ``simulate`` call, which a chain of calls would restart at every frame.
    """

    L: int = 64
    D: float = 1.0
    nc: float = 0.7
    alpha: float = 0.0
    sigma: float = 0.0
    f: float = 0.7
    seed: int = 0
    gamma: float = 1.0
    VT: float = 0.0
    Cr: float = 1.0
    dt: float = 0.1
    steps_per_frame: int = 10
    t_withdraw: float | None = None
    t_fall: float = 1.0
    t_window: float = 50.0
    closed_loop: bool = False
    sentinel: SentinelParams = field(default_factory=SentinelParams)
    D_target: float | None = None
    D_t0: float = 0.0
    D_ramp: float = 100.0
    release: str = "none"
    release_t0: float = 0.0
    release_t1: float = 0.0
    release_speed: float = 1.0
    sigma_target: float | None = None
    sigma_t0: float = 0.0
    sigma_ramp: float = 100.0
    ell_n: float = 0.0
    tau_n: float = 0.0
    refractory_t: float = 0.0

    def replace(self, **kw) -> Settings:
        import dataclasses

        return dataclasses.replace(self, **kw)

    def config(self) -> SimulationConfig:
        """The :class:`SimulationConfig` of the run on its own clock: ``steps_per_frame`` steps,
        window from 0, alpha(t), D(t) and sigma(t) from t = 0, the release map's parameters
        (``simulate`` of ``replace(steps_per_frame=N).config()`` is the one long run of N steps,
        noise aside: see :class:`LiveRun`).

        Raises :class:`myometrium.errors.ParameterError` for an invalid value."""
        n = self.steps_per_frame
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 10_000:
            raise ParameterError("steps per frame", "an integer in [1, 10000]", n)
        if not isinstance(self.sentinel, SentinelParams):
            raise ParameterError("sentinel", "a SentinelParams instance", type(self.sentinel).__name__)
        for name in ("tau_n", "refractory_t"):
            v = getattr(self, name)
            if v != 0:
                raise ParameterError(name, NOT_CARRIED, v)
        return SimulationConfig(
            cell=CellParams(Cr=self.Cr),
            tissue=TissueParams(L=self.L, D=self.D, f=self.f, nc=self.nc),
            control=ControlParams(alpha=self.alpha, gamma=self.gamma, VT=self.VT),
            noise=NoiseParams(sigma=self.sigma, ell_n=self.ell_n),
            integration=IntegrationParams(dt=self.dt, steps=int(n), equilibration=0),
            schedule=self.schedule(),
            seed=self.seed,
            control_map=self.control_map(),
            D_schedule=self.D_schedule(),
            sigma_schedule=self.sigma_schedule(),
        )

    def schedule(self) -> AbstractSchedule:
        """alpha(t) on the run's clock."""
        if self.t_withdraw is None:
            return Tabulated((0.0,), (self.alpha,))
        tw = float(self.t_withdraw)
        if not math.isfinite(tw) or tw < 0:
            raise ParameterError("withdraw at t", "a time >= 0 (or empty: never)", self.t_withdraw)
        if not self.t_fall > 0:
            raise ParameterError("t_fall", "> 0", self.t_fall)
        return Tabulated((tw, tw + self.t_fall), (self.alpha, 0.0))

    def _ramp(self, what: str, start: float, target, t0, dur, hi: float) -> AbstractSchedule | None:
        if target is None:
            return None
        for name, v, top in ((f"{what} target", target, hi), (f"{what} ramp starts at t", t0, math.inf)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= top):
                raise ParameterError(name, ">= 0" if top == math.inf else f"in [0, {top:g}]", v)
        if not (isinstance(dur, (int, float)) and math.isfinite(dur) and dur > 0):
            raise ParameterError(f"{what} ramp duration", "> 0 (time units)", dur)
        return BurnInRamp(alpha_start=float(start), alpha_stop=float(target), t_burn=float(t0), t_ramp=float(dur))

    def D_schedule(self) -> AbstractSchedule | None:
        """D(t) on the run's clock: ``D`` until ``D_t0``, then linearly to ``D_target`` over
        ``D_ramp``, then held; None without a target (D constant). The RK4 bound on D is the
        engine's, checked by :class:`LiveRun` for the whole ramp."""
        return self._ramp("D", self.D, self.D_target, self.D_t0, self.D_ramp, math.inf)

    def sigma_schedule(self) -> AbstractSchedule | None:
        """sigma(t) on the run's clock, as :meth:`D_schedule` (``sigma_target`` in [0, 100])."""
        return self._ramp("sigma", self.sigma, self.sigma_target, self.sigma_t0, self.sigma_ramp, 100.0)

    def control_map(self) -> ControlMapParams:
        """The release of the control (:class:`~myometrium.params.ControlMapParams`; its own
        checks: ``release_t1 >= release_t0`` for the uniform draw, ``release_speed > 0``)."""
        if self.release not in RELEASES:
            raise ParameterError("release", "one of " + ", ".join(RELEASES), self.release)
        if self.release == "none":  # the times are not read
            return ControlMapParams()
        return ControlMapParams(release=self.release, release_t0=self.release_t0,
                                release_t1=self.release_t1 if self.release == "uniform" else 0.0,
                                release_speed=self.release_speed)


class _OpenLoop(AbstractSchedule):
    """The open-loop alpha(t) a running sentinel adds its pulses to, replaceable in place (a moved
    alpha slider acts on the running loop without starting a new sentinel)."""

    kind: ClassVar[str] = "explorer-open-loop"

    def __init__(self, schedule: AbstractSchedule) -> None:
        self.schedule = schedule

    def alpha(self, t):
        return self.schedule.alpha(t)

    def to_dict(self) -> dict[str, Any]:
        return self.schedule.to_dict()


class _Continued(AbstractObserver):
    """The sentinel's rolling windows seen through a chain of calls: set up on the first call only,
    step indices shifted to the chain's clock."""

    def __init__(self, chain: SentinelChain, inner: AbstractObserver) -> None:
        self.chain = chain
        self.inner = inner
        self.fields = inner.fields
        self.stride = inner.stride
        self._set = False

    def setup(self, info: RunInfo) -> None:
        if not self._set:
            self.inner.setup(info)
            self._set = True

    def update(self, first_step: int, data, active: np.ndarray) -> None:
        self.inner.update(self.chain.k + first_step, data, active)

    def result(self):
        return self.inner.result()


class SentinelChain(AbstractController):
    """One :class:`~myometrium.analysis.sentinel.SentinelController` carried across many
    :func:`simulate` calls.

    The engine counts each call's steps from 0, and starts a call's controller and observers
    afresh. This controller keeps one sentinel for all the calls: it starts the sentinel and its
    rolling windows on the first call only, shows them the chain's clock (each call's step
    indices plus :attr:`k`, the steps run before it; :meth:`advanced` moves it on), and asks the
    engine for a single decision, at the end of each call, which it passes on when the chain's
    step is a multiple of the sentinel's stride. A caller therefore ends its calls at those
    multiples (:meth:`LiveRun.advance` does): then the sentinel reads the same frames, decides at
    the same steps and sets the same gains as in one long call.

    Parameters
    ----------
    params : SentinelParams
    schedule : AbstractSchedule
        The open-loop alpha(t) on the chain's clock (:attr:`open_loop`; replace
        ``open_loop.schedule`` to change it while the sentinel runs).
    k0 : int
        The chain's step at the first call (the sentinel's clock starts there: its windows count
        frames from it, its pulse times and the open-loop schedule are read on the chain's clock).

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel) and Sec. 4 (actuation channel).
    """

    def __init__(self, params: SentinelParams, schedule: AbstractSchedule, k0: int = 0) -> None:
        self.sentinel = SentinelController(params)
        self.open_loop = _OpenLoop(schedule)
        self.k0 = self.k = int(k0)
        self.stride = 0
        self._obs = tuple(_Continued(self, o) for o in self.sentinel.observers)
        self._started = False
        self._cache: tuple[int, int, np.ndarray] | None = None

    @property
    def observers(self):
        return self._obs

    def start(self, schedules, dt: float, info: RunInfo) -> None:
        if not self._started:
            self.sentinel.start([self.open_loop], dt, info)
            self._started = True
        elif float(dt) != self.sentinel.dt:
            raise ParameterError("dt", f"the sentinel's dt ({self.sentinel.dt:g}; start a new sentinel)", dt)
        self.stride = int(info.steps)  # one decision: at the call's end
        self._cache = None

    def table(self, k0: int, n: int) -> np.ndarray:
        c = self._cache
        if c is not None and c[0] == k0 and c[1] == n:
            return c[2]
        return self.sentinel.table(self.k + k0, n)

    def maximum(self, steps: int) -> float:
        # No decision before a call's last step: the gains of the call are its table. The bound
        # is that table's maximum rounded up to a multiple of 2^-6, so that the step bound the
        # engine computes from it (cached on its value) is computed again only when alpha has
        # moved by that much, not at every call of a ramp or a pulse.
        tab = self.sentinel.table(self.k, steps)
        self._cache = (0, steps, tab)
        return math.ceil(float(np.max(tab)) * 64.0) / 64.0

    def decide(self, k: int, active: np.ndarray) -> None:
        K = self.k + k
        if K % self.sentinel.stride == 0:
            self.sentinel.decide(K, active)

    def result(self):
        import xarray as xr

        return xr.Dataset()  # the chain's records come out through drain(), call by call

    def advanced(self, n: int) -> None:
        """A call of ``n`` steps has run: move the chain's clock on."""
        self.k += int(n)

    def alpha_now(self) -> float:
        """alpha at the chain's current step (open loop plus every pulse so far)."""
        return float(self.sentinel.table(self.k, 0)[0, 0])

    @property
    def first_tau_step(self) -> int:
        """The chain's step of the sentinel's first tau_K (its W-th window's end)."""
        p = self.sentinel.params
        return self.k0 + p.window + (p.W - 1) * p.ews_stride

    def next_decision(self) -> int:
        """Steps from the chain's current step to the sentinel's next decision (1 .. stride)."""
        st = self.sentinel.stride
        return st - self.k % st


class LiveRun:
    """A lattice advanced frame by frame.

    Parameters
    ----------
    settings : Settings
    history : int
        Frames kept for the V(t) of a clicked site (a ring; memory does not grow with the run).
    backend : str
        Passed to :func:`simulate`. ``"sweep"`` (one thread) by default: a call of ten steps at
        L = 64 is too short to repay a parallel region's start per step on a loaded machine.

    Examples
    --------
    >>> run = LiveRun(Settings(L=8, steps_per_frame=5))
    >>> frame = run.advance()
    >>> frame["step"], frame["V"].shape
    (5, (8, 8))
    """

    def __init__(self, settings: Settings, history: int = 600, backend: str = "sweep") -> None:
        self.history = int(history)
        self.backend = backend
        self.settings = settings
        self.reset(settings)

    # ------------------------------------------------------------------ state
    def reset(self, settings: Settings | None = None) -> None:
        """A new realisation (from ``settings``' L, n_c, f, seed) at t = 0."""
        if settings is not None:
            self.settings = settings
        s = self.settings
        cfg = s.config()  # validates
        # member 0 of the run's config: the tissue (stream 0) and its release times (stream 2)
        self.tissue = tissues_for(cfg, [0])[0]
        self._set_release(self.tissue.release)
        _check_D_bound(s, self.tissue)
        self.state = np.array(self.tissue.init)
        self.step = 0
        self.calls = 0
        self.stats = RunningStats(s.L, s.t_window, DEFAULT_P_TH)
        self._ring = np.zeros((self.history, s.L, s.L), dtype=np.float32)
        self._ring_t = np.full(self.history, np.nan)
        self._n = 0
        self.chain = self._new_chain(s)

    def _set_release(self, release: np.ndarray) -> None:
        self.tissue = self.tissue.with_control(release=release)
        self._k_release = release_steps(release, self.settings.dt)

    def _call_tissue(self, state: np.ndarray) -> Tissue:
        """The tissue of a call from the current step K, starting at ``state``: the release times
        t_i' = (k_i - K) dt on the call's clock, 0 for a site released already (released again at
        the call's first step: its gain stays 0), so that the call releases each site at the step
        of one long run (k_i from :func:`release_steps`)."""
        t = self.tissue
        k = self._k_release
        rel = np.where(np.isfinite(k), np.maximum(k - self.step, 0.0) * self.settings.dt, np.inf)
        return Tissue(t.n_p, t.ctrl, state, t.gain, rel)

    def controlled_fraction(self) -> float:
        """n_c(t): the fraction of the lattice's sites that are in the controlled set C and not yet
        released at the current step K (k_i > K: a site with k_i = K is released at the start of
        the next step); n_c of the realisation before any release."""
        return float((self.tissue.controlled & (self._k_release > self.step)).mean())

    def _drive_schedules(self, s: Settings, t0: float) -> dict:
        """D(t) and sigma(t) of a call from time ``t0`` (:class:`Shifted` on the step grid)."""
        d, g = s.D_schedule(), s.sigma_schedule()
        return {"D_schedules": [Constant(s.D) if d is None else Shifted(d, t0, s.dt)],
                "sigma_schedules": [Constant(s.sigma) if g is None else Shifted(g, t0, s.dt)]}

    def drive_now(self) -> tuple[float, float]:
        """(D, sigma) at the current time."""
        s, t = self.settings, np.array([self.t])
        d, g = s.D_schedule(), s.sigma_schedule()
        return (s.D if d is None else float(d.alpha(t)[0]), s.sigma if g is None else float(g.alpha(t)[0]))

    def _new_chain(self, s: Settings) -> SentinelChain | None:
        """A new sentinel from the current step (None with the loop off)."""
        self._tau_K = math.nan
        return SentinelChain(s.sentinel, s.schedule(), self.step) if s.closed_loop else None

    def update(self, settings: Settings) -> bool:
        """Apply new settings; return True when they need (and got) a new realisation."""
        old = self.settings
        settings.config()  # validate before anything changes
        if any(getattr(old, k) != getattr(settings, k) for k in REALISATION_KEYS):
            self.reset(settings)
            return True
        _check_D_bound(settings, self.tissue)
        if settings.t_window != old.t_window:
            self.stats.t_window = float(settings.t_window)
        if settings.dt != old.dt or any(getattr(old, k) != getattr(settings, k) for k in RELEASE_KEYS):
            cmap = settings.control_map()
            self.settings = settings  # the release steps are counted in the new dt
            self._set_release(realise_control_map(cmap, settings.L, member_rng(settings.seed, 0, 2))[1])
        new_sched = settings.schedule()  # validates
        if not settings.closed_loop:
            self.chain = None
        elif (self.chain is None or settings.dt != old.dt
              or any(getattr(settings.sentinel, f.name) != getattr(old.sentinel, f.name)
                     for f in dataclasses.fields(SentinelParams) if f.name not in SENTINEL_LIVE_KEYS)):
            self.chain = self._new_chain(settings)
        else:  # theta, the refractory time and the open-loop alpha(t) act on the running sentinel
            self.chain.sentinel.params = settings.sentinel
            self.chain.open_loop.schedule = new_sched
        self.settings = settings
        return False

    @property
    def t(self) -> float:
        return self.step * self.settings.dt

    def _noise_key(self) -> np.uint64:
        ss = np.random.SeedSequence(int(self.settings.seed), spawn_key=(0, 2, self.calls))
        return np.uint64(ss.generate_state(1, dtype=np.uint64)[0])

    # ------------------------------------------------------------------ stepping
    def advance(self) -> dict:
        """Run ``steps_per_frame`` steps; return the new frame and the running statistics.

        Raises the engine's errors (:class:`myometrium.errors.UnstableTimeStepError` for a step
        above the RK4 bound, :class:`myometrium.errors.SimulationDiverged`) with the state left
        as it was (with the closed loop on, as it was after the frame's calls that ran: the
        sentinel has seen those)."""
        s = self.settings
        if self.chain is not None:
            return self._advance_closed()
        cfg = _call_config(s)
        t0 = self.t
        ds = simulate(cfg, tissues=[self._call_tissue(self.state)], schedules=[Shifted(s.schedule(), t0, s.dt)],
                      member_ids=[0], noise_keys=[self._noise_key()], backend=self.backend,
                      **self._drive_schedules(s, t0))
        self.state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
        self.step += cfg.integration.steps
        self.calls += 1
        return self._frame(cfg.integration.steps, float(s.schedule().alpha(np.array([self.t]))[0]))

    def _frame(self, n: int, alpha: float) -> dict:
        """Push a frame of ``n`` steps (the state now) to the statistics and the ring."""
        V, mu = self.state[0], self.state[3]
        self.stats.push(V, mu, dt_frame=n * self.settings.dt)
        i = self._n % self.history
        self._ring[i] = V
        self._ring_t[i] = self.t
        self._n += 1
        D, sigma = self.drive_now()
        return {
            "step": self.step, "t": self.t, "V": V, "mu": mu, "alpha": alpha,
            "f_o": self.stats.f_o, "mu_bar": self.stats.mu_bar, "power": self.stats.power_mean,
            "D": D, "sigma": sigma, "n_ctrl": self.controlled_fraction(),
        }

    def _advance_closed(self) -> dict:
        """A frame with the sentinel on: one call per stretch between its decisions.

        The frame's dict adds the sentinel's records since the last frame (``tau_t``, ``tau``: each
        new window's end time and tau_K, NaN before W windows; ``pulses``: the new pulse times) and
        ``tau_K``, the latest tau_K (NaN before W windows), and ``tau_first_t``, the time of the
        sentinel's first tau_K."""
        s, chain = self.settings, self.chain
        n_frame = s.steps_per_frame
        s.config()  # validates
        sched = s.schedule()
        chain.open_loop.schedule = sched
        state, done = self.state, 0
        tau_t, tau, pulses = [], [], []
        try:
            while done < n_frame:
                n = min(n_frame - done, chain.next_decision())
                cfg = _call_config(s.replace(steps_per_frame=n))
                tissue = self._call_tissue(state)
                # chunk=n: the observers' frame buffer holds this call's n frames, not 1,024
                ds = simulate(cfg, tissues=[tissue], schedules=[chain.open_loop], member_ids=[0],
                              noise_keys=[self._noise_key()], backend=self.backend, controller=chain, chunk=n,
                              **self._drive_schedules(s, self.t))
                state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
                chain.advanced(n)
                self.calls += 1
                done += n
                self.step += n
                rec = chain.sentinel.drain()
                tau_t.extend((rec["window_end_step"] * s.dt).tolist())
                tau.extend(rec["tau"][0].tolist())
                pulses.extend((rec["pulse_step"] * s.dt).tolist())
        finally:
            # a call that raised left the state of the calls before it (the sentinel has seen them)
            self.state = state
        fr = self._frame(done, chain.alpha_now())
        if tau:
            self._tau_K = tau[-1]
        fr.update(tau_t=tau_t, tau=tau, pulses=pulses, tau_K=self._tau_K,
                  tau_first_t=chain.first_tau_step * s.dt)
        return fr

    def site_trace(self, y: int, x: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, V) of site (y, x) over the frames in the ring, oldest first."""
        L = self.settings.L
        if not (0 <= y < L and 0 <= x < L):
            raise ParameterError("site", f"(y, x) in [0, {L - 1}]^2", (y, x))
        n = min(self._n, self.history)
        order = (np.arange(n) + (self._n - n)) % self.history
        return self._ring_t[order].copy(), self._ring[order, y, x].astype(float)


def _call_config(s: Settings) -> SimulationConfig:
    """The config of one call: the run's, with the release times on the call's tissue (the engine
    takes them from there when tissues are given) and D(t), sigma(t) passed shifted."""
    return dataclasses.replace(s.config(), control_map=ControlMapParams(), D_schedule=None, sigma_schedule=None)


def _check_D_bound(s: Settings, tissue: Tissue) -> None:
    """Refuse a D(t) ramp whose larger end is above the RK4 step bound at ``s.dt`` (the engine
    checks each call's steps only, so a ramp towards an unstable D would stop the run when it got
    there): a ParameterError naming the D target, with the largest stable D (by bisection on
    :func:`myometrium.model.stability.max_stable_dt`, as the engine finds it) in the message."""
    if s.D_target is None:
        return
    hi = max(float(s.D), float(s.D_target))
    cell = CellParams(Cr=s.Cr)
    n_p = np.unique(tissue.n_p)
    a_max = float(s.alpha)  # the open loop's largest gain (the withdrawal only lowers it)
    if max_stable_dt(cell, hi, n_p, a_max, s.gamma) >= s.dt:
        return
    a, b = 0.0, hi  # the bound at D = a is >= dt (or dt is too long at any D), at D = b it is not
    for _ in range(40):
        m = 0.5 * (a + b)
        a, b = (m, b) if max_stable_dt(cell, m, n_p, a_max, s.gamma) >= s.dt else (a, m)
    raise ParameterError("D target", f"in [0, {a:.4g}] (RK4 stability bound at dt = {s.dt:g})", s.D_target,
                         "lower the D target or dt")
