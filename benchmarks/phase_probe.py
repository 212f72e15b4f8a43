"""Does the engine's rate follow the machine's arithmetic rate?

    python benchmarks/phase_probe.py [--rounds 14] [--steps 1200] [--members 16] [--json]

Alternates, in one process, a batch run of the engine (L = 64, deterministic, both cores) and the
arithmetic-bound probe (``myometrium.bench.arithmetic_bound``: the site-step's floating-point work
with the states in registers, no memory traffic). If the two rates move together, the machine's
drift is in its clock or in the CPU time the VM gets; if the engine moves alone, the drift is on its
memory side (caches shared with whatever else runs on the host's cores, memory bandwidth). Prints
each pair, the correlation of the two series and their coefficients of variation (measured on the
Skylake-SP VM: correlation 0.26, the engine's fast runs with ordinary bound rates).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from myometrium.bench import _config, arithmetic_bound
from myometrium.engine import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=14)
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--members", type=int, default=16)
    ap.add_argument("--json", action="store_true", dest="as_json")
    a = ap.parse_args()
    for name in ("rounds", "steps", "members"):
        if getattr(a, name) < 2:
            ap.error(f"--{name} must be >= 2, got {getattr(a, name)}")  # exit status 2
    L = 64
    cfg = _config(L, a.members, False, a.steps)
    simulate(_config(L, a.members, False, 10))  # compile
    arithmetic_bound(2, site_steps=5e7, repeats=1)
    engine, bound = [], []
    for i in range(a.rounds):
        t0 = time.perf_counter()
        simulate(cfg)
        engine.append(a.steps * L * L * a.members / (time.perf_counter() - t0))
        bound.append(arithmetic_bound(2, site_steps=1.5e8, repeats=1))
        if not a.as_json:
            print(f"{i:3d}  engine {engine[-1]:.3e}  bound {bound[-1]:.3e}  "
                  f"ratio {engine[-1] / bound[-1]:.3f}", flush=True)
    e, b = np.array(engine), np.array(bound)
    res = {"engine_site_steps_per_s": engine, "bound_site_steps_per_s": bound,
           "correlation": float(np.corrcoef(e, b)[0, 1]),
           "engine_cv": float(e.std() / e.mean()), "bound_cv": float(b.std() / b.mean())}
    if a.as_json:
        print(json.dumps(res))
    else:
        print(f"correlation {res['correlation']:.2f}; coefficient of variation: engine "
              f"{res['engine_cv']:.3f}, bound {res['bound_cv']:.3f}")


if __name__ == "__main__":
    main()
