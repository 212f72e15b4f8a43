"""Cost of closing the sentinel's loop at the ensemble level: the closed-loop ensemble (Fig. CL1's
tasks) beside the open-loop ensemble of Fig. 5 (its tasks), one run, interleaved member by member.

    python benchmarks/closed_loop_ensemble.py [--members 4] [--L 64] [--n-burn 2000] [--n-ramp 40000]
                                              [--no-combined] [--json]

Defaults: the SI's per-trajectory scale (L = 64, 42,000 steps, N_win = 4,096, Delta = 512), one
member per run as both experiments batch them. Prints each member's wall times and the ratio of
the totals, closed / open (target <= 1.3), and the combined-sentinel controller's ratio. Also
``myometrium bench --closed-loop``. See :mod:`myometrium.bench_closed_loop`.
"""

from __future__ import annotations

import argparse
import json


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=4)
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--n-burn", type=int, default=2000)
    ap.add_argument("--n-ramp", type=int, default=40000)
    ap.add_argument("--window", type=int, default=4096)
    ap.add_argument("--stride", type=int, default=512)
    ap.add_argument("--no-combined", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    from myometrium.bench_closed_loop import run_closed_loop_bench

    res = run_closed_loop_bench(members=a.members, L=a.L, n_burn=a.n_burn, n_ramp=a.n_ramp, window=a.window,
                                stride=a.stride, combined=not a.no_combined, progress=not a.json)
    if a.json:
        print(json.dumps(res))
        return
    print(f"L={res['L']}, {res['members']} members, {res['steps_open']} steps, batch 1: open {res['open_total_s']:.1f} s, "
          f"closed {res['closed_total_s']:.1f} s, ratio {res['ratio']:.3f} (target <= {res['target']})")
    print(f"CPU time (all threads): open {sum(res['open_cpu_s']):.1f} s, closed {sum(res['closed_cpu_s']):.1f} s, "
          f"ratio {res['ratio_cpu']:.3f}")
    if "ratio_combined" in res:
        print(f"combined-sentinel controller {res['combined_total_s']:.1f} s, ratio {res['ratio_combined']:.3f}")
    print(f"load average before {res['load_before']}, after {res['load_after']}")


if __name__ == "__main__":
    main()
