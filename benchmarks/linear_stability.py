"""alpha_lin by linear stability: one L = 64 realisation, and the Fig. 2a grid (paper profile).

Usage: python benchmarks/linear_stability.py [--M M] [--workers W] [--out DIR]

Prints the computation time of alpha_lin for three L = 64 realisations (D = 1, n_c = 0.7; start-up
and the first import aside) and the wall time of the paper-profile Fig. 2a grid (3 D x 9 n_c x M
realisations) through the local process pool, with the time extrapolated to M = 10 when M < 10.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from myometrium.analysis.linear_stability import linear_critical_gain
from myometrium.experiments.base import Profile, RunContext
from myometrium.experiments.bistable import linear_sweep
from myometrium.params import TissueParams
from myometrium.tissue import member_rng, realise_tissue


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--M", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--skip-single", action="store_true")
    args = ap.parse_args()
    if not args.skip_single:
        for m in range(3):
            t = realise_tissue(TissueParams(L=64, D=1.0, nc=0.7), member_rng(20260101, m))
            t0, c0 = time.perf_counter(), time.process_time()
            r = linear_critical_gain(t, 1.0)
            print(f"L=64 D=1 nc=0.7 m={m}: alpha_lin={r.alpha_lin:.6f} ({r.crossing}, omega={r.omega:.4f}) "
                  f"in {time.perf_counter() - t0:.2f} s wall, {time.process_time() - c0:.2f} s CPU, {r.solves} shift-invert solves, {r.restarts} restarts",
                  flush=True)
    out = args.out or Path(tempfile.mkdtemp(prefix="alpha-lin-"))
    ctx = RunContext(out=out, workers=args.workers, executor="local", progress=False)
    t0 = time.perf_counter()
    ds = linear_sweep(Profile("paper"), ctx, M=args.M)
    wall = time.perf_counter() - t0
    n = ds["alpha_lin"].size
    print(f"Fig. 2a grid by linear stability: {n} realisations in {wall:.1f} s on {args.workers} workers "
          f"(sum of per-task times {float(ds['lin_wall_s'].sum()):.1f} s)")
    if args.M < 10:
        print(f"extrapolated to M = 10 ({3 * 9 * 10} realisations): {wall * 10 / args.M:.0f} s")
    print(ds["alpha_lin"].mean("realisation").to_pandas().round(4))


if __name__ == "__main__":
    main()
