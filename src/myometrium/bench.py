"""Engine benchmarks: site-steps per second of the compiled engine and of the NumPy reference,
measured side by side in one process (``myometrium bench``; ``benchmarks/bench_engine.py``).

A site-step is one lattice site advanced by one full RK4 step (all four variables).
"""

from __future__ import annotations

import os
import platform
import statistics
import time

import numba
import numpy as np

from . import _codegen, reference
from .engine import simulate
from .kernels.sweep import FIXED_L
from .errors import ParameterError
from .observers import RollingPower
from .model.equations import pack_params
from .runtime.executors import _Bar
from .params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams
from .tissue import member_rng, realise_tissue

CASES = [
    # name, L, members, noise
    ("L64_1member", 64, 1, False),
    ("L64_1member_noise", 64, 1, True),
    ("L64_batch16", 64, 16, False),
    ("L64_batch16_noise", 64, 16, True),
    ("L256_1member", 256, 1, False),
    ("L256_1member_noise", 256, 1, True),
]

SCALING = [32, 64, 128, 256, 512]

#: Steps of the paper's trajectory (T = 2**15 at dt = 0.1), timed once a run (not with --quick).
PAPER_STEPS = 327_680

#: The performance targets, set for a two-core machine, reported beside what a run measures
#: (``targets`` of :func:`run_benchmarks`): (bound, ">=" or "<="). Float64, L = 64, a batch of 16 on
#: both cores, ratios to the NumPy reference timed in the same run; the cost per site-step from
#: L = 32 to 512 within 2x (max/min of the scaling series' rates); one 327,680-step L = 64
#: trajectory (deterministic, one member) in under 30 s. BENCHMARKS.md says where they are met.
TARGETS = {
    "batch16_deterministic_site_steps_per_s": (1.5e8, ">="),
    "batch16_deterministic_ratio": (15.0, ">="),
    "batch16_noise_site_steps_per_s": (1.2e8, ">="),
    "batch16_noise_ratio": (15.0, ">="),
    "cost_per_site_step_max_over_min_L32_512": (2.0, "<="),
    "paper_trajectory_s": (30.0, "<="),
}


def _scaling_members(L: int) -> int:
    """Members of the scaling series at L: 16 lattices' worth of L = 64 sites, one from L = 512."""
    return max(1, (64 * 64 * 16) // (L * L)) if L <= 256 else 1


def _config(L: int, members: int, noise: bool, steps: int, D: float = 1.0, window: bool = True) -> SimulationConfig:
    integ = IntegrationParams(dt=0.1, steps=steps)
    if not window:  # a one-step analysis window: (almost) no window sums accumulated
        integ = IntegrationParams(dt=0.1, steps=steps, equilibration=steps - 1)
    return SimulationConfig(
        tissue=TissueParams(L=L, D=D, nc=0.7),
        control=ControlParams(alpha=0.3),
        noise=NoiseParams(sigma=0.05 if noise else 0.0),
        integration=integ,
        members=members,
        seed=1,
    )


#: The timing helpers below give the best of REPEATS runs taken back to back: the machine may be
#: shared, and the fastest run is the one least disturbed by other processes (engine and reference
#: are treated alike). :func:`run_benchmarks` calls them with one run each, in rounds (ROUNDS).
REPEATS = 3


def _engine_rate(L, members, noise, site_steps, observers=(), D=1.0, repeats=REPEATS, backend="auto",
                 window=True) -> float:
    steps = max(50, int(site_steps / (L * L * members)))
    cfg = _config(L, members, noise, steps, D, window)
    best = 0.0
    for _ in range(repeats):
        obs = [o() for o in observers]
        t0 = time.perf_counter()
        simulate(cfg, observers=obs, backend=backend)
        dt = time.perf_counter() - t0
        best = max(best, steps * L * L * members / dt)
    return best


def _reference_rate(L, noise, site_steps, repeats=REPEATS) -> float:
    steps = max(5, int(site_steps / (L * L)))
    cfg = _config(L, 1, noise, steps)
    tissue = realise_tissue(cfg.tissue, member_rng(1, 0))
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        reference.integrate(tissue, cfg.alpha_schedule, steps, 0.1, cfg.cell, cfg.control, cfg.tissue.D,
                            sigma=cfg.noise.sigma, noise_key=7)
        best = max(best, steps * L * L / (time.perf_counter() - t0))
    return best


def _generator_ns(L: int = 64, fields: int = 2000) -> float:
    """CPU ns per Gaussian sample of the kernels' generator alone (whole 64 x 64 fields, one thread)."""
    from .kernels.rng import STREAM_PROCESS, fill_field

    out = np.empty(L * L)
    key, stream = np.uint64(1), np.uint64(STREAM_PROCESS)
    fill_field(out, key, stream, np.uint64(0), 0, 1)
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.process_time()
        for k in range(fields):
            fill_field(out, key, stream, np.uint64(k), 0, 1)
        best = min(best, (time.process_time() - t0) / (fields * L * L) * 1e9)
    return best


def numpy_normal_ns(n: int = 1 << 20, repeats: int = REPEATS) -> float:
    """Wall ns per sample of NumPy's own Gaussian sampler (``Generator.standard_normal`` into a
    preallocated array, one thread; best of ``repeats``). Not a figure of this package: a calibration
    of the machine by code that is the same everywhere, so that rates measured on two machines can be
    compared (about 10 ns on the machine the rate targets were set for; BENCHMARKS.md lists the
    machines measured)."""
    rng = np.random.default_rng(0)
    out = np.empty(n)
    rng.standard_normal(out=out)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(8):
            rng.standard_normal(out=out)
        best = min(best, (time.perf_counter() - t0) / (8 * n) * 1e9)
    return best


#: Sites per block of the arithmetic-bound probe: 6 arrays of 512 doubles (24 kB) stay in L1.
BOUND_SITES = 512


def arithmetic_bound(threads: int, site_steps: float = 2e8, repeats: int = REPEATS) -> float:
    """Site-steps per second of :func:`myometrium.kernels.bound.advance_cells` on ``threads``
    threads (one block of BOUND_SITES sites each): the lattice site-step's floating-point work alone,
    states in registers. Best of ``repeats``."""
    from .kernels import bound

    cfg = _config(64, 1, False, 1)
    prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, cfg.integration.dt,
                      cfg.integration.vmax)
    alpha = cfg.control.alpha
    S = np.zeros((threads, 6, BOUND_SITES))
    S[:, 0] = 0.05
    S[:, 4] = cfg.cell.Cr
    S[:, 5, ::2] = cfg.control.gamma  # half the sites controlled
    steps = max(10, int(site_steps / (threads * BOUND_SITES)))
    bound.advance_cells(S.copy(), alpha, prm, 1)  # compile
    saved = numba.get_num_threads()
    numba.set_num_threads(min(threads, saved))
    try:
        best = 0.0
        for _ in range(repeats):
            W = S.copy()
            t0 = time.perf_counter()
            bound.advance_cells(W, alpha, prm, steps)
            best = max(best, steps * threads * BOUND_SITES / (time.perf_counter() - t0))
    finally:
        numba.set_num_threads(saved)
    return best


