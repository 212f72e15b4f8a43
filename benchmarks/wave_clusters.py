"""Cost of Fig. 2d's streaming wave-cluster labelling: the compiled labeller against the scipy one.

    python benchmarks/wave_clusters.py [--L 64] [--frames 2000] [--steps 20000] [--rounds 2]

1. A realistic activity field: ``--frames`` frames of V recorded (after ``--burn`` steps) from one
   noisy run near the phase boundary, the configuration of a Fig. 2d task
   (:func:`myometrium.experiments.noise.cluster_task`: D = 1, sigma = 0.05, realisation 0 of the
   phase boundary's seed, realisation ``--member``, n_c and alpha given by ``--nc`` and
   ``--alpha``). The defaults, n_c = 0.7, alpha = 0.171 (the mean alpha_lin of realisations 0-2
   at L = 64, 0.161 (BENCHMARKS.md), plus 0.01): realisation 0 (alpha_lin 0.186) still
   oscillates there, dense activity; realisation 2 (alpha_lin 0.137) is past its own boundary,
   sparse noise-driven avalanches.
2. Frames per second of the observer's per-frame work (running-mean amplitude, 5 thresholds,
   neighbour condition, labelling) fed the recorded frames in engine-sized chunks, for both
   labellers, checked to give the same Dataset; and of the bare labellers on the binary volume of
   threshold 0.05 (no amplitude).
3. One Fig. 2d-like task, ``--steps`` steps with T_eq = ``--eq`` (default 4,000 steps, the quick
   profile's: 2 T_m, so that the running mean has forgotten its start): the simulation alone, with an
   observer that is fed V every step and does nothing (the engine's share: recording, hand-over),
   with the compiled observer, with the scipy observer, interleaved in ``--rounds`` rounds; prints
   the times and the ratios to the simulation alone. ``--threads`` Numba threads (default 1, as
   the local pool's workers run the Fig. 2d tasks).
Every timing is given as wall time and as the process's CPU time (``time.process_time``, all
threads): on a shared, loaded machine the wall time counts the time the process waited for a core.
The first round compiles if the kernels are not cached (the compiled labeller is warmed first).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

THRESHOLDS = (0.03, 0.04, 0.05, 0.06, 0.08)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--nc", type=float, default=0.7)
    ap.add_argument("--alpha", type=float, default=0.171)
    ap.add_argument("--member", type=int, default=0, help="realisation (tissue and noise stream)")
    ap.add_argument("--burn", type=int, default=4000)
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--chunk", type=int, default=1024, help="frames per observer update (the engine's chunk)")
    ap.add_argument("--steps", type=int, default=12000)
    ap.add_argument("--eq", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()

    import numba

    numba.set_num_threads(a.threads)

    from myometrium.analysis.wave_clusters import (
        CompiledClusterLabeller,
        StreamingClusterLabeller,
        WaveClusterObserver,
        activity_volume,
    )
    from myometrium.engine import simulate
    from myometrium.experiments.base import Profile
    from myometrium.experiments.noise import _config, scale
    from myometrium.observers import AbstractObserver, MemoryRecorder, RunInfo

    class FedOnly(AbstractObserver):
        """Fed V every step, computes nothing."""

        fields = ("V",)
        stride = 1

        def update(self, first_step, data, active):
            pass

        def result(self):
            import xarray as xr

            return xr.Dataset()

    seed = scale(Profile("quick")).seed
    base = {"L": a.L, "D": 1.0, "nc": a.nc, "alpha": a.alpha, "sigma": 0.05, "dt": 0.1, "seed": seed, "M": 1}

    def cfg(steps: int, eq: int):
        return _config(dict(base, steps=steps, eq=eq))

    # warm the kernels (the engine's and the labeller's) on a small lattice
    simulate(_config(dict(base, L=8, steps=50, eq=10)), member_ids=[a.member],
             observers=[WaveClusterObserver(THRESHOLDS, tau_mean=20.0)])

    # 1. the recorded activity field
    t = time.perf_counter()
    ds = simulate(cfg(a.burn + a.frames, a.burn), member_ids=[a.member], observers=[MemoryRecorder(("V",), stride=1)])
    V = ds["rec_V"].values[0]  # (burn + frames, L, L)
    print(f"recorded {V.shape[0]} frames at L = {a.L} in {time.perf_counter() - t:.1f} s "
          f"(n_c = {a.nc}, alpha = {a.alpha}, sigma = 0.05, realisation {a.member})")
    b05 = activity_volume(V, 0.05, dt=0.1, tau_mean=200.0, start=a.burn)
    print(f"active fraction of site-time after the burn-in, threshold 0.05: {b05.mean():.2e}")

    # 2. the observer's per-frame work on the recorded frames
    info = RunInfo(n_members=1, L=a.L, dt=0.1, steps=V.shape[0], t_eq=a.burn,
                   controlled=np.zeros((1, a.L, a.L), bool), n_p=np.ones((1, a.L, a.L), int))
    fps, cps, results = {}, {}, {}
    n_lab = V.shape[0] - a.burn  # frames labelled (the others only move the running mean)
    for r in range(a.rounds):
        for lab in (("compiled", "scipy") if r % 2 == 0 else ("scipy", "compiled")):
            obs = WaveClusterObserver(THRESHOLDS, labeller=lab)
            obs.setup(info)
            t, c = time.perf_counter(), time.process_time()
            for k0 in range(0, V.shape[0], a.chunk):
                obs.update(1 + k0, {"V": V[None, k0 : k0 + a.chunk]}, np.ones(1, bool))
            res = obs.result()
            fps.setdefault(lab, []).append(n_lab / (time.perf_counter() - t))
            cps.setdefault(lab, []).append(n_lab / (time.process_time() - c))
            results[lab] = res
    same = results["compiled"].identical(results["scipy"])
    n_cl = [int(x) for x in results["compiled"]["wave_n_clusters"].values[0]]
    print(f"observer, {len(THRESHOLDS)} thresholds, labelled frames per wall second, per round: "
          + "; ".join(f"{k} {', '.join(f'{x:.0f}' for x in v)}" for k, v in fps.items()))
    print("  per CPU second: " + "; ".join(f"{k} {', '.join(f'{x:.0f}' for x in v)}" for k, v in cps.items()))
    print(f"  clusters per threshold {n_cl}; identical Datasets: {same}; speed-up "
          f"{max(fps['compiled']) / max(fps['scipy']):.1f}x wall, {max(cps['compiled']) / max(cps['scipy']):.1f}x CPU "
          "(best rounds)")
    bare = {}
    for _ in range(a.rounds):
        for name, cls in (("compiled", CompiledClusterLabeller), ("scipy", StreamingClusterLabeller)):
            lab = cls((a.L, a.L))
            c = time.process_time()
            for k0 in range(0, b05.shape[0], a.chunk):
                lab.push(b05[k0 : k0 + a.chunk])
            lab.flush()
            bare.setdefault(name, []).append(b05.shape[0] / (time.process_time() - c))
    print("bare labeller, one binary volume (threshold 0.05), frames per CPU second, per round: "
          + "; ".join(f"{k} {', '.join(f'{x:.0f}' for x in v)}" for k, v in bare.items()))

    # 3. one Fig. 2d-like task
    task = cfg(a.steps, a.eq)
    runs = {
        "simulation alone": lambda: simulate(task, member_ids=[a.member]),
        "with a do-nothing observer": lambda: simulate(task, member_ids=[a.member], observers=[FedOnly()]),
        "with compiled observer": lambda: simulate(task, member_ids=[a.member], observers=[WaveClusterObserver(THRESHOLDS)]),
        "with scipy observer": lambda: simulate(task, member_ids=[a.member],
                                                observers=[WaveClusterObserver(THRESHOLDS, labeller="scipy")]),
    }
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for r in range(a.rounds):
        order = list(runs) if r % 2 == 0 else list(runs)[::-1]
        for k in order:
            t, c = time.perf_counter(), time.process_time()
            runs[k]()
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(time.process_time() - c)
    print(f"Fig. 2d-like task, L = {a.L}, {a.steps} steps (T_eq = {a.eq}), {len(THRESHOLDS)} thresholds, "
          f"{a.threads} Numba thread(s):")
    for name, tab in (("wall", wall), ("CPU", cpu)):
        alone = statistics.median(tab["simulation alone"])
        for k, v in tab.items():
            print(f"  {name:4s} {k:27s} " + ", ".join(f"{x:.2f} s" for x in v)
                  + f"  (median {statistics.median(v):.2f} s, {statistics.median(v) / alone:.2f}x the simulation alone)")


if __name__ == "__main__":
    main()
