"""Controllers: what sets each member's gain alpha(t), chunk by chunk.

A controller is the object :func:`myometrium.engine.simulate` asks for the gains of every chunk
(:meth:`AbstractController.table`). A closed-loop controller also *reads*: it owns observers
(:attr:`AbstractController.observers`), which the engine feeds like any other, and at every
multiple of its :attr:`~AbstractController.stride` the engine calls
:meth:`~AbstractController.decide` with what those observers have seen up to that step; the gains
of the next stride may then depend on it. The split follows diffrax's step-size controller, which
reads the solver's error estimate and sets the next step: the controller never holds the engine,
and the engine loop stays one loop.

An open-loop schedule is the controller that reads nothing: :class:`ScheduleGains` (stride 0, no
observers), which is what the engine uses when no controller is given.

Controllers whose decision needs the analysis layer (the early-warning sentinel,
:class:`myometrium.analysis.sentinel.SentinelController`) live there and subclass
:class:`AbstractController`.

References
----------
Ferro, Somazzi & Sornette, Sec. 2 (alpha(t), Eq. 1) and Sec. 4 ("Limitations and future
directions": the actuation channel d alpha / dt = -r + kappa u(t)).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
import xarray as xr

from .observers import AbstractObserver, RunInfo
from .params import AbstractSchedule

__all__ = ["AbstractController", "ScheduleGains"]


class AbstractController(ABC):
    """Base of the objects that set alpha(t) of every member of a run.

    The engine calls, in this order: :meth:`start` once (before the step bound is checked and the
    observers are set up), :meth:`maximum` once, then per chunk ``[k0, k0 + n)``
    :meth:`table`, and, after the chunk's frames have been handed to the observers, :meth:`decide`
    at every step ``k1`` that is a multiple of :attr:`stride` (never when ``stride == 0``). The
    engine cuts the chunks at those multiples, so a chunk never spans a decision.
    :meth:`result` is merged into the run's Dataset.

    Everything a controller decides must be a function of one member's own observations and
    parameters, so that a member gives the same bits in any batch.
    """

    #: steps between decisions; 0: the controller reads nothing and is never consulted mid-run
    stride: int = 0

    @property
    def observers(self) -> Sequence[AbstractObserver]:
        """The observers whose state :meth:`decide` reads (fed by the engine, not merged)."""
        return ()

    def start(self, schedules: Sequence[AbstractSchedule], dt: float, info: RunInfo) -> None:
        """Called once before the run with the members' open-loop schedules, dt and the run's info."""

    @abstractmethod
    def table(self, k0: int, n: int) -> np.ndarray:
        """The (B, 2n + 1) C-contiguous gain table of steps ``k0 .. k0 + n - 1``: row b holds alpha
        at ``t = (k0 + j/2) dt``, ``j = 0 .. 2n`` (the RK4 stages' times)."""

    @abstractmethod
    def maximum(self, steps: int) -> float:
        """An upper bound of every member's alpha over ``[0, steps dt]`` (the RK4 step bound's input)."""

    def decide(self, k: int, active: np.ndarray) -> None:
        """Read the observers after step ``k`` and set the gains of the steps from ``k`` on."""

    def result(self) -> xr.Dataset:
        """What the controller did (alpha(t), pulses, ...), dims starting with ``member``."""
        return xr.Dataset()


class ScheduleGains(AbstractController):
    """alpha(t) of each member at the half steps of a chunk, from open-loop schedules.

    The engine asks :meth:`table` once per chunk for the (B, 2n + 1) gains of steps k0 .. k0 + n - 1
    (row b: alpha at t = (k0 + j/2) dt, j = 0 .. 2n), so the RK4 stages see alpha at t, t + h/2 and
    t + h. Members whose schedules are equal (frozen dataclasses compare by value) share one
    evaluation. It reads nothing (stride 0): the open-loop controller.
    """

    stride = 0

    def __init__(self, schedules: Sequence[AbstractSchedule], dt: float):
        self.dt = dt
        groups: dict = {}
        self._unique: list[AbstractSchedule] = []
        self._index = np.empty(len(schedules), dtype=np.int64)
        for i, s in enumerate(schedules):
            try:
                key = ("v", s, hash(s))
            except TypeError:  # an unhashable user schedule: grouped by identity only
                key = ("id", id(s), 0)
            if key not in groups:
                groups[key] = len(self._unique)
                self._unique.append(s)
            self._index[i] = groups[key]

    def table(self, k0: int, n: int) -> np.ndarray:
        """The (B, 2n + 1) C-contiguous gain table of steps k0 .. k0 + n - 1."""
        t = (k0 + 0.5 * np.arange(2 * n + 1)) * self.dt
        vals = np.stack([s.alpha(t) for s in self._unique])
        return np.ascontiguousarray(vals[self._index])

    def maximum(self, steps: int) -> float:
        """The largest gain of any member over [0, steps dt], sampled at 2,049 times (the step bound's
        input)."""
        return max(float(np.max(s.alpha(np.linspace(0.0, steps * self.dt, 2049)))) for s in self._unique)
