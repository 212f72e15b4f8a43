"""Interleaved A/B of two versions of the engine in one process.

    python benchmarks/ab_interleaved.py PKG_A PKG_B [--L 64] [--members 16] [--steps 200]
                                        [--rounds 12] [--threads 2] [--noise] [--backend sweep]

PKG_A, PKG_B are ``myometrium`` package folders (say ``src/myometrium`` and the same folder of a
``git worktree`` of another commit). Each is copied to a temporary folder under a name of its own and
imported, so both are compiled and run in the same process, alternately (A B, B A, ...). The
per-round ratio B / A cancels most of a shared machine's drift (on a shared VM absolute rates move by
+-20-40% within minutes; BENCHMARKS.md). Prints the median rates and the median and
interquartile range of the ratio. The first round compiles (minutes, cached in the copies).
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("packages", nargs=2, type=Path)
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--members", type=int, default=16)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=12)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--backend", default="sweep")
    a = ap.parse_args()

    for pkg in a.packages:
        if not (pkg / "engine.py").is_file():
            ap.error(f"packages: {pkg} is not a myometrium package folder (no engine.py)")  # exit 2
    tmp = Path(tempfile.mkdtemp(prefix="myo_ab_"))
    names = []
    for i, pkg in enumerate(a.packages):
        name = f"myo_ab{i}"
        shutil.copytree(pkg, tmp / name, ignore=shutil.ignore_patterns("__pycache__"))
        names.append(name)
    sys.path.insert(0, str(tmp))
    import numba

    numba.set_num_threads(a.threads)
    sims, cfgs = [], []
    for name in names:
        sim = importlib.import_module(name + ".engine").simulate
        config = importlib.import_module(name + ".bench")._config
        sim(config(a.L, a.members, a.noise, 10), backend=a.backend)  # compile
        sims.append(sim)
        cfgs.append(config(a.L, a.members, a.noise, a.steps))
    rates = [[], []]
    for r in range(a.rounds):
        for i in ((0, 1) if r % 2 == 0 else (1, 0)):
            t0 = time.perf_counter()
            sims[i](cfgs[i], backend=a.backend)
            rates[i].append(a.steps * a.L * a.L * a.members / (time.perf_counter() - t0))
    ratio = [b / x for x, b in zip(rates[0], rates[1])]
    q1, _, q3 = statistics.quantiles(ratio, n=4)
    for pkg, rs in zip(a.packages, rates):
        print(f"{str(pkg):40s} median {statistics.median(rs):.3e}  best {max(rs):.3e} site-steps/s")
    print(f"B / A: median {statistics.median(ratio):.3f}, interquartile range [{q1:.3f}, {q3:.3f}]"
          f" over {a.rounds} rounds")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
