"""Reference integrators of one noiseless cell on a linear ramp, in float64 and in D-digit decimals.

A second implementation of the engine's scheme (classical RK4 with alpha evaluated at the stage
times) for the isolated cell of Eq. (3) on alpha(t) = alpha0 - r t, written as plain scalar Python so
that the arithmetic can be changed: :func:`ramp_rk4` in float64 in two formulations (the plain state,
or the deviation from the moving equilibrium, whose round-off is ~r times smaller) and
:func:`ramp_rk4_decimal` in :mod:`decimal` arithmetic at any number of digits. They measure what
caps the slow-passage delay of Fig. 3b in double precision (round-off re-seeding the Hopf mode).

Both share their terms with the rest of the package (:mod:`myometrium.model.equations`, whose
plain-arithmetic terms accept Decimals) and stream V (or the deviation u) block by block to a
callback, which decides when to stop (the onset detector of :mod:`myometrium.analysis.slow_passage`);
nothing of the run is kept. The operation order of every expression is part of what these
integrators measure (their round-off is the effective noise of Fig. 3c), so it is fixed here.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (3), (6)-(7); Baer, Erneux & Rinzel (1989).
"""

from __future__ import annotations

import decimal
import math
from collections.abc import Callable

import numpy as np

from .model import equations as eq
from .model.cell import controlled_fixed_point
from .params import CellParams

__all__ = ["BlockCallback", "ramp_rk4", "ramp_rk4_decimal"]

#: ``on_block(buf) -> stop``: called with the last ``block`` values of V (or u), shape (block, 1);
#: return True to end the integration.
BlockCallback = Callable[[np.ndarray], bool]


