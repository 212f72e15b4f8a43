"""The structure of the process noise on dV/dt: correlated in time (Ornstein-Uhlenbeck), in space
(a Gaussian kernel on the torus) and with an amplitude sigma(t) that follows a schedule.

The paper's noise is white (Methods: <chi_i(t) chi_j(t')> = sigma^2 delta_ij delta(t - t')); the
engine adds it after each RK4 step as V += sigma sqrt(h) xi_k with xi_k ~ N(0, 1) per site
(:mod:`myometrium.kernels.lattice`). The paper leaves coloured or spatially correlated noise open;
the choices made here, each exposed as a parameter of :class:`myometrium.params.NoiseParams`, are:

Time (``tau_n`` > 0)
    The forcing is sigma zeta(t) in dV/dt, with zeta a stationary Ornstein-Uhlenbeck process of
    correlation time tau_n. Per site the engine carries xi_k, the unit-variance OU process sampled
    at the steps, updated exactly:

        xi_{k+1} = rho xi_k + sqrt(1 - rho^2) eta_{k+1},   rho = exp(-h / tau_n),

    with eta_k the step's white field (the same counter-based N(0, 1) field as the white noise),
    and xi_0 = eta_0 (the stationary law from the first step on, so every site's sequence is a
    stationary AR(1) with autocorrelation rho^|lag| = exp(-|lag| h / tau_n)). The step adds
    sigma sqrt(h) c xi_k to V, where c is set by ``ou_scale``:

    * ``"intensity"`` (default): zeta has unit intensity, <zeta(t) zeta(s)> = exp(-|t - s| /
      tau_n) / (2 tau_n), so that tau_n -> 0 is the white noise of the same sigma. c^2 h is the
      exact variance of the step integral of zeta, h - tau_n (1 - rho), i.e. c^2 = 1 - (tau_n /
      h)(1 - rho): c -> 1 and rho -> 0 as tau_n -> 0, and the scheme becomes the white one.
      Chosen because it keeps sigma the quantity the paper's experiments set (the noise floor of
      V stays comparable as tau_n varies at fixed sigma when tau_n is small against the cell's
      time scales).
    * ``"variance"``: zeta has unit variance (sigma is the forcing's standard deviation): the
      step adds sigma h xi_k (c = sqrt(h)). tau_n -> 0 then makes the noise vanish.

    The step integral is represented by xi_k alone (the forcing held over the step, its variance
    exact for ``"intensity"``); the error against the exact integral is O(h / tau_n) in the lag
    covariances, small for tau_n >> h.

Space (``ell_n`` > 0)
    The white field of each step is convolved on the torus with a separable Gaussian kernel,
    K(x, y) = k(x) k(y), k(d) proportional to exp(-delta(d)^2 / ell_n^2) with delta the torus
    distance, truncated where it falls below 1e-16 of its peak and normalised so that sum k^2 = 1:
    each site keeps unit variance, and the covariance of two sites is the circular autocorrelation
    of k along each axis, C(dx) C(dy) with C(d) = sum_j k(j) k(j + d) = exp(-delta^2 / (2 ell_n^2))
    up to a relative 2 exp(-pi^2 ell_n^2 / 2) (the lattice sum; 3e-9 at ell_n = 2) and the torus
    images (exp(-L^2 / (8 ell_n^2))). So ell_n is the standard deviation of the Gaussian
    covariance, not of the kernel (whose width is ell_n / sqrt(2)). Spatial structure is applied
    first, then the OU update, so the space-time covariance is separable: C(dx) C(dy) rho^|lag|.

Amplitude (``sigma(t)``)
    The step's amplitude is sigma(t_k) at the start of the step (the Euler-Maruyama choice for
    the Ito integral of sigma(t) dW, consistent with the additive scheme's strong order 1).

References
----------
Ferro, Somazzi & Sornette, Eq. (1) and Methods (process noise chi_i(t)); the exact OU update is
Gillespie, Phys. Rev. E 54, 2084 (1996).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["OU_SCALES", "ou_coefficients", "spatial_covariance", "spatial_kernel", "torus_kernel_taps"]

#: Normalisations of the OU forcing (``NoiseParams.ou_scale``).
OU_SCALES = ("intensity", "variance")

#: Truncation of the Gaussian kernel: taps below this fraction of the peak are dropped
#: (exp(-delta^2 / ell^2) < 1e-16 beyond delta = ell sqrt(ln 1e16) = 6.07 ell).
_KERNEL_CUT = 1.0e-16


def ou_coefficients(dt: float, tau_n: float, ou_scale: str = "intensity") -> tuple[float, float, float]:
    """(rho, sqrt(1 - rho^2), c) of the exact OU update and the step's scale (module docstring).

    ``tau_n = 0`` gives (0, 1, 1): the white noise. ``c`` multiplies the unit-variance xi_k in the
    step's increment sigma sqrt(h) c xi_k.
    """
    if tau_n == 0.0:
        return 0.0, 1.0, 1.0
    x = dt / tau_n
    rho = math.exp(-x)
    s = math.sqrt(-math.expm1(-2.0 * x))  # sqrt(1 - rho^2), accurate for small x
    if ou_scale == "variance":
        return rho, s, math.sqrt(dt)
    # c^2 = 1 - (tau / h)(1 - rho) = (x - (1 - e^-x)) / x, written with expm1 for small x
    c2 = (x + math.expm1(-x)) / x
    return rho, s, math.sqrt(max(c2, 0.0))


def spatial_kernel(L: int, ell_n: float) -> np.ndarray:
    """The 1D kernel k(d), d = 0 .. L-1 (offsets on the torus), of the spatial structure: k(d)
    proportional to exp(-delta(d)^2 / ell_n^2), delta(d) = min(d, L - d), taps below 1e-16 of the
    peak set to 0, normalised to sum k^2 = 1. ``ell_n = 0``: the identity (k = (1, 0, ..., 0))."""
    d = np.arange(L)
    delta = np.minimum(d, L - d).astype(float)
    if ell_n == 0.0:
        return (d == 0).astype(float)
    k = np.exp(-((delta / ell_n) ** 2))
    k[k < _KERNEL_CUT] = 0.0
    return k / math.sqrt(float(np.sum(k * k)))


def torus_kernel_taps(L: int, ell_n: float) -> tuple[np.ndarray, np.ndarray]:
    """The nonzero taps of :func:`spatial_kernel` as (offsets, weights), offsets in [0, L): the
    convolution out[x] = sum_t w_t in[(x - o_t) mod L] (the kernel is even, so the sign of the
    offset does not matter)."""
    k = spatial_kernel(L, ell_n)
    offs = np.flatnonzero(k)
    return offs.astype(np.int64), np.ascontiguousarray(k[offs])


def spatial_covariance(L: int, ell_n: float) -> np.ndarray:
    """The exact covariance C(d), d = 0 .. L-1, along one axis of the structured field: the
    circular autocorrelation sum_j k(j) k(j + d) of :func:`spatial_kernel` (C(0) = 1). Two sites
    (dy, dx) apart have covariance C(dy) C(dx)."""
    k = spatial_kernel(L, ell_n)
    return np.array([float(np.dot(k, np.roll(k, -d))) for d in range(L)])
