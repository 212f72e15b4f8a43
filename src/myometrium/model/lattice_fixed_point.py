"""The quiescent state of the lattice of Eq. (1) at tau = 0 and its sparse Jacobian.

At constant gain alpha the fixed points of Eq. (1) satisfy, site by site, g* = V*,
(K + C_r) Vp* = K VpR + C_r V*, mu* = alpha (V* - V_T) on controlled sites (control weight
c_i > 0) and mu* = mu_free (the constant mu of an uncontrolled site: d mu/dt = 0 there; the paper's
initial state has mu = 0). V* solves one sparse nonlinear system in the L^2 unknowns V::

    F_i(V) = A V_i (V_i - omega)(1 - V_i) - V_i + n_p,i Ct (VpR - V_i) + D (lap V)_i
             - chi_i alpha (V_i - V_T) - (1 - chi_i) mu_free = 0,     Ct = K C_r / (K + C_r),

with chi_i = 1 on C and the periodic five-point Laplacian; with gain sensitivities s_i
(:class:`~myometrium.params.ControlMapParams`) the gain of site i is alpha s_i in place of alpha. Its Jacobian ``F_V = diag(f_V(V) - 1 -
n_p Ct - chi alpha) + D lap`` is symmetric. :func:`lattice_fixed_point` solves F = 0 by Newton's
method and :func:`follow_fixed_point` follows the branch in alpha from a large gain downward.

The Jacobian of the full state (V, g, Vp on every site, mu on controlled sites -- the mu of
uncontrolled sites is constant and drops out) is :meth:`LatticeLinearisation.jacobian`.
``(J - sigma I)^{-1}`` is applied through the Schur complement onto V
(:meth:`LatticeLinearisation.shift_invert`): g, Vp and mu enter J only through diagonal blocks, so
eliminating them leaves the L^2 x L^2 complex-symmetric matrix

    T(sigma) = diag(a - sigma - eps / (eps + sigma) + n_p C_r^2 / (K + C_r + sigma)
                    - chi c gamma alpha / (c gamma + sigma)) + D lap,     a = f_V(V*) - n_p C_r,

and one sparse LU of T(sigma) serves every application. J has the eigenvalue lambda exactly when
T(lambda) is singular; T(0) = F_V, so a real eigenvalue of J crosses zero exactly where the
fixed-point branch folds.

References
----------
Ferro, Somazzi & Sornette, Eq. (1) and its fixed point (Sec. 3.1, Eq. 4 for one site); SI Eq. (A3)
(the one-site Jacobian, :func:`myometrium.model.cell.jacobian`, which is the diagonal block here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from .._numerics import arpack_start
from ..errors import ParameterError, UnsupportedModelError
from ..params import CellParams, ControlParams
from ..tissue import Tissue
from .cell import _ct, controlled_fixed_points, f_V

__all__ = [
    "FixedPointBranch",
    "LatticeFixedPoint",
    "LatticeLinearisation",
    "fixed_point_residual",
    "follow_fixed_point",
    "initial_guess",
    "lattice_fixed_point",
    "periodic_laplacian",
]

_DEFAULT_CELL = CellParams()
_DEFAULT_CONTROL = ControlParams()


def periodic_laplacian(L: int) -> sp.csr_matrix:
    """The five-point Laplacian (sum of the four neighbours minus 4 V) on the L x L torus, sparse,
    on the raster order of the sites (index y L + x). L = 1 gives the zero matrix (a lone cell);
    L = 2 counts each wrap neighbour twice, as the lattice kernels do."""
    if isinstance(L, bool) or not isinstance(L, (int, np.integer)) or L < 1:
        raise ParameterError("L", "an integer >= 1", L)
    n = L * L
    i = np.arange(n)
    y, x = np.divmod(i, L)
    cols = [((y + dy) % L) * L + (x + dx) % L for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0))]
    A = sp.coo_matrix((np.ones(4 * n), (np.tile(i, 4), np.concatenate(cols))), shape=(n, n)).tocsr()
    return (A - 4.0 * sp.identity(n, format="csr")).tocsr()


def _check_alpha(alpha: float) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating, np.integer)) \
            or not math.isfinite(alpha) or alpha < 0:
        raise ParameterError("alpha", "a finite real >= 0", alpha)
    return float(alpha)


def _check_D(D: float) -> float:
    if isinstance(D, bool) or not isinstance(D, (int, float, np.floating, np.integer)) \
            or not math.isfinite(D) or D < 0:
        raise ParameterError("D", "a finite real >= 0", D)
    return float(D)


@dataclass(frozen=True)
class _Sites:
    """Per-site coefficients of the fixed-point system (flat raster order)."""

    n_p: np.ndarray  # float
    chi: np.ndarray  # 1.0 on C, 0.0 outside
    cw: np.ndarray  # control weight c_i
    lap: sp.csr_matrix
    L: int
    gain: np.ndarray  # gain sensitivity s_i (the site's gain is alpha s_i)

    @classmethod
    def of(cls, tissue: Tissue) -> _Sites:
        cw = tissue.ctrl.ravel().astype(float)
        return cls(tissue.n_p.ravel().astype(float), (cw > 0).astype(float), cw,
                   periodic_laplacian(tissue.L), tissue.L, tissue.gain.ravel().astype(float))


def _F(V, s: _Sites, D, alpha, cell, VT, mu_free):
    c = cell
    ct = _ct(c)
    cubic = c.A * V * (V - c.omega) * (1.0 - V)
    return (cubic - V + s.n_p * ct * (c.VpR - V) + D * (s.lap @ V)
            - s.chi * (alpha * s.gain) * (V - VT) - (1.0 - s.chi) * mu_free)


def _FV(V, s: _Sites, D, alpha, cell) -> sp.csc_matrix:
    d = f_V(V, cell) - 1.0 - s.n_p * _ct(cell) - s.chi * (alpha * s.gain)
    return (sp.diags(d) + D * s.lap).tocsc()


def _lu(M: sp.spmatrix):
    # the matrices here have the symmetric five-point pattern: a minimum-degree ordering of A^T + A
    # with preference for diagonal pivots keeps the fill ~5x below the default COLAMD ordering and
    # the factorisation ~4x faster at L = 64 (measured); a pivot is still taken where the diagonal is
    # below 1% of its column's largest entry
    return sla.splu(sp.csc_matrix(M), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.01)


def fixed_point_residual(
    V, tissue: Tissue, D: float, alpha: float, cell: CellParams = _DEFAULT_CELL, VT: float = 0.0,
    mu_free: float = 0.0,
) -> float:
    """max_i |F_i(V)| of the fixed-point system (module docstring) at V of shape (L, L)."""
    s = _Sites.of(tissue)
    V = np.asarray(V, dtype=float).ravel()
    return float(np.abs(_F(V, s, _check_D(D), _check_alpha(alpha), cell, float(VT), float(mu_free))).max())


def initial_guess(tissue: Tissue, alpha: float, cell: CellParams = _DEFAULT_CELL, VT: float = 0.0) -> np.ndarray:
    """Newton's starting point: every site's own single-cell fixed point (D = 0, Eq. 4) -- at gain
    alpha s_i on C (s_i the tissue's gain sensitivity), at alpha = 0 outside. Shape (L, L)."""
    alpha = _check_alpha(alpha)
    V = np.empty(tissue.L * tissue.L)
    npv = tissue.n_p.ravel()
    chi = tissue.controlled.ravel()
    gv = np.where(chi, tissue.gain.ravel(), 0.0)
    for n in np.unique(npv):
        for gs in np.unique(gv):
            m = (npv == n) & (gv == gs)
            if m.any():
                V[m] = controlled_fixed_points([alpha * gs], cell, float(n), VT)[0, 0]
    return V.reshape(tissue.L, tissue.L)


@dataclass(frozen=True)
class LatticeFixedPoint:
    """A fixed point of Eq. (1) (tau = 0).

    Attributes
    ----------
    alpha, D : the gain and the coupling.
    V : (L, L) V*.
    state : (4, L, L) (V*, g*, Vp*, mu*); mu* = mu_free on uncontrolled sites.
    residual : max |F(V*)| (module docstring).
    iterations : Newton steps taken.
    converged : residual <= the requested tolerance.
    """

    alpha: float
    D: float
    V: np.ndarray = field(repr=False)
    state: np.ndarray = field(repr=False)
    residual: float
    iterations: int
    converged: bool

    def summary(self) -> dict:
        """Scalars for reports: V* range and means on and off C, residual, Newton steps."""
        V = self.V
        return {"alpha": self.alpha, "V_min": float(V.min()), "V_max": float(V.max()),
                "V_mean": float(V.mean()), "residual": self.residual, "newton_iterations": self.iterations,
                "converged": self.converged}


def _state(V: np.ndarray, tissue: Tissue, alpha: float, cell: CellParams, VT: float, mu_free: float) -> np.ndarray:
    c = cell
    Vp = (c.K * c.VpR + c.Cr * V) / (c.K + c.Cr) if c.K + c.Cr > 0 else np.full_like(V, c.VpR)
    mu = np.where(tissue.controlled, (alpha * tissue.gain) * (V - VT), mu_free)
    return np.stack([V, V.copy(), Vp, mu])


def lattice_fixed_point(
    tissue: Tissue,
    D: float,
    alpha: float,
    cell: CellParams = _DEFAULT_CELL,
    VT: float = 0.0,
    *,
    V0: np.ndarray | None = None,
    mu_free: float = 0.0,
    tol: float = 1e-13,
    maxiter: int = 40,
) -> LatticeFixedPoint:
    """The fixed point of Eq. (1) nearest ``V0`` by Newton's method on F(V) = 0.

    Parameters
    ----------
    tissue : Tissue
        The realisation (n_p map, controlled set).
    D, alpha : float
        Coupling and gain (alpha >= 0).
    cell : CellParams
    VT : float
        Target voltage V_T.
    V0 : (L, L) array, optional
        Starting point (default :func:`initial_guess`).
    mu_free : float
        mu of the uncontrolled sites (constant in time; 0 from the paper's initial state).
    tol : float
        Stop when max |F| <= tol (default 1e-13, a few ulps of the O(1) terms of F).
    maxiter : int

    Returns
    -------
    LatticeFixedPoint
        ``converged`` is False when Newton did not reach ``tol`` in ``maxiter`` steps (for instance
        beyond a fold of the branch).

    References
    ----------
    Paper, Eq. (1) at d/dt = 0; Sec. 3.1 (the one-site equation, Eq. 4).
    """
    D, alpha = _check_D(D), _check_alpha(alpha)
    s = _Sites.of(tissue)
    V = (initial_guess(tissue, alpha, cell, VT) if V0 is None else np.asarray(V0, dtype=float)).ravel().copy()
    if V.size != s.n_p.size:
        raise ParameterError("V0", f"of shape ({s.L}, {s.L})", np.shape(V0))
    r = np.abs(F := _F(V, s, D, alpha, cell, VT, mu_free)).max()
    it = 0
    while r > tol and it < maxiter:
        dV = _lu(_FV(V, s, D, alpha, cell)).solve(-F)
        # damping: a full step that increases the residual is halved (at most 10 times); near the
        # solution the full step is always taken, so the convergence stays quadratic
        lam = 1.0
        for _ in range(10):
            Vn = V + lam * dV
            Fn = _F(Vn, s, D, alpha, cell, VT, mu_free)
            rn = np.abs(Fn).max()
            if np.isfinite(rn) and rn < r:
                break
            lam *= 0.5
        it += 1
        if not (np.isfinite(rn) and rn < r):
            break
        V, F, r = Vn, Fn, rn
    Vg = V.reshape(s.L, s.L)
    return LatticeFixedPoint(alpha, D, Vg, _state(Vg, tissue, alpha, cell, VT, mu_free), float(r), it,
                             bool(r <= tol))


@dataclass(frozen=True)
class FixedPointBranch:
    """The quiescent branch followed in alpha (:func:`follow_fixed_point`).

    ``points`` in the order computed (decreasing alpha); ``status`` "ok" or "fold" (the branch
    could not be continued below ``alpha_fold``: Newton failed with steps down to ``min_step``;
    the largest eigenvalue of F_V there is reported as ``fold_eig``, which tends to 0 at a fold).
    """

    points: list[LatticeFixedPoint]
    status: str
    alpha_fold: float = math.nan
    fold_eig: float = math.nan


def follow_fixed_point(
    tissue: Tissue,
    D: float,
    alpha_stop: float,
    alpha_start: float,
    cell: CellParams = _DEFAULT_CELL,
    VT: float = 0.0,
    *,
    start: LatticeFixedPoint | None = None,
    mu_free: float = 0.0,
    max_step: float = 0.5,
    min_step: float = 1e-6,
    tol: float = 1e-13,
    max_dV: float = 0.05,
) -> FixedPointBranch:
    """Follow the quiescent branch from ``alpha_start`` (a large gain) down to ``alpha_stop``.

    Natural-parameter continuation with a tangent predictor: at each accepted gain the branch's
    slope dV/dalpha = -F_V^{-1} dF/dalpha (dF/dalpha = -chi (V - V_T)) predicts V at the next gain,
    and Newton corrects it. A step is at most ``max_dV / max|dV/dalpha|`` (the predictor moves no
    site by more than ``max_dV``), and it is rejected when Newton fails or when its correction
    moves a site by more than ``max_dV`` from the prediction: near a fold the slope diverges, and a
    longer step would let Newton converge to another branch beyond the fold (measured: with a
    steep cubic, A = 12, the unguarded continuation jumped from the low-V branch to the high-V one
    and reported no fold). A rejected step is halved; when it falls below ``min_step`` the branch
    is declared folded at the last accepted gain. The first point is found from
    :func:`initial_guess` at ``alpha_start`` (or is ``start``), where the control pins C near V_T
    and the branch is the one the control creates.

    References
    ----------
    Paper, Eq. (1); Sec. 3.1.
    """
    D = _check_D(D)
    a0, a1 = _check_alpha(alpha_start), _check_alpha(alpha_stop)
    if a1 > a0:
        raise ParameterError("alpha_stop", f"<= alpha_start={a0:g}", a1)
    s = _Sites.of(tissue)
    p = start if start is not None else lattice_fixed_point(tissue, D, a0, cell, VT, mu_free=mu_free, tol=tol)
    if not p.converged:
        return FixedPointBranch([p], "fold", a0, _largest_eig(p, s, D, cell))
    pts = [p]
    h = max_step
    while p.alpha > a1:
        V = p.V.ravel()
        slope = _lu(_FV(V, s, D, p.alpha, cell)).solve(s.chi * s.gain * (V - VT))  # dV/dalpha
        smax = float(np.max(np.abs(slope)))
        if smax * h > max_dV:
            h = max(max_dV / smax, min_step)
        while True:
            an = max(a1, p.alpha - h)
            pred = V - (p.alpha - an) * slope
            q = lattice_fixed_point(tissue, D, an, cell, VT, V0=pred.reshape(s.L, s.L), mu_free=mu_free, tol=tol)
            if q.converged and float(np.max(np.abs(q.V.ravel() - pred))) <= max_dV:
                break
            h *= 0.5
            if h < min_step:
                return FixedPointBranch(pts, "fold", p.alpha, _largest_eig(p, s, D, cell))
        pts.append(q)
        p = q
        h = min(max_step, 2.0 * h)
    return FixedPointBranch(pts, "ok")


def _largest_eig(p: LatticeFixedPoint, s: _Sites, D: float, cell: CellParams) -> float:
    M = _FV(p.V.ravel(), s, D, p.alpha, cell)
    if M.shape[0] <= 64:
        return float(np.linalg.eigvalsh(M.toarray()).max())
    return float(sla.eigsh(M, k=1, which="LA", v0=arpack_start(M.shape[0]), return_eigenvectors=False)[0])


class LatticeLinearisation:
    """The Jacobian of Eq. (1) (tau = 0) at a fixed point, and shift-inverted solves with it.

    Unknowns, in this order: V (L^2 sites, raster order), g (L^2), Vp (L^2), mu (the m controlled
    sites, in raster order). Size 3 L^2 + m.

    Parameters
    ----------
    tissue : Tissue
    fp : LatticeFixedPoint
        The fixed point (its V and alpha are used; only V enters the Jacobian).
    cell, control : parameters (``control.gamma``; its alpha is ignored, ``fp.alpha`` is used).

    References
    ----------
    Paper, Eq. (1); SI Eq. (A3) (the one-site block).
    """

    def __init__(self, tissue: Tissue, fp: LatticeFixedPoint, cell: CellParams = _DEFAULT_CELL,
                 control: ControlParams = _DEFAULT_CONTROL) -> None:
        if (tissue.gain != 1.0).any():
            raise UnsupportedModelError("LatticeLinearisation covers a uniform gain (gain sensitivities "
                                        "s_i = 1); this tissue has a mosaic")
        self.tissue, self.fp, self.cell = tissue, fp, cell
        self.gamma = float(control.gamma)
        s = _Sites.of(tissue)
        self._s = s
        self.n = s.n_p.size
        self.ctrl_index = np.flatnonzero(s.chi > 0)
        self.m = self.ctrl_index.size
        self.size = 3 * self.n + self.m
        self.alpha, self.D = fp.alpha, fp.D
        V = fp.V.ravel()
        self.a = f_V(V, cell) - s.n_p * cell.Cr  # dV/dV without the Laplacian
        self.cg = s.cw[self.ctrl_index] * self.gamma  # c gamma on C

    def jacobian(self) -> sp.csr_matrix:
        """The sparse Jacobian J (size 3 L^2 + m)."""
        c, s, n, m = self.cell, self._s, self.n, self.m
        I = sp.identity(n, format="csr")
        E = sp.coo_matrix((np.ones(m), (self.ctrl_index, np.arange(m))), shape=(n, m)).tocsr()
        J = sp.bmat([
            [sp.diags(self.a) + self.D * s.lap, -I, sp.diags(s.n_p * c.Cr), -E],
            [c.eps * I, -c.eps * I, None, None],
            [c.Cr * I, None, -(c.K + c.Cr) * I, None],
            [sp.diags(self.cg * self.alpha) @ E.T, None, None, sp.diags(-self.cg)],
        ], format="csr")
        return J

    def schur(self, sigma: complex) -> sp.csc_matrix:
        """T(sigma), the Schur complement of J - sigma I onto V (module docstring)."""
        c, s = self.cell, self._s
        sig = complex(sigma)
        d = (self.a - sig - c.eps / (c.eps + sig) + s.n_p * c.Cr**2 / (c.K + c.Cr + sig)).astype(complex)
        d[self.ctrl_index] -= self.cg * self.alpha / (self.cg + sig)
        T = sp.diags(d) + self.D * s.lap
        return sp.csc_matrix(T)

    def shift_invert(self, sigma: complex) -> sla.LinearOperator:
        """The operator x -> (J - sigma I)^{-1} x by block elimination onto V (one sparse LU of
        T(sigma), L^2 x L^2, instead of one of J, 3 L^2 + m square)."""
        c, s, n = self.cell, self._s, self.n
        sig = complex(sigma)
        lu = _lu(self.schur(sig))
        ci, cg, alpha = self.ctrl_index, self.cg, self.alpha
        fe, fp_, fm = 1.0 / (c.eps + sig), 1.0 / (c.K + c.Cr + sig), 1.0 / (cg + sig)
        npcr = s.n_p * c.Cr
        dtype = complex

        def mv(b):
            b = np.asarray(b).ravel()
            bV, bg, bp, bm = b[:n], b[n:2 * n], b[2 * n:3 * n], b[3 * n:]
            r = (bV - bg * fe + npcr * bp * fp_).astype(dtype)
            r[ci] -= bm * fm
            yV = lu.solve(r)
            return np.concatenate([yV, (c.eps * yV - bg) * fe, (c.Cr * yV - bp) * fp_, (cg * alpha * yV[ci] - bm) * fm])

        return sla.LinearOperator((self.size, self.size), matvec=mv, dtype=dtype)

    def reduced(self) -> sp.csc_matrix:
        """F_V = T(0), the Jacobian of the fixed-point system (symmetric); singular exactly where J
        has the eigenvalue 0."""
        return _FV(self.fp.V.ravel(), self._s, self.D, self.alpha, self.cell)

    def site_amplitude(self, vec: np.ndarray) -> np.ndarray:
        """|V component|^2 of an eigenvector of J, normalised to sum 1, as an (L, L) map."""
        w = np.abs(np.asarray(vec)[: self.n]) ** 2
        return (w / w.sum()).reshape(self._s.L, self._s.L)
