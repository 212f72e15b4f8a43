"""The RK4 time-step bound for the lattice of Eq. (1).

RK4 applied to y' = lambda y multiplies y by R(h lambda), R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24. A
step h is *numerically* stable when |R(h lambda)| <= 1 for every eigenvalue with Re lambda < 0 of the
frozen-coefficient linearisation (eigenvalues with Re lambda >= 0 are physical instabilities, such as
the Hopf mode, and say nothing about the step). The linearisation of one site with n_p passive cells,
control weight c and gain alpha, coupled to a Fourier mode of the lattice Laplacian with eigenvalue
-4 D sin^2(...) in [-8D, 0], is the 4x4 matrix

    [[f_V(V) - n_p C_r + D lam_lap, -1,   n_p C_r,    -1      ],
     [eps,                          -eps, 0,          0       ],
     [C_r,                          0,    -(K + C_r), 0       ],
     [c gamma alpha,                0,    0,          -gamma  ]]

We take the worst case over V in [-0.25, 1.25] (the range the voltage visits), every n_p present,
lam_lap on a grid of [-8, 0] and alpha in {0, alpha_max}, and return the largest h for which all
stable eigenvalues lie in the RK4 region.
"""

from __future__ import annotations

import functools

import numpy as np

from ..errors import UnstableTimeStepError
from ..params import CellParams
from .cell import jacobian as single_cell_jacobian

V_RANGE = (-0.25, 1.25)


def _rk4_amp_horner(z: np.ndarray) -> np.ndarray:
    # |R(z)| by Horner's rule: complex powers z**3, z**4 are ~10x slower on large arrays
    return np.abs(1 + z * (1 + z / 2 * (1 + z / 3 * (1 + z / 4))))


#: The closed left half-disk |z| <= _R_INSIDE lies inside the RK4 region. By the maximum-modulus
#: principle |R| on it peaks on its boundary: on the semicircle |R| <= 0.873, and on the imaginary
#: segment |R(iy)|^2 = 1 - y^6/72 + y^8/576 <= 1 for |y| <= 2 sqrt 2 (tests/test_stability.py checks
#: both). So no ray from 0 into the left half-plane leaves the region before s = _R_INSIDE.
_R_INSIDE = 2.5
_GRID = np.linspace(1e-6, 4.0, 4001)
_BLOCK = 64


def _ray_limits(lams: np.ndarray) -> np.ndarray:
    """For each eigenvalue lam (Re < 0), the largest h > 0 with |R(h lam)| <= 1 along the ray from 0
    (its first exit): the first point of the grid _GRID (in units of 1/|lam|) outside the region,
    then 60 bisections between it and the point before. The whole-grid scan
    (:func:`_ray_limits_full_scan`) gives the same numbers; here the grid is scanned in
    blocks from s = _R_INSIDE outwards (every point below it is inside, see _R_INSIDE), and stops
    once every ray has left: ~5 blocks of 64 points instead of the whole grid of 4001, because the
    bound is evaluated for every site kind of every batch."""
    lams = np.asarray(lams, dtype=complex)
    mag = np.abs(lams)
    u = lams / mag
    if (u.real > 0).any():  # the half-disk argument holds for the left half-plane only
        return _ray_limits_full_scan(lams)
    s = _GRID
    n = len(u)
    first = np.full(n, -1)
    todo = np.arange(n)
    j0 = int(np.searchsorted(s, _R_INSIDE, side="right"))
    while todo.size and j0 < len(s):
        blk = s[j0:j0 + _BLOCK]
        out = _rk4_amp_horner(blk[None, :] * u[todo, None]) > 1.0 + 1e-12
        hit = out.any(axis=1)
        first[todo[hit]] = j0 + np.argmax(out[hit], axis=1)
        todo = todo[~hit]
        j0 += _BLOCK
    anyout = first >= 0
    return _bisect(u, mag, np.where(anyout, first, 0), anyout)


def _bisect(u, mag, i, anyout):
    """The ray limits from the first grid point ``i`` outside the region on each ray (bisection
    between grid points i - 1 and i; inf where no grid point is outside)."""
    s = _GRID
    lo, hi = s[np.maximum(i - 1, 0)], s[i]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        up = _rk4_amp_horner(mid * u) > 1.0 + 1e-12
        hi = np.where(up, mid, hi)
        lo = np.where(up, lo, mid)
    return np.where(anyout, lo / mag, np.inf)