def ramp_rk4(
    alpha0: float,
    rate: float,
    n_max: int,
    block: int,
    on_block: BlockCallback,
    *,
    shifted: bool,
    dt: float,
    cell: CellParams,
    n_p: float = 1,
    gamma: float = 1.0,
    VT: float = 0.0,
) -> int:
    """Integrate the cell from the fixed point of ``alpha0`` for at most ``n_max`` RK4 steps.

    * ``shifted=False``: the plain state x = (V, g, Vp, mu), as the engine integrates it. The state
      is O(0.2), so each step adds round-off ~1e-17 to it.
    * ``shifted=True``: the deviation y = x - x*(alpha(t)) from the moving fixed point, with the
      cubic expanded exactly about V* (:func:`~myometrium.model.equations.cubic_taylor`) so that
      F(x*) = 0 drops out symbolically::

          du/dt = A[f1 u + f2 u^2 - u^3] - w + n_p C_r (p - u) - m + r dV*/dalpha
          dw/dt = eps (u - w)                                   + r dV*/dalpha
          dp/dt = -K p - C_r (p - u)                            + r C_r/(K + C_r) dV*/dalpha
          dm/dt = gamma (alpha u - m)                           + r (V* - V_T + alpha dV*/dalpha)

      with dV*/dalpha = (V* - V_T)/(G'(V*) - alpha) (implicit differentiation of Eq. 4; the
      r-terms are -d x*/dt for the linear control law, mu* = alpha (V* - V_T)). V* at the stage
      times is Newton-polished from the previous one. Round-off now scales with |y| ~ r (the
      adiabatic lag), i.e. it is ~1e-5 times smaller at r = 1e-5: the same float64 arithmetic with
      a far smaller effective noise. The physics is identical (the expansion is exact).

    After every step V (plain) or u (shifted) is written to a buffer of ``block`` values, handed
    to ``on_block`` when full. Returns the number of steps taken.
    """
    A, om, eps, K, VpR, Cr = cell.A, cell.omega, cell.eps, cell.K, cell.VpR, cell.Cr
    npc = n_p * Cr
    npct = n_p * eq.passive_conductance(K, Cr)
    gam, r, h = gamma, float(rate), float(dt)
    x0 = controlled_fixed_point(alpha0, cell, n_p, VT)

    def vstar(al, V):  # Newton on G(V) - mu*(V) = 0 (Eq. 4) from a nearby V
        for _ in range(3):
            f = eq.cubic(V, A, om) - V + npct * (VpR - V) - eq.control_rest(V, al, VT)
            d = A * eq.cubic_taylor(V, om)[0] - 1 - npct - eq.control_rest_slope(al)
            V = V - f / d
        return V

    if shifted:
        s = [0.0, 0.0, 0.0, 0.0]
        Vs = float(x0[0])

        def F(y, al, Vs):
            u, w, p, m = y
            f1, f2 = eq.cubic_taylor(Vs, om)
            dVs = (Vs - VT) / (A * f1 - 1 - npct - eq.control_rest_slope(al))
            return (
                A * (f1 * u + f2 * u * u - u * u * u) - w + npc * (p - u) - m + r * dVs,
                eq.recovery(u, w, eps) + r * dVs,
                -K * p - Cr * (p - u) + r * Cr / (K + Cr) * dVs,
                eq.control_drift(u, m, al, gam, 0) + r * (Vs - VT + al * dVs),
            )
    else:
        s = [float(v) for v in x0]
        Vs = 0.0

        def F(y, al, Vs):
            V, g, Vp, mu = y
            return (
                eq.voltage_drift(V, g, Vp, mu, npc, A, om),
                eq.recovery(V, g, eps),
                eq.passive_drift(V, Vp, K, VpR, Cr),
                eq.control_drift(V, mu, al, gam, VT),
            )

    buf = np.empty((block, 1))
    j = 0
    k = 0
    Vs0 = Vs
    while k < n_max:
        t = k * h
        a0_, a1_, a2_ = alpha0 - r * t, alpha0 - r * (t + 0.5 * h), alpha0 - r * (t + h)
        if shifted:
            V0, V1 = Vs0, vstar(a1_, Vs0)
            V2 = vstar(a2_, V1)
        else:
            V0 = V1 = V2 = 0.0
        k1 = F(s, a0_, V0)
        y2 = [s[i] + 0.5 * h * k1[i] for i in range(4)]
        k2 = F(y2, a1_, V1)
        y3 = [s[i] + 0.5 * h * k2[i] for i in range(4)]
        k3 = F(y3, a1_, V1)
        y4 = [s[i] + h * k3[i] for i in range(4)]
        k4 = F(y4, a2_, V2)
        s = [s[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
        Vs0 = V2
        k += 1
        buf[j, 0] = s[0]
        j += 1
        if j == block:
            j = 0
            if on_block(buf):
                break
    return k


def ramp_rk4_decimal(
    alpha0: float,
    rate: float,
    n_max: int,
    block: int,
    on_block: BlockCallback,
    *,
    digits: int,
    dt: float,
    cell: CellParams,
    n_p: int = 1,
    gamma: float = 1.0,
    VT: float = 0.0,
) -> int:
    """The plain formulation of :func:`ramp_rk4` with every operation in ``digits``-digit decimals.

    :mod:`decimal` (libmpdec) rounds every operation correctly at ``digits`` significant digits, so
    the round-off that re-seeds the Hopf mode is ~10^-digits instead of ~1e-17. The parameters are
    converted from their float64 values (their shortest repr), the fixed point of ``alpha0`` is
    Newton-polished in the same precision, and ``on_block`` receives float(V). Returns the number of
    steps taken.
    """
    with decimal.localcontext() as ctx:
        ctx.prec = int(digits)
        D = decimal.Decimal
        A, om, eps, K, VpR, Cr = (
            D(repr(float(x))) for x in (cell.A, cell.omega, cell.eps, cell.K, cell.VpR, cell.Cr)
        )
        two, half, six = D(2), D("0.5"), D(6)
        npc = D(n_p) * Cr
        npct = D(n_p) * eq.passive_conductance(K, Cr)
        gam, vt = D(repr(float(gamma))), D(repr(float(VT)))
        a0, r, h = D(repr(float(alpha0))), D(repr(float(rate))), D(repr(float(dt)))
        V = D(repr(float(controlled_fixed_point(alpha0, cell, n_p, VT)[0])))
        for _ in range(8):  # Newton on G(V) - mu*(V) = 0 (Eq. 4) at this precision
            f = eq.cubic(V, A, om) - V + npct * (VpR - V) - eq.control_rest(V, a0, vt)
            d = A * eq.cubic_taylor(V, om)[0] - 1 - npct - eq.control_rest_slope(a0)
            V = V - f / d
        y = [V, V, eq.passive_rest(V, K, VpR, Cr), eq.control_rest(V, a0, vt)]

        def F(y, al):
            V, g, Vp, mu = y
            return (
                eq.voltage_drift(V, g, Vp, mu, npc, A, om),
                eq.recovery(V, g, eps),
                eq.passive_drift(V, Vp, K, VpR, Cr),
                eq.control_drift(V, mu, al, gam, vt),
            )

        buf = np.empty((block, 1))
        j = k = 0
        while k < n_max:
            t = k * h
            al0, al1, al2 = a0 - r * t, a0 - r * (t + half * h), a0 - r * (t + h)
            k1 = F(y, al0)
            k2 = F([y[i] + half * h * k1[i] for i in range(4)], al1)
            k3 = F([y[i] + half * h * k2[i] for i in range(4)], al1)
            k4 = F([y[i] + h * k3[i] for i in range(4)], al2)
            y = [y[i] + h / six * (k1[i] + two * k2[i] + two * k3[i] + k4[i]) for i in range(4)]
            k += 1
            buf[j, 0] = float(y[0])
            j += 1
            if j == block:
                j = 0
                if on_block(buf):
                    break
    return k


def steps_to(alpha0: float, alpha_stop: float, rate: float, dt: float) -> int:
    """Number of RK4 steps of the ramp from ``alpha0`` down to ``alpha_stop`` (rounded up)."""
    return math.ceil((alpha0 - alpha_stop) / rate / dt)