def machine() -> dict:
    info = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "numba": numba.__version__,
        "numpy": np.__version__,
        # "512": kernels compiled for 512-bit vectors (myometrium._codegen); "default": LLVM's choice
        "simd_width": _codegen.state,
    }
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


#: The timings of a bench run are taken in ROUNDS rounds: each round times every case, every point
#: of the scaling series and every breakdown entry once, in that order, and each rate is the best
#: over the rounds. On a shared VM the rates drift in phases of a minute or more (the same
#: configuration measured 1.29e8, 1.69e8 and 1.29e8 in one run, BENCHMARKS.md), so repeats taken
#: back to back fall in one phase; repeats a round apart (~30-40 s) sample several. The per-round
#: rates and their medians are reported beside the bests.
ROUNDS = 3


def _jobs(quick: bool) -> list[tuple[str, str, object]]:
    """(group, key, zero-argument timing) for one round: each timing returns one rate."""
    eng_ss = 2e7 if quick else 1e8
    ref_ss = 2e5 if quick else 1e6
    jobs = []
    for name, L, members, noise in CASES:
        jobs.append(("engine", name, lambda L=L, m=members, n=noise: _engine_rate(L, m, n, eng_ss,
                                                                                   repeats=1)))
        jobs.append(("reference", name, lambda L=L, n=noise: _reference_rate(L, n, ref_ss, repeats=1)))
    for L in SCALING:
        jobs.append(("scaling", str(L), lambda L=L: _engine_rate(L, _scaling_members(L), False, eng_ss,
                                                                 repeats=1)))
    breakdown = {
        "batch16_L64_deterministic": {},
        "no_stencil_D0": {"D": 0.0},
        "with_noise": {"noise": True},
        "no_window_sums": {"window": False},
        "with_rolling_power_observer": {
            "observers": [lambda: RollingPower(window=4096, step=512)]},
        "four_pass_kernel": {"backend": "members"},  # the plain kernel, the sweep's oracle
        "four_pass_kernel_with_noise": {"noise": True, "backend": "members"},
    }
    for key, kw in breakdown.items():
        kw = dict(kw)
        noise = kw.pop("noise", False)
        jobs.append(("breakdown", key, lambda n=noise, kw=kw: _engine_rate(64, 16, n, eng_ss,
                                                                           repeats=1, **kw)))
    return jobs


def _paper_trajectory_s() -> float:
    """Wall time of one PAPER_STEPS-step L = 64 run of one member (deterministic), as a user runs it."""
    cfg = _config(64, 1, False, PAPER_STEPS)
    t0 = time.perf_counter()
    simulate(cfg)
    return time.perf_counter() - t0


def _targets(measured: dict) -> dict:
    """Each target of TARGETS with the value measured and whether it is met (None: not measured)."""
    out = {}
    for key, (bound, op) in TARGETS.items():
        v = measured.get(key)
        met = None if v is None else (v >= bound if op == ">=" else v <= bound)
        out[key] = {"target": bound, "op": op, "measured": v, "met": met}
    return out


