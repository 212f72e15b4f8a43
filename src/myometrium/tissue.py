"""One quenched tissue realisation and the package's seeding scheme.

A :class:`Tissue` holds what Eq. (1) draws once and keeps fixed: the controlled set C, the Poisson
numbers n_p,i of passive cells, and the small random initial state. The same tissue can be run at
many control gains (the phase-boundary bisection does exactly that).

Seeding (Scientific Python SPEC 7): every random function takes ``rng: Generator | int``. Member k
of a run with master seed s draws its tissue from ``SeedSequence(s, spawn_key=(k, 0))`` and its noise
key from ``SeedSequence(s, spawn_key=(k, 1))`` -- the same streams as ``SeedSequence(s).spawn(k+1)[k]``'s
children -- so a member's numbers never depend on batch size, worker count or executor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .params import ControlMapParams, TissueParams

__all__ = ["Tissue", "as_generator", "controlled_fraction_profile", "member_rng", "noise_key",
           "realise_control_map", "realise_tissue"]


def as_generator(rng: np.random.Generator | int | np.random.SeedSequence) -> np.random.Generator:
    """SPEC 7 coercion: a Generator passes through, an int or SeedSequence seeds a new one."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    raise ParameterError("rng", "a numpy Generator, SeedSequence or integer seed", rng)


def member_rng(seed: int, member: int, stream: int = 0) -> np.random.Generator:
    """Generator of stream ``stream`` (0: tissue) of member ``member`` under master seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(member), int(stream))))


def noise_key(seed: int, member: int) -> np.uint64:
    """64-bit key of the in-kernel counter-based noise of member ``member`` (stream 1)."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(member), 1))
    return np.uint64(ss.generate_state(1, dtype=np.uint64)[0])


