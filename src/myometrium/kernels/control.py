"""The switches of the per-site control (:class:`myometrium.params.ControlMapParams`): release
times and refractory intervals, applied to the control slots of the packed buffer before a step.

Private: every CPU kernel calls :func:`control_events` (or, in registers, :func:`site_events`) at
the start of each step when ``RunArrays.events`` is set, and never otherwise, so that a run without
release times or refractory intervals pays nothing for them. The law they switch is stated in
:mod:`myometrium.model.equations`.

Rules (documented choices; the paper leaves the timing implicit)
----------------------------------------------------------------
At the start of step k (time t_k = k dt), per site:

* release: if t_k >= t_i the gain sensitivity slot becomes 0 for good (``S_GAIN``), so every RK4
  stage of this and later steps sees d mu/dt = -c gamma mu;
* crossing: if V at the end of the previous step was below V_r and V now is at or above it, the
  crossing step k is stored (``S_KCROSS``); the first step has no previous value, so a site that
  starts above V_r has not crossed;
* refractory: the control rate slot ``S_C`` is 0 while k - k_cross < t_r / dt and c gamma
  (``S_CBASE``) otherwise: all four stages of ceil(t_r / dt) steps see d mu/dt = 0.

Detecting at step ends costs one pass over the sites per step and nothing inside the RK4 stages; a
crossing is seen at most one step late.
"""

from __future__ import annotations

from numba import njit

from .layout import S_C, S_CBASE, S_GAIN, S_KCROSS, S_TREL, S_V, S_VLAST

__all__ = ["control_events", "site_events"]


@njit(inline="always")
def site_events(k, dt, v, vlast, trel, kcross, cbase, gain, vr, tr_steps):
    """The switches at one site at the start of step ``k``: returns (gain, c gamma, V_last,
    k_cross) for the step (see the module's rules)."""
    if k * dt >= trel:
        gain = 0.0
    if vlast < vr and v >= vr:
        kcross = float(k)
    cg = 0.0 if k - kcross < tr_steps else cbase
    return gain, cg, v, kcross


@njit(cache=True)
def control_events(Pb, m, k, dt, vr, tr_steps):
    """Apply :func:`site_events` to the ``m`` sites of one member's packed buffer ``Pb``."""
    for q in range(m):
        gain, cg, vl, kc = site_events(k, dt, Pb[S_V, q], Pb[S_VLAST, q], Pb[S_TREL, q], Pb[S_KCROSS, q],
                                       Pb[S_CBASE, q], Pb[S_GAIN, q], vr, tr_steps)
        Pb[S_GAIN, q] = gain
        Pb[S_C, q] = cg
        Pb[S_VLAST, q] = vl
        Pb[S_KCROSS, q] = kc
