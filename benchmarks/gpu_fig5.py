"""Fig. 5's paper-scale EWS ensemble on the GPU, timed: every (n_c, class) as one batch of members.

For each n_c of the paper's setup (9 values) and each class (transition, null), the N = 100
trajectories (L = 64, 2,000 burn-in + 40,000 ramp steps, sigma = 0.05, sigma_V = 0.1, rolling
windows 4,096 / 512) run as one batch (:func:`myometrium.experiments.ews.run_batch`, what
``reproduce --device cuda`` runs) on ``backend="cuda"`` (a member's bits do not depend on its
batch). alpha_c is taken as one value for every n_c (``--alpha-c``): the
ramps' position does not change the cost. Member 0 of the first batch is compared with the task
function :func:`myometrium.experiments.ews.run_trajectory` on the CPU. Results are written to
``--out`` (JSON) after every batch, so a run cut short by its time limit still reports.

    python benchmarks/gpu_fig5.py --out fig5.json [--members 100] [--ncs 0.1,0.2,...]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from myometrium.experiments.base import Profile
from myometrium.experiments.ews import (
    CLASSES,
    OFFSETS,
    BatchArgs,
    TrajectoryArgs,
    _seed,
    run_batch,
    run_trajectory,
    setup_for,
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--members", type=int, default=None, help="default: the setup's (paper: 100)")
    ap.add_argument("--ncs", default=None, help="comma-separated subset of the paper's n_c")
    ap.add_argument("--alpha-c", type=float, default=0.5)
    ap.add_argument("--backend", default="cuda")
    ap.add_argument("--profile", default="paper", help="the EWS setup of a profile (tiny: a smoke test)")
    args = ap.parse_args()
    setup = setup_for(Profile(args.profile))
    if args.members is None:
        args.members = setup.members
    ncs = setup.ncs if args.ncs is None else tuple(float(x) for x in args.ncs.split(","))
    rec = {"setup": {"L": setup.L, "steps": setup.steps, "members": args.members, "ncs": list(ncs),
                     "window": setup.window, "stride": setup.stride}, "backend": args.backend,
           "batches": []}
    t_all = time.perf_counter()
    for nc in ncs:
        for cls in CLASSES:
            a0, a1 = OFFSETS[cls]
            traj = TrajectoryArgs(
                L=setup.L, D=setup.D, nc=nc, alpha_start=round(args.alpha_c + a0, 12),
                alpha_stop=round(args.alpha_c + a1, 12), dt=setup.dt, n_burn=setup.n_burn,
                n_ramp=setup.n_ramp, window=setup.window, stride=setup.stride, sigma=setup.sigma,
                sigma_obs=setup.sigma_obs, prep=setup.prep, seed=_seed(nc, cls), member=0, cls=cls)
            t0 = time.perf_counter()
            ds = run_batch(BatchArgs(traj, tuple(range(args.members)), args.backend))
            b = {"nc": nc, "cls": cls, "wall_s": time.perf_counter() - t0,
                 "simulate_wall_s": float(ds.attrs["sim_wall_s"]),
                 "ews_metric_wall_s": float(ds.attrs["ews_metric_wall_s"]),
                 "site_steps": int(ds.attrs["site_steps"])}
            if not rec["batches"]:  # member 0 against the task function on the CPU
                one = run_trajectory(traj)
                x = ds["ews"].isel(member=0).values
                y = one["ews"].isel(member=0).transpose(*ds["ews"].isel(member=0).dims).values
                ok = np.isfinite(x) & np.isfinite(y)
                b["member0_vs_cpu_max_abs_diff"] = float(np.max(np.abs(x[ok] - y[ok]))) if ok.any() else None
                b["member0_vs_cpu_max_rel_diff"] = (float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(np.abs(y[ok]), 1e-300)))
                                                    if ok.any() else None)
                b["member0_cpu_wall_s"] = float(one.attrs["sim_wall_s"])
            rec["batches"].append(b)
            rec["total_wall_s"] = time.perf_counter() - t_all
            with open(args.out, "w") as fh:
                json.dump(rec, fh, indent=1)
            print(json.dumps(b), flush=True)
    rec["complete"] = True
    with open(args.out, "w") as fh:
        json.dump(rec, fh, indent=1)
    print(f"Fig. 5 ensemble ({len(ncs)} n_c x 2 classes x {args.members}): {rec['total_wall_s']:.1f} s")


if __name__ == "__main__":
    main()
