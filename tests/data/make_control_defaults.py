"""Write ``control_defaults.npz``: final states and window sums of short runs on every CPU backend,
made by a version of the engine without the per-site control slots (gain sensitivity, release
time, refractory record; commit 7077fc4).

``tests/test_control_map.py`` runs the same configurations with every control-map option at its
default and asserts the same bits. Run from the repository root (PYTHONPATH=src) only to remake the
file from a code path known to be the reference one.
"""

from pathlib import Path

import numpy as np

from myometrium.engine import simulate
from myometrium.params import (ControlParams, IntegrationParams, NoiseParams, SimulationConfig,
                               TissueParams)

#: name -> (L, backend, sigma, tau, members, steps)
CASES = {
    "sweep_noise": (8, "sweep", 0.05, 0.0, 2, 300),
    "sweep_delay": (8, "sweep", 0.0, 0.5, 2, 300),
    "members_noise": (8, "members", 0.05, 0.0, 2, 300),
    "rows_noise": (8, "sweep-rows", 0.05, 0.0, 1, 300),
    "cells_delay_noise": (1, "cells", 0.05, 0.5, 3, 300),
    "sweep_flat32": (32, "sweep", 0.05, 0.0, 1, 100),
}


def config(L, sigma, tau, members, steps):
    return SimulationConfig(tissue=TissueParams(L=L, nc=0.7, init_amplitude=0.3),
                            control=ControlParams(alpha=0.6, tau=tau),
                            noise=NoiseParams(sigma=sigma),
                            integration=IntegrationParams(steps=steps, equilibration=steps // 3),
                            seed=11, members=members)


def run(name):
    L, backend, sigma, tau, members, steps = CASES[name]
    ds = simulate(config(L, sigma, tau, members, steps), backend=backend)
    return np.stack([ds[v].values for v in ("V", "g", "Vp", "mu", "power", "mu2_mean")])


if __name__ == "__main__":
    out = {name: run(name) for name in CASES}
    np.savez_compressed(Path(__file__).with_name("control_defaults.npz"), **out)
    print("wrote", {k: v.shape for k, v in out.items()})
