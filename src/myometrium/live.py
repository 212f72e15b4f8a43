"""Frames as they come: an observer that hands each recorded frame to a callable, and running
statistics of a stream of frames whose memory does not depend on the run's length.

Used by the movies (:mod:`myometrium.plotting.animate`) and the browser explorer
(:mod:`myometrium.app`): both show f_o(t) and the control effort while the lattice evolves, which
the window statistics of :func:`myometrium.engine.simulate` (one number per run, over
(T_eq, T]) cannot give.

The power p_i of Eq. (5) is there a mean square over a fixed window. A running estimate needs a
window that moves with t; an exponentially weighted one (time constant ``t_window``) is chosen
because it holds two L x L arrays whatever the window's length, where a boxcar window of W frames
holds W of them (or W / step blocks, as :class:`myometrium.observers.RollingPower` does). Its
recurrence (for a frame x, weight a = 1 - exp(-dt_frame / t_window))

    d = x - m;   m <- m + a d;   s <- (1 - a) (s + a d^2)

is West's exponentially weighted mean and variance: s equals the exponentially weighted mean of
x^2 minus the square of that of x (as ``pandas.Series.ewm(alpha=a, adjust=False)`` computes them,
``var(bias=True)``; tests/test_animate.py compares the two), without that difference's
cancellation.

References
----------
Ferro, Somazzi & Sornette, Eqs. (5)-(6): f_o = (1/L^2) sum_i H(p_i - p_th), and the control
effort mu_bar, the site and time mean of mu^2.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from .engine import DEFAULT_P_TH
from .errors import ParameterError
from .observers import FIELDS, AbstractObserver, _check_stride

__all__ = ["FrameStream", "RunningStats"]


class RunningStats:
    """Exponentially weighted per-site power of V and mean of mu^2 over a stream of frames.

    Parameters
    ----------
    L : int
        Lattice side.
    t_window : float
        Time constant of the exponential window, in model time units (> 0).
    p_th : float
        Oscillation threshold on the per-site power for :attr:`f_o` (Eq. 5).

    Notes
    -----
    The first frame sets the running mean and a zero variance, so :attr:`f_o` starts at 0 and
    needs about ``t_window`` to settle. Frames may come at any spacing (each :meth:`push` names
    its own ``dt_frame``).

    Examples
    --------
    A site that alternates between 0 and 1 oscillates, a constant one does not:

    >>> import numpy as np
    >>> st = RunningStats(L=2, t_window=5.0)
    >>> for k in range(200):
    ...     V = np.zeros((2, 2)); V[0, 0] = k % 2
    ...     st.push(V, dt_frame=1.0)
    >>> st.f_o
    0.25
    >>> round(float(st.power[0, 0]), 2)
    0.25
    """

    def __init__(self, L: int, t_window: float = 100.0, p_th: float = DEFAULT_P_TH) -> None:
        if isinstance(L, bool) or not isinstance(L, (int, np.integer)) or L < 1:
            raise ParameterError("L", "an integer >= 1", L)
        if not (isinstance(t_window, (int, float)) and math.isfinite(t_window) and t_window > 0):
            raise ParameterError("t_window", "a finite number > 0 (model time units)", t_window)
        self.L = int(L)
        self.t_window = float(t_window)
        self.p_th = float(p_th)
        self.frames = 0
        self._m = np.zeros((self.L, self.L))
        self._s = np.zeros((self.L, self.L))
        self._mu2 = 0.0

    def push(self, V: np.ndarray, mu: np.ndarray | None = None, *, dt_frame: float) -> None:
        """Take one frame of V (and optionally mu), ``dt_frame`` time units after the last one."""
        V = np.asarray(V, dtype=float)
        if self.frames == 0:
            self._m[:] = V
            self._s[:] = 0.0
            if mu is not None:
                self._mu2 = float(np.mean(np.square(mu)))
        else:
            a = -math.expm1(-float(dt_frame) / self.t_window)
            d = V - self._m
            self._m += a * d
            self._s += a * d * d
            self._s *= 1.0 - a
            if mu is not None:
                self._mu2 += a * (float(np.mean(np.square(mu))) - self._mu2)
        self.frames += 1

    @property
    def power(self) -> np.ndarray:
        """Per-site power of mean-removed V over the exponential window (a copy)."""
        return self._s.copy()

    @property
    def f_o(self) -> float:
        """Fraction of sites whose power exceeds ``p_th`` (Eq. 5)."""
        return float((self._s > self.p_th).mean())

    @property
    def power_mean(self) -> float:
        """Site mean of the power (the lattice's rolling power)."""
        return float(self._s.mean())

    @property
    def mu_bar(self) -> float:
        """Exponentially weighted mean over time of the site mean of mu^2 (Eq. 6's integrand)."""
        return self._mu2


class FrameStream(AbstractObserver):
    """Hand every ``stride``-th frame of one member to ``on_frame(step, frame)`` while the run goes.

    ``frame`` maps each of ``fields`` to an (L, L) array, valid only during the call (copy it to
    keep it). Nothing is kept between chunks, so memory does not grow with the run.

    Parameters
    ----------
    on_frame : callable
        ``on_frame(step: int, frame: Mapping[str, ndarray]) -> None``; ``step`` is the global step
        after which the frame was taken.
    fields : tuple of str
        From ``("V", "V_obs", "mu")``.
    stride : int
        Steps between frames.
    member : int
        Position of the member in the batch.
    """

    def __init__(
        self,
        on_frame: Callable[[int, Mapping[str, np.ndarray]], None],
        fields: tuple[str, ...] = ("V",),
        stride: int = 1,
        member: int = 0,
    ) -> None:
        for f in fields:
            if f not in FIELDS:
                raise ParameterError("fields", f"a subset of {FIELDS}", f)
        if not fields:
            raise ParameterError("fields", "at least one field", fields)
        self.on_frame = on_frame
        self.fields = tuple(fields)
        self.stride = _check_stride(stride)
        self.member = int(member)

    def setup(self, info) -> None:
        super().setup(info)
        if not 0 <= self.member < info.n_members:
            raise ParameterError("member", f"in [0, {info.n_members - 1}]", self.member)

    def update(self, first_step, data, active):
        if not active[self.member]:
            return
        n = data[self.fields[0]].shape[1]
        for j in range(n):
            self.on_frame(first_step + j * self.stride, {f: data[f][self.member, j] for f in self.fields})

    def result(self):
        import xarray as xr

        return xr.Dataset()
