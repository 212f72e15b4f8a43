"""Frozen, validated parameter sets with the paper's defaults.

Every parameter object is an immutable dataclass, validated at construction. Its
:meth:`to_dict` is the provenance record written into result attributes, and
:func:`config_hash` of it is the result-store key.

References
----------
Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox*, Eq. (1) and Methods;
cell parameters from Singh et al. (2012) as quoted there: A=3, omega=0.2, epsilon=0.08,
K=0.25, V_p^R=1.5, C_r=1; f=0.7 mean passive cells per myocyte; gamma=1, tau=0, V_T=0.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .errors import ConfigError, ParameterError
from .validate import finite as _check_finite
from .validate import in_range as _check_range
from .validate import integer as _check_int

#: Normalisations of the Ornstein-Uhlenbeck noise (:mod:`myometrium.model.noise`).
_OU_SCALES = ("intensity", "variance")

__all__ = [
    "AbstractSchedule",
    "BurnInRamp",
    "CellParams",
    "Constant",
    "ControlMapParams",
    "ControlParams",
    "IntegrationParams",
    "NoiseParams",
    "RampDownUp",
    "SimulationConfig",
    "Tabulated",
    "TissueParams",
    "config_hash",
    "schedule_from_dict",
]


class _Params:
    """Mixin: dict round trip and replace for frozen dataclasses."""

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]

    @classmethod
    def from_dict(cls, d: dict[str, Any]):
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(d) - names
        if unknown:
            raise ConfigError(
                f"unknown key(s) {sorted(unknown)} for [{cls.__name__}]; allowed: {sorted(names)}"
            )
        return cls(**d)

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True)
class CellParams(_Params):
    """Single myocyte + passive-cell kinetics (Eq. 1, first three lines).

    Attributes
    ----------
    A : activation kinetics of the active cell.
    omega : excitation threshold.
    eps : recovery rate epsilon.
    K : passive-cell relaxation rate towards ``VpR``.
    VpR : passive-cell resting potential V_p^R.
    Cr : active--passive coupling C_r.
    """

    A: float = 3.0
    omega: float = 0.2
    eps: float = 0.08
    K: float = 0.25
    VpR: float = 1.5
    Cr: float = 1.0

    def __post_init__(self) -> None:
        _check_range("A", self.A, 0.0, lo_open=True)
        _check_range("omega", self.omega, 0.0, 1.0)
        _check_range("eps", self.eps, 0.0, lo_open=True)
        _check_range("K", self.K, 0.0)
        _check_finite("VpR", self.VpR)
        _check_range("Cr", self.Cr, 0.0)


@dataclass(frozen=True)
class TissueParams(_Params):
    """The lattice: size, diffusive coupling, passive-cell density and control coverage.

    Attributes
    ----------
    L : lattice side (the lattice is L x L, periodic).
    D : nearest-neighbour diffusive coupling.
    f : mean of the Poisson number n_p of passive cells per myocyte.
    nc : fraction n_c of controlled myocytes; exactly ``round(nc * L**2)`` sites are controlled.
    init_amplitude : initial V, g, V_p drawn uniformly in [0, init_amplitude) ("small random values");
        mu(0) = 0 always (paper, Methods).
    nc_gradient : change of the controlled fraction across the lattice along y, the fundus-cervix
        axis: row y holds ``round(n_c(y) L)`` controlled sites with
        ``n_c(y) = nc + nc_gradient * ((y + 1/2) / L - 1/2)`` (row 0 the fundal edge; a positive
        gradient leaves the fundus weakly controlled). 0 (default): the paper's uniform draw,
        bit for bit, and absent from :meth:`to_dict` so that parameter hashes are unchanged.
    """

    L: int = 64
    D: float = 1.0
    f: float = 0.7
    nc: float = 0.7
    init_amplitude: float = 0.01
    nc_gradient: float = 0.0

    def __post_init__(self) -> None:
        _check_int("L", self.L, 1, 4096)
        _check_range("D", self.D, 0.0)
        _check_range("f", self.f, 0.0, 50.0)
        _check_range("n_c", self.nc, 0.0, 1.0)
        _check_range("init_amplitude", self.init_amplitude, 0.0)
        _check_finite("nc_gradient", self.nc_gradient)
        if self.nc_gradient != 0:
            half = 0.5 * abs(float(self.nc_gradient))
            if self.nc - half < -1e-12 or self.nc + half > 1 + 1e-12:
                raise ParameterError("nc_gradient", f"such that n_c(y) stays in [0, 1]: |nc_gradient| <= "
                                     f"{2 * min(self.nc, 1 - self.nc):g} at n_c = {self.nc:g}", self.nc_gradient)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        if d["nc_gradient"] == 0:
            del d["nc_gradient"]
        return d


@dataclass(frozen=True)
class ControlParams(_Params):
    """Linear adaptive control (Eq. 1, last line): d mu/dt = gamma (alpha r(t - tau) - mu).

    ``alpha`` here is the constant gain used when no schedule is given.
    """

    alpha: float = 0.0
    gamma: float = 1.0
    tau: float = 0.0
    VT: float = 0.0

    def __post_init__(self) -> None:
        _check_range("alpha", self.alpha, 0.0)
        _check_range("gamma", self.gamma, 0.0, lo_open=True)
        _check_range("tau", self.tau, 0.0, 1.0e4)
        _check_finite("V_T", self.VT)


def _as_map(name: str, value: Any) -> tuple[tuple[float, ...], ...] | None:
    """An (L, L) map given as nested sequences or an array, as a tuple of tuples of floats (hashable);
    None stays None. Its shape is checked against the lattice by :class:`SimulationConfig`."""
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise ParameterError(name, "a square (L, L) map", a.shape)
    return tuple(tuple(float(v) for v in row) for row in a)


@dataclass(frozen=True)
class ControlMapParams(_Params):
    """Control that differs from site to site and switches off: the per-site extensions of the mu
    equation of Eq. (1) (the law is stated in :mod:`myometrium.model.equations`).

    Three independent features, each off by default (and then every result is the same bits as
    without them):

    * gain sensitivity s_i (``sensitivity``): d mu_i/dt = c_i gamma (alpha s_i r_i - mu_i), a mosaic
      of progesterone resistance (the paper's remark after Eq. 2 allows alpha_i = alpha s_i).
      ``"uniform"``: s_i = 1. ``"lognormal"``: s_i i.i.d. lognormal with mean 1 and coefficient of
      variation ``sensitivity_cv`` (log-sd sqrt(ln(1 + cv^2)), log-mean -ln(1 + cv^2)/2).
      ``"gradient"``: s(y) = 1 + ``sensitivity_gradient`` ((y + 1/2)/L - 1/2) along the
      fundus-cervix axis y (row 0 the fundal edge; |gradient| <= 2 keeps s >= 0). ``"map"``: the
      (L, L) array ``sensitivity_map`` (finite, >= 0).
    * release times t_i (``release``, regional progesterone withdrawal): from the first step that
      starts at t >= t_i the site's gain is zero and its mu relaxes to zero at rate c_i gamma.
      ``"none"``: t_i = +inf. ``"uniform"``: t_i i.i.d. uniform in [``release_t0``,
      ``release_t1``]. ``"front"``: a front leaves the fundal edge at ``release_t0`` and moves
      along y at ``release_speed`` sites per time unit, t_i = t0 + (y + 1/2) / speed. ``"map"``:
      the (L, L) array ``release_map`` (>= 0; +inf: never).
    * refractory controller (``refractory_t`` > 0): when V_i is found to have crossed
      ``refractory_V`` upward (V below the level at one step end and at or above it at the next),
      the site's controller is disabled (d mu_i/dt = 0) for the steps that start within
      ``refractory_t`` of that step end; a crossing inside the interval starts it again.
      ``refractory_t = 0`` (default): never disabled.

    The random maps are drawn per member from the member's stream 2
    (:func:`myometrium.tissue.member_rng`), so they are fixed by ``(seed, member)`` and do not
    move the tissue's own draws.
    The switches act at step boundaries: the paper leaves the timing implicit, and a step-wise
    switch keeps every RK4 stage of a step on one smooth right-hand side (fourth order between
    switches); the error of a switch is at most one step ``dt`` in its time.

    References
    ----------
    Ferro, Somazzi & Sornette, Eq. (1) (last line) and the remark on differential sensitivity after
    Eq. (2).
    """

    sensitivity: str = "uniform"
    sensitivity_cv: float = 0.0
    sensitivity_gradient: float = 0.0
    sensitivity_map: tuple | None = None
    release: str = "none"
    release_t0: float = 0.0
    release_t1: float = 0.0
    release_speed: float = 1.0
    release_map: tuple | None = None
    refractory_V: float = 0.5
    refractory_t: float = 0.0

    SENSITIVITIES: ClassVar[tuple[str, ...]] = ("uniform", "lognormal", "gradient", "map")
    RELEASES: ClassVar[tuple[str, ...]] = ("none", "uniform", "front", "map")

    def __post_init__(self) -> None:
        if self.sensitivity not in self.SENSITIVITIES:
            raise ParameterError("sensitivity", "one of " + ", ".join(self.SENSITIVITIES), self.sensitivity)
        if self.release not in self.RELEASES:
            raise ParameterError("release", "one of " + ", ".join(self.RELEASES), self.release)
        _check_range("sensitivity_cv", self.sensitivity_cv, 0.0, 10.0)
        _check_range("sensitivity_gradient", self.sensitivity_gradient, -2.0, 2.0)
        _check_range("release_t0", self.release_t0, 0.0)
        # the window [t0, t1] of the uniform draw; t1 is not read by the other kinds
        _check_range("release_t1", self.release_t1, float(self.release_t0) if self.release == "uniform" else 0.0)
        _check_range("release_speed", self.release_speed, 0.0, lo_open=True)
        _check_finite("refractory_V", self.refractory_V)
        _check_range("refractory_t", self.refractory_t, 0.0)
        smap = _as_map("sensitivity_map", self.sensitivity_map)
        rmap = _as_map("release_map", self.release_map)
        if (smap is None) != (self.sensitivity != "map"):
            raise ParameterError("sensitivity_map", "given exactly when sensitivity = 'map'",
                                 "None" if smap is None else "a map")
        if (rmap is None) != (self.release != "map"):
            raise ParameterError("release_map", "given exactly when release = 'map'",
                                 "None" if rmap is None else "a map")
        if smap is not None:
            a = np.asarray(smap)
            if not (np.isfinite(a).all() and (a >= 0).all()):
                raise ParameterError("sensitivity_map", "finite and >= 0 everywhere",
                                     float(a[~(np.isfinite(a) & (a >= 0))][0]))
        if rmap is not None:
            a = np.asarray(rmap)
            if np.isnan(a).any() or (a < 0).any():
                raise ParameterError("release_map", "in [0, inf] everywhere (inf: never released)",
                                     float(a[np.isnan(a) | (a < 0)][0]))
        object.__setattr__(self, "sensitivity_map", smap)
        object.__setattr__(self, "release_map", rmap)

    @property
    def is_default(self) -> bool:
        """Every feature off: s_i = 1, no release, no refractory interval."""
        return self.sensitivity == "uniform" and self.release == "none" and self.refractory_t == 0

    @property
    def events(self) -> bool:
        """Whether a run needs the per-step switch pass (release times or a refractory interval)."""
        return self.release != "none" or self.refractory_t > 0

    def map_size(self) -> int | None:
        """The L of a given map (None without one)."""
        for m in (self.sensitivity_map, self.release_map):
            if m is not None:
                return len(m)
        return None

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in super().to_dict().items() if v is not None}
        for k in ("sensitivity_map", "release_map"):
            if k in d:  # JSON/TOML: lists; +inf (never released) as the string "inf"
                d[k] = [[v if np.isfinite(v) else "inf" for v in row] for row in d[k]]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ControlMapParams:
        d = dict(d)
        for k in ("sensitivity_map", "release_map"):
            if d.get(k) is not None:
                d[k] = [[float(v) for v in row] for row in d[k]]
        return super().from_dict(d)


@dataclass(frozen=True)
class NoiseParams(_Params):
    """Additive process noise sigma on dV/dt and observation noise sigma_obs on recorded V.

    ``<chi_i(t) chi_j(t')> = sigma^2 delta_ij delta(t - t')`` (paper, Methods). The observation noise is
    added only to the copy of V handed to observers that ask for ``"V_obs"`` (SI, EWS: sigma_V = 0.1).

    Structure of the process noise (:mod:`myometrium.model.noise`; the defaults are the paper's
    white noise, absent from :meth:`to_dict`): ``tau_n`` the correlation time of an
    Ornstein-Uhlenbeck forcing (0: white in time), ``ell_n`` the correlation length of a Gaussian
    spatial covariance on the torus (0: independent sites), ``ou_scale`` the OU normalisation
    (``"intensity"``: tau_n -> 0 recovers the white noise of the same sigma; ``"variance"``: sigma
    is the forcing's standard deviation). A time-varying amplitude sigma(t) is
    ``SimulationConfig.sigma_schedule``.
    """

    sigma: float = 0.0
    sigma_obs: float = 0.0
    tau_n: float = 0.0
    ell_n: float = 0.0
    ou_scale: str = "intensity"

    def __post_init__(self) -> None:
        _check_range("sigma", self.sigma, 0.0, 100.0)
        _check_range("sigma_obs", self.sigma_obs, 0.0, 100.0)
        _check_range("tau_n", self.tau_n, 0.0, 1.0e6)
        _check_range("ell_n", self.ell_n, 0.0, 1.0e3)
        if self.ou_scale not in _OU_SCALES:
            raise ParameterError("ou_scale", "one of " + ", ".join(repr(s) for s in _OU_SCALES), self.ou_scale)

    def to_dict(self) -> dict[str, Any]:
        d = super().to_dict()
        for k, default in (("tau_n", 0.0), ("ell_n", 0.0), ("ou_scale", "intensity")):
            if d[k] == default:  # white noise: absent, so that parameter hashes are unchanged
                del d[k]
        return d


@dataclass(frozen=True)
class IntegrationParams(_Params):
    """Time stepping.

    Attributes
    ----------
    dt : RK4 step (paper: 0.1).
    steps : number of steps (paper: 2**15 time units = 327,680 steps).
    equilibration : steps discarded before the analysis window [T_eq, T] (default: half the run).
        ``None`` means ``steps // 2``.
    vmax : a member whose |V| exceeds this (or turns NaN/Inf) is stopped with an error.
    """

    dt: float = 0.1
    steps: int = 327_680
    equilibration: int | None = None
    vmax: float = 1.0e3

    def __post_init__(self) -> None:
        _check_range("dt", self.dt, 0.0, 10.0, lo_open=True)
        _check_int("steps", self.steps, 1)
        if self.equilibration is not None:
            _check_int("equilibration", self.equilibration, 0, self.steps - 1)
        _check_range("vmax", self.vmax, 0.0, lo_open=True)

    @property
    def t_eq(self) -> int:
        """Equilibration steps actually used."""
        return self.steps // 2 if self.equilibration is None else self.equilibration


# ----------------------------------------------------------------------------- schedules


class AbstractSchedule(ABC):
    """A control-gain schedule alpha(t), t in model time units (not steps)."""

    kind: ClassVar[str]

    @abstractmethod
    def alpha(self, t: np.ndarray) -> np.ndarray:
        """Vectorised alpha at times ``t``."""

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # type: ignore[arg-type]
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return {"kind": self.kind, **d}


@dataclass(frozen=True)
class Constant(AbstractSchedule):
    """alpha(t) = value."""

    value: float = 0.0
    kind: ClassVar[str] = "constant"

    def __post_init__(self) -> None:
        _check_range("alpha", self.value, 0.0)

    def alpha(self, t):
        return np.full(np.shape(t), float(self.value))


@dataclass(frozen=True)
class BurnInRamp(AbstractSchedule):
    """Hold ``alpha_start`` for ``t_burn``, then move linearly to ``alpha_stop`` over ``t_ramp``, then hold.

    This is the SI's "adiabatic time-series generation" schedule (with t_burn = N_burn dt,
    t_ramp = N_ramp dt).
    """

    alpha_start: float = 1.0
    alpha_stop: float = 0.8
    t_burn: float = 200.0
    t_ramp: float = 4000.0
    kind: ClassVar[str] = "burn_in_ramp"

    def __post_init__(self) -> None:
        _check_range("alpha_start", self.alpha_start, 0.0)
        _check_range("alpha_stop", self.alpha_stop, 0.0)
        _check_range("t_burn", self.t_burn, 0.0)
        _check_range("t_ramp", self.t_ramp, 0.0, lo_open=True)

    @property
    def rate(self) -> float:
        return (self.alpha_start - self.alpha_stop) / self.t_ramp

    def alpha(self, t):
        t = np.asarray(t, dtype=float)
        s = np.clip((t - self.t_burn) / self.t_ramp, 0.0, 1.0)
        return self.alpha_start + s * (self.alpha_stop - self.alpha_start)


@dataclass(frozen=True)
class RampDownUp(AbstractSchedule):
    """alpha(t) = alpha0 - rate t down to ``alpha_min``, then back up at the same rate to ``alpha_end``.

    Used for slow passage through the Hopf point and hysteresis (Sec. 3.2, Eq. 6). ``alpha_end``
    defaults to ``alpha0``; after it is reached alpha is held.
    """

    alpha0: float = 1.0
    rate: float = 1.0e-5
    alpha_min: float = 0.0
    alpha_end: float | None = None
    t_hold: float = 0.0
    kind: ClassVar[str] = "ramp_down_up"

    def __post_init__(self) -> None:
        _check_range("alpha0", self.alpha0, 0.0)
        _check_range("rate", self.rate, 0.0, lo_open=True)
        _check_range("alpha_min", self.alpha_min, 0.0, self.alpha0)
        if self.alpha_end is not None:
            _check_range("alpha_end", self.alpha_end, self.alpha_min)
        _check_range("t_hold", self.t_hold, 0.0)

    @property
    def t_turn(self) -> float:
        """Time at which alpha reaches ``alpha_min`` (start of the hold at the bottom)."""
        return (self.alpha0 - self.alpha_min) / self.rate

    @property
    def t_end(self) -> float:
        end = self.alpha0 if self.alpha_end is None else self.alpha_end
        return self.t_turn + self.t_hold + (end - self.alpha_min) / self.rate

    def alpha(self, t):
        t = np.asarray(t, dtype=float)
        end = self.alpha0 if self.alpha_end is None else self.alpha_end
        down = self.alpha0 - self.rate * t
        up = self.alpha_min + self.rate * (t - self.t_turn - self.t_hold)
        a = np.where(t <= self.t_turn, down, np.where(t <= self.t_turn + self.t_hold, self.alpha_min, up))
        return np.minimum(a, end) if end >= self.alpha_min else a


@dataclass(frozen=True)
class Tabulated(AbstractSchedule):
    """Any schedule: piecewise-linear through (times, values), held constant outside."""

    times: tuple[float, ...] = (0.0,)
    values: tuple[float, ...] = (0.0,)
    kind: ClassVar[str] = "tabulated"

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", tuple(float(x) for x in self.times))
        object.__setattr__(self, "values", tuple(float(x) for x in self.values))
        if len(self.times) != len(self.values) or len(self.times) == 0:
            raise ParameterError("schedule.times/values", "non-empty and of equal length",
                                 (len(self.times), len(self.values)))
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ParameterError("schedule.times", "strictly increasing", self.times)
        for v in self.values:
            _check_range("alpha", v, 0.0)

    def alpha(self, t):
        return np.interp(np.asarray(t, dtype=float), self.times, self.values)


_SCHEDULES: dict[str, type[AbstractSchedule]] = {
    c.kind: c for c in (Constant, BurnInRamp, RampDownUp, Tabulated)
}


def schedule_from_dict(d: dict[str, Any]) -> AbstractSchedule:
    """Build a schedule from ``{"kind": ..., **fields}``."""
    d = dict(d)
    kind = d.pop("kind", None)
    if kind not in _SCHEDULES:
        raise ConfigError(f"schedule kind must be one of {sorted(_SCHEDULES)}; got {kind!r}")
    cls = _SCHEDULES[kind]
    names = {f.name for f in fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"unknown key(s) {sorted(unknown)} for schedule {kind!r}; allowed: {sorted(names)}")
    return cls(**d)


# ----------------------------------------------------------------------------- full config


@dataclass(frozen=True)
class SimulationConfig:
    """Everything that defines a lattice run (one or several members).

    ``schedule=None`` means ``Constant(control.alpha)``. Member k of a run uses the random streams
    derived from ``(seed, k)`` (see :mod:`myometrium.tissue`), so results do not depend on how
    members are batched or distributed. ``control_map`` holds the per-site control
    (:class:`ControlMapParams`); at its default it is left out of :meth:`to_dict`, so the
    parameter hashes of runs without it stay what they were.
    """

    cell: CellParams = field(default_factory=CellParams)
    tissue: TissueParams = field(default_factory=TissueParams)
    control: ControlParams = field(default_factory=ControlParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    integration: IntegrationParams = field(default_factory=IntegrationParams)
    schedule: AbstractSchedule | None = None
    seed: int = 0
    members: int = 1
    control_map: ControlMapParams = field(default_factory=ControlMapParams)
    D_schedule: AbstractSchedule | None = None
    sigma_schedule: AbstractSchedule | None = None

    _SECTIONS: ClassVar[dict[str, type]] = {
        "cell": CellParams,
        "tissue": TissueParams,
        "control": ControlParams,
        "noise": NoiseParams,
        "integration": IntegrationParams,
        "control_map": ControlMapParams,
    }

    def __post_init__(self) -> None:
        _check_int("seed", self.seed, 0, 2**63 - 1)
        _check_int("members", self.members, 1, 1_000_000)
        if not isinstance(self.control_map, ControlMapParams):
            raise ParameterError("control_map", "a ControlMapParams", type(self.control_map).__name__)
        n = self.control_map.map_size()
        if n is not None and n != self.tissue.L:
            raise ParameterError("control_map maps", f"of shape ({self.tissue.L}, {self.tissue.L}) (the lattice)",
                                 (n, n))
        for name in ("D_schedule", "sigma_schedule"):
            s = getattr(self, name)
            if s is not None and not isinstance(s, AbstractSchedule):
                raise ParameterError(name, "an AbstractSchedule or None", type(s).__name__)

    @property
    def alpha_schedule(self) -> AbstractSchedule:
        return self.schedule if self.schedule is not None else Constant(self.control.alpha)

    @property
    def coupling_schedule(self) -> AbstractSchedule:
        """D(t): ``D_schedule``, or the constant ``tissue.D``."""
        return self.D_schedule if self.D_schedule is not None else Constant(self.tissue.D)

    @property
    def noise_schedule(self) -> AbstractSchedule:
        """sigma(t): ``sigma_schedule``, or the constant ``noise.sigma``."""
        return self.sigma_schedule if self.sigma_schedule is not None else Constant(self.noise.sigma)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {name: getattr(self, name).to_dict() for name in self._SECTIONS}
        if self.control_map.is_default:  # absent by default: parameter hashes stay what they were
            del d["control_map"]
        d["schedule"] = self.alpha_schedule.to_dict()
        d["seed"] = self.seed
        d["members"] = self.members
        for name in ("D_schedule", "sigma_schedule"):  # absent when not set: hashes unchanged
            if getattr(self, name) is not None:
                d[name] = getattr(self, name).to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimulationConfig:
        d = dict(d)
        kw: dict[str, Any] = {}
        for name, sub in cls._SECTIONS.items():
            if name in d:
                val = d.pop(name)
                if not isinstance(val, dict):
                    raise ConfigError(f"[{name}] must be a table; got {val!r}")
                kw[name] = sub.from_dict(val)
        for name in ("schedule", "D_schedule", "sigma_schedule"):
            if name in d:
                kw[name] = schedule_from_dict(d.pop(name))
        for k in ("seed", "members"):
            if k in d:
                kw[k] = d.pop(k)
        if d:
            raise ConfigError(
                f"unknown top-level key(s) {sorted(d)}; allowed: {sorted([*cls._SECTIONS, 'schedule', 'D_schedule', 'sigma_schedule', 'seed', 'members'])}"
            )
        return cls(**kw)

    @classmethod
    def from_toml(cls, path: str | Path) -> SimulationConfig:
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {path}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"malformed TOML in {path}: {exc}") from None
        return cls.from_dict(data)

    def to_toml(self) -> str:
        import tomli_w

        d = self.to_dict()
        d["integration"] = {k: v for k, v in d["integration"].items() if v is not None}
        return tomli_w.dumps(d)

    def replace(self, **changes) -> SimulationConfig:
        return dataclasses.replace(self, **changes)


def config_hash(obj: Any, n: int = 16) -> str:
    """Stable hex digest of a parameter object (anything with ``to_dict``) or a JSON-able value."""
    data = obj.to_dict() if hasattr(obj, "to_dict") else obj
    blob = json.dumps(data, sort_keys=True, default=_json_default).encode()
    return hashlib.sha256(blob).hexdigest()[:n]


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if hasattr(o, "to_dict"):
        return o.to_dict()
    raise TypeError(f"not JSON serialisable: {type(o)}")
