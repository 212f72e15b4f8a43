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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..engine import DEFAULT_P_TH, simulate
from ..errors import ParameterError
from ..live import RunningStats
from ..params import (
    AbstractSchedule,
    CellParams,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from ..tissue import Tissue, member_rng, realise_tissue

__all__ = ["REALISATION_KEYS", "LiveRun", "Settings", "Shifted"]

#: Settings that define the quenched realisation: changing one draws a new tissue and restarts.
REALISATION_KEYS = ("L", "nc", "f", "seed")


@dataclass(frozen=True)
class Shifted(AbstractSchedule):
    """``base`` seen from a clock that started at ``t0``: alpha(t) = base.alpha(t + t0)."""

    base: AbstractSchedule = field(default_factory=lambda: Tabulated())
    t0: float = 0.0
    kind: ClassVar[str] = "shifted"

    def alpha(self, t):
        return self.base.alpha(np.asarray(t, dtype=float) + self.t0)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t0": self.t0, "base": self.base.to_dict()}


@dataclass(frozen=True)
class Settings:
    """What the explorer's controls set (paper defaults; Eq. 1's parameters).

    ``t_withdraw``: time at which the gain falls from ``alpha`` to 0 over ``t_fall`` (control
    withdrawn at term); ``None``: constant gain.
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

    def replace(self, **kw) -> Settings:
        import dataclasses

        return dataclasses.replace(self, **kw)

    def config(self) -> SimulationConfig:
        """The :class:`SimulationConfig` of one call (``steps_per_frame`` steps, window from 0).

        Raises :class:`myometrium.errors.ParameterError` for an invalid value."""
        n = self.steps_per_frame
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 10_000:
            raise ParameterError("steps per frame", "an integer in [1, 10000]", n)
        return SimulationConfig(
            cell=CellParams(Cr=self.Cr),
            tissue=TissueParams(L=self.L, D=self.D, f=self.f, nc=self.nc),
            control=ControlParams(alpha=self.alpha, gamma=self.gamma, VT=self.VT),
            noise=NoiseParams(sigma=self.sigma),
            integration=IntegrationParams(dt=self.dt, steps=int(n), equilibration=0),
            seed=self.seed,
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
        self.tissue = realise_tissue(cfg.tissue, member_rng(s.seed, 0, 0))
        self.state = np.array(self.tissue.init)
        self.step = 0
        self.calls = 0
        self.stats = RunningStats(s.L, s.t_window, DEFAULT_P_TH)
        self._ring = np.zeros((self.history, s.L, s.L), dtype=np.float32)
        self._ring_t = np.full(self.history, np.nan)
        self._n = 0

    def update(self, settings: Settings) -> bool:
        """Apply new settings; return True when they need (and got) a new realisation."""
        old = self.settings
        settings.config()  # validate before anything changes
        if any(getattr(old, k) != getattr(settings, k) for k in REALISATION_KEYS):
            self.reset(settings)
            return True
        if settings.t_window != old.t_window:
            self.stats.t_window = float(settings.t_window)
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
        as it was."""
        s = self.settings
        cfg = s.config()
        t0 = self.t
        tissue = Tissue(self.tissue.n_p, self.tissue.ctrl, self.state)
        ds = simulate(cfg, tissues=[tissue], schedules=[Shifted(s.schedule(), t0)], member_ids=[0],
                      noise_keys=[self._noise_key()], backend=self.backend)
        self.state = np.stack([ds[v].values[0] for v in ("V", "g", "Vp", "mu")])
        self.step += cfg.integration.steps
        self.calls += 1
        V, mu = self.state[0], self.state[3]
        self.stats.push(V, mu, dt_frame=cfg.integration.steps * cfg.integration.dt)
        i = self._n % self.history
        self._ring[i] = V
        self._ring_t[i] = self.t
        self._n += 1
        return {
            "step": self.step, "t": self.t, "V": V, "mu": mu,
            "alpha": float(s.schedule().alpha(np.array([self.t]))[0]),
            "f_o": self.stats.f_o, "mu_bar": self.stats.mu_bar, "power": self.stats.power_mean,
        }

    def site_trace(self, y: int, x: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, V) of site (y, x) over the frames in the ring, oldest first."""
        L = self.settings.L
        if not (0 <= y < L and 0 <= x < L):
            raise ParameterError("site", f"(y, x) in [0, {L - 1}]^2", (y, x))
        n = min(self._n, self.history)
        order = (np.arange(n) + (self._n - n)) % self.history
        return self._ring_t[order].copy(), self._ring[order, y, x].astype(float)
