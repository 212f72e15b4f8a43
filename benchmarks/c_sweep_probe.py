"""The engine's sweep written a second time, in C, compiled by gcc: same bits? how fast?

    python benchmarks/c_sweep_probe.py [--members 16] [--steps 300] [--rounds 10] [--threads 2]
                                       [--variant carry|recompute] [--cflags "-O3 ..."] [--json]

``benchmarks/c_sweep/sweep.c`` is an independent C version of one deterministic RK4 step of the
single-sweep kernel (``kernels/sweep.py``: tau = 0, sigma = 0, no window sums, L = 64 fixed), with
the same expressions in the same order. This script compiles it with gcc (``-ffp-contract=off``:
no fused multiply-adds beyond the explicit ``fma()`` calls), loads it with ctypes, checks that it
gives the engine's bits from the same tissues, and then times the two alternately in one process
(A B, B A, ...; batch of members, one member per thread, OpenMP in C, Numba's threads in the
engine). The engine's time is its own ``wall_s`` (the kernel loop of ``simulate``, set-up excluded).

The question it answers is whether the engine's rate on this machine is limited by what Numba and
LLVM make of the algorithm, or by the algorithm on the machine: a second compiler on the same
algorithm. Needs gcc with OpenMP (exit status 2 with a message if it is missing).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "c_sweep" / "sweep.c"
DEFAULT_CFLAGS = "-O3 -march=native -mprefer-vector-width=512"
L = 64
#: "carry": the site-local stage values (g, Vp, mu and their accumulators) carried from stage to
#: stage in rings (the engine's algorithm with a delay); "recompute": every stage recomputes them
#: from the old state and the V stage inputs (stage 4 too, where the engine recomputes in stages 2
#: and 3 only). Both give the engine's bits.
VARIANTS = ("carry", "recompute")


def build(cflags: str, out: Path) -> ctypes.CDLL:
    cc = shutil.which("gcc")
    if cc is None:
        print("c_sweep_probe: gcc not found on PATH (needed to compile benchmarks/c_sweep/sweep.c)",
              file=sys.stderr)
        sys.exit(2)
    so = out / "sweep.so"
    cmd = [cc, *cflags.split(), "-ffp-contract=off", "-fopenmp", "-fPIC", "-shared", f"-DLL={L}",
           "-o", str(so), str(SOURCE), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        print(res.stderr, file=sys.stderr)
        sys.exit(2)
    lib = ctypes.CDLL(str(so))
    d = ctypes.POINTER(ctypes.c_double)
    lib.advance.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, d, d, d, d, d, d, d, d, ctypes.c_int, ctypes.c_int]
    lib.advance.restype = ctypes.c_int
    return lib


def ptr(a: np.ndarray):
    """A C double pointer to a contiguous float64 array."""
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class CKernel:
    """The C sweep on a batch: the tissues of ``cfg`` (members 0 .. B-1), gain constant."""

    def __init__(self, lib: ctypes.CDLL, cfg, variant: str = "carry", threads: int = 2):
        from myometrium.engine import tissues_for
        from myometrium.model.equations import pack_params

        if cfg.tissue.L != L or cfg.control.tau != 0 or cfg.noise.sigma != 0:
            raise ValueError(f"the C sweep runs L = {L}, tau = 0, sigma = 0 only")
        self.lib, self.variant, self.threads = lib, VARIANTS.index(variant), threads
        self.B = B = cfg.members
        self.tis = tissues_for(cfg, range(B))
        self.prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, cfg.integration.dt,
                               cfg.integration.vmax)
        self.alpha = np.full(B, float(cfg.control.alpha))
        self.stride = L * L + 40  # members a padded slot apart, as in the engine's packed buffer
        self.npc = self._fill([t.n_p * cfg.cell.Cr for t in self.tis])
        self.cg = self._fill([t.ctrl * cfg.control.gamma for t in self.tis])

    def _fill(self, fields):
        a = np.zeros((self.B, self.stride))
        a[:, :L * L] = np.stack([np.ravel(f) for f in fields])
        return a

    def run(self, n: int):
        """(V, g, Vp, mu) after n steps from the tissues' initial state, each (B, L, L), and the
        wall time of the kernel call."""
        st = [self._fill([t.init[i] for t in self.tis]) for i in range(4)]
        t0 = time.perf_counter()
        nbad = self.lib.advance(self.B, n, self.stride, *(ptr(s) for s in st), ptr(self.npc),
                                ptr(self.cg), ptr(self.alpha), ptr(self.prm), self.threads, self.variant)
        wall = time.perf_counter() - t0
        if nbad:
            raise RuntimeError(f"{nbad} members diverged in the C kernel")
        return [s[:, :L * L].reshape(self.B, L, L) for s in st], wall


def compare(ds, state) -> tuple[bool, float]:
    """Whether the engine's final (V, g, Vp, mu) in ``ds`` equal ``state`` bit for bit, and the
    largest absolute difference."""
    same, maxdiff = True, 0.0
    for name, c in zip(("V", "g", "Vp", "mu"), state):
        e = ds[name].values
        same &= bool(np.array_equal(e, c))
        maxdiff = max(maxdiff, float(np.max(np.abs(e - c))))
    return same, maxdiff


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--members", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cflags", default=DEFAULT_CFLAGS)
    ap.add_argument("--variant", choices=VARIANTS, default="carry")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    for name in ("members", "steps", "rounds", "threads"):
        if getattr(a, name) < 1:
            ap.error(f"--{name}: must be >= 1, got {getattr(a, name)}")  # exit 2

    import numba

    from myometrium.bench import _config
    from myometrium.engine import simulate

    numba.set_num_threads(a.threads)
    tmp = Path(tempfile.mkdtemp(prefix="myo_csweep_"))
    lib = build(a.cflags, tmp)
    B = a.members
    cfg = _config(L, B, False, a.steps, window=False)
    ck = CKernel(lib, cfg, a.variant, a.threads)
    same, maxdiff = compare(simulate(cfg, backend="sweep"), ck.run(a.steps)[0])

    rates = {"engine": [], "c": []}
    work = a.steps * L * L * B
    for r in range(a.rounds):
        for who in (("engine", "c") if r % 2 == 0 else ("c", "engine")):
            if who == "engine":
                wall = float(simulate(cfg, backend="sweep").attrs["wall_s"])
            else:
                wall = ck.run(a.steps)[1]
            rates[who].append(work / wall)
    ratio = [c / e for e, c in zip(rates["engine"], rates["c"])]
    q1, _, q3 = statistics.quantiles(ratio, n=4) if len(ratio) > 1 else (ratio[0], 0, ratio[0])
    out = {
        "L": L, "members": B, "steps": a.steps, "variant": a.variant, "rounds": a.rounds, "threads": a.threads,
        "cflags": a.cflags + " -ffp-contract=off -fopenmp",
        "gcc": subprocess.run(["gcc", "-dumpfullversion"], capture_output=True, text=True).stdout.strip(),
        "bit_identical": same, "max_abs_diff": maxdiff,
        "engine_median": statistics.median(rates["engine"]), "engine_best": max(rates["engine"]),
        "c_median": statistics.median(rates["c"]), "c_best": max(rates["c"]),
        "c_over_engine_median": statistics.median(ratio), "c_over_engine_iqr": [q1, q3],
    }
    shutil.rmtree(tmp, ignore_errors=True)
    if a.json:
        print(json.dumps(out))
        return
    print(f"gcc {out['gcc']} {out['cflags']}")
    print(f"same bits as the engine after {a.steps} steps: {same} (max |diff| {maxdiff:.3g})")
    for who in ("engine", "c"):
        print(f"{who:7s} median {out[who + '_median']:.3e}  best {out[who + '_best']:.3e} site-steps/s")
    print(f"C / engine: median {out['c_over_engine_median']:.3f}, interquartile range [{q1:.3f}, {q3:.3f}]"
          f" over {a.rounds} rounds")


if __name__ == "__main__":
    main()