def _ray_limits_full_scan(lams: np.ndarray) -> np.ndarray:
    """:func:`_ray_limits` by scanning the whole grid on every ray: the reference it is tested against."""
    lams = np.asarray(lams, dtype=complex)
    mag = np.abs(lams)
    u = lams / mag
    out = _rk4_amp_horner(_GRID[None, :] * u[:, None]) > 1.0 + 1e-12
    return _bisect(u, mag, np.argmax(out, axis=1), out.any(axis=1))


def mode_jacobian(V, lap, cell: CellParams, n_p: float, ca: float, gamma: float, D: float) -> np.ndarray:
    """Frozen-coefficient Jacobian of one site kind coupled to Fourier modes of the Laplacian.

    The single cell's Jacobian (:func:`myometrium.model.cell.jacobian`, SI Eq. A3) at voltages ``V``
    (shape (n,)) with control weight times gain ``ca``, plus ``D * lap`` on its (V, V) entry for each
    Laplacian eigenvalue in ``lap`` (shape (m,)): shape (n, m, 4, 4). On a homogeneous lattice state
    this is the Jacobian of Eq. (1) restricted to the mode (``tests/test_equations.py`` checks it
    against finite differences of the compiled drift).
    """
    V = np.asarray(V, dtype=float)
    lap = np.asarray(lap, dtype=float)
    state = np.zeros((len(V), 4))
    state[:, 0] = V
    J = np.repeat(single_cell_jacobian(state, ca, cell, n_p, gamma)[:, None], len(lap), axis=1)
    J[..., 0, 0] += D * lap[None, :]
    return J


def max_stable_dt(
    cell: CellParams, D: float, n_p_values, alpha_max: float = 0.0, gamma: float = 1.0, controlled: bool = True
) -> float:
    """Largest RK4 step that keeps every decaying linear mode of the lattice stable."""
    n_p_values = np.unique(np.asarray(list(n_p_values), dtype=float))
    return _max_stable_dt_cached(cell, float(D), tuple(float(x) for x in n_p_values), float(alpha_max),
                                 float(gamma), bool(controlled))


@functools.lru_cache(maxsize=1024)
def _max_stable_dt_cached(cell, D, n_p_values, alpha_max, gamma, controlled) -> float:
    # the Jacobian depends on (a, c) only through c * a: evaluate each distinct product once
    ca_values = sorted({c * a for a in {0.0, float(alpha_max)} for c in ((0.0, 1.0) if controlled else (0.0,))})
    best = np.inf
    for n_p in n_p_values:
        for ca in ca_values:
            best = min(best, _bound_one(cell, D, n_p, ca, gamma))
    return float(best)


@functools.lru_cache(maxsize=4096)
def _bound_one(cell, D, n_p, ca, gamma) -> float:
    """The step bound of one site kind (n_p passive cells, control weight times gain ``ca``): the
    smallest ray limit of its stable eigenvalues over the V and Laplacian grids (inf if none).
    Cached on its own: a batch's bound is the minimum over the kinds its members hold, and members
    of another batch (another realisation, another gain) mostly hold the same kinds, so a cache of
    whole sets of kinds alone would recompute most of them."""
    J = mode_jacobian(np.linspace(*V_RANGE, 31), np.linspace(-8.0, 0.0, 9), cell, n_p, ca, gamma, D)
    ev = np.linalg.eigvals(J.reshape(-1, 4, 4)).ravel()
    ev = ev[ev.real < -1e-12]
    # only the stiffest few matter; dedupe to keep this fast
    ev = np.unique(np.round(ev, 6))
    ev = ev[np.argsort(-np.abs(ev))][:40]
    return float(_ray_limits(ev).min()) if ev.size else np.inf


def check_dt(dt: float, cell: CellParams, D: float, n_p_values, alpha_max: float, gamma: float) -> float:
    """Raise :class:`UnstableTimeStepError` when ``dt`` exceeds the RK4 bound; return the bound."""
    n_p_values = list(n_p_values)
    bound = max_stable_dt(cell, D, n_p_values, alpha_max, gamma)
    if dt > bound:
        raise UnstableTimeStepError(
            "dt",
            f"<= {bound:.4g} (RK4 stability bound for D={D:g}, max n_p={int(max(n_p_values))}, "
            f"C_r={cell.Cr:g}, alpha_max={alpha_max:g})",
            dt,
            "reduce dt",
        )
    return bound
