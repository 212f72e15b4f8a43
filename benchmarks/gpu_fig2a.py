"""Fig. 2a's paper-scale searches on the GPU, timed: the realisations of one (D, n_c) in lockstep.

For each (D, n_c) given, the M realisations (paper: L = 64, T = 327,680 steps, 10 realisations)
run :func:`myometrium.experiments.phase_boundary.realisations_task` (what ``reproduce --device
cuda`` runs for Fig. 2a): alpha_lin of each realisation first, on the host's CPU cores (a process
pool), then every round of their alpha_c searches and f_o grids as one simulate call on
``--backend`` (cuda). Reports per (D, n_c) the wall time of both parts, the site-steps, the rate,
alpha_c, alpha_lin and alpha_50 of each realisation, and the extrapolation to the 27 (D, n_c) of
the paper's grid. Results are written to ``--out`` (JSON) after every (D, n_c).

    python benchmarks/gpu_fig2a.py --out fig2a.json [--cells 1.0:0.7,0.5:0.3] [--profile paper]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np


def _lin(a):
    from myometrium.experiments.bistable import linear_task

    return float(linear_task(a)["alpha_lin"])


def main() -> None:
    from myometrium.experiments.base import Profile
    from myometrium.experiments.phase_boundary import _task_args, realisations_task, scale

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--cells", default="1.0:0.7", help="comma-separated D:n_c pairs")
    ap.add_argument("--backend", default="cuda")
    ap.add_argument("--max-members", type=int, default=256)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="processes for alpha_lin")
    args = ap.parse_args()
    sc = scale(Profile(args.profile))
    out = {"profile": args.profile, "L": sc.L, "M": sc.M, "steps": sc.steps, "backend": args.backend, "cells": []}
    for cell in args.cells.split(","):
        D, nc = (float(x) for x in cell.split(":"))
        t0 = time.perf_counter()
        lin_args = [{"L": sc.L, "D": D, "nc": nc, "m": m, "seed": sc.seed, "alpha_max": sc.alpha_max,
                     "tol_lin": sc.tol_lin} for m in range(sc.M)]
        with ProcessPoolExecutor(max_workers=min(args.workers, sc.M)) as ex:
            lin = list(ex.map(_lin, lin_args))
        t_lin = time.perf_counter() - t0
        a = _task_args(sc, D, nc, 0)
        a.pop("m")
        a.update(ms=list(range(sc.M)), alpha_lin=lin, backend=args.backend, max_members=args.max_members)
        t0 = time.perf_counter()
        ds = realisations_task(a)
        t_sim = time.perf_counter() - t0
        steps = float(ds["site_steps"].sum())
        out["cells"].append({
            "D": D, "nc": nc, "alpha_lin_wall_s": t_lin, "search_wall_s": t_sim, "site_steps": steps,
            "site_steps_per_s": steps / t_sim, "alpha_lin": lin, "alpha_c": ds["alpha_c"].values.tolist(),
            "alpha_50": ds["alpha_50"].values.tolist(),
        })
        walls = [c["alpha_lin_wall_s"] + c["search_wall_s"] for c in out["cells"]]
        out["fig2a_27_cells_estimate_s"] = float(np.mean(walls)) * 27
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
        print(json.dumps(out["cells"][-1]), flush=True)


if __name__ == "__main__":
    main()
