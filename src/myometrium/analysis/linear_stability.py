"""Linear stability of the quiescent lattice (tau = 0): rightmost eigenvalues and alpha_lin.

* :func:`hopf_band`: the band of frequencies in which the lattice's near-critical eigenvalues lie,
  from the single-cell Jacobian (SI Eq. A3) of every site kind present, with each Fourier mode of
  the Laplacian added to its V entry.
* :func:`rightmost_eigenvalues`: shift-invert Arnoldi (``scipy.sparse.linalg.eigs`` on
  ``(J - sigma I)^{-1}``, applied through the Schur complement of
  :class:`~myometrium.model.lattice_fixed_point.LatticeLinearisation`) at shifts 0.05 + i omega_j
  beside the imaginary axis, spanning the Hopf band, plus the real shift sigma = 0. At sigma = 0
  the Schur complement is the symmetric F_V, singular exactly when J has the eigenvalue 0; its
  largest eigenvalue (Lanczos, ``eigsh``) is the real-crossing indicator ``fold_eig`` (< 0: no
  real eigenvalue of J has crossed zero).
* :func:`linear_critical_gain`: alpha_lin, the gain below which the quiescent state is unstable,
  by following the critical eigenvalue in alpha (one shift at the previous eigenvalue per gain) and
  Brent's method on its real part, with full scans only at the start and to verify the result.
* :func:`mode_diagnostics`: participation ratio of the critical mode and its weight on S_max, the
  largest uncontrolled cluster of the variability analysis (:mod:`.cluster_graph`).

References
----------
Ferro, Somazzi & Sornette, Eq. (1), Sec. 3.1 (alpha_c, Fig. 2a) and SI A1 (Hopf test through the
spectral abscissa), SI A2 (S_max and the extreme-value argument).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as sla
import xarray as xr
from scipy import optimize
from threadpoolctl import threadpool_limits

from .._numerics import arpack_start
from ..errors import ParameterError
from ..model.cell import controlled_fixed_points, jacobian
from ..model.lattice_fixed_point import (
    LatticeFixedPoint,
    LatticeLinearisation,
    follow_fixed_point,
    lattice_fixed_point,
)
from ..params import CellParams, ControlParams
from ..tissue import Tissue
from .cluster_graph import largest_cluster, oscillator_mask

__all__ = [
    "LinearBoundary",
    "Spectrum",
    "hopf_band",
    "linear_critical_gain",
    "mode_diagnostics",
    "rightmost_eigenvalues",
    "stability_at",
]

_DEFAULT_CELL = CellParams()
_DEFAULT_CONTROL = ControlParams()


def hopf_band(
    tissue: Tissue, D: float, alpha: float, cell: CellParams = _DEFAULT_CELL, gamma: float = 1.0,
    depth: float = 0.05,
) -> tuple[float, float]:
    """(omega_lo, omega_hi): the imaginary parts of the single-cell eigenvalues with
    Re lambda >= -``depth``, over every (n_p, controlled) kind present in ``tissue``, gains 0 (the
    uncontrolled sites) and ``alpha`` (the controlled ones) and Laplacian modes -4 D sin^2 in
    [-8 D, 0] added to the V entry of the Jacobian (SI Eq. A3).

    A lattice eigenvalue near the imaginary axis is a mixture of such site modes, so its frequency
    lies in (or just beside) this band; the shifts of :func:`rightmost_eigenvalues` cover it with a
    margin. ``depth`` = 0.05 keeps the near-critical modes and drops strongly damped ones. (The
    isolated uncontrolled n_p = 1 cell alone has omega ~ 0.06; on the lattice at D >= 0.5 every
    near-axis eigenvalue found lies at omega ~ 0.15-0.25.)
    """
    lap = np.linspace(-8.0 * D, 0.0, 17)
    ims: list[float] = []
    kinds = {(int(n), bool(c)) for n, c in zip(tissue.n_p.ravel(), tissue.controlled.ravel())}
    for n_p, ctl in sorted(kinds):
        a = alpha if ctl else 0.0
        x = controlled_fixed_points([a], cell, float(n_p))[0]
        J = np.repeat(jacobian(x, a, cell, float(n_p), gamma)[None], lap.size, axis=0)
        # uncontrolled (a = 0): the mu row decouples and adds only the real eigenvalue -gamma
        J[:, 0, 0] += D * lap
        ev = np.linalg.eigvals(J).ravel()
        sel = (ev.real >= -depth) & (ev.imag > 1e-9)
        ims += ev.imag[sel].tolist()
    if not ims:
        return (0.0, 0.0)
    return (float(min(ims)), float(max(ims)))


def _shifts(band: tuple[float, float], spacing: float, margin: float, floor: float) -> np.ndarray:
    lo, hi = max(band[0] - margin, floor), max(band[1] + margin, floor)
    n = max(1, math.ceil((hi - lo) / spacing) + 1)
    return np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])


@dataclass
class Spectrum:
    """Rightmost eigenvalues of J at one gain (:func:`rightmost_eigenvalues`).

    ``eigenvalues`` sorted by decreasing real part (upper half-plane members of complex pairs and
    real ones), ``vectors`` their eigenvectors (columns), ``residuals`` ||J x - lambda x|| / ||x||,
    ``shifts`` the complex shifts used, ``fold_eig`` the largest eigenvalue of F_V (the real
    shift), ``solves`` the number of sparse LU factorisations.
    """

    alpha: float
    eigenvalues: np.ndarray
    vectors: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    shifts: np.ndarray = field(repr=False)
    fold_eig: float = math.nan
    solves: int = 0

    @property
    def abscissa(self) -> float:
        """max Re lambda over the eigenvalues found (the real crossing is ``fold_eig``'s sign)."""
        return float(self.eigenvalues.real.max()) if self.eigenvalues.size else -math.inf


def _eigs_near(lin: LatticeLinearisation, sigma: complex, k: int, v0=None, tol: float = 1e-12,
               maxiter: int | None = None, ncv: int = 20):
    """Eigenpairs of J nearest ``sigma`` by shift-invert Arnoldi (ARPACK, ``which="LM"`` on
    (J - sigma I)^{-1}; lambda = sigma + 1/nu). Eigenpairs ARPACK did not converge are dropped."""
    op = lin.shift_invert(sigma)
    k = min(k, lin.size - 2)
    ncv = min(lin.size - 1, max(2 * k + 1, ncv))
    try:
        nu, vec = sla.eigs(op, k=k, which="LM", v0=arpack_start(op.shape[0]) if v0 is None else v0, ncv=ncv,
                           tol=tol, maxiter=maxiter)
    except sla.ArpackNoConvergence as exc:
        nu, vec = exc.eigenvalues, exc.eigenvectors
    return complex(sigma) + 1.0 / nu, vec


def _fold_eig(lin: LatticeLinearisation) -> float:
    M = lin.reduced()
    if M.shape[0] <= 64:
        return float(np.linalg.eigvalsh(M.toarray()).max())
    return float(sla.eigsh(M, k=1, which="LA", tol=1e-10, v0=arpack_start(M.shape[0]),
                           return_eigenvectors=False)[0])


def rightmost_eigenvalues(
    lin: LatticeLinearisation,
    *,
    shifts=None,
    k: int = 6,
    spacing: float = 0.06,
    margin: float = 0.03,
    offset: float = 0.05,
    floor: float = 0.09,
    tol: float = 1e-10,
) -> Spectrum:
    """The rightmost eigenvalues of the lattice Jacobian by shift-invert Arnoldi.

    Parameters
    ----------
    lin : LatticeLinearisation
    shifts : sequence of float, optional
        Frequencies omega_j of the shifts offset + i omega_j; default: :func:`hopf_band` widened by
        ``margin``, from ``floor`` up, covered with spacing <= ``spacing``.
    k : int
        Eigenvalues per shift (the k nearest to it).
    offset : float
        Real part of the shifts. An eigenvalue with Re >= 0 and |omega - omega_j| <= spacing / 2 is
        within sqrt(offset^2 + spacing^2 / 4) = 0.058 of a shift, while the cluster of ~n_c L^2 real
        eigenvalues at ~ -eps (the recovery variable of the controlled sites) is >= 0.14 away: the
        shifts find the near-critical eigenvalues first and never have to resolve that cluster (on
        the axis, at omega = 0.03, a shift took 20-50x longer for that reason: 8-16 s against
        0.4 s at L = 64, measured).
    floor : float
        Lowest shift frequency; with the offset it reaches eigenvalues with Re >= 0 down to
        omega ~ 0.03.
    tol : float
        ARPACK's relative tolerance.

    Returns
    -------
    Spectrum
        Found eigenvalues (duplicates between shifts merged) and the real-shift indicator.

    Notes
    -----
    Each shift is exact for the k eigenvalues nearest to it; an eigenvalue near the imaginary axis
    with frequency inside the band is within spacing / 2 of a shift, so it is missed only if k
    others are nearer to every shift. The tests check the rightmost eigenvalue against
    ``scipy.linalg.eigvals`` of the dense J on small lattices.

    References
    ----------
    SI A1: stability from the spectral abscissa; Eq. (1).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _rightmost(lin, shifts, k, spacing, margin, offset, floor, tol)


def _rightmost(lin, shifts, k, spacing, margin, offset, floor, tol) -> Spectrum:
    if shifts is None:
        band = hopf_band(lin.tissue, lin.D, lin.alpha, lin.cell, lin.gamma)
        shifts = _shifts(band, spacing, margin, floor)
    shifts = offset + 1j * np.asarray(shifts, dtype=float)
    vals, vecs = [], []
    for sig in shifts:
        # maxiter caps the restarts; the eigenvalues nearest the shift converge first
        lam, vec = _eigs_near(lin, complex(sig), k, tol=tol, maxiter=200)
        vals.append(lam)
        vecs.append(vec)
    lam = np.concatenate(vals) if vals else np.zeros(0, complex)
    vec = np.concatenate(vecs, axis=1) if vecs else np.zeros((lin.size, 0), complex)
    # keep one member of each pair (Im >= 0) and merge the copies found from neighbouring shifts
    keep = lam.imag >= -1e-10
    lam, vec = lam[keep], vec[:, keep]
    order = np.argsort(-lam.real, kind="stable")
    lam, vec = lam[order], vec[:, order]
    uniq: list[int] = []
    for i, x in enumerate(lam):
        if all(abs(x - lam[j]) > 1e-9 * max(1.0, abs(x)) for j in uniq):
            uniq.append(i)
    lam, vec = lam[uniq], vec[:, uniq]
    J = lin.jacobian()
    res = np.array([np.linalg.norm(J @ vec[:, i] - lam[i] * vec[:, i]) / np.linalg.norm(vec[:, i])
                    for i in range(lam.size)])
    return Spectrum(lin.alpha, lam, vec, res, shifts, _fold_eig(lin), len(shifts))


@dataclass
class LinearBoundary:
    """alpha_lin of one realisation (:func:`linear_critical_gain`).

    Attributes
    ----------
    alpha_lin : the gain where the spectral abscissa crosses zero (NaN if not stabilised below
        alpha_max; alpha_lo if already stable there).
    status : "ok", "not_stabilised" (unstable at alpha_max) or "stable_at_lo" (stable at alpha_lo).
    crossing : "hopf" (a complex pair crosses; ``omega`` its frequency) or "fold" (a real
        eigenvalue crosses zero: the fixed-point branch folds).
    eigenvalue : the critical eigenvalue at alpha_lin.
    bracket : (a, b) with b - a <= tol: unstable at a, stable at b (verified by a full scan at b).
    mode : (L, L) weight |delta V_i|^2 of the critical mode (sum 1).
    participation, participation_fraction, smax_overlap, u_overlap, peak_in_smax : see
        :func:`mode_diagnostics`.
    fixed_point : the quiescent state at alpha_lin.
    leading : the rightmost eigenvalues of the verifying scan at b.
    solves, wall_s, restarts : cost counters.
    slope : d Re lambda / d alpha of the critical eigenvalue at alpha_lin (Hopf crossings).
    """

    alpha_lin: float
    status: str
    crossing: str = ""
    eigenvalue: complex = complex(math.nan, math.nan)
    omega: float = math.nan
    bracket: tuple[float, float] = (math.nan, math.nan)
    mode: np.ndarray | None = field(default=None, repr=False)
    participation: float = math.nan
    participation_fraction: float = math.nan
    smax_overlap: float = math.nan
    smax_size: int = 0
    u_overlap: float = math.nan
    peak_in_smax: bool = False
    fixed_point: LatticeFixedPoint | None = field(default=None, repr=False)
    leading: np.ndarray = field(default_factory=lambda: np.zeros(0, complex), repr=False)
    fold_eig: float = math.nan
    solves: int = 0
    wall_s: float = 0.0
    restarts: int = 0
    slope: float = math.nan

    def to_dataset(self) -> xr.Dataset:
        """The scalar results as a Dataset (what the experiments store per realisation)."""
        return xr.Dataset({
            "alpha_lin": ((), self.alpha_lin, {"long_name": "gain where the spectral abscissa crosses zero"}),
            "alpha_lin_status": ((), self.status),
            "crossing": ((), self.crossing or "none", {"long_name": "hopf (complex pair) or fold (real)"}),
            "omega_lin": ((), self.omega, {"long_name": "Hopf frequency at alpha_lin"}),
            "participation": ((), self.participation,
                              {"long_name": "participation ratio of the critical mode (sites)"}),
            "smax_overlap": ((), self.smax_overlap, {"long_name": "weight of the critical mode on S_max"}),
            "u_overlap": ((), self.u_overlap,
                          {"long_name": "weight of the critical mode on U (uncontrolled n_p = 1)"}),
            "peak_in_smax": ((), int(self.peak_in_smax)),
            "smax_size_lin": ((), self.smax_size),
            "lin_wall_s": ((), self.wall_s, {"long_name": "computation time of alpha_lin"}),
            "lin_solves": ((), self.solves),
            "slope_lin": ((), self.slope, {"long_name": "d Re lambda / d alpha at alpha_lin"}),
        })

    def to_dict(self) -> dict:
        return {
            "alpha_lin": self.alpha_lin, "status": self.status, "crossing": self.crossing,
            "eigenvalue": [self.eigenvalue.real, self.eigenvalue.imag], "omega": self.omega,
            "bracket": list(self.bracket), "participation": self.participation,
            "participation_fraction": self.participation_fraction, "smax_overlap": self.smax_overlap,
            "smax_size": self.smax_size, "u_overlap": self.u_overlap, "peak_in_smax": self.peak_in_smax,
            "fold_eig": self.fold_eig, "solves": self.solves, "wall_s": self.wall_s, "restarts": self.restarts,
            "slope": self.slope,
            "leading_eigenvalues": [[z.real, z.imag] for z in self.leading[:8]],
            "fixed_point": self.fixed_point.summary() if self.fixed_point is not None else None,
        }


def mode_diagnostics(weight: np.ndarray, tissue: Tissue) -> dict:
    """Localisation of a mode with site weights ``weight`` (L, L), sum 1.

    Returns ``participation`` = 1 / sum w_i^2 (the number of sites the mode occupies; L^2 for a
    uniform mode, 1 for one site), ``participation_fraction`` = participation / L^2,
    ``smax_overlap`` = sum of w over S_max (the largest 4-connected cluster of uncontrolled n_p = 1
    sites on the torus, :func:`.cluster_graph.largest_cluster`), ``smax_size``, ``u_overlap`` = sum
    of w over all uncontrolled n_p = 1 sites, and ``peak_in_smax`` (the mode's largest site lies in
    S_max).

    References
    ----------
    SI A2, "Largest cluster dominance at low n_c".
    """
    w = np.asarray(weight, dtype=float)
    w = w / w.sum()
    u = oscillator_mask(tissue.controlled, tissue.n_p)
    s = largest_cluster(u)
    peak = np.unravel_index(int(np.argmax(w)), w.shape)
    pr = 1.0 / float((w * w).sum())
    return {"participation": pr, "participation_fraction": pr / w.size, "smax_overlap": float(w[s].sum()),
            "smax_size": int(s.sum()), "u_overlap": float(w[u].sum()), "peak_in_smax": bool(s[peak])}


def stability_at(
    tissue: Tissue, D: float, alpha: float, cell: CellParams = _DEFAULT_CELL,
    control: ControlParams = _DEFAULT_CONTROL, *, alpha_start: float | None = None, k: int = 8,
) -> tuple[LatticeFixedPoint, Spectrum, str]:
    """The fixed point at ``alpha`` (followed down from ``alpha_start``, default max(alpha, 2)) and
    its rightmost eigenvalues. Returns (fixed point, spectrum, branch status "ok" | "fold")."""
    _check_tau(control)
    a0 = max(float(alpha), 2.0) if alpha_start is None else float(alpha_start)
    br = follow_fixed_point(tissue, D, float(alpha), a0, cell, control.VT)
    p = br.points[-1]
    lin = LatticeLinearisation(tissue, p, cell, control)
    return p, rightmost_eigenvalues(lin, k=k), br.status


def _check_tau(control: ControlParams) -> None:
    if control.tau != 0:
        raise ParameterError("tau", "0 (the linear stability analysis is for the undelayed control)",
                             control.tau, "use the simulated phase boundary for tau > 0")


class _Tracker:
    """Fixed points and the followed eigenvalue at the gains evaluated so far."""

    def __init__(self, tissue, D, cell, control, top: LatticeFixedPoint):
        self.tissue, self.D, self.cell, self.control = tissue, D, cell, control
        self.fps: dict[float, LatticeFixedPoint] = {top.alpha: top}
        self.eig: dict[float, tuple[complex, np.ndarray]] = {}
        self.solves = 0
        self.fold: float | None = None

    def fixed_point(self, a: float) -> LatticeFixedPoint:
        if a in self.fps:
            return self.fps[a]
        # the branch was followed down from alpha_max once (points at least every 0.5); here Newton
        # starts from the line through the two computed points nearest a (one or two steps for the
        # small gain changes of the root finder), and a failure is handed to the continuation
        near = sorted(self.fps, key=lambda x: abs(x - a))[:2]
        V0 = self.fps[near[0]].V
        if len(near) == 2 and abs(near[0] - near[1]) <= 0.1:
            a0, a1 = near
            V0 = V0 + (self.fps[a0].V - self.fps[a1].V) * ((a - a0) / (a0 - a1))
        p = lattice_fixed_point(self.tissue, self.D, a, self.cell, self.control.VT, V0=V0)
        if not p.converged:
            above = [x for x in self.fps if x > a]
            a0 = min(above) if above else max(self.fps)
            br = follow_fixed_point(self.tissue, self.D, min(a, a0), a0, self.cell, self.control.VT,
                                    start=self.fps[a0], max_step=max(a0 - a, 1e-12))
            if br.status != "ok":
                self.fold = br.alpha_fold
                raise _Fold(br.alpha_fold)
            p = br.points[-1]
        self.fps[a] = p
        return p

    def lin(self, a: float) -> LatticeLinearisation:
        return LatticeLinearisation(self.tissue, self.fixed_point(a), self.cell, self.control)

    def follow(self, a: float, guess: complex, v0=None) -> tuple[complex, np.ndarray]:
        """The eigenvalue nearest ``guess`` at gain ``a`` (one shift-invert solve)."""
        lin = self.lin(a)
        # the shift sits within ~1e-3 of the wanted eigenvalue: a short Krylov space suffices
        lam, vec = _eigs_near(lin, guess, 2, v0=v0, tol=1e-11, ncv=8)
        self.solves += 1
        i = int(np.argmin(np.abs(lam - guess)))
        out = (complex(lam[i]), vec[:, i])
        self.eig[a] = out
        return out

    def nearest(self, a: float) -> tuple[complex, np.ndarray]:
        b = min(self.eig, key=lambda x: abs(x - a))
        return self.eig[b]


class _Fold(Exception):
    def __init__(self, alpha):
        self.alpha = alpha


def linear_critical_gain(
    tissue: Tissue,
    D: float,
    cell: CellParams = _DEFAULT_CELL,
    control: ControlParams = _DEFAULT_CONTROL,
    *,
    alpha_lo: float = 0.0,
    alpha_max: float = 2.0,
    tol: float = 1e-4,
    k: int = 6,
    max_restarts: int = 4,
    start: str = "bottom",
) -> LinearBoundary:
    """alpha_lin: the gain below which the quiescent state of ``tissue`` is linearly unstable.

    Procedure:

    1. The fixed-point branch is followed from ``alpha_max`` down to ``alpha_lo``
       (:func:`~myometrium.model.lattice_fixed_point.follow_fixed_point`); if it folds on the way,
       the fold is a real crossing and alpha_lin is the fold gain (``crossing="fold"``).
    2. ``start="bottom"`` (default): a full scan at ``alpha_lo``; if no eigenvalue has Re >= 0
       and F_V is negative definite the state is stable there (``status="stable_at_lo"``,
       alpha_lin = alpha_lo); otherwise its rightmost eigenvalue is followed up in alpha to its
       crossing, as below. ``start="top"``: a full scan (:func:`rightmost_eigenvalues`) at ``alpha_max`` (any
       eigenvalue with Re >= 0 there: ``status="not_stabilised"``); its rightmost eigenvalue is
       followed down in alpha, one shift-invert solve per gain with the shift at the eigenvalue
       extrapolated from the last two gains (secant steps on Re lambda(alpha) until it changes
       sign, then Brent's method to ``tol`` / 4). If it never crosses, the "bottom" procedure
       follows. ("bottom" took 16 solves against 26 for "top" on L = 24, D = 1, n_c = 0.7, where
       following the eigenvalue from alpha_max = 2 takes many steps.)
    3. A full scan at b = alpha_lin + tol / 2 verifies that nothing else is unstable there. If an
       eigenvalue with Re >= 0 remains, it crosses at a higher gain: the rightmost such one is
       followed up from b in the same way (at most ``max_restarts`` times; then
       ``status="unverified"``).

    The result brackets the crossing by [a, b], b - a <= tol, unstable at a, stable at b. Stability
    on (b, alpha_max) is the monotone behaviour of the abscissa in alpha (increasing gain damps
    every controlled site), not checked gain by gain; the tests check it against dense
    eigenvalues on a grid of gains.

    Parameters
    ----------
    tissue : Tissue
    D : float
    cell, control : parameters (control.tau must be 0; gamma and V_T are used).
    alpha_lo, alpha_max : float
        The gains searched.
    tol : float
        Width of the final bracket (default 1e-4).
    k : int
        Eigenvalues per shift of the full scans.
    max_restarts : int
        Verification failures tolerated (step 3).
    start : {"top", "bottom"}
        Where the followed eigenvalue is taken from (step 2).

    Returns
    -------
    LinearBoundary

    References
    ----------
    Paper, Sec. 3.1 (alpha_c) and SI A1 (spectral abscissa); Eq. (1).
    """
    _check_tau(control)
    if not (math.isfinite(alpha_lo) and math.isfinite(alpha_max) and 0.0 <= alpha_lo < alpha_max):
        raise ParameterError("alpha_lo, alpha_max", "finite with 0 <= alpha_lo < alpha_max", (alpha_lo, alpha_max))
    if not (math.isfinite(tol) and tol > 0):
        raise ParameterError("tol", "a finite number > 0", tol)
    if start not in ("top", "bottom"):
        raise ParameterError("start", "'top' or 'bottom'", start)
    # ARPACK's vectors are short (3 L^2 + m): threaded BLAS only adds synchronisation, and on a
    # loaded machine it made one shift-invert solve at L = 8 take 8 s instead of 0.06 s (measured)
    with threadpool_limits(limits=1, user_api="blas"):
        return _linear_critical_gain(tissue, D, cell, control, alpha_lo, alpha_max, tol, k, max_restarts, start)


def _linear_critical_gain(tissue, D, cell, control, alpha_lo, alpha_max, tol, k, max_restarts, start):
    t0 = time.perf_counter()
    br = follow_fixed_point(tissue, D, alpha_lo, alpha_max, cell, control.VT)
    if br.status == "fold" and br.alpha_fold >= alpha_max:
        return LinearBoundary(math.nan, "not_stabilised", "fold", fold_eig=br.fold_eig,
                              wall_s=time.perf_counter() - t0)
    tr = _Tracker(tissue, D, cell, control, br.points[0])
    for p in br.points[1:]:
        tr.fps[p.alpha] = p
    solves = 0

    def fold_result(a_f, restarts):
        p = tr.fps[a_f]
        lin = LatticeLinearisation(tissue, p, cell, control)
        sp_ = rightmost_eigenvalues(lin, k=k)
        return _result(a_f, "ok", "fold", 0j, (a_f - tol, a_f), lin.site_amplitude(_null_mode(lin)), tissue, p,
                       sp_, solves + sp_.solves, t0, restarts)

    if br.status == "fold":
        return fold_result(br.alpha_fold, 0)

    def follow(a0, a1):
        """Crossing of the eigenvalue stored at a0, followed towards a1 (NaN: none; a fold raises)."""
        nonlocal solves
        tr.solves = 0
        try:
            return _follow_to_crossing(tr, a0, a1, tol)
        finally:
            solves += tr.solves

    a_root = math.nan
    try:
        if start == "top":
            # the rightmost eigenvalue at alpha_max, followed down to its crossing
            scan = rightmost_eigenvalues(tr.lin(alpha_max), k=k)
            solves += scan.solves
            if scan.abscissa >= 0 or scan.fold_eig >= 0:
                return LinearBoundary(math.nan, "not_stabilised", "hopf", leading=scan.eigenvalues, solves=solves,
                                      wall_s=time.perf_counter() - t0)
            tr.eig = {alpha_max: (complex(scan.eigenvalues[0]), scan.vectors[:, 0])}
            a_root = follow(alpha_max, alpha_lo)
        if math.isnan(a_root):
            # from below: the rightmost eigenvalue at alpha_lo, followed up to its crossing
            scan = rightmost_eigenvalues(tr.lin(alpha_lo), k=k)
            solves += scan.solves
            if scan.abscissa < 0 and scan.fold_eig < 0:
                return _result(alpha_lo, "stable_at_lo", "", complex(scan.eigenvalues[0]), (alpha_lo, alpha_lo),
                               tr.lin(alpha_lo).site_amplitude(scan.vectors[:, 0]), tissue, tr.fps[alpha_lo], scan,
                               solves, t0, 0)
            tr.eig = {alpha_lo: (complex(scan.eigenvalues[0]), scan.vectors[:, 0])}
            a_root = follow(alpha_lo, alpha_max)
        restarts = 0
        while True:
            if math.isnan(a_root):
                return LinearBoundary(math.nan, "not_stabilised", "hopf", solves=solves,
                                      wall_s=time.perf_counter() - t0, restarts=restarts)
            b = min(a_root + 0.5 * tol, alpha_max)
            a = max(a_root - 0.5 * tol, alpha_lo)
            # only the signs of the real parts matter here: a looser ARPACK tolerance
            ver = rightmost_eigenvalues(tr.lin(b), k=k, tol=1e-8)
            solves += ver.solves
            lam_b, _ = tr.nearest(b)
            others = [i for i in range(ver.eigenvalues.size)
                      if ver.eigenvalues[i].real >= 0 and abs(ver.eigenvalues[i] - lam_b) > 1e-6]
            if not others or restarts >= max_restarts:
                lam_a, vec_a = tr.follow(a, tr.nearest(a)[0], v0=tr.nearest(a)[1])
                solves += 1
                crossing = "hopf" if abs(lam_a.imag) > 1e-8 else "fold"
                out = _result(a_root, "ok" if not others else "unverified", crossing, lam_a, (a, b),
                              tr.lin(a).site_amplitude(vec_a), tissue, tr.fps[a], ver, solves, t0, restarts)
                # d Re lambda / d alpha at the crossing, from the two followed gains nearest it
                (x1, (l1, _)), (x2, (l2, _)) = sorted(tr.eig.items(), key=lambda kv: abs(kv[0] - a_root))[:2]
                out.slope = (l2.real - l1.real) / (x2 - x1) if x2 != x1 else math.nan
                return out
            # another eigenvalue is still unstable at b: it crosses at a higher gain
            i = max(others, key=lambda j: ver.eigenvalues[j].real)
            tr.eig = {b: (complex(ver.eigenvalues[i]), ver.vectors[:, i])}
            restarts += 1
            a_root = follow(b, alpha_max)
    except _Fold as f:
        return fold_result(f.alpha, 0)


def _null_mode(lin: LatticeLinearisation) -> np.ndarray:
    M = lin.reduced()
    if M.shape[0] <= 64:
        x = np.linalg.eigh(M.toarray())[1][:, -1]
    else:
        _, v = sla.eigsh(M, k=1, which="LA", tol=1e-10, v0=arpack_start(M.shape[0]))
        x = v[:, 0]
    return np.concatenate([x, np.zeros(lin.size - x.size)])


def _follow_to_crossing(tr: _Tracker, a_start: float, a_end: float, tol: float) -> float:
    """Follow the eigenvalue stored at ``a_start`` towards ``a_end`` (up or down in alpha) to where
    its real part changes sign; the root to tol / 4, NaN if it does not change sign on the way.

    Steps: 0.05 first, then the secant prediction of the crossing (x 1.2), between tol and 4x the
    last step; the shift of each solve is the eigenvalue extrapolated from the last two gains."""
    lam, vec = tr.eig[a_start]
    sgn0 = lam.real >= 0
    d = 1.0 if a_end > a_start else -1.0
    pts = [(a_start, lam)]
    h = min(0.05, abs(a_end - a_start))
    a = a_start
    while True:
        an = a + d * h
        an = min(an, a_end) if d > 0 else max(an, a_end)
        if len(pts) >= 2:
            (a1, l1), (a2, l2) = pts[-2], pts[-1]
            guess = l2 + (l2 - l1) * (an - a2) / (a2 - a1)
        else:
            guess = lam
        lam_n, vec = tr.follow(an, guess, v0=vec)
        pts.append((an, lam_n))
        if (lam_n.real >= 0) != sgn0:
            break
        if an == a_end:
            return math.nan
        (a1, l1), (a2, l2) = pts[-2], pts[-1]
        slope = (l2.real - l1.real) / (a2 - a1) * d  # dRe/d(step)
        toward = slope * l2.real < 0
        h_pred = abs(l2.real / slope) * 1.2 if toward else 2 * h
        h = float(np.clip(h_pred, tol, 4 * abs(a2 - a1)))
        a = an
    lo, hi = sorted((pts[-2][0], pts[-1][0]))

    def f(x):
        b = min(tr.eig, key=lambda y: abs(y - x))
        g, v = tr.eig[b]
        return tr.follow(x, g, v0=v)[0].real

    if hi - lo <= tol / 4:
        return 0.5 * (lo + hi)
    return float(optimize.brentq(f, lo, hi, xtol=tol / 4, rtol=1e-12))


def _result(alpha_lin, status, crossing, lam, bracket, weight, tissue, fp, spec: Spectrum, solves, t0, restarts):
    d = mode_diagnostics(weight, tissue)
    return LinearBoundary(
        float(alpha_lin), status, crossing, complex(lam), abs(complex(lam).imag) if crossing == "hopf" else 0.0,
        (float(bracket[0]), float(bracket[1])), weight, d["participation"], d["participation_fraction"],
        d["smax_overlap"], d["smax_size"], d["u_overlap"], d["peak_in_smax"], fp, spec.eigenvalues,
        spec.fold_eig, int(solves), time.perf_counter() - t0, restarts,
    )
