"""The cost of closing the loop: the closed-loop ensemble beside the open-loop ensemble of Fig. 5.

Both ensembles are run the way the experiments run them -- one task per member, one member per
``simulate`` call (:func:`myometrium.experiments.ews.run_trajectory` for Fig. 5,
:func:`myometrium.experiments.closed_loop.run_member` for Fig. CL1) -- on the same members of the
same configuration: the SI's transition ramp (alpha_c + 0.2 -> alpha_c over ``n_ramp`` steps after
``n_burn``), sigma = 0.05, sigma_V = 0.1, N_win and Delta of the SI. The open member streams the
Fig. 5 metrics (:class:`~myometrium.analysis.ews.RollingEWS`); the closed member runs the same
observer inside the sentinel controller (tau_K, pulses, alpha set every Delta) and, with
``combined``, inside the combined-sentinel controller (spatial statistics, 14 tau_K, the score).
Members are interleaved (open, closed, [combined], then the next member in the reverse order), so
a drift of the machine's speed loads both sides alike. The ratio is total closed wall time over
total open wall time; the target is at most 1.3. On a machine shared with other work the ratio of
the process CPU times (all threads; ``ratio_cpu``) is the steadier measure, and both are reported.

``python benchmarks/closed_loop_ensemble.py`` or ``myometrium bench --closed-loop``.

References
----------
Ferro, Somazzi & Sornette, Fig. 5 (the open-loop ensemble), Sec. 4 (the closed loop).
"""

from __future__ import annotations

import dataclasses
import os
import time

__all__ = ["TARGET_RATIO", "run_closed_loop_bench"]

#: closed-loop ensemble wall time over the open-loop ensemble's, at most
TARGET_RATIO = 1.3


def run_closed_loop_bench(members: int = 4, L: int = 64, n_burn: int = 2_000, n_ramp: int = 40_000,
                          window: int = 4_096, stride: int = 512, alpha_c: float = 0.1, nc: float = 0.7,
                          combined: bool = True, progress: bool = False) -> dict:
    """Time ``members`` members open (Fig. 5 task) and closed (Fig. CL1 task), interleaved.

    Returns a dict: per-member wall times ``open_s``, ``closed_s`` (and ``combined_s``), their
    totals, ``ratio`` (closed / open), ``ratio_combined``, ``target``, the load average before and
    after, and the configuration."""
    from .analysis.combined import FEATURES, CombinedModel
    from .analysis.combined_sentinel import CombinedParams, CombinedSentinelController
    from .analysis.ews import Preprocessing, RollingEWS
    from .analysis.sentinel import SentinelController, SentinelParams
    from .engine import simulate
    from .errors import ParameterError
    from .experiments.closed_loop import MemberArgs, run_member
    from .experiments.ews import TrajectoryArgs, run_trajectory
    from .params import BurnInRamp, IntegrationParams, NoiseParams, SimulationConfig, TissueParams

    if isinstance(members, bool) or not isinstance(members, int) or members < 1:
        raise ParameterError("members", "an integer >= 1", members)
    dt = 0.1
    a0, a1 = round(alpha_c + 0.2, 12), round(alpha_c, 12)
    sched = BurnInRamp(alpha_start=a0, alpha_stop=a1, t_burn=n_burn * dt, t_ramp=n_ramp * dt)
    steps = n_burn + n_ramp
    steps_c = steps  # the same steps on both sides (the last decision falls on the last multiple of Delta)
    sp = SentinelParams(window=window, ews_stride=stride, stride=stride, refractory=window * dt,
                        width=stride * dt, kappa=0.05 / (stride * dt))
    seed = 5_000
    load0 = os.getloadavg()

    def open_(k):
        run_trajectory(TrajectoryArgs(L=L, D=1.0, nc=nc, alpha_start=a0, alpha_stop=a1, dt=dt, n_burn=n_burn,
                                      n_ramp=n_ramp, window=window, stride=stride, sigma=0.05, sigma_obs=0.1,
                                      prep=Preprocessing(), seed=seed, member=k))

    def closed(k):
        run_member(MemberArgs(L=L, D=1.0, nc=nc, schedule=sched, steps=steps_c, dt=dt, sigma=0.05,
                              sigma_obs=0.1, sentinel=sp, p_osc=0.03, settle=n_burn, seed=seed, member=k))

    n = len(FEATURES)
    model = CombinedModel(features=FEATURES, mean=(0.0,) * n, scale=(1.0,) * n, coef=(1.0 / n,) * n,
                          intercept=0.0)
    cfg = SimulationConfig(tissue=TissueParams(L=L, D=1.0, nc=nc), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                           integration=IntegrationParams(dt=dt, steps=steps_c, equilibration=0),
                           schedule=sched, seed=seed, members=1)

    def combined_(k):
        simulate(cfg, member_ids=[k], controller=CombinedSentinelController(CombinedParams(model=model, sentinel=sp)))

    # the first use of the kernels, the observers' window kernels included, compiles them: a small run
    # of every case first, not timed
    wcfg = SimulationConfig(tissue=TissueParams(L=L, nc=nc), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                            integration=IntegrationParams(dt=dt, steps=4 * stride, equilibration=0),
                            schedule=sched, seed=seed, members=1)
    wsp = dataclasses.replace(sp, window=2 * stride // 4, ews_stride=stride // 4, stride=stride // 4)
    simulate(wcfg, observers=[RollingEWS(window=wsp.window, stride=wsp.ews_stride, schedules=sched)])
    simulate(wcfg, controller=SentinelController(wsp))
    if combined:
        simulate(wcfg, controller=CombinedSentinelController(CombinedParams(model=model, sentinel=wsp)))
    cases = {"open": open_, "closed": closed}
    if combined:
        cases["combined"] = combined_
    times = {c: [0.0] * members for c in cases}
    cpu = {c: [0.0] * members for c in cases}
    t_all = time.perf_counter()
    for k in range(members):
        order = list(cases) if k % 2 == 0 else list(cases)[::-1]
        for c in order:
            t0, c0 = time.perf_counter(), time.process_time()
            cases[c](k)
            times[c][k] = time.perf_counter() - t0
            cpu[c][k] = time.process_time() - c0
            if progress:
                print(f"member {k} {c}: {times[c][k]:.1f} s wall, {cpu[c][k]:.1f} s CPU", flush=True)
    res = {
        "L": L, "members": members, "steps_open": steps, "steps_closed": steps_c, "window": window,
        "stride": stride, "batch": 1, "open_s": times["open"], "closed_s": times["closed"],
        "open_total_s": sum(times["open"]), "closed_total_s": sum(times["closed"]),
        "ratio": sum(times["closed"]) / sum(times["open"]), "target": TARGET_RATIO,
        "open_cpu_s": cpu["open"], "closed_cpu_s": cpu["closed"],
        "ratio_cpu": sum(cpu["closed"]) / sum(cpu["open"]),
        "load_before": list(load0), "load_after": list(os.getloadavg()),
        "bench_wall_s": time.perf_counter() - t_all,
    }
    res["met"] = res["ratio"] <= TARGET_RATIO
    if combined:
        res["combined_s"] = times["combined"]
        res["combined_total_s"] = sum(times["combined"])
        res["ratio_combined"] = res["combined_total_s"] / res["open_total_s"]
        res["combined_cpu_s"] = cpu["combined"]
        res["ratio_combined_cpu"] = sum(cpu["combined"]) / sum(cpu["open"])
    return res