@dataclass(frozen=True, eq=False)
class Tissue:
    """A quenched realisation of the lattice.

    Attributes
    ----------
    n_p : (L, L) int array, number of passive cells attached to each myocyte.
    ctrl : (L, L) float array, control weight of each site (1 in C, 0 outside; values in between
        model the paper's remark on differential sensitivity, Eq. 2).
    init : (4, L, L) float array, initial (V, g, V_p, mu); mu(0) = 0.
    gain : (L, L) float array, the gain sensitivity s_i of each site (alpha_i = alpha s_i; >= 0,
        finite); None (default): 1 everywhere. See :class:`~myometrium.params.ControlMapParams`.
    release : (L, L) float array, the release time t_i of each site (in [0, inf]; inf: never);
        None (default): inf everywhere.
    """

    n_p: np.ndarray
    ctrl: np.ndarray
    init: np.ndarray
    gain: np.ndarray | None = None
    release: np.ndarray | None = None

    def __post_init__(self) -> None:
        n_p = np.ascontiguousarray(self.n_p, dtype=np.int64)
        ctrl = np.ascontiguousarray(self.ctrl, dtype=np.float64)
        init = np.ascontiguousarray(self.init, dtype=np.float64)
        if n_p.ndim != 2 or n_p.shape[0] != n_p.shape[1]:
            raise ParameterError("n_p", "a square (L, L) array", n_p.shape)
        L = n_p.shape[0]
        if ctrl.shape != (L, L):
            raise ParameterError("ctrl", f"of shape ({L}, {L})", ctrl.shape)
        if init.shape != (4, L, L):
            raise ParameterError("init", f"of shape (4, {L}, {L})", init.shape)
        if (n_p < 0).any():
            raise ParameterError("n_p", ">= 0 everywhere", int(n_p.min()))
        if ((ctrl < 0) | (ctrl > 1)).any() or not np.isfinite(ctrl).all():
            raise ParameterError("ctrl", "in [0, 1] everywhere", float(ctrl.min()))
        if not np.isfinite(init).all():
            raise ParameterError("init", "finite", "non-finite entries")
        gain = np.ones((L, L)) if self.gain is None else np.ascontiguousarray(self.gain, dtype=np.float64)
        release = (np.full((L, L), np.inf) if self.release is None
                   else np.ascontiguousarray(self.release, dtype=np.float64))
        for name, arr in (("gain", gain), ("release", release)):
            if arr.shape != (L, L):
                raise ParameterError(name, f"of shape ({L}, {L})", arr.shape)
        if not (np.isfinite(gain) & (gain >= 0)).all():
            raise ParameterError("gain", "finite and >= 0 everywhere", float(gain[~(np.isfinite(gain) & (gain >= 0))][0]))
        if (np.isnan(release) | (release < 0)).any():
            raise ParameterError("release", "in [0, inf] everywhere", float(release[np.isnan(release) | (release < 0)][0]))
        for name, arr in (("n_p", n_p), ("ctrl", ctrl), ("init", init), ("gain", gain), ("release", release)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def L(self) -> int:
        return int(self.n_p.shape[0])

    @property
    def controlled(self) -> np.ndarray:
        """Boolean mask of the controlled set C."""
        return self.ctrl > 0

    @property
    def nc(self) -> float:
        return float(self.controlled.mean())

    def with_control(self, gain: np.ndarray | None = None, release: np.ndarray | None = None) -> Tissue:
        """This tissue with the gain sensitivities and release times given (None: keep this one's)."""
        return Tissue(self.n_p, self.ctrl, self.init, self.gain if gain is None else gain,
                      self.release if release is None else release)

    @classmethod
    def homogeneous(
        cls, L: int = 1, n_p: int = 1, controlled: bool = True, init: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    ) -> Tissue:
        """A uniform lattice (``L=1`` is one isolated cell: its periodic Laplacian vanishes)."""
        if L < 1:
            raise ParameterError("L", "an integer >= 1", L)
        st = np.empty((4, L, L))
        st[:] = np.asarray(init, dtype=float)[:, None, None]
        return cls(np.full((L, L), n_p), np.full((L, L), 1.0 if controlled else 0.0), st)


def controlled_fraction_profile(params: TissueParams) -> np.ndarray:
    """n_c(y) of each row y (row 0: the fundal edge), see ``TissueParams.nc_gradient``."""
    y = (np.arange(params.L) + 0.5) / params.L - 0.5
    return params.nc + params.nc_gradient * y


def realise_tissue(params: TissueParams, rng: np.random.Generator | int) -> Tissue:
    """Draw one realisation: exactly ``round(nc L^2)`` controlled sites uniformly without replacement
    (with ``params.nc_gradient``: ``round(n_c(y) L)`` in each row y instead),
    n_p,i i.i.d. Poisson(f), and (V, g, V_p) uniform in [0, init_amplitude), mu = 0.

    Examples
    --------
    >>> from myometrium.params import TissueParams
    >>> t = realise_tissue(TissueParams(L=4, nc=0.5), rng=3)
    >>> int(t.controlled.sum()), t.nc, t.init.shape
    (8, 0.5, (4, 4, 4))
    >>> t.n_p.tolist()
    [[1, 0, 1, 1], [1, 1, 0, 0], [1, 0, 2, 1], [1, 0, 2, 1]]
    >>> bool((realise_tissue(TissueParams(L=4, nc=0.5), rng=3).n_p == t.n_p).all())  # same seed, same tissue
    True

    References
    ----------
    Paper, Sec. 3.1, steps (i)-(iii) of the realisation procedure.
    """
    rng = as_generator(rng)
    L = params.L
    n = L * L
    ctrl = np.zeros(n)
    if params.nc_gradient == 0:
        n_ctrl = int(round(params.nc * n))
        ctrl[rng.choice(n, size=n_ctrl, replace=False)] = 1.0
    else:
        # fundus-cervix gradient: round(n_c(y) L) controlled sites drawn uniformly in each row
        for y, nc_y in enumerate(controlled_fraction_profile(params)):
            k = int(round(min(max(nc_y, 0.0), 1.0) * L))
            ctrl[y * L + rng.choice(L, size=k, replace=False)] = 1.0
    n_p = rng.poisson(params.f, size=n)
    init = np.zeros((4, L, L))
    init[:3] = rng.uniform(0.0, params.init_amplitude, size=(3, L, L)) if params.init_amplitude > 0 else 0.0
    return Tissue(n_p.reshape(L, L), ctrl.reshape(L, L), init)


def realise_control_map(params: ControlMapParams, L: int,
                        rng: np.random.Generator | int) -> tuple[np.ndarray, np.ndarray]:
    """The (L, L) gain sensitivities s_i and release times t_i of one member, drawn as ``params``
    says (:class:`~myometrium.params.ControlMapParams`). The defaults (s = 1, t = inf) draw nothing.

    Examples
    --------
    >>> from myometrium.params import ControlMapParams
    >>> s, t = realise_control_map(ControlMapParams(sensitivity="gradient", sensitivity_gradient=1.0), 4, 0)
    >>> s[:, 0].tolist(), bool(np.isinf(t).all())
    ([0.625, 0.875, 1.125, 1.375], True)

    References
    ----------
    Paper, Eq. (1) and the remark on differential sensitivity after Eq. (2).
    """
    rng = as_generator(rng)
    y = ((np.arange(L) + 0.5) / L)[:, None] * np.ones((1, L))
    if params.sensitivity == "uniform":
        gain = np.ones((L, L))
    elif params.sensitivity == "lognormal":
        s2 = np.log1p(params.sensitivity_cv**2)
        gain = rng.lognormal(-0.5 * s2, np.sqrt(s2), size=(L, L)) if s2 > 0 else np.ones((L, L))
    elif params.sensitivity == "gradient":
        gain = 1.0 + params.sensitivity_gradient * (y - 0.5)
    else:
        gain = np.array(params.sensitivity_map, dtype=float)
    if params.release == "none":
        release = np.full((L, L), np.inf)
    elif params.release == "uniform":
        release = rng.uniform(params.release_t0, params.release_t1, size=(L, L))
    elif params.release == "front":
        release = params.release_t0 + (y * L) / params.release_speed
    else:
        release = np.array(params.release_map, dtype=float)
    if gain.shape != (L, L) or release.shape != (L, L):
        raise ParameterError("control_map maps", f"of shape ({L}, {L}) (the lattice)", gain.shape)
    return np.maximum(gain, 0.0), release
