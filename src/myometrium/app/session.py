"""The explorer's run: one long :func:`simulate` call while it plays, its frames streamed.

No physics here. :class:`LiveRun` runs :func:`myometrium.engine.simulate` in a background thread
(the producer) with a :class:`myometrium.live.FrameStream` observer that takes the state after
every ``steps_per_frame`` steps, ``chunk=steps_per_frame`` (one kernel call a frame) and an
``until`` observer that hands each frame over and stops the run when asked. The hand-over is
bounded: the producer computes a frame only against a credit that :meth:`LiveRun.advance` gives
(``ahead`` frames in advance, none by default), so a paused page costs nothing and memory stays
flat (no recording but the frame). :meth:`LiveRun.advance` takes the next frame and updates, in the
caller's thread, the running statistics (:class:`myometrium.live.RunningStats`: f_o, the rolling
power and mu_bar) and a ring of recent frames for the V(t) of a clicked site.

What one run means:

* Within a run the frames are those of one long ``simulate`` call of the same configuration, bit
  for bit: the counter-based noise, the Ornstein-Uhlenbeck variable (``tau_n``), the correlated
  field (``ell_n``), the refractory controller's crossing clock, D(t), sigma(t) and the release
  (tests/test_explorer.py). The first run after a reset uses the member's own noise key, so it
  is the run ``simulate(settings.config())`` gives.
* A change of the settings (other than the exponential window of the statistics) ends the run at
  the last frame computed (the last one handed out, unless ``ahead`` > 0: the frames computed
  in advance are still handed out first), then a new run starts from the final state
  (V, g, Vp, mu) that ``simulate`` returned. That is a new ``simulate`` call: its noise stream is its own (stream 2 of ``SeedSequence(seed)``, counted
  by run), and the OU variable and the refractory clock start afresh (OU at 0, no site
  refractory), as in any call that starts from a given state.
* A run has a bounded number of steps (``simulate`` needs one): :data:`HORIZON_FRAMES` frames,
  at most :data:`HORIZON_STEPS` steps. When it ends the producer starts the next run from its
  final state, as after a change.
* Across runs the time-dependent inputs keep the lattice's clock (steps since the last reset):
  alpha(t), D(t) and sigma(t) through :class:`Shifted` on the step grid (the values of one long call, bit for bit,
  on a ramp too), the release times as t_i' = (k_i - K) dt, with k_i the step at which one long
  run releases site i (:func:`release_steps`) and 0 for a site released already (released at
  the run's first step: its gain stays 0).
* Delay (tau > 0) is not offered: the public API carries no delay history into a run.

The closed loop (``Settings.closed_loop``: the sentinel of Sec. 3.3 firing hormonal pulses,
:class:`myometrium.analysis.sentinel.SentinelController`) needs state that outlives a run when a
setting changes (theta, the refractory time and the open-loop alpha(t) act on the running
sentinel): the rolling windows' ring of the last N_win frames, the last W metric values and
their Kendall pair count, the pulse times and the refractory clock. One ``SentinelController``
lives on across the runs inside :class:`SentinelChain`, the runs' controller (a new one only
where a change of kappa, w, the metric, the subset or dt asks for it), which shows it the
lattice's clock (each run's steps plus the step the run started at) and passes on
the engine's decisions at the lattice's multiples of the sentinel's stride. The sentinel's own
code is then the only code that updates that state, so the streamed closed loop is
``simulate(controller=SentinelController(...))`` bit for bit: the V field, alpha(t), every
window's tau_K and every pulse time (tests/test_explorer.py).

Threads: the producer only computes (``simulate``, the frame's copies and a few scalars); every
Bokeh model update stays in the caller's (the server's document) thread. :meth:`LiveRun.close`
(and a reset, and the LiveRun's collection) stops the producer and joins it.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import weakref
from collections import deque
from typing import Any, ClassVar

import numba
import numpy as np

from ..analysis.sentinel import SentinelController, SentinelParams
from ..controllers import AbstractController
from ..engine import DEFAULT_P_TH, simulate, tissues_for
from ..errors import ParameterError
from ..live import FrameStream, RunningStats
from ..model.stability import max_stable_dt
from ..observers import AbstractObserver, RunInfo
from ..params import (
    AbstractSchedule,
    CellParams,
    Constant,
    ControlMapParams,
    SimulationConfig,
)
from ..tissue import Tissue, member_rng, realise_control_map
from .settings import Settings, Shifted, release_steps

__all__ = ["HORIZON_FRAMES", "HORIZON_STEPS", "REALISATION_KEYS", "RELEASE_KEYS", "LiveRun", "SentinelChain",
           "Settings", "Shifted", "release_steps"]

#: Settings that define the quenched realisation: changing one draws a new tissue and restarts.
REALISATION_KEYS = ("L", "nc", "f", "seed")

#: Settings that define the release times: changing one redraws them (stream 2 of the seed, as
#: :func:`myometrium.engine.tissues_for` draws them) and keeps the state and the clock.
RELEASE_KEYS = ("release", "release_t0", "release_t1", "release_speed")

#: Frames of one ``simulate`` run of the stream, at most (then the next run starts from its
#: final state). 2^16 frames is over an hour of play at 15 frames a second; the bound keeps the
#: engine's per-run set-up (its chunk boundaries, the check of D(t) and sigma(t) at every stage
#: time of the run) small.
HORIZON_FRAMES = 2**16

#: Steps of one run, at most (a long frame makes fewer frames a run).
HORIZON_STEPS = 10**7

#: With the closed loop on, a run is also short enough that at most this many pulses can fire in
#: it: the engine checks the RK4 step bound once a run, against the open-loop maximum plus one
#: lift per possible pulse (:meth:`SentinelChain.maximum`), and a bound over an hour of pulses
#: would be the gain of no run.
PULSES_PER_RUN = 64

#: Sentinel parameters that act on the running sentinel; a change of any other one (or of dt)
#: starts a new sentinel (kappa and w would rewrite the lift of the pulses already fired, the
#: metric and subset the meaning of the tau_K history).
SENTINEL_LIVE_KEYS = ("theta", "refractory")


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
    """The sentinel's rolling windows seen through the runs of a lattice: set up in the first
    run only, step indices shifted to the lattice's clock (the run's steps plus its first step)."""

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
        self.inner.update(self.chain.origin + first_step, data, active)

    def result(self):
        return self.inner.result()


class SentinelChain(AbstractController):
    """One :class:`~myometrium.analysis.sentinel.SentinelController` carried across the
    :func:`simulate` runs of a lattice (from a reset on).

    The engine counts each run's steps from 0 and starts a run's controller and observers afresh.
    This controller keeps one sentinel for all the runs: it starts the sentinel and its rolling
    windows in the first run only and shows them the lattice's clock, each run's step indices
    plus :attr:`origin`, the lattice's step at which the run started (:meth:`begin` sets it). The
    engine decides at the multiples of this controller's :attr:`stride` on the run's clock; the
    stride is the greatest common divisor of the sentinel's stride S and ``origin mod S`` (S when
    the run starts on a multiple of S), so the run's chunk boundaries include every step of the
    lattice's clock that is a multiple of S, and :meth:`decide` passes the engine's decision on exactly
    there. The sentinel then reads the same frames, decides at the same steps and sets the same
    gains as in one long call.

    Parameters
    ----------
    params : SentinelParams
    schedule : AbstractSchedule
        The open-loop alpha(t) on the lattice's clock (:attr:`open_loop`; replace
        ``open_loop.schedule`` between runs to change it while the sentinel lives on).
    k0 : int
        The lattice's step at the first run (the sentinel's clock starts there: its windows count
        frames from it, its pulse times and the open-loop schedule are read on the lattice's clock).

    References
    ----------
    Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel) and Sec. 4 (actuation channel).
    """

    def __init__(self, params: SentinelParams, schedule: AbstractSchedule, k0: int = 0) -> None:
        self.sentinel = SentinelController(params)
        self.open_loop = _OpenLoop(schedule)
        self.k0 = self.origin = int(k0)
        self.stride = self.sentinel.stride
        self._obs = tuple(_Continued(self, o) for o in self.sentinel.observers)
        self._started = False

    @property
    def observers(self):
        return self._obs

    def begin(self, origin: int) -> None:
        """The next run starts at the lattice's step ``origin``."""
        self.origin = int(origin)
        S = int(self.sentinel.stride)
        r = self.origin % S
        self.stride = S if r == 0 else math.gcd(S, r)

    def start(self, schedules, dt: float, info: RunInfo) -> None:
        if not self._started:
            self.sentinel.start([self.open_loop], dt, info)
            self._started = True
        elif float(dt) != self.sentinel.dt:
            raise ParameterError("dt", f"the sentinel's dt ({self.sentinel.dt:g}; start a new sentinel)", dt)

    def table(self, k0: int, n: int) -> np.ndarray:
        return self.sentinel.table(self.origin + k0, n)

    def maximum(self, steps: int) -> float:
        """A bound of alpha over the run's ``steps``: the open-loop maximum over the run (sampled
        at 2,049 times, as :meth:`myometrium.controllers.ScheduleGains.maximum`) plus one lift
        (:attr:`SentinelParams.lift`) per pulse fired so far and per pulse that can fire in the run
        (one per decision, at most one per refractory time), or the cap; rounded up to a multiple
        of 2^-6 (the engine's step bound is cached on its value)."""
        p, dt = self.sentinel.params, self.sentinel.dt
        t = np.linspace(self.origin * dt, (self.origin + steps) * dt, 2049)
        base = float(np.max(self.open_loop.alpha(t)))
        n_dec = steps // p.stride + 1
        n_run = n_dec if p.refractory <= 0 else min(n_dec, int(steps * dt // p.refractory) + 1)
        fired = sum(len(x) for x in self.sentinel._pulses)
        bound = base + (fired + n_run) * p.lift
        if p.alpha_max is not None:
            bound = min(bound, p.alpha_max)
        return math.ceil(bound * 64.0) / 64.0

    def decide(self, k: int, active: np.ndarray) -> None:
        K = self.origin + k
        if K % self.sentinel.stride == 0:
            self.sentinel.decide(K, active)

    def result(self):
        import xarray as xr

        return xr.Dataset()  # the chain's records come out through the sentinel's drain(), frame by frame

    def alpha_at(self, K: int) -> float:
        """alpha at the lattice's step ``K`` (open loop plus every pulse so far)."""
        return float(self.sentinel.table(int(K), 0)[0, 0])

    @property
    def first_tau_step(self) -> int:
        """The lattice's step of the sentinel's first tau_K (its W-th window's end)."""
        p = self.sentinel.params
        return self.k0 + p.window + (p.W - 1) * p.ews_stride


class _Stop(AbstractObserver):
    """The stream's ``until`` observer and hand-over: after each chunk the engine calls
    :meth:`finished`; at a frame's end (a frame the :class:`~myometrium.live.FrameStream` took in
    the chunk) it puts the frame into the queue, then waits for the credit of the next frame; it
    says "finished" when the stream is asked to stop, at a frame's end only, so that a run ends
    on a frame."""

    fields = ("V",)

    def __init__(self, stream: _Stream, stride: int) -> None:
        self.stream = stream
        self.stride = int(stride)

    def update(self, first_step, data, active) -> None:
        pass  # the frames come through the FrameStream

    def result(self):
        import xarray as xr

        return xr.Dataset()

    def finished(self):
        st = self.stream
        if not st.taken:
            return None  # inside a frame (a chunk cut at a sentinel decision): no stop here
        for step, V, mu in st.taken:
            st.emit(step, V, mu)
        st.taken.clear()
        return np.array([not st.credit()])


class _Stream:
    """The producer thread and its hand-over queue.

    The thread runs ``simulate`` runs back to back (:data:`HORIZON_FRAMES` frames each) from
    ``state`` at the lattice's step ``K``; each frame goes into :attr:`frames` against one credit
    (:meth:`give`), so at most ``ahead`` frames wait there unrequested. After a stop (or an
    error) the queue ends with ``("end", state, K, runs)``: the final state, its step, and the
    number of runs of the lattice so far."""

    def __init__(self, owner: LiveRun, ahead: int) -> None:
        s = owner.settings
        self.settings = s
        self.tissue = owner.tissue
        self.k_release = owner._k_release
        self.state = np.array(owner.state)
        self.K = owner.run_step
        self.runs = owner.runs
        self.chain = owner.chain
        self.backend = owner.backend
        self.threads = numba.get_num_threads()
        self.frames: queue.Queue = queue.Queue()
        self.taken: list = []
        self.stop = threading.Event()
        self._credits = threading.Semaphore(int(ahead))
        self.origin = self.K  # the step the current run started at
        self.thread = threading.Thread(target=self._produce, name="myometrium-stream", daemon=True)
        self.thread.start()

    def give(self) -> None:
        """One more frame may be computed."""
        self._credits.release()

    def credit(self) -> bool:
        """Wait for a credit; False when the stream is asked to stop first."""
        while not self.stop.is_set():
            if self._credits.acquire(timeout=0.5):
                return not self.stop.is_set()  # close() releases one to wake the thread
        return False

    def emit(self, k: int, V: np.ndarray, mu: np.ndarray) -> None:
        """Put the frame after the run's step ``k`` into the queue, with what the page shows
        beside it, evaluated for the run that computed it."""
        s, K = self.settings, self.origin + int(k)
        t = np.array([K * s.dt])
        item = {"step": K, "V": V, "mu": mu, "n_ctrl": float((self.tissue.controlled & (self.k_release > K)).mean())}
        d, g = s.D_schedule(), s.sigma_schedule()
        item["D"] = s.D if d is None else float(d.alpha(t)[0])
        item["sigma"] = s.sigma if g is None else float(g.alpha(t)[0])
        if self.chain is None:
            item["alpha"] = float(s.schedule().alpha(t)[0])
        else:
            item["alpha"] = self.chain.alpha_at(K)
            item["records"] = self.chain.sentinel.drain()
        self.frames.put(("frame", item))

    def _take(self, step: int, frame) -> None:
        self.taken.append((int(step), np.array(frame["V"]), np.array(frame["mu"])))

    def _run(self) -> int:
        """One ``simulate`` run from (``state``, ``K``); the steps it ran."""
        s = self.settings
        spf = s.steps_per_frame
        n = max(1, min(HORIZON_FRAMES, HORIZON_STEPS // spf))
        if self.chain is not None:  # at most PULSES_PER_RUN pulses in a run (see PULSES_PER_RUN)
            p = self.chain.sentinel.params
            per = max(int(p.stride), math.ceil(p.refractory / s.dt))
            n = max(1, min(n, PULSES_PER_RUN * per // spf))
        cfg = dataclasses.replace(_call_config(s), integration=dataclasses.replace(
            _call_config(s).integration, steps=n * spf))
        self.origin = K = self.K
        t0 = K * s.dt
        tissue = _run_tissue(self.tissue, self.k_release, self.state, K, s.dt)
        keys = None if self.runs == 0 else [_noise_key(s.seed, self.runs)]
        kw = {"controller": self.chain} if self.chain is not None else {}
        if self.chain is not None:
            self.chain.begin(K)
            self.chain.open_loop.schedule = s.schedule()
            sched = self.chain.open_loop
        else:
            sched = Shifted(s.schedule(), t0, s.dt)
        ds = simulate(cfg, tissues=[tissue], schedules=[sched], member_ids=[0], noise_keys=keys,
                      observers=[FrameStream(self._take, fields=("V", "mu"), stride=spf)],
                      until=_Stop(self, spf), chunk=spf, backend=self.backend,
                      **_drive_schedules(s, t0), **kw)
        self.runs += 1
        done = int(ds["steps_done"].values[0])
        self.state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
        self.K = K + done
        return done

    def _produce(self) -> None:
        numba.set_num_threads(self.threads)  # Numba's thread count is the calling thread's
        try:
            if self.credit():
                while not self.stop.is_set():
                    self._run()
        except Exception as exc:  # noqa: BLE001 -- handed to the page's thread, which raises it
            self.frames.put(("error", exc))
        finally:
            self.frames.put(("end", self.state, self.K, self.runs))

    def close(self) -> None:
        self.stop.set()
        self._credits.release()
        if self.thread is not threading.current_thread():
            self.thread.join()


def _stop_holder(holder: list) -> None:
    st = holder[0]
    if st is not None:
        st.stop.set()
        st.give()


class LiveRun:
    """A lattice played frame by frame: one long :func:`simulate` run while it plays, its
    frames streamed from a producer thread (see the module's notes).

    Parameters
    ----------
    settings : Settings
    history : int
        Frames kept for the V(t) of a clicked site (a ring; memory does not grow with the run).
    backend : str
        Passed to :func:`simulate`. ``"sweep"`` (one thread) by default: one frame's chunk of ten
        steps at L = 64 is too short to repay a parallel region's start on a loaded machine.
    ahead : int
        Frames the producer may compute before they are asked for (>= 0). 0 (the default): a
        frame is computed when :meth:`advance` asks for it, so a change acts from the next frame
        and a paused page has no frame computed in advance. A frame at L = 64 (ten steps) takes
        well under a millisecond and the page's own work tens of them (BENCHMARKS.md), so
        computing ahead buys the page no frame rate; with ``ahead`` > 0 the frames computed
        before a change are still handed out first (the change acts ``ahead`` frames later).

    Attributes
    ----------
    step, t : the lattice's step and time of the last frame handed out.
    V, mu : that frame's fields (L, L).
    state : (4, L, L) the full state (V, g, Vp, mu) at :attr:`run_step`, where the next run
        starts: the realisation's initial state, or the final state of the last run.
    runs : the ``simulate`` runs of the lattice so far (the first one after a reset has the
        member's own noise key; run r > 0 has its own key, :func:`_noise_key`).

    Examples
    --------
    >>> run = LiveRun(Settings(L=8, steps_per_frame=5))
    >>> frame = run.advance()
    >>> frame["step"], frame["V"].shape
    (5, (8, 8))
    >>> run.close()
    """

    def __init__(self, settings: Settings, history: int = 600, backend: str = "sweep", ahead: int = 0) -> None:
        if isinstance(ahead, bool) or not isinstance(ahead, (int, np.integer)) or ahead < 0:
            raise ParameterError("ahead", "an integer >= 0", ahead)
        self.history = int(history)
        self.backend = backend
        self.ahead = int(ahead)
        self.settings = settings
        self._holder: list = [None]  # the running stream, stopped if this LiveRun is collected
        weakref.finalize(self, _stop_holder, self._holder)
        self.reset(settings)

    # ------------------------------------------------------------------ the stream
    @property
    def _stream(self) -> _Stream | None:
        return self._holder[0]

    def _end_stream(self, keep: bool) -> None:
        """Stop the producer and join it; the frames it computed stay to be handed out (``keep``)
        or are dropped; the next run starts from its final state."""
        st = self._stream
        if st is None:
            return
        st.close()
        self._holder[0] = None
        while True:  # the frames computed, an error (the run it ended is dropped), the end
            item = st.frames.get_nowait()
            if item[0] == "frame" and keep:
                self._pending.append(item[1])
            elif item[0] == "end":
                _, self.state, self.run_step, self.runs = item
                break

    def close(self) -> None:
        """Stop the producer thread (if any) and join it. The run can be played on afterwards."""
        self._end_stream(keep=True)

    @property
    def streaming(self) -> bool:
        """Whether a producer thread is running."""
        return self._stream is not None

    # ------------------------------------------------------------------ state
    def reset(self, settings: Settings | None = None) -> None:
        """A new realisation (from ``settings``' L, n_c, f, seed) at t = 0."""
        s = settings if settings is not None else self.settings
        cfg = s.config()  # validates
        self._end_stream(keep=False)
        self.settings = s
        # member 0 of the run's config: the tissue (stream 0) and its release times (stream 2)
        self.tissue = tissues_for(cfg, [0])[0]
        self._set_release(self.tissue.release)
        _check_D_bound(s, self.tissue)
        self.state = np.array(self.tissue.init)
        self.V, self.mu = self.state[0].copy(), self.state[3].copy()
        self.step = self.run_step = 0
        self.runs = 0
        self._pending: deque = deque()
        self.stats = RunningStats(s.L, s.t_window, DEFAULT_P_TH)
        self._ring = np.zeros((self.history, s.L, s.L), dtype=np.float32)
        self._ring_t = np.full(self.history, np.nan)
        self._n = 0
        self.chain = self._new_chain(s)

    def _set_release(self, release: np.ndarray) -> None:
        self.tissue = self.tissue.with_control(release=release)
        self._k_release = release_steps(release, self.settings.dt)

    def controlled_fraction(self) -> float:
        """n_c(t): the fraction of the lattice's sites that are in the controlled set C and not yet
        released at the current step K (k_i > K: a site with k_i = K is released at the start of
        the next step); n_c of the realisation before any release."""
        return float((self.tissue.controlled & (self._k_release > self.step)).mean())

    def drive_now(self) -> tuple[float, float]:
        """(D, sigma) at the current time."""
        s, t = self.settings, np.array([self.t])
        d, g = s.D_schedule(), s.sigma_schedule()
        return (s.D if d is None else float(d.alpha(t)[0]), s.sigma if g is None else float(g.alpha(t)[0]))

    def _new_chain(self, s: Settings) -> SentinelChain | None:
        """A new sentinel from the step the next run starts at (None with the loop off)."""
        self._tau_K = math.nan
        return SentinelChain(s.sentinel, s.schedule(), self.run_step) if s.closed_loop else None

    def update(self, settings: Settings) -> bool:
        """Apply new settings; return True when they need (and got) a new realisation.

        Any change but the statistics' window ends the running ``simulate`` run: the frames it
        has computed are still handed out, and the next run starts from its final state with the
        new settings."""
        old = self.settings
        settings.config()  # validate before anything changes
        if any(getattr(old, k) != getattr(settings, k) for k in REALISATION_KEYS):
            self.reset(settings)
            return True
        _check_D_bound(settings, self.tissue)
        if settings.t_window != old.t_window:
            self.stats.t_window = float(settings.t_window)
        if settings.replace(t_window=old.t_window) == old:
            self.settings = settings
            return False
        self._end_stream(keep=True)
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

    # ------------------------------------------------------------------ stepping
    def advance(self) -> dict:
        """The next frame (``steps_per_frame`` steps on) and the running statistics.

        Raises the engine's errors (:class:`myometrium.errors.UnstableTimeStepError` for a step
        above the RK4 bound, :class:`myometrium.errors.SimulationDiverged`) in this thread; the
        run then starts again, at the next call, from the state where the failed ``simulate`` run
        started (:attr:`state`, :attr:`run_step`; the clock goes back there)."""
        if not self._pending:
            st = self._stream
            if st is None:
                st = _Stream(self, self.ahead)
                self._holder[0] = st
            st.give()
            item = st.frames.get()
            if item[0] == "end":  # the stream stopped on its own (its LiveRun was being collected)
                self._holder[0] = None
                _, self.state, self.run_step, self.runs = item
                return self.advance()
            if item[0] == "error":
                st.close()
                self._holder[0] = None
                end = st.frames.get()
                _, self.state, self.run_step, self.runs = end
                self.step = min(self.step, self.run_step)
                raise item[1]
            self._pending.append(item[1])
        return self._frame(self._pending.popleft())

    def _frame(self, item: dict) -> dict:
        """Hand out a frame: the statistics, the ring and what the page shows."""
        s = self.settings
        n = item["step"] - self.step
        self.step = item["step"]
        self.V, self.mu = item["V"], item["mu"]
        self.stats.push(self.V, self.mu, dt_frame=n * s.dt)
        i = self._n % self.history
        self._ring[i] = self.V
        self._ring_t[i] = self.t
        self._n += 1
        fr = {"step": self.step, "t": self.t, "V": self.V, "mu": self.mu, "alpha": item["alpha"],
              "f_o": self.stats.f_o, "mu_bar": self.stats.mu_bar, "power": self.stats.power_mean,
              "D": item["D"], "sigma": item["sigma"], "n_ctrl": item["n_ctrl"]}
        rec = item.get("records")
        if rec is not None:
            # the sentinel's records since the last frame (tau_t, tau: each new window's end time
            # and tau_K, NaN before W windows; pulses: the new pulse times), the latest tau_K and
            # the time of the sentinel's first tau_K
            tau = rec["tau"][0].tolist()
            if tau:
                self._tau_K = tau[-1]
            chain = self.chain
            first = chain.first_tau_step if chain is not None else self.step
            fr.update(tau_t=(rec["window_end_step"] * s.dt).tolist(), tau=tau,
                      pulses=(rec["pulse_step"] * s.dt).tolist(), tau_K=self._tau_K, tau_first_t=first * s.dt)
        return fr

    def site_trace(self, y: int, x: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, V) of site (y, x) over the frames in the ring, oldest first."""
        L = self.settings.L
        if not (0 <= y < L and 0 <= x < L):
            raise ParameterError("site", f"(y, x) in [0, {L - 1}]^2", (y, x))
        n = min(self._n, self.history)
        order = (np.arange(n) + (self._n - n)) % self.history
        return self._ring_t[order].copy(), self._ring[order, y, x].astype(float)


def _noise_key(seed: int, run: int) -> np.uint64:
    """The noise key of run ``run`` > 0 of a lattice (counted from its reset) (stream 2 of ``SeedSequence(seed)``,
    counted by run): each run's increments are its own, repeatable from the seed."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(0, 2, int(run)))
    return np.uint64(ss.generate_state(1, dtype=np.uint64)[0])


def _run_tissue(tissue: Tissue, k_release: np.ndarray, state: np.ndarray, K: int, dt: float) -> Tissue:
    """The tissue of a run from the lattice's step K, starting at ``state``: the release times
    t_i' = (k_i - K) dt on the run's clock, 0 for a site released already (released again at the
    run's first step: its gain stays 0), so that the run releases each site at the step of one
    long run (k_i from :func:`release_steps`)."""
    rel = np.where(np.isfinite(k_release), np.maximum(k_release - K, 0.0) * dt, np.inf)
    return Tissue(tissue.n_p, tissue.ctrl, state, tissue.gain, rel)


def _drive_schedules(s: Settings, t0: float) -> dict:
    """D(t) and sigma(t) of a run from time ``t0`` (:class:`Shifted` on the step grid)."""
    d, g = s.D_schedule(), s.sigma_schedule()
    return {"D_schedules": [Constant(s.D) if d is None else Shifted(d, t0, s.dt)],
            "sigma_schedules": [Constant(s.sigma) if g is None else Shifted(g, t0, s.dt)]}


def _call_config(s: Settings) -> SimulationConfig:
    """The config of one run: the lattice's, with the release times on the run's tissue (the
    engine takes them from there when tissues are given; the refractory controller stays in the
    control map) and D(t), sigma(t) passed shifted."""
    cm = ControlMapParams(refractory_t=s.refractory_t, refractory_V=s.refractory_V)
    return dataclasses.replace(s.config(), control_map=cm, D_schedule=None, sigma_schedule=None)


def _check_D_bound(s: Settings, tissue: Tissue) -> None:
    """Refuse a D(t) ramp whose larger end is above the RK4 step bound at ``s.dt`` (the engine
    checks each run's steps only, so a ramp towards an unstable D would stop the run when it got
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
