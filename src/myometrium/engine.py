"""The one entry point for lattice runs: :func:`simulate`.

It validates the inputs (including the RK4 step bound), lays out a batch of B members, runs the
compiled kernels chunk by chunk, hands recorded fields to streaming observers, stops members early
when a stop criterion says so, guards against NaN/Inf/runaway voltages and returns an
``xarray.Dataset``.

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
from ._numerics import zeros_aligned
from .errors import ParameterError, SimulationDiverged
from .kernels import cell as C
from .kernels import fused as F
from .kernels import lattice as K
from .kernels import sweep as SW
from .kernels.rng import MAX_PAIRS, MAX_STEPS, STREAM_OBSERVATION, add_normals
from .model.equations import pack_params
from .model.stability import check_dt
from .observers import AbstractObserver, RunInfo
from .params import AbstractSchedule, SimulationConfig
from .tissue import Tissue, member_rng, noise_key, realise_tissue

__all__ = ["simulate", "DEFAULT_P_TH", "RECORD_BUDGET", "fraction_oscillating", "tissues_for"]

#: Default threshold on the per-cell power p_i (mean square of mean-removed V over [T_eq, T]) above
#: which a site counts as oscillating (Eq. 5). Oscillating sites have p ~ 1e-2 to 1e-1, settled sites
#: decay towards p < 1e-12. Near alpha_c the lattice relaxes slowly, so in short runs alpha_c moves with
#: p_th (spread over p_th in [1e-9, 1e-3] ~ 1/T: 0.125 at 6,000 steps, 0.03 at 24,000, extrapolated 0.002
#: at the paper's 327,680; measured by the phase-boundary analysis, Fig. 2a claims). f_o is a
#: deterministic-run metric: with process noise (sigma = 0.05: noise-floor std of V ~ 0.02,
#: p ~ 4e-4) every site exceeds p_th, so noisy experiments use mu_bar, wave clusters or EWS metrics.
DEFAULT_P_TH = 1.0e-5


def tissues_for(config: SimulationConfig, member_ids: Sequence[int]) -> list[Tissue]:
    """The tissue realisations of members ``member_ids`` of ``config`` (stream 0 of each member)."""
    return [realise_tissue(config.tissue, member_rng(config.seed, k, 0)) for k in member_ids]


def fraction_oscillating(power: np.ndarray, p_th: float = DEFAULT_P_TH) -> np.ndarray:
    """f_o = (1/L^2) sum_i H(p_i - p_th) (Eq. 5) over the last two axes."""
    return (np.asarray(power) > p_th).mean(axis=(-2, -1))


@dataclass
class _Batch:
    V: np.ndarray
    g: np.ndarray
    Vp: np.ndarray
    mu: np.ndarray


def _as_list(x, n, name):
    if isinstance(x, (list, tuple)):
        if len(x) != n:
            raise ParameterError(name, f"a single value or a list of {n} (one per member)", f"list of {len(x)}")
        return list(x)
    return [x] * n


#: Smallest L at which "auto" splits the rows of a member across threads. Per step the bands pay two
#: parallel-region launches, which small lattices do not repay: one member on two threads against
#: the whole-member sweep on one, Intel Skylake-SP, 2026-12-16, 512-bit code: L = 32 0.61x, 48 0.80x,
#: 64 1.17-1.27x, 128 1.31x, 256 1.56x, 512 1.66x; 256-bit code: 48 1.44x, 64 1.50x, 96 1.48x
#: (BENCHMARKS.md). Those were the double-buffered bands; the in-place bands since measured 0.94-0.96x
#: of them at L = 64 (the deferred rows' copy) and 1.12-1.19x at 512, so L = 64 stays above 1.
ROWS_MIN_L = 64
#: Default ``record_budget`` of :func:`simulate`: 128 MiB of one recorded field per member and
#: chunk, i.e. 4,096 frames at L = 64 and 1,024 at L = 128. The default chunk (1,024 steps) is thus
#: shortened only for L > 128, and no experiment of the package has a chunk that it shortens (the
#: longest, the slow passage's 4,096 steps, runs at L <= 64): their results are unchanged. Without
#: it the observers' buffer held ``members x (chunk + 1) x L^2`` doubles per field whatever L:
#: 8.6 GB for 16 members at L = 256 with a rolling-power observer (BENCHMARKS.md), now 16 x 128 MiB.
RECORD_BUDGET = 128 * 2**20

#: Kernel choices of :func:`simulate` (``"auto"`` picks by layout and size; the others give identical bits).
BACKENDS = ("auto", "sweep", "sweep-rows", "members", "rows", "fused", "fused-rows", "cells")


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
    backend : {"auto", "sweep", "sweep-rows", "members", "rows", "fused", "fused-rows", "cells"}
        Parallel layout: one member per thread, or rows of each member split across threads.
        ``"cells"`` (chosen by ``"auto"`` when L == 1): isolated cells kept in registers, see
        :mod:`.kernels.cell` (bit-identical to ``"members"``).
        ``"fused"`` / ``"fused-rows"``: the same layouts with the wavefront kernels of
        :mod:`.kernels.fused` (one sweep over the rows per step; bit-identical results).
        ``"sweep"`` (chosen by ``"auto"`` for one member per thread, L >= 4): all four stages in
        one pass with ring buffers of rows, :mod:`.kernels.sweep` (bit-identical; the fastest).
        ``"sweep-rows"`` (chosen by ``"auto"`` for fewer members than threads at L >= ``ROWS_MIN_L``):
        the same sweep on bands of rows of one member, one band per thread.
    record_budget : int
        Bytes that one member's frames of one recorded field may take in one chunk (see
        :data:`RECORD_BUDGET`): with observers the chunk holds at most ``record_budget // (8 L^2)``
        frames. It depends on L and the stride only, not on the batch, so a member gives the same
        bits in any batch; a different budget changes the chunks, hence the round-off of the
        observers' chunk-wise sums and where ``until`` can stop a member.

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
    dt, steps, t_eq = ip.dt, ip.steps, ip.t_eq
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
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ParameterError("chunk", "an integer >= 1", chunk)
    if isinstance(record_budget, bool) or not isinstance(record_budget, (int, np.integer)) or record_budget < 1:
        raise ParameterError("record_budget", "an integer >= 1 (bytes)", record_budget)
    if backend not in BACKENDS:
        raise ParameterError("backend", "one of " + ", ".join(repr(b) for b in BACKENDS), backend)

    if tissues is None:
        tlist = tissues_for(cfg, member_ids)
    else:
        tlist = _as_list(tissues, B, "tissues")
    L = tlist[0].L
    if any(t.L != L for t in tlist):
        raise ParameterError("tissues", "all of the same L", sorted({t.L for t in tlist}))
    if L * ((L + 1) // 2) > MAX_PAIRS:
        raise ParameterError("L", f"<= {int(math.isqrt(2 * MAX_PAIRS))}", L)
    if steps >= MAX_STEPS:
        raise ParameterError("steps", f"< {MAX_STEPS}", steps)
    slist = _as_list(schedules if schedules is not None else cfg.alpha_schedule, B, "schedules")
    for s in slist:
        if not isinstance(s, AbstractSchedule):
            raise ParameterError("schedules", "AbstractSchedule instances", type(s).__name__)
    if noise_keys is None:
        keys = np.array([noise_key(cfg.seed, k) for k in member_ids], dtype=np.uint64)
    else:
        keys = np.asarray(_as_list(list(noise_keys), B, "noise_keys"), dtype=np.uint64)

    tau = cfg.control.tau
    if 0.0 < tau < dt:
        raise ParameterError("tau", f"0 or >= dt={dt:g} (the delay buffer interpolates between stored steps)", tau)

    # alpha tabulated at half steps, chunk by chunk; the stability check needs its maximum
    # members sharing a schedule (frozen dataclasses compare by value) share one evaluation
    uniq: dict = {}
    sched_index = np.empty(B, dtype=np.int64)
    uniq_list: list[AbstractSchedule] = []
    for i, s in enumerate(slist):
        try:
            key = ("v", s, hash(s))
        except TypeError:  # an unhashable user schedule: group by identity only
            key = ("id", id(s), 0)
        if key not in uniq:
            uniq[key] = len(uniq_list)
            uniq_list.append(s)
        sched_index[i] = uniq[key]

    def alpha_tab(k0: int, n: int) -> np.ndarray:
        t = (k0 + 0.5 * np.arange(2 * n + 1)) * dt
        vals = np.stack([s.alpha(t) for s in uniq_list])
        return np.ascontiguousarray(vals[sched_index])

    alpha_max = 0.0
    for s in uniq_list:
        probe = s.alpha(np.linspace(0.0, steps * dt, 2049))
        alpha_max = max(alpha_max, float(np.max(probe)))
    n_p_all = np.unique(np.concatenate([np.unique(t.n_p) for t in tlist]))
    check_dt(dt, cfg.cell, cfg.tissue.D, n_p_all, alpha_max, cfg.control.gamma)

    prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, dt, ip.vmax)
    # one padded allocation per batch holds every per-site array of every member (see kernels.lattice)
    n_site = L * L
    P = zeros_aligned((B, K.N_SLOTS, n_site + K.PAD))  # slots on cache lines where L*L % 8 == 0

    def slot(i: int) -> np.ndarray:
        return P[:, i, :n_site].reshape(B, L, L)

    st = _Batch(slot(K.S_V), slot(K.S_G), slot(K.S_VP), slot(K.S_MU))
    for i, arr in enumerate((st.V, st.g, st.Vp, st.mu)):
        arr[:] = np.stack([t.init[i] for t in tlist])
    # per-site coefficients of the drift (model.equations.drift): n_p C_r and c gamma
    slot(K.S_NP)[:] = np.stack([t.n_p for t in tlist]) * cfg.cell.Cr
    slot(K.S_C)[:] = np.stack([t.ctrl for t in tlist]) * cfg.control.gamma
    vref, s1, s2, smu2 = slot(K.S_VREF), slot(K.S_S1), slot(K.S_S2), slot(K.S_SMU2)

    tau_steps = tau / dt
    m = int(math.ceil(tau_steps)) + 5 if tau > 0 else 1
    hist = zeros_aligned((B, m, n_site + K.PAD)) if tau > 0 else np.zeros((B, 1, 1))
    if tau > 0:
        hist[:, :, :n_site] = st.V.reshape(B, 1, n_site)
    acc_count = np.zeros(B, dtype=np.int64)
    status = np.zeros(B, dtype=np.int64)
    bad_step = np.zeros(B, dtype=np.int64)
    bad_site = np.zeros(B, dtype=np.int64)
    active = np.ones(B, dtype=np.bool_)
    steps_done = np.zeros(B, dtype=np.int64)

    obs = list(observers) + ([until] if until is not None else [])
    info = RunInfo(
        n_members=B, L=L, dt=dt, steps=steps, t_eq=t_eq,
        controlled=np.stack([t.controlled for t in tlist]), n_p=np.stack([t.n_p for t in tlist]),
    )
    for o in obs:
        o.setup(info)
    need = {f for o in obs for f in o.fields}
    rec_stride = math.gcd(*[int(o.stride) for o in obs]) if obs else 0
    if obs:
        frames = max(1, int(record_budget) // (8 * L * L))  # frames of one field one member may hold
        chunk = max(rec_stride, (min(chunk, frames * rec_stride) // rec_stride) * rec_stride)
    rec_mu_on = "mu" in need
    nrec_max = chunk // rec_stride + 1 if obs else 1
    recV = np.zeros((B, nrec_max, L, L)) if obs else np.zeros((B, 1, 1, 1))
    recMu = np.zeros((B, nrec_max, L, L)) if rec_mu_on else np.zeros((B, 1, 1, 1))

    nthreads = numba.get_num_threads()
    # Fewer members than threads: "auto" splits the rows of each member into bands swept in parallel
    # by the single-sweep kernel ("sweep-rows", from L = ROWS_MIN_L). On the Intel Skylake-SP machine
    # it beat the row-parallel wavefront ("fused-rows", which "auto" took before) with 256-bit code by
    # 1.4-1.8x at L = 128..512 (5.9e7 vs 3.5e7 at 128, 5.6e7 vs 3.2e7 at 512) and the one-thread sweep
    # by 1.29-1.65x from L = 48; with 512-bit code see ROWS_MIN_L. Not measured on AVX2-only CPUs.
    use_rows = backend in ("rows", "fused-rows")
    sweep_rows = L >= SW.MIN_L and (backend == "sweep-rows" or (
        backend == "auto" and B < nthreads and L >= ROWS_MIN_L))
    fused = backend in ("fused", "fused-rows")
    kern = F if fused else K
    # whole members per thread: the single-sweep kernel (ring buffers of rows; kernels/sweep.py)
    if backend == "sweep" or (backend == "auto" and L >= SW.MIN_L):
        kern = SW if L >= SW.MIN_L else K
    # isolated cells: the register-resident kernel (bit-identical to the lattice path at L = 1)
    use_cells = L == 1 and backend in ("auto", "cells")

    sweep_ws = None  # the sweep kernel's work space, allocated once per run
    sweep_members, sweep_bands = SW.kernels_for(L)  # copies compiled for this L where there are some
    # chunk boundaries: multiples of `chunk`, plus T_eq (the analysis window starts on a boundary)
    bounds = sorted(set(range(0, steps, chunk)) | {t_eq, steps})
    bar = None
    if progress:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        bar = Progress(TextColumn("simulate"), BarColumn(), TextColumn("{task.completed}/{task.total} steps"),
                       TimeElapsedColumn(), TimeRemainingColumn(), transient=True)
        bar.start()
        task = bar.add_task("sim", total=steps)
    t0 = time.perf_counter()
    try:
        for k0, k1 in zip(bounds[:-1], bounds[1:]):
            n = k1 - k0
            if n <= 0:
                continue
            acc_on = k0 >= t_eq
            if k0 == t_eq:
                vref[:] = st.V
            args = (
                P, L, alpha_tab(k0, n), prm, keys, active, k0, n, hist, tau_steps, acc_on,
                rec_stride, recV, recMu, rec_mu_on, status, bad_step, bad_site,
            )
            if use_cells:
                C.advance_cells(*args)
            elif sweep_rows:
                if sweep_ws is None:
                    sweep_ws = SW.workspace(SW.bands(L, nthreads), L)
                    sweep_deferred = SW.deferred_space(sweep_ws.shape[0], L)
                sweep_bands(*args, sweep_ws, sweep_ws.shape[0], sweep_deferred)
            elif use_rows:
                kern.advance_rows(*args, nthreads)
            elif kern is SW:
                if sweep_ws is None:
                    sweep_ws = SW.workspace(B, L)
                sweep_members(*args, sweep_ws)
            else:
                kern.advance_members(*args)
            bad = np.flatnonzero(status != K.STATUS_OK)
            if bad.size:
                b = int(bad[0])
                site = divmod(int(bad_site[b]), L)
                raise SimulationDiverged(member_ids[b], int(bad_step[b]), site, float(st.V[b][site]), ip.vmax)
            steps_done[active] = k1
            if acc_on:
                acc_count[active] += n
            if obs:
                first_rec = (k0 // rec_stride + 1) * rec_stride
                nrec = k1 // rec_stride - k0 // rec_stride
                data = {}
                if "V" in need or "V_obs" in need:
                    data["V"] = recV[:, :nrec]
                if "V_obs" in need:
                    vobs = np.array(recV[:, :nrec], copy=True)
                    if cfg.noise.sigma_obs > 0:
                        add_normals(vobs, keys, np.uint64(STREAM_OBSERVATION), first_rec, rec_stride,
                                    cfg.noise.sigma_obs)
                    data["V_obs"] = vobs
                if rec_mu_on:
                    data["mu"] = recMu[:, :nrec]
                if nrec > 0:
                    for o in obs:
                        r = int(o.stride) // rec_stride
                        off = (-(first_rec // rec_stride)) % r
                        sub = {f: data[f][:, off::r] for f in o.fields}
                        if sub[o.fields[0]].shape[1]:
                            o.update(first_rec + off * rec_stride, sub, active.copy())
            if until is not None:
                fin = until.finished()
                if fin is not None:
                    active &= ~np.asarray(fin, dtype=bool)
            if bar is not None:
                bar.update(task, completed=k1)
            if not active.any():
                break
    finally:
        if bar is not None:
            bar.stop()
    wall = time.perf_counter() - t0

    cnt = np.maximum(acc_count, 1)[:, None, None]
    with np.errstate(invalid="ignore"):
        mean_dv = s1 / cnt
        power = np.where(acc_count[:, None, None] > 0, np.maximum(s2 / cnt - mean_dv**2, 0.0), np.nan)
        V_mean = np.where(acc_count[:, None, None] > 0, vref + mean_dv, np.nan)
        mu2_mean = np.where(acc_count[:, None, None] > 0, smu2 / cnt, np.nan)
    f_o = np.where(acc_count > 0, fraction_oscillating(power, p_th), np.nan)
    mu_bar = mu2_mean.mean(axis=(1, 2))

    dims3 = ("member", "y", "x")
    ds = xr.Dataset(
        {
            "power": (dims3, power, {"long_name": "power of mean-removed V over (T_eq, T] (p_i)", "units": "V^2"}),
            "V_mean": (dims3, V_mean, {"long_name": "mean of V over (T_eq, T]"}),
            "mu2_mean": (dims3, mu2_mean, {"long_name": "mean of mu^2 over (T_eq, T]"}),
            "f_o": (("member",), f_o, {"long_name": "fraction of oscillating sites (Eq. 5)", "p_th": p_th}),
            "mu_bar": (("member",), mu_bar, {"long_name": "control effort (Eq. 6)"}),
            "V": (dims3, st.V.copy(), {"long_name": "final membrane potential"}),
            "g": (dims3, st.g.copy(), {"long_name": "final conductance"}),
            "Vp": (dims3, st.Vp.copy(), {"long_name": "final passive-cell potential"}),
            "mu": (dims3, st.mu.copy(), {"long_name": "final control"}),
            "controlled": (dims3, info.controlled),
            "n_p": (dims3, info.n_p),
            "steps_done": (("member",), steps_done),
            "window_steps": (("member",), acc_count, {"long_name": "steps in the analysis window"}),
        },
        coords={"member": np.asarray(member_ids)},
        attrs={
            "config": json.dumps(cfg.to_dict()),
            "schedules": json.dumps([s.to_dict() for s in slist]),
            "seed": cfg.seed,
            "package": "myometrium",
            "version": __version__,
            "wall_s": wall,
            "site_steps": int(steps_done.sum()) * L * L,
        },
    )
    for o in obs:
        r = o.result()
        if "member" in r.dims:
            r = r.assign_coords(member=np.asarray(member_ids))
        ds = ds.merge(r, compat="override")
    return ds
