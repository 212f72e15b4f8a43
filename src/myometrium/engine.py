"""The one entry point for lattice runs: :func:`simulate`.

:func:`simulate` is a short composition of named steps, each a function or a small object here:

1. resolve the batch (:func:`_resolve`): members, tissues, schedules, noise keys, validated;
2. the gain table (:class:`ScheduleGains`): alpha at the half steps of each chunk, members sharing
   a schedule evaluated once; the RK4 step bound is checked against its maximum; the coupling D(t)
   and noise amplitude sigma(t) the same way (:func:`_drive`: tables only where not constant; D(t)
   checked against the bound at every stage time of the run, :func:`_check_coupling`) with the
   noise structure of :mod:`myometrium.model.noise`;
3. allocate (:func:`_allocate`): the packed buffer of every member, the delay ring buffer, the status
   arrays, and the observers' chunk buffer (:class:`_ObserverFeed`), as one
   :class:`~.kernels.layout.RunArrays`;
4. select a backend from the registry (:func:`myometrium.backends.select`);
5. run the chunks (:func:`_run_chunks`): the backend advances the batch, the guard raises on a
   diverged member, the observers get the chunk's recorded fields, the stop criterion retires
   members;
6. build the Dataset (:func:`_dataset`).

The split follows diffrax's solver / step-size controller / SaveAt: the backend is the solver, the
gain table the controller (a closed-loop controller is one more object with the same ``table``
method, consulted per chunk), the observer feed the SaveAt.

Memory does not grow with the number of steps: the state, work buffers, delay ring buffer and one
chunk of recorded fields (only if an observer asks) are all that is held.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
import xarray as xr

from . import __version__
from . import backends as _backends
from .controllers import AbstractController, ScheduleGains
from ._numerics import zeros_aligned
from .errors import ParameterError, SimulationDiverged
from .kernels.layout import N_SLOTS, PAD, S_C, S_G, S_MU, S_NP, S_S1, S_S2, S_SMU2, S_V, S_VP, S_VREF
from .kernels.layout import S_CBASE, S_GAIN, S_KCROSS, S_TREL, S_VLAST
from .kernels.layout import STATUS_OK, ChunkArgs, RunArrays
from .kernels.rng import MAX_PAIRS, MAX_STEPS, STREAM_OBSERVATION, add_normals
from .model.equations import P_D, P_SIGMA, pack_params
from .model.noise import ou_coefficients, torus_kernel_taps
from .model.stability import check_dt, max_stable_dt
from .observers import AbstractObserver, RunInfo
from .params import AbstractSchedule, Constant, SimulationConfig
from .tissue import Tissue, member_rng, noise_key, realise_control_map, realise_tissue

__all__ = ["simulate", "BACKENDS", "DEFAULT_P_TH", "RECORD_BUDGET", "ScheduleGains", "fraction_oscillating",
           "tissues_for"]

#: Default threshold on the per-cell power p_i (mean square of mean-removed V over [T_eq, T]) above
#: which a site counts as oscillating (Eq. 5). Oscillating sites have p ~ 1e-2 to 1e-1, settled sites
#: decay towards p < 1e-12. Near alpha_c the lattice relaxes slowly, so in short runs alpha_c moves with
#: p_th (spread over p_th in [1e-9, 1e-3] ~ 1/T: 0.125 at 6,000 steps, 0.03 at 24,000, extrapolated 0.002
#: at the paper's 327,680; measured by the phase-boundary analysis, Fig. 2a claims). f_o is a
#: deterministic-run metric: with process noise (sigma = 0.05: noise-floor std of V ~ 0.02,
#: p ~ 4e-4) every site exceeds p_th, so noisy experiments use mu_bar, wave clusters or EWS metrics.
DEFAULT_P_TH = 1.0e-5

#: Default ``record_budget`` of :func:`simulate`: 128 MiB of one recorded field per member and
#: chunk, i.e. 4,096 frames at L = 64 and 1,024 at L = 128, so the default chunk (1,024 steps) is
#: shortened only for L > 128. It bounds the observers' buffer (``members x frames x L^2`` doubles
#: per field) by the lattice size instead of the chunk: 16 members at L = 256 with a rolling-power
#: observer hold 16 x 128 MiB, not 8.6 GB (BENCHMARKS.md).
RECORD_BUDGET = 128 * 2**20

#: Kernel choices of :func:`simulate`: ``"auto"`` and the names of :data:`myometrium.backends.REGISTRY`.
BACKENDS = _backends.names()


def tissues_for(config: SimulationConfig, member_ids: Sequence[int]) -> list[Tissue]:
    """The tissue realisations of members ``member_ids`` of ``config`` (stream 0 of each member),
    with the gain sensitivities and release times of ``config.control_map`` (stream 2)."""
    out = []
    cmap = config.control_map
    for k in member_ids:
        t = realise_tissue(config.tissue, member_rng(config.seed, k, 0))
        if cmap.sensitivity != "uniform" or cmap.release != "none":
            t = t.with_control(*realise_control_map(cmap, t.L, member_rng(config.seed, k, 2)))
        out.append(t)
    return out


def fraction_oscillating(power: np.ndarray, p_th: float = DEFAULT_P_TH) -> np.ndarray:
    """f_o = (1/L^2) sum_i H(p_i - p_th) (Eq. 5) over the last two axes."""
    return (np.asarray(power) > p_th).mean(axis=(-2, -1))


# ----------------------------------------------------------------------------- 1. the batch
@dataclass(frozen=True)
class _Batch:
    """The validated members of one run: global ids, tissues, schedules, noise keys, lattice size."""

    member_ids: list[int]
    tissues: list[Tissue]
    schedules: list[AbstractSchedule]
    keys: np.ndarray
    L: int


def _as_list(x, n, name):
    if isinstance(x, (list, tuple)):
        if len(x) != n:
            raise ParameterError(name, f"a single value or a list of {n} (one per member)",
                                 f"list of {len(x)}")
        return list(x)
    return [x] * n


def _resolve(cfg: SimulationConfig, tissues, schedules, member_ids, noise_keys) -> _Batch:
    """The batch's members, tissues, schedules and keys, validated (ParameterError otherwise)."""
    if member_ids is None:
        # a per-member list of tissues, schedules or keys fixes the batch size
        sizes = {len(x) for x in (tissues, schedules, noise_keys) if isinstance(x, (list, tuple))}
        if len(sizes) > 1:
            raise ParameterError("tissues/schedules/noise_keys", "lists of one common length", sorted(sizes))
        member_ids = list(range(sizes.pop() if sizes else cfg.members))
    member_ids = [int(k) for k in member_ids]
    B = len(member_ids)
    if B == 0:
        raise ParameterError("members", ">= 1", 0)
    cmap = cfg.control_map
    if tissues is not None and (cmap.sensitivity != "uniform" or cmap.release != "none"):
        raise ParameterError("control_map", "sensitivity 'uniform' and release 'none' when tissues are "
                             "given (their maps are the tissues' own)",
                             f"sensitivity={cmap.sensitivity!r}, release={cmap.release!r}",
                             "pass the maps on the tissues: Tissue.with_control(gain, release)")
    tlist = tissues_for(cfg, member_ids) if tissues is None else _as_list(tissues, B, "tissues")
    L = tlist[0].L
    if any(t.L != L for t in tlist):
        raise ParameterError("tissues", "all of the same L", sorted({t.L for t in tlist}))
    if L * ((L + 1) // 2) > MAX_PAIRS:
        raise ParameterError("L", f"<= {int(math.isqrt(2 * MAX_PAIRS))}", L)
    slist = _as_list(schedules if schedules is not None else cfg.alpha_schedule, B, "schedules")
    for s in slist:
        if not isinstance(s, AbstractSchedule):
            raise ParameterError("schedules", "AbstractSchedule instances", type(s).__name__)
    if noise_keys is None:
        keys = np.array([noise_key(cfg.seed, k) for k in member_ids], dtype=np.uint64)
    else:
        keys = np.asarray(_as_list(list(noise_keys), B, "noise_keys"), dtype=np.uint64)
    return _Batch(member_ids, tlist, slist, keys, L)


def _check_options(cfg: SimulationConfig, chunk, record_budget, backend) -> None:
    ip = cfg.integration
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ParameterError("chunk", "an integer >= 1", chunk)
    if (isinstance(record_budget, bool) or not isinstance(record_budget, (int, np.integer))
            or record_budget < 1):
        raise ParameterError("record_budget", "an integer >= 1 (bytes)", record_budget)
    if backend not in BACKENDS:
        raise ParameterError("backend", "one of " + ", ".join(repr(b) for b in BACKENDS), backend)
    if ip.steps >= MAX_STEPS:
        raise ParameterError("steps", f"< {MAX_STEPS}", ip.steps)
    tau = cfg.control.tau
    if 0.0 < tau < ip.dt:
        raise ParameterError(
            "tau", f"0 or >= dt={ip.dt:g} (the delay buffer interpolates between stored steps)", tau)


# ----------------------------------------------------------------------------- 2. the gains
# ScheduleGains (the open-loop controller) lives in .controllers and is re-exported here.


# ------------------------------------------------------------- 2b. coupling and noise schedules
#: Steps of the run evaluated at a time when a D(t) or sigma(t) schedule is checked (bounded memory).
_CHECK_BLOCK = 1 << 16


def _member_schedules(x, default: AbstractSchedule, n: int, name: str) -> list[AbstractSchedule]:
    """One schedule per member from ``x`` (None: ``default``; one schedule; or a list of n)."""
    out = _as_list(x if x is not None else default, n, name)
    for s in out:
        if not isinstance(s, AbstractSchedule):
            raise ParameterError(name, "AbstractSchedule instances", type(s).__name__)
    return out


def _constant_value(schedules: Sequence[AbstractSchedule]) -> float | None:
    """The common value when every member's schedule is the same :class:`Constant` (the kernels then
    read it from the packed parameters, as without a schedule), else None (a table per chunk)."""
    if all(isinstance(s, Constant) for s in schedules) and len({float(s.value) for s in schedules}) == 1:
        return float(schedules[0].value)
    return None


def _schedule_range(schedules: Sequence[AbstractSchedule], steps: int, dt: float):
    """(min, t_min, max, t_max) of the schedules over every time the kernels read them: the half
    steps t = j dt / 2, j = 0 .. 2 steps (the RK4 stage times of every step of the run)."""
    lo, t_lo, hi, t_hi = math.inf, 0.0, -math.inf, 0.0
    groups: dict = {}
    for s in schedules:  # members with equal schedules (frozen dataclasses) are checked once
        try:
            groups.setdefault(("v", s), s)
        except TypeError:  # an unhashable user schedule: by identity
            groups.setdefault(("id", id(s)), s)
    uniq = list(groups.values())
    for j0 in range(0, 2 * steps + 1, 2 * _CHECK_BLOCK):
        t = 0.5 * dt * np.arange(j0, min(j0 + 2 * _CHECK_BLOCK, 2 * steps + 1))
        for s in uniq:
            v = np.asarray(s.alpha(t), dtype=float)
            if v.shape != t.shape or not np.all(np.isfinite(v)):
                bad = v if v.shape != t.shape else v[~np.isfinite(v)][0]
                raise ParameterError("schedule", "finite values of the shape of t at every time", bad)
            i, k = int(np.argmin(v)), int(np.argmax(v))
            if v[i] < lo:
                lo, t_lo = float(v[i]), float(t[i])
            if v[k] > hi:
                hi, t_hi = float(v[k]), float(t[k])
    return lo, t_lo, hi, t_hi


def _check_coupling(cfg: SimulationConfig, schedules, n_p_all, alpha_max: float) -> None:
    """D(t) >= 0 at every stage time of the run, and within the RK4 step bound at its maximum
    (the bound falls as D grows: the stiffest mode is the lattice's diffusive one): a ParameterError
    naming D(t), the allowed range (the largest stable D, by bisection on the bound of
    :func:`myometrium.model.stability.max_stable_dt`) and the offending value."""
    ip = cfg.integration
    lo, t_lo, hi, t_hi = _schedule_range(schedules, ip.steps, ip.dt)
    if lo < 0.0:
        raise ParameterError("D(t)", ">= 0 at every time of the run", f"{lo:g} at t = {t_lo:g}")
    args = (cfg.cell, n_p_all, alpha_max, cfg.control.gamma)
    if max_stable_dt(cfg.cell, hi, *args[1:]) >= ip.dt:
        return
    a, b = 0.0, hi  # the bound at D = a is >= dt, at D = b it is not
    if max_stable_dt(cfg.cell, 0.0, *args[1:]) < ip.dt:
        check_dt(ip.dt, cfg.cell, 0.0, n_p_all, alpha_max, cfg.control.gamma)  # dt itself is too long
    for _ in range(40):
        m = 0.5 * (a + b)
        a, b = (m, b) if max_stable_dt(cfg.cell, m, *args[1:]) >= ip.dt else (a, m)
    raise ParameterError(
        "D(t)", f"in [0, {a:.4g}] at every time of the run (RK4 stability bound at dt={ip.dt:g}: "
        f"at D = {hi:g} dt must be <= {max_stable_dt(cfg.cell, hi, *args[1:]):.4g}; max n_p="
        f"{int(max(n_p_all))}, C_r={cfg.cell.Cr:g}, alpha_max={alpha_max:g})",
        f"{hi:g} at t = {t_hi:g}", "lower D(t) or dt")


def _check_sigma(cfg: SimulationConfig, schedules) -> float:
    """sigma(t) in [0, 100] at every step of the run (ParameterError naming sigma(t)); its maximum."""
    lo, t_lo, hi, t_hi = _schedule_range(schedules, cfg.integration.steps, cfg.integration.dt)
    if lo < 0.0:
        raise ParameterError("sigma(t)", "in [0, 100] at every time of the run", f"{lo:g} at t = {t_lo:g}")
    if hi > 100.0:
        raise ParameterError("sigma(t)", "in [0, 100] at every time of the run", f"{hi:g} at t = {t_hi:g}")
    return hi


@dataclass
class _Drive:
    """D(t) and sigma(t) of the batch and the noise structure: the tables of each chunk (None where
    the value is a constant of the packed parameters), the kernel features they use (a backend
    that lacks one refuses the run), and the noise structure's arrays for :class:`RunArrays`."""

    D_gains: ScheduleGains | None
    sigma_gains: ScheduleGains | None
    D_const: float
    sigma_const: float
    noise_on: bool
    ou: np.ndarray
    xoff: np.ndarray
    xw: np.ndarray
    features: frozenset

    def tables(self, k0: int, n: int) -> dict:
        """The ChunkArgs fields of chunk [k0, k0 + n) (none where constant)."""
        out = {}
        if self.D_gains is not None:
            out["D"] = self.D_gains.table(k0, n)
        if self.sigma_gains is not None:
            out["sigma"] = self.sigma_gains.table(k0, n)
        return out


def _drive(cfg: SimulationConfig, D_list, sigma_list, L: int) -> _Drive:
    """The coupling and noise schedules of the batch, resolved (bound checks are the caller's)."""
    dt = cfg.integration.dt
    d_const, s_const = _constant_value(D_list), _constant_value(sigma_list)
    feats = set()
    if d_const is None:
        feats.add("D(t)")
    if s_const is None:
        feats.add("sigma(t)")
    nz = cfg.noise
    if nz.tau_n > 0:
        feats.add("tau_n")
        ou = np.array(ou_coefficients(dt, nz.tau_n, nz.ou_scale))
    else:
        ou = np.zeros(0)
    if nz.ell_n > 0:
        feats.add("ell_n")
        xoff, xw = torus_kernel_taps(L, nz.ell_n)
    else:
        xoff, xw = np.zeros(0, dtype=np.int64), np.zeros(0)
    return _Drive(
        D_gains=None if d_const is not None else ScheduleGains(D_list, dt),
        sigma_gains=None if s_const is not None else ScheduleGains(sigma_list, dt),
        D_const=cfg.tissue.D if d_const is None else d_const,
        sigma_const=nz.sigma if s_const is None else s_const,
        noise_on=False, ou=ou, xoff=xoff, xw=xw, features=frozenset(feats))


# ----------------------------------------------------------------------------- 3. allocation
class _ObserverFeed:
    """The observers' side of the run: their common recording stride, the chunk length their buffers
    allow, the chunk buffers of recorded V and mu, and the hand-over of each chunk's frames."""

    def __init__(self, observers: Sequence[AbstractObserver], info: RunInfo, chunk: int, record_budget: int,
                 keys: np.ndarray, sigma_obs: float):
        self.observers = list(observers)
        self.keys = keys
        self.sigma_obs = sigma_obs
        for o in self.observers:
            o.setup(info)
        B, L = info.n_members, info.L
        self.need = {f for o in self.observers for f in o.fields}
        self.stride = math.gcd(*[int(o.stride) for o in self.observers]) if self.observers else 0
        if self.observers:
            # a chunk holds at most record_budget bytes of one field of one member: depends on L and
            # the stride only, so a member gives the same bits in any batch
            frames = max(1, int(record_budget) // (8 * L * L))
            r = self.stride
            chunk = max(r, (min(chunk, frames * r) // r) * r)
        self.chunk = chunk
        self.mu_on = "mu" in self.need
        nrec = chunk // self.stride + 1 if self.observers else 1
        self.recV = np.zeros((B, nrec, L, L)) if self.observers else np.zeros((B, 1, 1, 1))
        self.recMu = np.zeros((B, nrec, L, L)) if self.mu_on else np.zeros((B, 1, 1, 1))

    def feed(self, k0: int, k1: int, active: np.ndarray) -> None:
        """Hand the frames recorded after steps k0 + 1 .. k1 to each observer at its own stride."""
        if not self.observers:
            return
        r0 = self.stride
        first_rec = (k0 // r0 + 1) * r0
        nrec = k1 // r0 - k0 // r0
        data = {}
        if "V" in self.need or "V_obs" in self.need:
            data["V"] = self.recV[:, :nrec]
        if "V_obs" in self.need:
            vobs = np.array(self.recV[:, :nrec], copy=True)
            if self.sigma_obs > 0:
                add_normals(vobs, self.keys, np.uint64(STREAM_OBSERVATION), first_rec, r0, self.sigma_obs)
            data["V_obs"] = vobs
        if self.mu_on:
            data["mu"] = self.recMu[:, :nrec]
        if nrec > 0:
            for o in self.observers:
                r = int(o.stride) // r0
                off = (-(first_rec // r0)) % r
                sub = {f: data[f][:, off::r] for f in o.fields}
                if sub[o.fields[0]].shape[1]:
                    o.update(first_rec + off * r0, sub, active.copy())


def _allocate(cfg: SimulationConfig, batch: _Batch, feed: _ObserverFeed, drive: _Drive) -> RunArrays:
    """The run's arrays: one padded allocation holds every per-site array of every member
    (:mod:`.kernels.layout`), filled with the initial state and the drift's per-site coefficients
    n_p C_r and c gamma (:func:`myometrium.model.equations.drift`); the delay ring buffer holds the
    constant initial history."""
    B, L = len(batch.member_ids), batch.L
    n_site = L * L
    P = zeros_aligned((B, N_SLOTS, n_site + PAD))  # slots on cache lines where L*L % 8 == 0
    for i, slot in enumerate((S_V, S_G, S_VP, S_MU)):
        P[:, slot, :n_site] = np.stack([t.init[i] for t in batch.tissues]).reshape(B, n_site)
    P[:, S_NP, :n_site] = (np.stack([t.n_p for t in batch.tissues]) * cfg.cell.Cr).reshape(B, n_site)
    P[:, S_C, :n_site] = (np.stack([t.ctrl for t in batch.tissues]) * cfg.control.gamma).reshape(B, n_site)
    # the per-site control (ControlMapParams): gain sensitivity, release time, crossing record
    P[:, S_GAIN, :n_site] = np.stack([t.gain for t in batch.tissues]).reshape(B, n_site)
    P[:, S_TREL, :n_site] = np.stack([t.release for t in batch.tissues]).reshape(B, n_site)
    P[:, S_KCROSS, :n_site] = -np.inf
    P[:, S_VLAST, :n_site] = P[:, S_V, :n_site]
    P[:, S_CBASE, :n_site] = P[:, S_C, :n_site]
    cmap = cfg.control_map
    events = bool(cmap.refractory_t > 0 or any(np.isfinite(t.release).any() for t in batch.tissues))
    dt, tau = cfg.integration.dt, cfg.control.tau
    tau_steps = tau / dt
    if tau > 0:
        m = int(math.ceil(tau_steps)) + 5  # tau back, and a margin for the 4-point stencil
        hist = zeros_aligned((B, m, n_site + PAD))
        hist[:, :, :n_site] = P[:, S_V, None, :n_site]
    else:
        hist = np.zeros((B, 1, 1))
    prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, dt, cfg.integration.vmax)
    prm[P_D], prm[P_SIGMA] = drive.D_const, drive.sigma_const  # a constant schedule's value
    return RunArrays(
        P=P, L=L, prm=prm, keys=batch.keys, active=np.ones(B, dtype=np.bool_), hist=hist,
        tau_steps=tau_steps,
        rec_stride=feed.stride, recV=feed.recV, recMu=feed.recMu, rec_mu_on=feed.mu_on,
        status=np.zeros(B, dtype=np.int64), bad_step=np.zeros(B, dtype=np.int64),
        bad_site=np.zeros(B, dtype=np.int64),
        events=events, ev_vr=float(cmap.refractory_V), ev_tr=float(cmap.refractory_t) / dt,
        noise_on=drive.noise_on, ou=drive.ou, xoff=drive.xoff, xw=drive.xw,
    )


def _field(run: RunArrays, slot: int) -> np.ndarray:
    """The (B, L, L) view of one slot of the packed buffer."""
    B, L = run.P.shape[0], run.L
    return run.P[:, slot, : L * L].reshape(B, L, L)


# ----------------------------------------------------------------------------- 5. the chunk loop
@dataclass
class _Progress:
    """Steps done and steps in the analysis window, per member."""

    steps_done: np.ndarray
    window: np.ndarray


def _run_chunks(backend, run: RunArrays, ws, gains: AbstractController, feed: _ObserverFeed, until,
                batch: _Batch, steps: int, t_eq: int, chunk: int, vmax: float, bar=None,
                drive: _Drive | None = None) -> _Progress:
    """Advance the batch chunk by chunk. Chunk boundaries are the multiples of ``chunk`` plus T_eq
    (the analysis window starts on a boundary, where the reference V of the window sums is taken),
    plus the multiples of the controller's stride when it has one. After each chunk: a diverged
    member raises SimulationDiverged, the observers get the chunk's frames, the controller decides
    (at a multiple of its stride), and members ``until`` says are finished stop."""
    B = len(batch.member_ids)
    prog = _Progress(np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64))
    active = run.active
    V, vref = _field(run, S_V), _field(run, S_VREF)
    stride = int(gains.stride)
    cuts = set(range(0, steps, chunk)) | {t_eq, steps}
    if stride:
        cuts |= set(range(0, steps, stride))
    bounds = sorted(cuts)
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        n = k1 - k0
        if n <= 0:
            continue
        acc_on = k0 >= t_eq
        if k0 == t_eq:
            vref[:] = V
        extra = drive.tables(k0, n) if drive is not None else {}
        backend.advance(run, ChunkArgs(alpha=gains.table(k0, n), k0=k0, n=n, acc_on=acc_on, **extra), ws)
        bad = np.flatnonzero(run.status != STATUS_OK)
        if bad.size:
            b = int(bad[0])
            site = divmod(int(run.bad_site[b]), run.L)
            raise SimulationDiverged(batch.member_ids[b], int(run.bad_step[b]), site, float(V[b][site]),
                                     vmax)
        prog.steps_done[active] = k1
        if acc_on:
            prog.window[active] += n
        feed.feed(k0, k1, active)
        if stride and k1 % stride == 0:
            gains.decide(k1, active)
        if until is not None:
            fin = until.finished()
            if fin is not None:
                active &= ~np.asarray(fin, dtype=bool)
        if bar is not None:
            bar.update(k1)
        if not active.any():
            break
    return prog


class _Bar:
    """A rich progress bar over the run's steps."""

    def __init__(self, steps: int):
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        self._bar = Progress(TextColumn("simulate"), BarColumn(),
                             TextColumn("{task.completed}/{task.total} steps"),
                             TimeElapsedColumn(), TimeRemainingColumn(), transient=True)
        self._bar.start()
        self._task = self._bar.add_task("sim", total=steps)

    def update(self, k: int) -> None:
        self._bar.update(self._task, completed=k)

    def stop(self) -> None:
        self._bar.stop()


# ----------------------------------------------------------------------------- 6. the Dataset
def _dataset(cfg: SimulationConfig, batch: _Batch, run: RunArrays, info: RunInfo, prog: _Progress,
             observers: Sequence[AbstractObserver], p_th: float, wall: float) -> xr.Dataset:
    """The window statistics (Eqs. 5-6), the final state, the tissue and every observer's result."""
    acc = prog.window
    cnt = np.maximum(acc, 1)[:, None, None]
    has = acc[:, None, None] > 0
    s1, s2, smu2, vref = (_field(run, s) for s in (S_S1, S_S2, S_SMU2, S_VREF))
    with np.errstate(invalid="ignore"):
        mean_dv = s1 / cnt
        power = np.where(has, np.maximum(s2 / cnt - mean_dv**2, 0.0), np.nan)
        V_mean = np.where(has, vref + mean_dv, np.nan)
        mu2_mean = np.where(has, smu2 / cnt, np.nan)
    f_o = np.where(acc > 0, fraction_oscillating(power, p_th), np.nan)
    mu_bar = mu2_mean.mean(axis=(1, 2))
    dims3 = ("member", "y", "x")
    ds = xr.Dataset(
        {
            "power": (dims3, power, {"long_name": "power of mean-removed V over (T_eq, T] (p_i)", "units": "V^2"}),
            "V_mean": (dims3, V_mean, {"long_name": "mean of V over (T_eq, T]"}),
            "mu2_mean": (dims3, mu2_mean, {"long_name": "mean of mu^2 over (T_eq, T]"}),
            "f_o": (("member",), f_o, {"long_name": "fraction of oscillating sites (Eq. 5)", "p_th": p_th}),
            "mu_bar": (("member",), mu_bar, {"long_name": "control effort (Eq. 6)"}),
            "V": (dims3, _field(run, S_V).copy(), {"long_name": "final membrane potential"}),
            "g": (dims3, _field(run, S_G).copy(), {"long_name": "final conductance"}),
            "Vp": (dims3, _field(run, S_VP).copy(), {"long_name": "final passive-cell potential"}),
            "mu": (dims3, _field(run, S_MU).copy(), {"long_name": "final control"}),
            "controlled": (dims3, info.controlled),
            "n_p": (dims3, info.n_p),
            "steps_done": (("member",), prog.steps_done),
            "window_steps": (("member",), acc, {"long_name": "steps in the analysis window"}),
        },
        coords={"member": np.asarray(batch.member_ids)},
        attrs={
            "config": json.dumps(cfg.to_dict()),
            "schedules": json.dumps([s.to_dict() for s in batch.schedules]),
            "seed": cfg.seed,
            "package": "myometrium",
            "version": __version__,
            "wall_s": wall,
            "site_steps": int(prog.steps_done.sum()) * run.L * run.L,
        },
    )
    for o in observers:
        r = o.result()
        if "member" in r.dims:
            r = r.assign_coords(member=np.asarray(batch.member_ids))
        ds = ds.merge(r, compat="override")
    return ds


# ----------------------------------------------------------------------------- the entry point
def simulate(
    config: SimulationConfig | None = None,
    *,
    tissues: Tissue | Sequence[Tissue] | None = None,
    schedules: AbstractSchedule | Sequence[AbstractSchedule] | None = None,
    member_ids: Sequence[int] | None = None,
    noise_keys: Sequence[int] | None = None,
    observers: Sequence[AbstractObserver] = (),
    until: AbstractObserver | None = None,
    chunk: int = 1024,
    progress: bool = False,
    p_th: float = DEFAULT_P_TH,
    backend: str = "auto",
    record_budget: int = RECORD_BUDGET,
    controller: AbstractController | None = None,
    D_schedules: AbstractSchedule | Sequence[AbstractSchedule] | None = None,
    sigma_schedules: AbstractSchedule | Sequence[AbstractSchedule] | None = None,
) -> xr.Dataset:
    """Integrate Eq. (1) for a batch of members.

    Parameters
    ----------
    config : SimulationConfig
        Physics, integration and seeding. Defaults to the paper's parameters.
    tissues : Tissue or list of Tissue, optional
        Realisations to run (one shared by all members, or one per member). Default: member k's own
        realisation drawn from ``(config.seed, k)``.
    schedules : schedule or list, optional
        alpha(t) per member. Default ``config.alpha_schedule``.
    member_ids : list of int, optional
        Global indices of the members of this batch (default ``range(config.members)``). Seeds and noise
        are functions of the member index, so running members [0..7] as one batch or as [0..3] and
        [4..7] gives identical bits.
    noise_keys : list of int, optional
        Override the 64-bit noise key of each member (default: derived from ``(config.seed, k)``).
    observers : list of AbstractObserver
        Streaming reductions; their results are merged into the returned Dataset.
    until : AbstractObserver, optional
        Stop criterion: after each chunk, members for which ``until.finished()`` is True stop.
        It is also run as an observer and its result merged.
    chunk : int
        Steps per kernel call (observers see one chunk at a time). With observers it is rounded down
        to a multiple of their recording stride and shortened where ``record_budget`` requires.
    progress : bool
        Show a rich progress bar.
    p_th : float
        Oscillation threshold used for ``f_o`` in the output (``power`` is returned too).
    backend : {"auto", "cpu", "cells", "cuda", "sweep-rows", "sweep", "members"}
        Which kernel runs the batch (:mod:`myometrium.backends`; every one gives the same bits).
        ``"auto"`` takes, in this order: ``"cells"`` for L = 1 (isolated cells in registers,
        :mod:`.kernels.cell`); ``"cuda"`` (:mod:`.kernels.cuda`) only where a CUDA GPU and the
        optional numba-cuda package are present and the batch has at least
        ``backends.CUDA_MIN_SITES`` sites (named without them it raises ParameterError);
        ``"sweep-rows"`` for fewer members than threads at L >=
        ``backends.ROWS_MIN_L`` (the rows of one member in bands, one band per thread);
        ``"sweep"`` for L >= 4 (whole members on separate threads, all four RK4 stages in one pass
        over the rows, :mod:`.kernels.sweep`); else ``"members"`` (the plain four-pass kernel,
        :mod:`.kernels.lattice`, the compiled oracle). ``"cpu"`` is ``"auto"`` without the GPU.
        A named backend that cannot run L gives way to ``"members"``.
    record_budget : int
        Bytes that one member's frames of one recorded field may take in one chunk (see
        :data:`RECORD_BUDGET`): with observers the chunk holds at most ``record_budget // (8 L^2)``
        frames. It depends on L and the stride only, not on the batch, so a member gives the same
        bits in any batch; a different budget changes the chunks, hence the round-off of the
        observers' chunk-wise sums and where ``until`` can stop a member.
    controller : AbstractController, optional
        What sets alpha(t) (:mod:`myometrium.controllers`). Default: the open-loop
        :class:`~.controllers.ScheduleGains` of ``schedules``. A closed-loop controller gets the
        members' schedules as its open-loop part, its observers are fed with the others (their
        results are not merged), it decides at every multiple of its stride, and its
        :meth:`~.controllers.AbstractController.result` is merged.
    D_schedules : schedule or list, optional
        The coupling D(t) per member (any :class:`~.params.AbstractSchedule`; its values are D).
        Default ``config.coupling_schedule`` (``config.D_schedule``, else the constant
        ``tissue.D``). Read by the kernels at the RK4 stage times t, t + h/2, t + h. Refused
        (ParameterError naming ``D(t)``) if negative at any stage time of the run or above the
        largest D for which dt is within the RK4 stability bound (the range is printed).
    sigma_schedules : schedule or list, optional
        The noise amplitude sigma(t) per member, default ``config.noise_schedule``; a step uses
        the value at its start. Refused if outside [0, 100] at any step. The noise structure
        (``config.noise.tau_n``, ``ell_n``, ``ou_scale``) is :mod:`myometrium.model.noise`.
        A backend without D(t), sigma(t), tau_n or ell_n (the GPU, the L = 1 cell kernel) raises
        UnsupportedModelError when named; ``"auto"`` passes it by.

    Returns
    -------
    xarray.Dataset
        ``power``, ``V_mean``, ``mu2_mean`` (member, y, x) over the window (T_eq, T]; ``f_o`` and
        ``mu_bar`` (Eq. 6) per member; final state ``V, g, Vp, mu``; ``controlled``, ``n_p``;
        ``steps_done``; plus every observer's variables. Attributes hold the parameters (JSON), the
        seed, member ids and the package version.

    References
    ----------
    Ferro, Somazzi & Sornette, Eq. (1), Eqs. (5)-(6).
    """
    cfg = config if config is not None else SimulationConfig()
    ip = cfg.integration
    _check_options(cfg, chunk, record_budget, backend)
    batch = _resolve(cfg, tissues, schedules, member_ids, noise_keys)
    info = RunInfo(
        n_members=len(batch.member_ids), L=batch.L, dt=ip.dt, steps=ip.steps, t_eq=ip.t_eq,
        controlled=np.stack([t.controlled for t in batch.tissues]),
        n_p=np.stack([t.n_p for t in batch.tissues]), member_ids=tuple(batch.member_ids),
    )
    if controller is None:
        gains: AbstractController = ScheduleGains(batch.schedules, ip.dt)
    elif isinstance(controller, AbstractController):
        gains = controller
        gains.start(batch.schedules, ip.dt, info)
    else:
        raise ParameterError("controller", "an AbstractController instance", type(controller).__name__)
    n_p_all = np.unique(np.concatenate([np.unique(t.n_p) for t in batch.tissues]))
    B = len(batch.member_ids)
    D_list = _member_schedules(D_schedules, cfg.coupling_schedule, B, "D_schedules")
    sigma_list = _member_schedules(sigma_schedules, cfg.noise_schedule, B, "sigma_schedules")
    drive = _drive(cfg, D_list, sigma_list, batch.L)
    alpha_max = gains.maximum(ip.steps)
    if drive.D_gains is None:
        check_dt(ip.dt, cfg.cell, drive.D_const, n_p_all, alpha_max, cfg.control.gamma)
    else:
        _check_coupling(cfg, D_list, n_p_all, alpha_max)
    if drive.sigma_gains is not None:
        drive.noise_on = _check_sigma(cfg, sigma_list) > 0.0
    elif drive.sigma_const < 0.0 or drive.sigma_const > 100.0:
        raise ParameterError("sigma(t)", "in [0, 100]", drive.sigma_const)

    obs = list(observers) + ([until] if until is not None else [])
    feed = _ObserverFeed(obs + list(gains.observers), info, chunk, record_budget, batch.keys,
                         cfg.noise.sigma_obs)
    run = _allocate(cfg, batch, feed, drive)
    nthreads = numba.get_num_threads()
    chosen = _backends.select(backend, batch.L, len(batch.member_ids), nthreads, drive.features)
    if backend == "auto" and chosen.name == "cuda" and (
            run.events or any((t.gain != 1.0).any() for t in batch.tissues)):
        # the GPU kernel does not run the per-site control: "auto" keeps to the CPU
        chosen = _backends.select(_backends.CPU_ONLY, batch.L, len(batch.member_ids), nthreads, drive.features)
    ws = chosen.workspace(run, nthreads)

    bar = _Bar(ip.steps) if progress else None
    t0 = time.perf_counter()
    try:
        prog = _run_chunks(chosen, run, ws, gains, feed, until, batch, ip.steps, ip.t_eq, feed.chunk,
                           ip.vmax, bar, drive)
    finally:
        if bar is not None:
            bar.stop()
    ds = _dataset(cfg, batch, run, info, prog, obs, p_th, time.perf_counter() - t0)
    if drive.D_gains is not None:
        ds.attrs["D_schedules"] = json.dumps([s.to_dict() for s in D_list])
    if drive.sigma_gains is not None:
        ds.attrs["sigma_schedules"] = json.dumps([s.to_dict() for s in sigma_list])
    if controller is not None and (r := gains.result()).variables:
        if "member" in r.dims:
            r = r.assign_coords(member=np.asarray(batch.member_ids))
        ds = ds.merge(r, compat="override")
    return ds