def run_benchmarks(quick: bool = False, rounds: int = ROUNDS, progress: bool = False) -> dict:
    """All cases, the L-scaling series and a breakdown of where the time goes, timed in ``rounds``
    interleaved rounds (see :data:`ROUNDS`); ``progress`` shows a progress bar on stderr."""
    if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
        raise ParameterError("rounds", "an integer >= 1", rounds)
    t_start = time.perf_counter()
    simulate(_config(8, 2, True, 20))  # compile outside the timings
    simulate(_config(128, 1, True, 20))
    for L in FIXED_L:  # the copies of the sweep kernels compiled for these L (kernels.sweep.FIXED_L):
        simulate(_config(L, 2, True, 20))  # whole members,
        simulate(_config(L, 1, True, 20))  # one member (in bands where L >= backends.ROWS_MIN_L)
    jobs = _jobs(quick)
    rates = {(g, k): [] for g, k, _ in jobs}
    order = []  # (group, key, rate) of every timing, in time order
    bar = _Bar("bench timings", rounds * len(jobs) + (0 if quick else 1), 0, progress)
    try:
        for _ in range(rounds):
            for g, k, job in jobs:
                rate = job()
                rates[(g, k)].append(rate)
                order.append((g, k, rate))
                bar.advance()
        traj = None if quick else _paper_trajectory_s()
        bar.advance()
    finally:
        bar.close()
    best = {gk: max(v) for gk, v in rates.items()}
    cases = []
    for name, L, members, noise in CASES:
        e, r = rates[("engine", name)], rates[("reference", name)]
        cases.append({
            "name": name, "L": L, "members": members, "noise": noise,
            "engine_site_steps_per_s": max(e), "reference_site_steps_per_s": max(r),
            "ratio": max(e) / max(r),
            "engine_rates_by_round": e, "reference_rates_by_round": r,
            # the ratio of each round's two timings, taken seconds apart, and its median
            "ratio_median_of_rounds": statistics.median(a / b for a, b in zip(e, r)),
        })
    scaling = [{"L": L, "members": _scaling_members(L),
                "engine_site_steps_per_s": best[("scaling", str(L))],
                "rates_by_round": rates[("scaling", str(L))]} for L in SCALING]
    breakdown = {k: best[(g, k)] for g, k in best if g == "breakdown"}
    rate16 = cases[2]["engine_site_steps_per_s"]
    # the same configuration (L = 64, batch 16, deterministic) is timed three times a round: as a
    # case, in the scaling series and as the breakdown's base. Their spread over the run is the
    # machine's drift (up to 1.3x within one run on a shared VM), to read beside any
    # single rate
    same_keys = {("engine", "L64_batch16"): "case", ("scaling", "64"): "scaling_series",
                 ("breakdown", "batch16_L64_deterministic"): "breakdown"}
    same = {name: best[gk] for gk, name in same_keys.items()}
    in_order = [rate for g, k, rate in order if (g, k) in same_keys]
    scaling_rates = [pt["engine_site_steps_per_s"] for pt in scaling]
    spread_L = max(scaling_rates) / min(scaling_rates)
    targets = _targets({
        "batch16_deterministic_site_steps_per_s": rate16,
        "batch16_deterministic_ratio": cases[2]["ratio"],
        "batch16_noise_site_steps_per_s": cases[3]["engine_site_steps_per_s"],
        "batch16_noise_ratio": cases[3]["ratio"],
        "cost_per_site_step_max_over_min_L32_512": spread_L,
        "paper_trajectory_s": traj,
    })
    nthreads = numba.get_num_threads()
    bound1 = arithmetic_bound(1)
    bound_all = arithmetic_bound(nthreads) if nthreads > 1 else bound1
    return {
        "cases": cases,
        "scaling": scaling,
        "breakdown_site_steps_per_s": breakdown,
        "rounds": rounds,
        "noise_generator_ns_per_sample": _generator_ns(),
        # NumPy's generator: a calibration of the machine by code that is not this package's
        "numpy_normal_ns_per_sample": numpy_normal_ns(),
        # the lattice site-step's floating-point work alone (kernels/bound.py), measured in this run:
        # the machine's arithmetic rate now; the engine's batch-16 rate as a fraction of it
        "arithmetic_bound_site_steps_per_s": {"1_thread": bound1, f"{nthreads}_threads": bound_all},
        "batch16_fraction_of_arithmetic_bound": rate16 / bound_all,
        "batch16_same_configuration_rates": same,
        "batch16_rates_in_time_order": in_order,
        "batch16_median_in_run": statistics.median(in_order),
        "batch16_spread_within_run": max(in_order) / min(in_order),
        # the paper's trajectory timed as one run (None with --quick), and estimated from the rates
        "paper_trajectory_s": traj,
        "paper_trajectory_s_estimate": PAPER_STEPS * 64 * 64 / cases[0]["engine_site_steps_per_s"],
        "batch16_paper_trajectory_s_per_member": PAPER_STEPS * 64 * 64 / rate16,
        "scaling_max_over_min": spread_L,
        "targets": targets,
        "bench_wall_s": time.perf_counter() - t_start,
        "machine": machine(),
        "load_average": list(os.getloadavg()),
    }
