"""The RK4 stage arithmetic at one site, written once for every kernel.

Each kernel (:mod:`.lattice`, :mod:`.sweep`, :mod:`.cell`, :mod:`.bound`) stores stage values
differently but evaluates a site through these three functions, so all of them give the same bits.

Classical RK4 for y' = F(y) with step h, per site and variable (k_i = F(S_i)):

    stage 1:  a = k1,           S2 = y + h/2 k1
    stage 2:  a = a + 2 k2,     S3 = y + h/2 k2
    stage 3:  a = a + 2 k3,     S4 = y + h   k3
    stage 4:  y' = y + h/6 (a + k4) + sqrt(h) sigma xi   (additive noise on V only)

``S = y + c k`` is one fused multiply-add (exact, see :mod:`myometrium._numerics`); ``a + 2k`` is left
as written (2k is exact, so it is the same number as fma(2, k, a)) because additions and FMAs run on
different pipes and this split balances them.
"""

from __future__ import annotations

from numba import njit

from .._numerics import fma
from ..model.equations import drift


@njit(inline="always")
def laplacian(up, down, left, right, v):
    """Five-point Laplacian, ((up + down) + (left + right)) - 4 v (one rounding for the last step;
    the pairwise sum shortens the dependency chain)."""
    return fma(-4.0, v, (up + down) + (left + right))


@njit(inline="always")
def stage_first(v, g, p, m, lap, npc, cg, alpha, r, coef, prm):
    """k1 = F(y): returns the accumulators (k1) and the next stage values y + coef k1."""
    dV, dg, dVp, dmu = drift(v, g, p, m, lap, npc, cg, alpha, r, prm)
    return dV, dg, dVp, dmu, fma(coef, dV, v), fma(coef, dg, g), fma(coef, dVp, p), fma(coef, dmu, m)


@njit(inline="always")
def stage_mid(sv, sg, sp, sm, lap, npc, cg, alpha, r, coef, aV, ag, ap, am, v, g, p, m, prm):
    """k = F(S): returns the accumulators a + 2k and the next stage values y + coef k."""
    dV, dg, dVp, dmu = drift(sv, sg, sp, sm, lap, npc, cg, alpha, r, prm)
    return (aV + 2.0 * dV, ag + 2.0 * dg, ap + 2.0 * dVp, am + 2.0 * dmu,
            fma(coef, dV, v), fma(coef, dg, g), fma(coef, dVp, p), fma(coef, dmu, m))


@njit(inline="always")
def stage_last(sv, sg, sp, sm, lap, npc, cg, alpha, r, h6, aV, ag, ap, am, v, g, p, m, xi, sq, prm):
    """k4 = F(S): returns the new state y + h/6 (a + k4), V with the noise increment sq * xi."""
    dV, dg, dVp, dmu = drift(sv, sg, sp, sm, lap, npc, cg, alpha, r, prm)
    return (fma(sq, xi, fma(h6, aV + dV, v)), fma(h6, ag + dg, g), fma(h6, ap + dVp, p),
            fma(h6, am + dmu, m))
