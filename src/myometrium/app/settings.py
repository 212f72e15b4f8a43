"""The explorer's settings: what the page's widgets set (:class:`Settings`) and the run they
describe on the lattice's own clock (:meth:`Settings.config`), with the two pieces that keep that
clock across runs started later (:class:`Shifted` for the schedules, :func:`release_steps` for the
release times). :mod:`myometrium.app.session` plays them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ..analysis.sentinel import SentinelParams
from ..engine import RECORD_BUDGET
from ..errors import ParameterError
from ..params import (
    AbstractSchedule,
    BurnInRamp,
    CellParams,
    ControlMapParams,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)

__all__ = ["RELEASES", "Settings", "Shifted", "release_steps"]

#: The explorer's release kinds (``"map"``, an array of times, has no control on the page).
RELEASES = ("none", "uniform", "front")


@dataclass(frozen=True)
class Shifted(AbstractSchedule):
    """``base`` seen from a clock that started at ``t0``: alpha(t) = base.alpha(t + t0).

    With ``dt`` > 0, ``t0`` is read as a whole number of steps K = round(t0 / dt), and a time on
    the half-step grid of a call, t = (j / 2) dt, is read as ((j / 2) + K) dt: the very number the
    engine stamps on that stage in one long call (``(k0 + j / 2) dt``, :class:`myometrium.controllers.ScheduleGains`),
    where t + t0 would differ from it at round-off. A sequence of runs then sees the schedule's values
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

    Pathways (each on the lattice's clock, continued across runs by :class:`LiveRun`):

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

    Noise in time and the refractory controller: ``tau_n`` the correlation time of an
    Ornstein-Uhlenbeck forcing (0: white), normalised by ``ou_scale``
    (:class:`~myometrium.params.NoiseParams`); ``refractory_t`` > 0 disables a site's control
    for that time after V crosses ``refractory_V`` upward (:class:`~myometrium.params.ControlMapParams`).
    Their state (the OU variable, the crossing clock) lives inside one ``simulate`` run: it runs
    on through the frames of a run and starts afresh when a change starts a new run.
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
    ou_scale: str = "intensity"
    refractory_t: float = 0.0
    refractory_V: float = 0.5

    def replace(self, **kw) -> Settings:

        return dataclasses.replace(self, **kw)

    def config(self) -> SimulationConfig:
        """The :class:`SimulationConfig` of the run on its own clock: ``steps_per_frame`` steps,
        window from 0, alpha(t), D(t) and sigma(t) from t = 0, the release map's and the
        refractory controller's parameters, the noise's structure (``simulate`` of
        ``replace(steps_per_frame=N).config()`` is the run of N steps that :class:`LiveRun`
        plays after a reset, frame by frame).

        Raises :class:`myometrium.errors.ParameterError` for an invalid value."""
        n = self.steps_per_frame
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 10_000:
            raise ParameterError("steps per frame", "an integer in [1, 10000]", n)
        if not isinstance(self.sentinel, SentinelParams):
            raise ParameterError("sentinel", "a SentinelParams instance", type(self.sentinel).__name__)
        if self.closed_loop and isinstance(self.L, (int, np.integer)) and self.L >= 1:
            # the sentinel records every step: a frame is one chunk only if the engine's chunk
            # buffer (RECORD_BUDGET bytes of one field) holds its steps
            most = max(1, RECORD_BUDGET // (8 * int(self.L) ** 2))
            if n > most:
                raise ParameterError("steps per frame", f"<= {most} with the closed loop on at L = {self.L}", n)
        return SimulationConfig(
            cell=CellParams(Cr=self.Cr),
            tissue=TissueParams(L=self.L, D=self.D, f=self.f, nc=self.nc),
            control=ControlParams(alpha=self.alpha, gamma=self.gamma, VT=self.VT),
            noise=NoiseParams(sigma=self.sigma, ell_n=self.ell_n, tau_n=self.tau_n, ou_scale=self.ou_scale),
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
        """The release of the control and the refractory controller
        (:class:`~myometrium.params.ControlMapParams`; its own checks: ``release_t1 >= release_t0``
        for the uniform draw, ``release_speed > 0``, ``refractory_t >= 0``)."""
        if self.release not in RELEASES:
            raise ParameterError("release", "one of " + ", ".join(RELEASES), self.release)
        refr = {"refractory_t": self.refractory_t, "refractory_V": self.refractory_V}
        if self.release == "none":  # the times are not read
            return ControlMapParams(**refr)
        return ControlMapParams(release=self.release, release_t0=self.release_t0,
                                release_t1=self.release_t1 if self.release == "uniform" else 0.0,
                                release_speed=self.release_speed, **refr)
