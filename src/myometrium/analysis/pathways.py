"""Pathways to loss of quiescence as trajectories through the phase diagram: where a pathway
crosses the linear-stability boundary, when the tissue starts to oscillate, and when it stops again
on the way back.

A *pathway* changes one ingredient of Eq. (1) slowly while the gain stays where a correctly
identified boundary puts it: the coupling D(t), the controlled set (control released site by site
at its release time t_i, so the controlled fraction falls as n_c(t) = |{i in C : t_i > t}| / L^2),
the noise amplitude sigma(t) and structure, or a controller that stops responding after an
excursion (refractory, :class:`~myometrium.params.ControlMapParams`).

Two questions are answered here without simulation or from a simulation's per-site summaries:

* **The linear crossing** (:func:`crossing_along`): the quiescent state's stability along the
  path. The gain at which a tissue with the path's D and controlled set loses linear stability,
  alpha_lin (:func:`~myometrium.analysis.linear_stability.linear_critical_gain`), is compared with
  the path's alpha; the first path position where alpha <= alpha_lin is found by bisection on a
  monotone margin (alpha_lin(D) is monotone over the D ranges used; the released set only grows,
  so alpha_lin(t) only grows), and the crossing's type (Hopf with its frequency, or fold) is the
  type of alpha_lin's critical eigenvalue there. Noise and the refractory switch do not move the
  quiescent state or its spectrum (the refractory switch acts only after V has crossed its level),
  so for those pathways the crossing is that of alpha(t) alone.
* **Tissue onset and offset** (:func:`tissue_onset`): from the per-site onset and offset times of
  :class:`~myometrium.analysis.onset.OnsetObserver`, the tissue oscillates at time t when at
  least a fraction ``f_on`` of its sites is in a sustained oscillation (onset <= t < offset); its
  onset is the first such time and its offset the first later time when the fraction falls below
  ``f_on`` again. ``f_on`` (the pathway figures' 0.1) asks a local wave to hold a tenth of the
  lattice before it counts, which keeps a noise-triggered wave that dies out (few sites, short)
  apart from a pathway's loss of quiescence. A criterion on the lattice mean of V instead would
  miss the oscillation that follows a crossing on a large lattice, which runs in patches out of
  phase.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 (alpha_c and f_o), Sec. 4 (discussion: other pathways,
progesterone resistance, failed re-engagement); Eq. (1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["Crossing", "crossing_along", "released_fraction", "tissue_onset"]


def tissue_onset(onset: np.ndarray, offset: np.ndarray, f_on: float = 0.1) -> tuple[float, float]:
    """(onset, offset) time of the tissue from per-site onset and offset times (module docstring).

    Parameters
    ----------
    onset, offset : arrays of the same shape
        Per-site times; NaN: never (an offset of NaN after an onset: still oscillating at the end).
    f_on : float in (0, 1]
        Fraction of sites that must oscillate together.

    Returns
    -------
    (t_on, t_off) : NaN where the tissue never reaches (leaves) ``f_on``.

    Examples
    --------
    >>> import numpy as np
    >>> on = np.array([1.0, 2.0, 3.0, np.nan]); off = np.array([5.0, np.nan, 4.0, np.nan])
    >>> tissue_onset(on, off, f_on=0.5)
    (2.0, 5.0)
    """
    if not (0.0 < f_on <= 1.0):
        raise ParameterError("f_on", "in (0, 1]", f_on)
    on = np.asarray(onset, dtype=float).ravel()
    off = np.asarray(offset, dtype=float).ravel()
    if on.shape != off.shape:
        raise ParameterError("offset", f"the shape of onset {on.shape}", off.shape)
    need = math.ceil(f_on * on.size - 1e-12)
    ev_t = np.concatenate([on[np.isfinite(on)], off[np.isfinite(off) & np.isfinite(on)]])
    ev_d = np.concatenate([np.ones(int(np.isfinite(on).sum())), -np.ones(int((np.isfinite(off) & np.isfinite(on)).sum()))])
    if ev_t.size == 0:
        return math.nan, math.nan
    order = np.lexsort((ev_d, ev_t))  # at equal times the offsets (-1) come first
    t, count = ev_t[order], np.cumsum(ev_d[order])
    up = np.flatnonzero(count >= need)
    if not up.size:
        return math.nan, math.nan
    t_on = float(t[up[0]])
    down = np.flatnonzero((count < need) & (np.arange(t.size) > up[0]))
    return t_on, (float(t[down[0]]) if down.size else math.nan)


def released_fraction(controlled: np.ndarray, release: np.ndarray, t: np.ndarray) -> np.ndarray:
    """n_c(t): the fraction of the lattice that is controlled and not yet released at times ``t``
    (a site is released from the first step with t_k >= t_i, :mod:`myometrium.kernels.control`)."""
    c = np.asarray(controlled, dtype=bool).ravel()
    r = np.sort(np.asarray(release, dtype=float).ravel()[c])
    t = np.asarray(t, dtype=float)
    return (c.sum() - np.searchsorted(r, t, side="right")) / c.size


@dataclass(frozen=True)
class Crossing:
    """Where a pathway first crosses the linear boundary.

    ``position``: the path coordinate at the crossing (NaN: no crossing on the path; the path's
    start if it starts unstable); ``kind``: "hopf", "fold", "none" (no crossing) or "start" (already
    unstable at the path's start); ``omega``: the Hopf frequency; ``alpha_lin``: alpha_lin at the
    crossing (at the path's end if none); ``evaluations``: alpha_lin computations made.
    """

    position: float
    kind: str
    omega: float
    alpha_lin: float
    evaluations: int


def crossing_along(boundary_at: Callable[[float], object], alpha_at: Callable[[float], float],
                   start: float, end: float, tol: float, integer: bool = False) -> Crossing:
    """The first position p on [start, end] where the path's gain alpha_at(p) <= alpha_lin(p).

    Parameters
    ----------
    boundary_at : p -> LinearBoundary (``alpha_lin``, ``crossing``, ``omega``) of the tissue at path
        position p. NaN alpha_lin (not stabilised up to its alpha_max) counts as unstable.
    alpha_at : p -> the path's gain at p.
    start, end : the path's ends (start < end or start > end: bisection keeps the order).
    tol : bisection tolerance on p (for ``integer`` paths 1, the default resolution).
    integer : p is an index (the number of released sites): bisection on integers.

    The margin m(p) = alpha_at(p) - alpha_lin(p) must change sign at most once on the path (module
    docstring); the ends are evaluated first.
    """
    count = [0]
    cache: dict[float, object] = {}

    def margin(p: float) -> tuple[float, object]:
        if p not in cache:
            cache[p] = boundary_at(p)
            count[0] += 1
        b = cache[p]
        a_lin = float(b.alpha_lin)
        return (alpha_at(p) - a_lin if math.isfinite(a_lin) else -math.inf), b

    m0, b0 = margin(start)
    if m0 <= 0:
        return Crossing(float(start), "start", float(getattr(b0, "omega", math.nan)), float(b0.alpha_lin), count[0])
    m1, b1 = margin(end)
    if m1 > 0:
        return Crossing(math.nan, "none", math.nan, float(b1.alpha_lin), count[0])
    lo, hi = float(start), float(end)  # margin > 0 at lo, <= 0 at hi
    while abs(hi - lo) > (1 if integer else tol):
        mid = (lo + hi) / 2
        if integer:
            mid = float(math.floor(mid) if hi > lo else math.ceil(mid))
            if mid in (lo, hi):
                break
        m, _ = margin(mid)
        lo, hi = (mid, hi) if m > 0 else (lo, mid)
    _, b = margin(hi)
    return Crossing(hi, str(b.crossing), float(b.omega), float(b.alpha_lin), count[0])

