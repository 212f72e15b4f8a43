"""Four-pass kernels vs the wavefront kernels, side by side in one run, for L = 32 .. 512.

Usage::

    python benchmarks/bench_fused.py [--threads N] [--members B] [--noise] [--repeats R]
                                     [--site-steps S] [--sizes 32,64,...] [--json]

NUMBA_NUM_THREADS is set to N (default 1) before numba is imported. With B >= N (default B = 1)
the batch is advanced by ``backend="members"`` and ``backend="fused"`` (one member per thread);
with B < N by ``"rows"`` and ``"fused-rows"`` (the rows of each member split across N threads),
the layouts ``backend="auto"`` picks in these cases. Runs of the two backends alternate
(A B A B ...), so a change in the load of a shared machine hits both alike. Reported per L and
backend: the best wall rate (site-steps/s) and the smallest CPU time per site-step
(``time.process_time``, all threads of this process), with the 1-minute load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--members", type=int, default=1)
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--site-steps", type=float, default=2.0e7, help="per timed run")
    ap.add_argument("--sizes", type=str, default="32,64,128,256,512")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    os.environ["NUMBA_NUM_THREADS"] = str(args.threads)

    import time

    from myometrium.engine import simulate
    from myometrium.params import (
        ControlParams,
        IntegrationParams,
        NoiseParams,
        SimulationConfig,
        TissueParams,
    )

    pair = ("members", "fused") if args.members >= args.threads else ("rows", "fused-rows")

    def cfg(L, steps):
        return SimulationConfig(
            tissue=TissueParams(L=L, D=1.0, nc=0.7),
            control=ControlParams(alpha=0.3),
            noise=NoiseParams(sigma=0.05 if args.noise else 0.0),
            integration=IntegrationParams(dt=0.1, steps=steps),
            members=args.members,
            seed=1,
        )

    for be in pair:  # compile (or load from cache) outside the timings
        simulate(cfg(8, 4), backend=be)
    cases = []
    for L in [int(s) for s in args.sizes.split(",")]:
        steps = max(20, int(args.site_steps / (L * L * args.members)))
        c = cfg(L, steps)
        res = {be: {"wall": [], "cpu": []} for be in pair}
        for _ in range(args.repeats):
            for be in pair:
                w0, c0 = time.perf_counter(), time.process_time()
                simulate(c, backend=be)
                res[be]["wall"].append(time.perf_counter() - w0)
                res[be]["cpu"].append(time.process_time() - c0)
        n = steps * L * L * args.members
        row = {"L": L, "steps": steps, "load1": os.getloadavg()[0]}
        for be in pair:
            row[f"{be}_site_steps_per_s"] = n / min(res[be]["wall"])
            row[f"{be}_cpu_ns_per_site_step"] = 1e9 * min(res[be]["cpu"]) / n
        row["speedup_wall"] = row[f"{pair[1]}_site_steps_per_s"] / row[f"{pair[0]}_site_steps_per_s"]
        row["speedup_cpu"] = row[f"{pair[0]}_cpu_ns_per_site_step"] / row[f"{pair[1]}_cpu_ns_per_site_step"]
        cases.append(row)
        if not args.json:
            print(f"L={L:4d} steps={steps:6d} load={row['load1']:5.1f} | "
                  + " | ".join(f"{be}: {row[f'{be}_site_steps_per_s']:.3g}/s "
                               f"{row[f'{be}_cpu_ns_per_site_step']:.1f} ns cpu" for be in pair)
                  + f" | x{row['speedup_wall']:.2f} wall, x{row['speedup_cpu']:.2f} cpu", flush=True)
    out = {"threads": args.threads, "members": args.members, "noise": args.noise, "backends": list(pair), "cases": cases,
           "cpu_count": os.cpu_count()}
    if args.json:
        print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
