"""Cost of closing the sentinel's loop: one Fig. 5 trajectory open (RollingEWS) against closed
(SentinelController), interleaved in one process.

    python benchmarks/closed_loop_cost.py [--L 64] [--n-burn 2000] [--n-ramp 40000] [--rounds 2]

Both runs are the same member of the same configuration (the SI's transition ramp, sigma = 0.05,
sigma_V = 0.1, N_win = 4,096, Delta = 512 at the defaults): the open one streams the Fig. 5
metrics with :class:`myometrium.analysis.ews.RollingEWS`, the closed one runs the same observer
inside :class:`myometrium.analysis.sentinel.SentinelController`, which also updates tau_K and
sets alpha every 512 steps. Prints the wall times per round and the median ratio closed / open
(the target: at most 1.3). The first round compiles if the kernels are not cached.
"""

from __future__ import annotations

import argparse
import statistics
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--n-burn", type=int, default=2000)
    ap.add_argument("--n-ramp", type=int, default=40000)
    ap.add_argument("--window", type=int, default=4096)
    ap.add_argument("--stride", type=int, default=512)
    ap.add_argument("--rounds", type=int, default=2)
    a = ap.parse_args()

    from myometrium.analysis.ews import RollingEWS
    from myometrium.analysis.sentinel import SentinelController, SentinelParams
    from myometrium.engine import simulate
    from myometrium.params import (
        BurnInRamp,
        IntegrationParams,
        NoiseParams,
        SimulationConfig,
        TissueParams,
    )

    sched = BurnInRamp(alpha_start=0.6, alpha_stop=0.4, t_burn=a.n_burn * 0.1, t_ramp=a.n_ramp * 0.1)
    cfg = SimulationConfig(tissue=TissueParams(L=a.L, D=1.0, nc=0.7), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                           integration=IntegrationParams(steps=a.n_burn + a.n_ramp, equilibration=0),
                           schedule=sched, members=1, seed=5)
    sp = SentinelParams(window=a.window, ews_stride=a.stride, stride=a.stride,
                        refractory=a.window * 0.1, width=a.stride * 0.1, kappa=0.05 / (a.stride * 0.1))

    def open_():
        simulate(cfg, member_ids=[0], observers=[RollingEWS(window=a.window, stride=a.stride, schedules=sched)])

    def closed():
        simulate(cfg, member_ids=[0], controller=SentinelController(sp))

    simulate(SimulationConfig(tissue=TissueParams(L=8), integration=IntegrationParams(steps=10)))  # load kernels
    ratios = []
    for r in range(a.rounds):
        order = (open_, closed) if r % 2 == 0 else (closed, open_)
        t = {}
        for f in order:
            t0 = time.perf_counter()
            f()
            t[f.__name__] = time.perf_counter() - t0
        ratios.append(t["closed"] / t["open_"])
        print(f"round {r}: open {t['open_']:.1f} s, closed {t['closed']:.1f} s, ratio {ratios[-1]:.3f}", flush=True)
    print(f"median ratio closed / open: {statistics.median(ratios):.3f} over {a.rounds} rounds "
          f"(L={a.L}, {a.n_burn + a.n_ramp} steps)")


if __name__ == "__main__":
    main()
